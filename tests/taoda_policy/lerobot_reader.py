"""Reads a dataset with LeRobot's own ``LeRobotDataset`` and saves what it returned (run in .venv-lerobot).

    .venv-lerobot/bin/python tests/taoda_policy/lerobot_reader.py DATASET_DIR OUT.npz

Not a test itself: ``test_lerobot_format.py`` runs it in LeRobot's environment and compares.
"""

import json
import sys

import numpy as np
from ledataset.datasets.lerobot_dataset import LeRobotDataset


def main(root: str, out: str) -> None:
    ds = LeRobotDataset("local/taoda", root=root)
    frames = [ds[i] for i in range(ds.num_frames)]
    arrays = {}
    for key in frames[0]:
        if key == "task":
            continue
        arrays[key] = np.stack([f[key].numpy() for f in frames])
    meta = {"num_episodes": ds.num_episodes, "num_frames": ds.num_frames, "fps": ds.fps,
            "tasks": [f["task"] for f in frames], "codebase_version": ds.meta.info["codebase_version"],
            "stats_keys": sorted(ds.meta.stats)}
    np.savez(out, meta=json.dumps(meta), **arrays)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
