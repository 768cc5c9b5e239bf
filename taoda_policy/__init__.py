"""TAO-DA dual-arm VLA policy: model, dataset format, training, offline evaluation.

Imports nothing of the simulator; consumes numpy arrays and strings. This top level is
kept light (no torch import) so `taoda_policy.client.BasePolicy` is cheap to use; the
model lives in submodules: `config`, `data`, `tokenizer`, `routing`, `encoder`, `dae`,
`model`, `features`, `checkpoint`, `policy`, `train`, `evaluate`, `cli`, `hf_encoder`.
"""

from taoda_policy.client import ActionChunk, BasePolicy
from taoda_policy.errors import (CheckpointError, ConfigError, DatasetError, EncoderError, ObservationError,
                                 PolicyError, TokenizerError)

__all__ = ["ActionChunk", "BasePolicy", "PolicyError", "ConfigError", "DatasetError", "TokenizerError",
           "CheckpointError", "ObservationError", "EncoderError"]
