"""Demonstration recording: scripted-expert rollouts of the G1 tasks written as TAO-DA datasets.

Every control step of a kept episode stores the three policy views (rendered without shadows
at policy resolution), both arms' states (7 joints + gripper opening), both arms' actions
(7 joint targets + gripper command), the normalised progress t/T, and pretraining targets for
the frozen encoder (:data:`TARGET_DIM` numbers: the task object's position and both TCPs, in
the robot's base frame [m]). Per episode: an instruction sampled from the task's pool, the
route label r = [r_L, r_R] and the task name. Episodes the expert failed are not written but
counted. ``meta/demos_attempts.jsonl`` records every attempted (task, seed) so an interrupted
run resumes where it stopped.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.g1 import constants as GK
from agents.g1 import model as GM
from agents.g1.controller import world_to_base
from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.errors import RestaurantError
from restaurant.experts.base import EpisodeResult, run_episode
from restaurant.experts.registry import EXPERTS
from restaurant.tasks.registry import load as load_task
from taoda_policy.constants import TASK_NAMES
from taoda_policy.data import DatasetWriter

TARGET_DIM = 9  # object xyz, left TCP xyz, right TCP xyz, base frame [m]
ATTEMPTS = "meta/demos_attempts.jsonl"


def g1_tasks() -> list[str]:
    """G1 tasks that have an expert, in the policy's task order."""
    return [t for t in TASK_NAMES if t in EXPERTS]


def episode_seed(seed: int, task: str, i: int) -> int:
    """Seed of episode ``i`` of ``task``: independent streams per task from one run seed."""
    return int(np.random.SeedSequence([seed, TASK_NAMES.index(task), i]).generate_state(1)[0])


@dataclass
class _Recorder:
    """Collects one episode's per-step arrays in the on_step callback."""

    steps: dict[str, list]

    @classmethod
    def new(cls) -> "_Recorder":
        keys = ("ego", "left_wrist", "right_wrist", "left_state", "right_state", "left_action", "right_action",
                "targets")
        return cls({k: [] for k in keys})

    def __call__(self, env: RestaurantEnv, rid: str, action: np.ndarray, expert, k: int) -> None:
        robot: GM.G1Robot = env.robots[rid]
        d = env.data
        for view, img in env.render_views(rid).items():
            self.steps[view].append(img)
        for side in GK.SIDES:
            self.steps[f"{side}_state"].append(robot.arm_state(d, side))
            self.steps[f"{side}_action"].append(np.r_[action[GM.ACTION_ARM[side]],
                                                      action[GM.ACTION_GRIPPER[side]]].astype(np.float32))
        base, lift = robot.base_pose(d), robot.torso_lift(d)
        name = expert.task.target(env.view, expert.params)
        obj = d.xpos[env.view.props[name].body] if name else d.xpos[robot.root_body]
        pts = [obj] + [d.site_xpos[robot.grippers[s].tcp_site_id] for s in GK.SIDES]
        self.steps["targets"].append(np.concatenate([world_to_base(base, p, None, lift)[0] for p in pts]).astype(np.float32))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.steps.items()}


def _read_attempts(root: Path) -> list[dict]:
    path = root / ATTEMPTS
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def record(tasks: list[str], episodes: int, seed: int, out: str | Path, show_progress: bool = True) -> dict:
    """Records ``episodes`` attempts per task into the dataset at ``out`` (resumable); returns a summary.

    The summary maps each task to {"kept", "failed", "frames"} and carries "frames_per_s" of
    this call's recording throughput (policy-resolution frames per wall second).
    """
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    unknown = [t for t in tasks if t not in EXPERTS or "g1" not in load_task(t).robot_types]
    if unknown:
        raise RestaurantError(f"no G1 expert for task(s) {unknown}; G1 tasks with experts: {g1_tasks()}")
    if episodes < 1:
        raise RestaurantError(f"--episodes must be >= 1, got {episodes}")
    root = Path(out)
    writer = DatasetWriter(root, target_dim=TARGET_DIM)
    attempts = _read_attempts(root)
    done = {(a["task"], a["i"]) for a in attempts if a.get("seed") == seed}
    env = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=600.0, n_guests=0))
    todo = [(t, i) for t in tasks for i in range(episodes) if (t, i) not in done]
    frames, t0 = 0, time.perf_counter()
    log = (root / ATTEMPTS).open("a")
    columns = [TextColumn("[bold]demos[/] {task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    with Progress(*columns, disable=not show_progress) as bar:
        job = bar.add_task("", total=len(todo))
        for task, i in todo:
            bar.update(job, description=task)
            rec = _Recorder.new()
            res: EpisodeResult = run_episode(env, task, episode_seed(seed, task, i), EXPERTS[task], on_step=rec)
            entry = {"task": task, "i": i, "seed": seed, "success": res.success, "reason": res.reason,
                     "steps": res.steps}
            if res.success and res.steps >= 2:
                arrays = rec.arrays()
                entry["episode_index"] = writer.add_episode(arrays, res.instruction, res.route, task)
                frames += res.steps
            log.write(json.dumps(entry, sort_keys=True) + "\n")
            log.flush()
            os.fsync(log.fileno())
            bar.advance(job)
    log.close()
    env.close()
    elapsed = time.perf_counter() - t0
    summary: dict = {}
    for a in _read_attempts(root):
        s = summary.setdefault(a["task"], {"kept": 0, "failed": 0, "frames": 0})
        if a["success"]:
            s["kept"] += 1
            s["frames"] += a["steps"]
        else:
            s["failed"] += 1
    summary["frames_per_s"] = frames / elapsed if elapsed > 0 and frames else 0.0
    return summary
