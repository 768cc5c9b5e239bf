"""Our demonstrations are LeRobot format v3.0: LeRobot's own reader opens a recorded dataset and
returns, frame by frame, what our loader returns.

LeRobot's reader runs in its own environment (``scripts/ensure-lerobot-env``; ``./run-tests --all``
builds it): its torchvision wheels need PyPI's CUDA torch, not the CPU torch this project pins.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from restaurant.demos import record
from taoda_policy.data import DemoDataset

ROOT = Path(__file__).resolve().parents[2]
LEROBOT_PYTHON = ROOT / ".venv-lerobot" / "bin" / "python"


@pytest.mark.slow
def test_lerobot_reads_a_recorded_dataset_as_we_do(tmp_path):
    if not LEROBOT_PYTHON.exists():
        pytest.fail(f"{LEROBOT_PYTHON} is missing: run scripts/ensure-lerobot-env (./run-tests --all does)")
    data = tmp_path / "demos"
    record(["bottle_grasping", "green_tea"], 1, seed=3, out=data, show_progress=False)
    out = tmp_path / "lerobot.npz"
    proc = subprocess.run([str(LEROBOT_PYTHON), str(Path(__file__).with_name("lerobot_reader.py")), str(data), str(out)],
                          capture_output=True, text=True, timeout=600, env={"HF_HUB_OFFLINE": "1", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = np.load(out)
    meta = json.loads(str(got["meta"]))
    ours = DemoDataset(data)
    assert meta["codebase_version"] == "v3.0" and meta["fps"] == 20
    assert meta["num_episodes"] == len(ours) == 2 and meta["num_frames"] == ours.num_frames
    assert {"observation.state", "action", "observation.images.ego", "progress"} <= set(meta["stats_keys"])
    start = 0
    for i in range(len(ours)):
        ep = ours.episode(i)
        rows = slice(start, start + ep.meta.length)
        start += ep.meta.length
        assert set(meta["tasks"][rows]) == {ep.meta.instruction}, "LeRobot's task text is the instruction"
        np.testing.assert_array_equal(got["observation.state"][rows], np.concatenate([ep.left_state, ep.right_state], 1))
        np.testing.assert_array_equal(got["action"][rows], np.concatenate([ep.left_action, ep.right_action], 1))
        np.testing.assert_array_equal(got["action.tcp"][rows][:, :10], ep.tcp_action["left"])
        np.testing.assert_array_equal(got["observation.targets"][rows], ep.targets)
        np.testing.assert_array_equal(got["progress"][rows], ep.progress)
        np.testing.assert_array_equal(got["episode_index"][rows], i)
        for view in ("ego", "left_wrist", "right_wrist"):  # LeRobot: (C, H, W) float in [0, 1]
            pixels = np.rint(got[f"observation.images.{view}"][rows] * 255).astype(np.uint8).transpose(0, 2, 3, 1)
            np.testing.assert_array_equal(pixels, ep.images[view])
    assert start == meta["num_frames"]
