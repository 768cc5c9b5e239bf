"""The one exception tree of `taoda_policy`.

Everything this package raises on purpose derives from `PolicyError`, so a caller
(the restaurant runner, a CLI wrapper) can catch the package's failures in one place
and still tell them apart by subclass.
"""

from __future__ import annotations


class PolicyError(Exception):
    """Root of every error raised on purpose by `taoda_policy`."""


class ConfigError(PolicyError, ValueError):
    """An unknown config name or an invalid config file (JSON)."""


class DatasetError(PolicyError):
    """A demonstration dataset is missing, corrupt, or does not match its schema."""


class TokenizerError(PolicyError, ValueError):
    """An instruction cannot be tokenized (e.g. it is empty)."""


class CheckpointError(PolicyError):
    """A checkpoint is corrupt, incomplete, or does not match its config."""


class ObservationError(PolicyError, ValueError):
    """An observation given to a policy lacks a key or has a wrong shape / dtype."""


class EncoderError(PolicyError):
    """A visual encoder (e.g. real SigLIP weights) cannot be loaded."""
