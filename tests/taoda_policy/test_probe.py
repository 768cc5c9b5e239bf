"""The localisation probe: features that carry the positions give small errors, features that do not, large."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from taoda_policy.errors import CheckpointError
from taoda_policy.evaluate import NEAR_M, probe_localisation

NEAR_KEY = f"prop from the nearer hand (within {NEAR_M * 100:.0f} cm)"


def _targets(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 21) targets in the G1 layout: 3 prop slots (xyz, cos, sin), left TCP, right TCP [m]; the left
    hand is near the first prop in half of the frames."""
    y = np.zeros((n, 21), np.float32)
    y[:, :3] = rng.uniform([0.3, -0.2, 0.7], [0.5, 0.2, 0.9], (n, 3))
    y[:, 15:18] = y[:, :3] + rng.normal(0, 0.2, (n, 3))
    near = np.arange(n) % 2 == 0
    y[near, 15:18] = y[near, :3] + rng.uniform(-0.05, 0.05, (int(near.sum()), 3))
    y[:, 18:21] = rng.uniform([0.3, -0.4, 0.7], [0.5, -0.2, 0.9], (n, 3))
    return y


def _run(tmp_path, informative: bool):
    rng = np.random.default_rng(0)
    proj = rng.normal(size=(21, 32)).astype(np.float32)
    for split, n in (("train", 4000), ("held_out", 500)):
        y = _targets(rng, n)
        x = y @ proj if informative else rng.normal(size=(n, 32)).astype(np.float32)
        vis = torch.as_tensor(x).reshape(n, 2, 16)
        (tmp_path / "cache").mkdir(exist_ok=True)
        save_file({"vis": vis, "e_full": vis.clone(), "targets": torch.as_tensor(y)}, str(tmp_path / "cache" / f"{split}.safetensors"))
    (tmp_path / "run_config.json").write_text(json.dumps({"model": {"pretrain_from_vl": False}}))
    return probe_localisation(tmp_path, steps=1500)


def test_features_that_carry_the_positions_localise(tmp_path):
    res = _run(tmp_path, informative=True)
    assert res["held_out_frames"] == 500 and res["features"] == "V"
    assert res["prop"]["median_cm"] < 1.5
    assert res[NEAR_KEY]["frames"] >= 200  # the left hand's near frames (right hand and far frames excluded)
    assert res[NEAR_KEY]["median_cm"] < 2.0


def test_features_without_the_positions_do_not(tmp_path):
    res = _run(tmp_path, informative=False)
    assert res["prop"]["median_cm"] > 5.0
    assert res[NEAR_KEY]["median_cm"] > 5.0


def test_a_run_without_a_cache_is_one_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="train the run first"):
        probe_localisation(tmp_path)
