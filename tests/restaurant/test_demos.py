"""Demonstrations: recorded through the real env and renderer, written in the TAO-DA format, loaded back."""

import json

import numpy as np
import pytest

from restaurant.demos import ATTEMPTS, TARGET_DIM, g1_tasks, record
from restaurant.errors import RestaurantError
from taoda_policy.data import DemoDataset


def test_record_resume_and_load_back(tmp_path):
    tasks = ["bottle_grasping", "green_tea"]
    summary = record(tasks, 1, seed=3, out=tmp_path, show_progress=False)
    assert summary["bottle_grasping"]["kept"] == 1 and summary["green_tea"]["kept"] == 1
    assert summary["frames_per_s"] > 0
    # Resuming the same command records nothing new.
    again = record(tasks, 1, seed=3, out=tmp_path, show_progress=False)
    assert again["frames_per_s"] == 0.0
    attempts = [json.loads(line) for line in (tmp_path / ATTEMPTS).read_text().splitlines()]
    assert len(attempts) == 2
    ds = DemoDataset(tmp_path)
    assert len(ds) == 2
    for i in range(len(ds)):
        ep = ds.episode(i)
        meta = ep.meta
        assert meta.task in tasks and meta.instruction
        if meta.task == "green_tea":
            assert tuple(meta.route) == (1, 0)  # the task's arm mode is left
        t = meta.length
        assert ep.images["ego"].shape == (t, 64, 64, 3) and ep.images["ego"].dtype == np.uint8
        assert ep.left_state.shape == (t, 8) and ep.right_action.shape == (t, 8)
        assert ep.targets.shape == (t, TARGET_DIM)
        np.testing.assert_allclose(ep.progress[[0, -1]], [0.0, 1.0])
        assert ep.images["ego"].std() > 5, "policy views must show the scene"


def test_every_g1_task_with_an_expert_is_recordable():
    assert {"steamer_delivery_left", "tea_pouring", "wipe_table"} <= set(g1_tasks())


def test_bad_requests_are_refused(tmp_path):
    with pytest.raises(RestaurantError, match="no G1 expert for task"):
        record(["guide_party"], 1, 0, tmp_path, show_progress=False)
    with pytest.raises(RestaurantError, match="--episodes must be >= 1, got 0"):
        record(["bottle_grasping"], 0, 0, tmp_path, show_progress=False)
