"""The shipped checkpoint loads through the checked loader and produces chunks for a G1 observation."""

import numpy as np
import torch

from taoda_policy.checkpoint import SHIPPED_CHECKPOINT
from taoda_policy.policy import TaoDaPolicy


def test_shipped_checkpoint_acts():
    torch.set_num_threads(1)
    policy = TaoDaPolicy.from_checkpoint(SHIPPED_CHECKPOINT)
    assert policy.model.cfg.variant == "dual_tower"
    rng = np.random.default_rng(0)
    obs = {k: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for k in ("ego", "left_wrist", "right_wrist")}
    obs["left_state"] = np.zeros(8, np.float32)
    obs["right_state"] = np.zeros(8, np.float32)
    chunk = policy.act(obs, "with your left hand, put the steamer on the table")
    assert chunk.left.shape == (16, 8) and chunk.right.shape == (16, 8)
    assert tuple(chunk.route) == (1, 0) and chunk.route_source == "rule"
    # The inactive (right) arm holds its state.
    np.testing.assert_allclose(chunk.right[:, :7], 0.0, atol=1e-6)
    assert 0.0 <= chunk.progress <= 1.0
