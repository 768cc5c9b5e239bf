"""Synthetic demonstrations for tests and benchmarks (no simulator needed).

Each episode: one coloured square (colour = task) at a random image position p ∈
[-0.7, 0.7]²; active arms move their 7 joints linearly from a random start to a goal
that is a fixed linear function of p, close the gripper half-way; inactive arms stay
still. Views: the ego view shows the square at p; a wrist view shows it (shifted)
only when its arm is active. Targets for encoder pretraining: p (2,).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from taoda_policy.constants import IMAGE_SIZE
from taoda_policy.data import DatasetWriter

SYNTHETIC_TASKS: dict[str, tuple[tuple[int, int], tuple[str, ...], tuple[int, int, int]]] = {
    "bottle_grasping": ((0, 1), ("grasp the bottle", "pick up the bottle", "take the bottle"), (220, 40, 40)),
    "fruit_grasping": ((1, 0), ("pick up the fruit", "grab the apple", "take the fruit"), (40, 200, 40)),
    "collaborative_tea": ((1, 1), ("make the tea together", "prepare collaborative tea", "serve the tea"),
                          (40, 60, 220)),
    "steamer_delivery_left": ((1, 0), ("deliver the steamer with your left arm", "bring the steamer basket"),
                              (220, 200, 40)),
}
"""task → (route, instruction pool, colour)."""

_GOAL_MAP = np.random.default_rng(1234).normal(0, 0.5, size=(2, 7, 2)).astype(np.float32)


def _draw(img: np.ndarray, p: np.ndarray, colour: tuple[int, int, int], half: int = 5) -> None:
    c = ((p + 1) / 2 * (IMAGE_SIZE - 1)).astype(int)
    img[max(0, c[1] - half): c[1] + half, max(0, c[0] - half): c[0] + half] = colour


def synthetic_episode(rng: np.random.Generator, task: str, length: int) -> tuple[dict, str, tuple[int, int]]:
    """One episode: (per-step arrays for `DatasetWriter.add_episode`, instruction, route)."""
    route, pool, colour = SYNTHETIC_TASKS[task]
    p = rng.uniform(-0.7, 0.7, size=2).astype(np.float32)
    steps: dict[str, np.ndarray] = {}
    bg = rng.integers(0, 40, size=(IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
    ego = bg.copy()
    _draw(ego, p, colour)
    views = {"ego": ego}
    for k, name in enumerate(("left_wrist", "right_wrist")):
        v = bg.copy()
        if route[k]:
            _draw(v, np.clip(p * 1.3 + (0.2 if k else -0.2), -1, 1), colour, half=9)
        views[name] = v
    for name, v in views.items():
        steps[name] = np.repeat(v[None], length, axis=0)
    alpha = np.linspace(0, 1, length, dtype=np.float32)[:, None]
    for k, arm in enumerate(("left", "right")):
        start = rng.uniform(-0.3, 0.3, size=7).astype(np.float32)
        goal = _GOAL_MAP[k] @ p if route[k] else start
        joints = start + alpha * (goal - start)
        grip = np.where(alpha[:, 0] < 0.5, 1.0, 0.0).astype(np.float32) if route[k] else np.ones(length, np.float32)
        state = np.concatenate([joints, grip[:, None]], axis=1)
        action = np.concatenate([state[1:], state[-1:]], axis=0)
        steps[f"{arm}_state"] = state.astype(np.float32)
        steps[f"{arm}_action"] = action.astype(np.float32)
    steps["targets"] = np.repeat(p[None], length, axis=0)
    return steps, str(rng.choice(pool)), route


def write_synthetic_dataset(root: str | Path, num_episodes: int, length: int = 24, seed: int = 0) -> Path:
    """Write (or resume up to) `num_episodes` synthetic episodes at `root`; target_dim 2."""
    writer = DatasetWriter(root, target_dim=2)
    tasks = list(SYNTHETIC_TASKS)
    for i in range(num_episodes):
        rng = np.random.default_rng([seed, i])  # per-episode stream: resuming gives the same episodes
        if writer.has_episode(i):
            continue
        task = tasks[i % len(tasks)]
        steps, instruction, route = synthetic_episode(rng, task, length)
        writer.add_episode(steps, instruction, route, task)
    return Path(root)
