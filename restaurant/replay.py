"""Replay: a recorded demonstration's own action labels, run as a policy through the closed-loop harness.

`ReplayPolicy` answers every call with the next chunk of the episode's recorded labels, exactly as a policy
that imitated them perfectly would: chunks of the model's horizon starting at the step it is called on, in the
dataset's action space (task space: the TCP pose the G1's IK turns into joint targets; joints otherwise), the
recorded route, and the recorded progress label t / (T − 1) as its claim. `replay_demos` starts each such
episode from the seed it was recorded on and judges it by the task's ground truth, with `policy_driven` as a
learned policy is run (`restaurant.closed_loop`). So its success rate is the ceiling that the action space,
the chunking, the IK and the claim at ``tau_done`` leave a policy: what a checkpoint loses beyond it is
imitation error, not the harness. Plain demonstrations only (a DART or perturbed-start episode's executed
actions are not its labels).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from restaurant.errors import RestaurantError
from taoda_policy.client import ActionChunk, BasePolicy
from taoda_policy.config import ModelConfig

HORIZON = ModelConfig.horizon  # the chunk length H a TAO-DA config has unless it says otherwise


class ReplayPolicy(BasePolicy):
    """One recorded episode (`taoda_policy.data.Episode`) as a policy: each call returns its labels
    a[k : k + H] (padded with the last), k the control steps executed since :meth:`reset`."""

    def __init__(self, episode, space: str = "tcp", horizon: int = HORIZON, exec_steps: int = 8) -> None:
        if space not in ("tcp", "joint"):
            raise ValueError(f"space must be 'tcp' or 'joint', got {space!r}")
        if space == "tcp" and episode.tcp_action is None:
            raise RestaurantError("this dataset has no TCP columns: replay it with space='joint'")
        self.episode, self.space, self.horizon = episode, space, horizon
        self.exec_steps = exec_steps  # the runner sets its own call period here
        self.reset()

    def reset(self) -> None:
        self._k = 0

    def act(self, observation: Mapping[str, np.ndarray], instruction: str) -> ActionChunk:
        ep = self.episode
        t = ep.meta.length
        rows = np.minimum(np.arange(self._k, self._k + self.horizon), t - 1)
        if self.space == "tcp":
            left, right = ep.tcp_action["left"][rows], ep.tcp_action["right"][rows]
        else:
            left, right = ep.left_action[rows], ep.right_action[rows]
        progress = float(ep.progress[min(self._k, t - 1)])
        self._k += self.exec_steps
        return ActionChunk(left=left.copy(), right=right.copy(), route=tuple(int(r) for r in ep.meta.route),
                           route_source="model", progress=progress, space=self.space)


@dataclass
class ReplayResult:
    """Per task: episodes replayed, successes and the failures' reasons."""

    task: str
    episodes: int = 0
    successes: int = 0
    reasons: Counter = field(default_factory=Counter)
    failed: list[int] = field(default_factory=list)  # dataset episode indices that failed

    def as_dict(self) -> dict:
        return {"task": self.task, "episodes": self.episodes, "successes": self.successes,
                "reasons": dict(sorted(self.reasons.items())), "failed_episodes": self.failed}


def replay_demos(root: str | Path, tasks: list[str] | None = None, episodes: int = 0, space: str = "tcp",
                 exec_steps: int = 8, show_progress: bool = True) -> dict[str, ReplayResult]:
    """Replays the plain demonstrations of ``root`` (``tasks``: all if None; at most ``episodes`` per task,
    0: all) through the closed-loop harness; → task → `ReplayResult`."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from restaurant.closed_loop import PolicyRunConfig, evaluate_episode
    from restaurant.demos import ATTEMPTS, episode_seed, g1_env_config, read_attempts
    from restaurant.env import RestaurantEnv
    from taoda_policy.data import DemoDataset

    root = Path(root)
    if not (root / ATTEMPTS).is_file():
        raise RestaurantError(f"{root} has no {ATTEMPTS}: replay needs the recording's attempt log (taoda demos)")
    if episodes < 0:
        raise RestaurantError(f"--episodes must be >= 0 (0: all), got {episodes}")
    if exec_steps < 1:
        raise RestaurantError(f"--exec-steps must be >= 1, got {exec_steps}")
    attempts = read_attempts(root)
    dataset = DemoDataset(root)
    known = sorted({a["task"] for a in attempts})
    unknown = sorted(set(tasks or ()) - set(known))
    if unknown:
        raise RestaurantError(f"no demonstrations of {unknown} in {root}; it holds {known}")
    todo, per_task = [], Counter()
    for a in attempts:
        plain = not a.get("dart_std") and not a.get("init_noise")
        if not (a["success"] and plain and "episode_index" in a) or (tasks and a["task"] not in tasks):
            continue
        if episodes and per_task[a["task"]] >= episodes:
            continue
        per_task[a["task"]] += 1
        todo.append(a)
    if not todo:
        raise RestaurantError(f"no plain demonstrations to replay in {root}")
    env = RestaurantEnv(g1_env_config())
    cfg = PolicyRunConfig(exec_steps=exec_steps)
    out: dict[str, ReplayResult] = {}
    columns = [TextColumn("[bold]replay[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeRemainingColumn()]
    try:
        with Progress(*columns, disable=not show_progress) as bar:
            job = bar.add_task("", total=len(todo))
            for a in todo:
                bar.update(job, description=a["task"])
                ep = dataset.episode(a["episode_index"], images=False)
                if ep.meta.task != a["task"] or ep.meta.length != a["steps"]:
                    raise RestaurantError(f"{root}: attempt {a['task']} #{a['i']} does not match dataset episode "
                                          f"{a['episode_index']} ({ep.meta.task}, {ep.meta.length} steps)")
                seed = episode_seed(a["seed"], a["task"], a["i"])  # a plain demonstration's stream
                o = evaluate_episode(env, ReplayPolicy(ep, space, exec_steps=exec_steps), a["task"], seed, cfg)
                r = out.setdefault(a["task"], ReplayResult(a["task"]))
                r.episodes += 1
                if o.success:
                    r.successes += 1
                else:
                    r.reasons[o.reason or "failed"] += 1
                    r.failed.append(int(a["episode_index"]))
                bar.advance(job)
    finally:
        env.close()
    return out
