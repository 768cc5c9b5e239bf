"""Closed-loop evaluation of a G1 arm policy (TAO-DA or any ``BasePolicy``) in the restaurant.

Each episode starts from the task expert's initial state (``Expert.setup``); from then on the
policy drives both arms and grippers from the three policy views, the arm states and the
instruction, in receding horizon (a chunk every ``exec_steps`` control steps). The base and
waist follow the expert's own schedule (TAO-DA outputs arm actions only; a G1's base is run
by its planner), so a policy must keep time with the task the way the demonstrations did.
Inference latency is modelled in sim time: a chunk requested at step k is used from step
k + ceil(latency / dt); until then the previous chunk keeps executing.

Disturbance conditions (the paper's real-robot table): ``random_init`` perturbs both arms'
initial joints by up to ``init_noise`` rad; ``inactive_disturbance`` adds persistent noise to
the seven-dimensional joint-state input of the task's inactive arm at every inference, the
active arm's state unchanged (the paper's protocol).

An arm that a chunk's route leaves inactive keeps its current joint targets: the policy's rows
for it say "hold" (they repeat the observed state), and holding the targets is that without
letting a disturbed observation, or gravity sag in the observed joints, walk the arm away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.g1 import constants as GK
from agents.g1 import model as GM
from restaurant.experts.base import EpisodeResult, Expert, run_episode
from restaurant.experts.registry import EXPERTS
from restaurant.env import RestaurantEnv

CONDITIONS = ("nominal", "random_init", "inactive_disturbance")


@dataclass(frozen=True)
class PolicyRunConfig:
    """How the policy is run in closed loop."""

    exec_steps: int = 8  # chunk steps executed before the next inference (receding horizon)
    latency_s: float = 0.0  # modelled inference latency [s] (sim time)
    condition: str = "nominal"  # one of CONDITIONS
    init_noise: float = 0.15  # random_init: uniform joint offset bound [rad]
    disturbance_std: float = 0.15  # inactive_disturbance: std of the noise on the inactive arm's joint state [rad]

    def __post_init__(self) -> None:
        if self.exec_steps < 1:
            raise ValueError(f"exec_steps must be >= 1, got {self.exec_steps}")
        if self.latency_s < 0:
            raise ValueError(f"latency_s must be >= 0, got {self.latency_s}")
        if self.condition not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {self.condition!r}")


def policy_driven(expert_cls: type[Expert], policy, cfg: PolicyRunConfig) -> type[Expert]:
    """An Expert class whose arms come from ``policy``; base, waist and timeline from ``expert_cls``."""

    class PolicyDriven(expert_cls):  # type: ignore[misc, valid-type]
        def setup(self) -> None:
            super().setup()
            policy.reset()
            self._k = 0
            self._chunk = None
            self._pending = None  # (arrival step, chunk) of a chunk still "in inference"
            self._instruction = self.task.sample_instruction(np.random.default_rng(self.rng.integers(1 << 31)),
                                                             self.params)
            self.routes: list[tuple[tuple[int, int], str, float]] = []
            label = self.task.route_label(self.params) if self.task.arm_mode is not None else (1, 1)
            self._disturbed = [side for side, r in zip(GK.SIDES, label) if not r]  # the task's inactive arm
            robot: GM.G1Robot = self.robot
            if cfg.condition == "random_init":
                lo, hi = np.array(GK.ARM_RANGES).T
                for side in GK.SIDES:
                    q = np.clip(robot.arm_qpos(self.env.data, side)
                                + self.rng.uniform(-cfg.init_noise, cfg.init_noise, GK.ARM_DOF), lo, hi)
                    self.env.data.qpos[robot.arms[side].qpos] = q
                    self.env.data.ctrl[robot.arms[side].ctrl] = q

        def _observe(self) -> dict[str, np.ndarray]:
            obs = dict(self.env.render_views(self.robot_id))
            for side in GK.SIDES:
                obs[f"{side}_state"] = self.robot.arm_state(self.env.data, side)
            if cfg.condition == "inactive_disturbance":
                for side in self._disturbed:
                    obs[f"{side}_state"][:7] += self.rng.normal(0.0, cfg.disturbance_std, GK.ARM_DOF).astype(np.float32)
            return obs

        def act(self) -> np.ndarray:
            base_action = super().act()  # the expert's base / waist schedule (its arm part is dropped)
            if self.failure:  # an expert IK failure on its virtual timeline must not end the policy's episode
                self.failure = None
            dt = self.env.config.control_dt
            if self._k % cfg.exec_steps == 0:
                chunk = policy.act(self._observe(), self._instruction)
                self.routes.append((tuple(chunk.route), chunk.route_source, float(chunk.progress)))
                delay = int(math.ceil(cfg.latency_s / dt - 1e-9))
                self._pending = (self._k + delay, chunk)
            if self._pending is not None and self._k >= self._pending[0]:
                self._chunk_start, self._chunk = self._pending
                self._pending = None
            a = base_action.copy()
            hold = self.robot.hold_action(self.env.data)
            for side in GK.SIDES:  # nothing arrived yet, or an inactive arm: keep the current targets
                a[GM.ACTION_ARM[side]] = hold[GM.ACTION_ARM[side]]
                a[GM.ACTION_GRIPPER[side]] = hold[GM.ACTION_GRIPPER[side]]
            if self._chunk is not None:
                i = min(self._k - self._chunk_start, self._chunk.left.shape[0] - 1)
                for side, arr, active in zip(GK.SIDES, (self._chunk.left, self._chunk.right), self._chunk.route):
                    if active:
                        a[GM.ACTION_ARM[side]] = arr[i, :7]
                        a[GM.ACTION_GRIPPER[side]] = arr[i, 7]
            self._k += 1
            return a

    PolicyDriven.__name__ = f"PolicyDriven{expert_cls.__name__}"
    return PolicyDriven


@dataclass(frozen=True)
class ClosedLoopResult:
    task: str
    condition: str
    successes: int
    episodes: int
    reasons: dict
    route_accuracy: float  # share of chunks whose route matched the task's label

    @property
    def rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0


def evaluate_task(env: RestaurantEnv, policy, task: str, seeds: list[int], cfg: PolicyRunConfig) -> ClosedLoopResult:
    """Runs ``policy`` on ``task`` for every seed; scored by the task's ground-truth predicates."""
    cls = policy_driven(EXPERTS[task], policy, cfg)
    reasons: dict[str, int] = {}
    ok, hit, total = 0, 0, 0
    for s in seeds:
        holder: dict = {}

        def on_step(env, rid, action, expert, k):
            holder["expert"] = expert

        res: EpisodeResult = run_episode(env, task, s, cls, on_step=on_step)
        ok += res.success
        reasons[res.reason] = reasons.get(res.reason, 0) + 1
        ex = holder.get("expert")
        if ex is not None and res.route is not None:
            hit += sum(tuple(r) == tuple(res.route) for r, _, _ in ex.routes)
            total += len(ex.routes)
    return ClosedLoopResult(task, cfg.condition, ok, len(seeds), reasons, hit / total if total else 0.0)
