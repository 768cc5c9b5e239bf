"""Shared fixtures of the taoda_policy tests: one thread (2 shared cores), tiny data."""

from __future__ import annotations

import numpy as np
import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A synthetic dataset of 12 episodes × 20 steps written with `DatasetWriter`."""
    from taoda_policy.synthetic import write_synthetic_dataset

    return write_synthetic_dataset(tmp_path_factory.mktemp("data") / "tiny", num_episodes=12, length=20, seed=0)


@pytest.fixture
def fake_observation():
    """Factory: `fake_observation(seed)` → a random observation following the G1 interface."""
    return make_fake_observation


def make_fake_observation(seed: int = 0) -> dict[str, np.ndarray]:
    """A random observation following the G1 interface."""
    rng = np.random.default_rng(seed)
    obs = {k: rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for k in ("ego", "left_wrist", "right_wrist")}
    obs["left_state"] = rng.uniform(-1, 1, 8).astype(np.float32)
    obs["right_state"] = rng.uniform(-1, 1, 8).astype(np.float32)
    return obs
