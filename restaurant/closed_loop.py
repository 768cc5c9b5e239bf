"""Closed-loop evaluation of a G1 arm policy (TAO-DA or any ``BasePolicy``) in the restaurant.

Each episode starts from the task expert's initial state (``Expert.setup``); from then on the
policy drives both arms and grippers from the three policy views, the arm states (and TCP
poses) and the episode's instruction, in receding horizon (a chunk every ``exec_steps``
control steps). The base and waist follow the expert's own schedule (TAO-DA outputs arm
actions only; a G1's base is run by its planner), so a policy must keep time with the task the
way the demonstrations did; the expert decides nothing else. **The episode is the policy's
own**: it ends when the policy claims it is done (the progress estimate of its newest chunk
reaches ``tau_done``; the robot then holds still while physics settles) or when the task's
budget runs out. Inference latency is modelled in sim time: a chunk requested at step k
arrives at step k + ceil(latency / dt), and everything it carries (arm targets, route,
progress, hence a claim) counts from then; until it arrives the previous chunk keeps executing.

A task-space chunk (``ActionChunk.space == "tcp"``: TCP poses in the torso frame) is turned
into joint targets by the G1's IK (mink), each executed step warm-started from the last
targets, as a G1 controller would.

Disturbance conditions (the paper's real-robot table): ``random_init`` perturbs both arms'
initial joints by up to ``init_noise`` rad; ``inactive_disturbance`` adds persistent noise to
the seven-dimensional joint-state input of the task's inactive arm at every inference, the
active arm's state unchanged (the paper's protocol; its TCP pose input is the pose of the
noised joints, as the robot's own forward kinematics would give).

An arm that a chunk's route leaves inactive keeps its current joint targets: the policy's rows
for it say "hold" (they repeat the observed state), and holding the targets is that without
letting a disturbed observation, or gravity sag in the observed joints, walk the arm away.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from agents.g1.controller import TcpKinematics
from restaurant.episode import EpisodeResult, perturb_arms, run_episode
from restaurant.experts.base import Expert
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
    tau_done: float = 0.9  # the policy claims the task done once its progress estimate reaches this (scenario default)
    privileged: bool = False  # the ceiling study only: the observation also carries the ground truth
    #   (``restaurant.demos.ground_truth``: the task's prop poses and both TCPs); never for a policy's result
    close_hold_s: float = 0.0  # a grasp reflex of the arm's controller: from the step a gripper's command falls
    #   below CLOSE_ONSET, that arm holds its joint targets this long [s] while the jaw closes (0: off)

    def __post_init__(self) -> None:
        if self.exec_steps < 1:
            raise ValueError(f"exec_steps must be >= 1, got {self.exec_steps}")
        if self.latency_s < 0:
            raise ValueError(f"latency_s must be >= 0, got {self.latency_s}")
        if self.condition not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {self.condition!r}")
        if not (0.0 < self.tau_done <= 1.0):
            raise ValueError(f"tau_done must be in (0, 1], got {self.tau_done}")
        if not self.close_hold_s >= 0:
            raise ValueError(f"close_hold_s must be >= 0, got {self.close_hold_s}")


CLOSE_ONSET = 0.5
"""A gripper command falling below this from above it is a close's onset (``PolicyRunConfig.close_hold_s``)."""


@functools.cache
def _kinematics() -> TcpKinematics:
    """One IK model pair per process (compiling it costs more than an episode's solves)."""
    return TcpKinematics()


def policy_driven(expert_cls: type[Expert], policy, cfg: PolicyRunConfig) -> type[Expert]:
    """An Expert class whose arms come from ``policy`` and whose end is the policy's claim; base and
    waist follow ``expert_cls``'s schedule."""

    class PolicyDriven(expert_cls):  # type: ignore[misc, valid-type]
        def setup(self) -> None:
            super().setup()
            self._begin_policy()

        def bind(self) -> str | None:
            """A shared world (the one-world trial): the expert binds its schedule to the world as it stands
            (base and waist follow it), then the policy's episode begins as after a staged setup."""
            why = super().bind()
            if why is None:
                self._begin_policy()
            return why

        def _begin_policy(self) -> None:
            if hasattr(policy, "exec_steps"):  # its call period here (a TAO-DA's progress cap counts it)
                policy.exec_steps = cfg.exec_steps
            policy.reset()
            self._k = 0
            self._chunk = None
            self._pending = None  # (arrival step, chunk) of a chunk still "in inference"
            self._claimed = False
            self._hold = None  # the action held after the claim
            self.expert_action: np.ndarray | None = None  # what the expert's schedule does this step, arms included
            self._kin = _kinematics()
            self._joint_targets: dict[str, np.ndarray] = {}
            self._grip_prev = {side: 1.0 for side in g1_consts.SIDES}  # the grasp reflex (close_hold_s): last command,
            self._reflex: dict[str, tuple[int, np.ndarray]] = {}  # ... and per arm (until step, held joint targets)
            self._instruction = self.instruction
            if self._instruction is None:
                raise ValueError("a policy-driven episode needs its instruction (EpisodeStepper sets it)")
            self.routes: list[tuple[tuple[int, int], str, float]] = []  # per arrived chunk: route, source, progress
            label = self.task.route_label(self.params) if self.task.arm_mode is not None else (1, 1)
            self._disturbed = [side for side, r in zip(g1_consts.SIDES, label) if not r]  # the task's inactive arm
            robot: g1_model.G1Robot = self.robot
            if cfg.condition == "random_init":
                perturb_arms(self.env, robot, self.rng, cfg.init_noise)

        @property
        def done(self) -> bool:
            return self._claimed

        def held_side(self) -> str | None:
            """By the robot's own feel alone, not the expert's schedule (its timeline is not the policy's): an
            arm whose jaw is closed on something, for a task that binds from the hand."""
            from restaurant.experts.g1_common import jaw_holds

            if not self.binds_from_hand:
                return None
            return next((s for s in g1_consts.SIDES if jaw_holds(self.robot, self.env.data, s)), None)

        @property
        def progress(self) -> float:
            return float(self.routes[-1][2]) if self.routes else 0.0

        def _observe(self) -> dict[str, np.ndarray]:
            d = self.env.data
            obs = dict(self.env.render_views(self.robot_id))
            obs.update(self.robot.observe_proprio(d))
            if cfg.condition == "inactive_disturbance":
                for side in self._disturbed:
                    obs[f"{side}_state"][:7] += self.rng.normal(0.0, cfg.disturbance_std,
                                                                g1_consts.ARM_DOF).astype(np.float32)
            for side in g1_consts.SIDES:
                obs[f"{side}_tcp"] = self._kin.pose(side, obs[f"{side}_state"][:7])
            if cfg.privileged:
                from restaurant.demos import ground_truth

                obs["ground_truth"] = ground_truth(self.env, self.robot_id, self.task.handled_objects(self.env.view,
                                                                                                      self.params))
            return obs

        def _arm_targets(self, side: str, row: np.ndarray, space: str) -> tuple[np.ndarray, float]:
            """One chunk row → (7 joint targets [rad], gripper command)."""
            if space == "tcp":
                q0 = self._joint_targets.get(side)
                if q0 is None:
                    q0 = self.env.data.ctrl[self.robot.arms[side].ctrl].copy()
                q = self._kin.joints(side, row[:9], q0)
                self._joint_targets[side] = q
                return q, float(row[9])
            return row[:7], float(row[7])

        def _close_reflex(self, side: str, q: np.ndarray, g: float, current: np.ndarray) -> np.ndarray:
            """The grasp reflex: at a close's onset (the command falls below CLOSE_ONSET) the arm keeps its
            current joint targets for ``close_hold_s``, then follows the chunk again (the rows it held over are
            skipped: the chunk's clock runs on)."""
            prev, self._grip_prev[side] = self._grip_prev[side], g
            until, held = self._reflex.get(side, (-1, current))
            if prev >= CLOSE_ONSET > g and self._k >= until:
                n = int(round(cfg.close_hold_s / self.env.config.control_dt))
                until, held = self._k + n, current.copy()
                self._reflex[side] = (until, held)
            return held if self._k < until else q

        def act(self) -> np.ndarray:
            if self._claimed:  # claimed: hold still while physics settles before the verdict
                return self._hold
            base_action = super().act()  # the expert's base / waist schedule (its arm part is dropped)
            self.expert_action = base_action  # ... whole, the expert's own action this step (relabelled demonstrations)
            if self.failure:  # an expert IK failure on its virtual timeline must not end the policy's episode
                self.failure = None
            dt = self.env.config.control_dt
            if self._k % cfg.exec_steps == 0:
                chunk = policy.act(self._observe(), self._instruction)
                delay = int(math.ceil(cfg.latency_s / dt - 1e-9))
                self._pending = (self._k + delay, chunk)
            if self._pending is not None and self._k >= self._pending[0]:
                self._chunk_start, self._chunk = self._pending
                self._pending = None
                self._joint_targets = {}
                c = self._chunk  # what it carries counts from its arrival: route, progress, claim
                self.routes.append((tuple(c.route), c.route_source, float(c.progress)))
            a = base_action.copy()
            hold = self.robot.hold_action(self.env.data)
            for side in g1_consts.SIDES:  # nothing arrived yet, or an inactive arm: keep the current targets
                a[g1_model.ACTION_ARM[side]] = hold[g1_model.ACTION_ARM[side]]
                a[g1_model.ACTION_GRIPPER[side]] = hold[g1_model.ACTION_GRIPPER[side]]
            if self._chunk is not None:
                c = self._chunk
                i = min(self._k - self._chunk_start, c.left.shape[0] - 1)
                space = getattr(c, "space", "joint")
                for side, arr, active in zip(g1_consts.SIDES, (c.left, c.right), c.route):
                    if active:
                        q, g = self._arm_targets(side, arr[i], space)
                        if cfg.close_hold_s > 0:
                            q = self._close_reflex(side, q, g, hold[g1_model.ACTION_ARM[side]])
                        a[g1_model.ACTION_ARM[side]] = q
                        a[g1_model.ACTION_GRIPPER[side]] = g
                if c.progress >= cfg.tau_done:
                    self._claimed = True
                    self._hold = a.copy()  # arms keep this step's targets; base and waist stop where they are
                    self._hold[g1_model.ACTION_BASE] = hold[g1_model.ACTION_BASE]
                    self._hold[g1_model.ACTION_LIFT] = hold[g1_model.ACTION_LIFT]
            self._k += 1
            return a

    PolicyDriven.__name__ = f"PolicyDriven{expert_cls.__name__}"
    return PolicyDriven


@dataclass(frozen=True)
class EpisodeOutcome:
    """One closed-loop episode, scored by ground truth."""

    seed: int
    success: bool
    reason: str  # "success", a failure predicate, "not done" (claimed, not done), "timeout" (never claimed)
    sim_time: float  # [s] until the verdict
    route_hits: int  # chunks whose route matched the task's label
    chunks: int


@dataclass(frozen=True)
class ClosedLoopResult:
    task: str
    condition: str
    successes: int
    episodes: int
    reasons: dict
    route_accuracy: float  # share of chunks whose route matched the task's label
    outcomes: tuple[EpisodeOutcome, ...] = ()

    @property
    def rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0


def evaluate_episode(env: RestaurantEnv, policy, task: str, seed: int, cfg: PolicyRunConfig) -> EpisodeOutcome:
    """Runs ``policy`` on one episode of ``task``; scored by the task's ground-truth predicates."""
    holder: dict = {}

    def on_step(env, rid, action, expert, k):
        holder["expert"] = expert

    res: EpisodeResult = run_episode(env, task, seed, policy_driven(EXPERTS[task], policy, cfg), on_step=on_step)
    ex = holder.get("expert")
    routes = ex.routes if ex is not None and res.route is not None else []
    return EpisodeOutcome(int(seed), bool(res.success), res.reason, float(res.sim_time),
                          sum(tuple(r) == tuple(res.route) for r, _, _ in routes), len(routes))


def summarise(task: str, condition: str, outcomes: list[EpisodeOutcome]) -> ClosedLoopResult:
    """Aggregate episodes of one (task, condition) cell."""
    reasons: dict[str, int] = {}
    for o in outcomes:
        reasons[o.reason] = reasons.get(o.reason, 0) + 1
    hits, total = sum(o.route_hits for o in outcomes), sum(o.chunks for o in outcomes)
    return ClosedLoopResult(task, condition, sum(o.success for o in outcomes), len(outcomes), reasons,
                            hits / total if total else 0.0, tuple(outcomes))


def evaluate_task(env: RestaurantEnv, policy, task: str, seeds: list[int], cfg: PolicyRunConfig) -> ClosedLoopResult:
    """Runs ``policy`` on ``task`` for every seed; scored by the task's ground-truth predicates."""
    return summarise(task, cfg.condition, [evaluate_episode(env, policy, task, s, cfg) for s in seeds])


# -- many cells, in worker processes --------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """One (checkpoint, task, condition) cell of a closed-loop study."""

    checkpoint: str
    task: str
    run: PolicyRunConfig


_WORKER: dict = {}


def _episode_job(job: tuple[int, Cell, int]) -> tuple[int, EpisodeOutcome]:
    """Worker side: one episode of one cell (the env and each checkpoint's policy built once per process)."""
    import torch

    from restaurant.demos import g1_env_config
    from taoda_policy.policy import TaoDaPolicy

    index, cell, seed = job
    if "env" not in _WORKER:
        torch.set_num_threads(_WORKER.get("threads", 1))
        _WORKER["env"] = RestaurantEnv(g1_env_config())
        _WORKER["policies"] = {}
    pols = _WORKER["policies"]
    if cell.checkpoint not in pols:
        pols[cell.checkpoint] = TaoDaPolicy.from_checkpoint(cell.checkpoint, seed=_WORKER["policy_seed"],
                                                            **_WORKER["policy_kw"])
    return index, evaluate_episode(_WORKER["env"], pols[cell.checkpoint], cell.task, seed, cell.run)


def seed_list(text: str) -> list[int]:
    """Episode seeds a trace script takes: "A-B" (both included) or "A,B,C"."""
    if "-" in text:
        a, b = (int(x) for x in text.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",")]


def as_evaluated(task: str, checkpoint: str, first_seed: int, **policy_kw) -> type[Expert]:
    """The class an episode of ``task`` runs as in ``taoda eval --closed-loop --first-seed first_seed`` (nominal,
    the default run settings), for tracing the very episodes the evaluation scored: the checkpoint's policy with
    its noise seeded by the first seed, torch on one thread (as each evaluation worker; this sets the process's
    torch threads). ``checkpoint`` "expert": the task's expert. ``policy_kw`` as :func:`run_cells` takes it."""
    if checkpoint == "expert":
        return EXPERTS[task]
    import torch

    from taoda_policy.policy import TaoDaPolicy

    torch.set_num_threads(1)
    policy = TaoDaPolicy.from_checkpoint(checkpoint, seed=first_seed, **policy_kw)
    return policy_driven(EXPERTS[task], policy, PolicyRunConfig())


def _init_worker(threads: int, policy_seed: int, policy_kw: dict) -> None:
    _WORKER.update(threads=threads, policy_seed=policy_seed, policy_kw=dict(policy_kw))


def run_cells(cells: list[Cell], seeds: list[int], workers: int = 1, threads: int = 1, policy_seed: int = 0,
              on_cell=None, on_episode=None, policy_kw: dict | None = None) -> list[ClosedLoopResult]:
    """Evaluates every cell on every seed, episodes spread over ``workers`` processes.

    ``policy_kw``: the inference settings every checkpoint is loaded with
    (:meth:`taoda_policy.policy.TaoDaPolicy.from_checkpoint`: noise_scale, noise, progress_cap,
    blend_steps, flow_steps); default: the policy's own defaults.

    Each episode depends only on its cell and seed (the env is reset from the seed, the policy's
    noise restarts from ``policy_seed`` at every episode), so results are the same with any number
    of workers. ``on_cell(index, result)`` is called as each cell completes, ``on_episode()`` after
    every episode.
    """
    jobs = [(i, c, s) for i, c in enumerate(cells) for s in seeds]
    got: dict[int, list[EpisodeOutcome]] = {i: [] for i in range(len(cells))}
    results: dict[int, ClosedLoopResult] = {}

    def collect(i: int, o: EpisodeOutcome) -> None:
        got[i].append(o)
        if on_episode is not None:
            on_episode()
        if len(got[i]) == len(seeds):
            outs = sorted(got[i], key=lambda x: x.seed)
            results[i] = summarise(cells[i].task, cells[i].run.condition, outs)
            if on_cell is not None:
                on_cell(i, results[i])

    if workers <= 1:
        _init_worker(threads, policy_seed, policy_kw or {})
        for job in jobs:
            collect(*_episode_job(job))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers, _init_worker, (threads, policy_seed, policy_kw or {})) as pool:
            for i, o in pool.imap_unordered(_episode_job, jobs):
                collect(i, o)
    return [results[i] for i in range(len(cells))]
