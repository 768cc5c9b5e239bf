"""One task episode, stepped one control tick at a time.

:func:`run_episode` resets the env, runs the expert, updates the task's counters (the tea
stream), checks the task's failure and success predicates every tick, and returns one
:class:`EpisodeResult`. ``on_step`` receives every tick (for demonstration recording).

:class:`EpisodeStepper` is the loop of :func:`run_episode` turned inside out, so that a
caller can interleave many episodes with other work (the full-service trial steps each
working robot's episode between scheduler ticks). Construction resets the env, resolves the
task's parameters, builds and sets up the expert (or a policy-driven expert); :meth:`step`
runs one control tick; :meth:`result` scores the episode.

Two ways to end, chosen by ``stop_on_failure``:

- ``True`` (task checks, demonstrations): the first failure predicate ends the episode, as
  :func:`run_episode` always did;
- ``False`` (full-service trials): the robot does not know the ground truth, so it goes on
  until its own motion is done; the first failure predicate that held is kept as the verdict.

A physics failure (``env.failure``) or an expert error always ends the episode.

``world=True`` runs the task in the world as it stands (the one-world trial, issue 11): the env is
not reset and nothing is staged; the expert binds to the bodies where they are (``Expert.bind``)
and a precondition that does not hold fails the episode with its reason. Several such episodes
(and drives, ``restaurant.traffic``) then share one env: each control step, :meth:`act` gives the
robot's action, the caller steps the env once with every robot's action, and :meth:`observe`
books the step (counters, predicates, the verdict). :meth:`step` is the two with the env stepped
in between, for an episode alone.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from restaurant.env import RestaurantEnv
from restaurant.experts.base import Expert, ExpertError
from restaurant.tasks.base import TaskSpec, TaskState, dropped
from worlds import constants as world_consts
from restaurant.tasks.registry import load as load_task

SETTLE_S = 0.5  # after the expert finishes, physics settles this long before the verdict [s]
INSTRUCTION_STREAM = 7  # the episode's instruction is drawn from default_rng([seed, INSTRUCTION_STREAM])
INIT_STREAM = 8  # a perturbed start (``init_noise``) is drawn from default_rng([seed, INIT_STREAM])


def perturb_arms(env, robot, rng: np.random.Generator, bound: float) -> None:
    """Both arms' joints (and their position targets) moved by a uniform offset in [-bound, bound] rad each,
    within the joint ranges: the closed loop's ``random_init`` condition, and demonstrations recorded from
    such starts (``init_noise``)."""
    from agents.g1 import constants as g1_consts

    lo, hi = np.array(g1_consts.ARM_RANGES).T
    for side in g1_consts.SIDES:
        q = np.clip(robot.arm_qpos(env.data, side) + rng.uniform(-bound, bound, g1_consts.ARM_DOF), lo, hi)
        env.data.qpos[robot.arms[side].qpos] = q
        env.data.ctrl[robot.arms[side].ctrl] = q


@dataclass(frozen=True)
class EpisodeResult:
    """Outcome of one expert episode."""

    task: str
    seed: int
    params: dict
    robot: str
    success: bool
    reason: str  # "success", a failure predicate's reason, "timeout", "expert: ...", "physics: ..."
    steps: int  # control ticks run
    sim_time: float  # [s]
    instruction: str
    route: tuple[int, int] | None  # G1 tasks: [r_L, r_R]


def sample_params(task: TaskSpec, rng: np.random.Generator) -> dict[str, Any]:
    """Episode parameters drawn uniformly from each parameter's choices (variety for demos)."""
    return {p.name: p.choices[int(rng.integers(len(p.choices)))] for p in task.params}


def pick_robot(env: RestaurantEnv, task: TaskSpec, params: Mapping[str, Any]) -> str:
    """The robot that performs ``task``: the one named by a robot parameter, else the first capable one."""
    types = dict(env.config.robots)
    for key in ("courier", "arm"):
        # A G1 task may name a courier as its hand-off partner: that one does not perform it.
        if key in params and types.get(str(params[key])) in task.robot_types:
            return str(params[key])
    for rid, rtype in env.config.robots:
        if rtype in task.robot_types:
            return rid
    raise ExpertError(f"task {task.name}: no robot of type {task.robot_types} in the scenario")


class EpisodeStepper:
    """A task episode in ``env`` run tick by tick (see the module docstring).

    Args:
        env: the restaurant (reset here with ``seed``).
        task_name: task-library name.
        seed: the episode's seed: parameters, placement, expert timing, instruction.
        expert_cls: the expert (or ``closed_loop.policy_driven`` wrapper) that acts.
        params: parameters to use; missing ones are drawn from the task's choices.
        robot_id: the robot that acts; default: the one the parameters name, else the first capable.
        on_step: called every tick before physics with (env, robot, action, expert, k).
        stop_on_failure: end at the first failure predicate (True) or only keep it as the verdict.
        world: run in the world as it stands (see the module docstring).
        bodies: with ``world``, role -> body name: the bodies the trial bound to the task's roles (the
            cooked steamer is the one to hand over, wherever the opening put it).
        traffic: with ``world``, the shared floor's drives under way (robot id -> ``traffic.Drive``): the
            task's drive legs join them and keep the floor's rules (wait, yield, keep the gap).
        leaving: with ``traffic``, the robot this one starts beside by design (the G1 that just loaded a
            courier's tray): its first drive leaves it without holding for it.
        perturb: ``perturb(action, k) -> action`` maps the robot's action to the one executed (DART
            demonstrations: the label ``on_step`` saw is the expert's, the executed one is noised).
        init_noise: a staged G1 episode starts with both arms' joints moved by up to this much [rad]
            (:func:`perturb_arms`, drawn from the ``INIT_STREAM`` stream: the expert's draws are unchanged),
            as the closed loop's ``random_init`` starts them: demonstrations from such starts.
    """

    def __init__(self, env: RestaurantEnv, task_name: str, seed: int, expert_cls: type, *,
                 params: Mapping[str, Any] | None = None, robot_id: str | None = None,
                 on_step: Callable[..., None] | None = None, stop_on_failure: bool = True,
                 perturb: Callable[[np.ndarray, int], np.ndarray] | None = None, world: bool = False,
                 bodies: Mapping[str, str] | None = None, traffic: dict | None = None,
                 leaving: str | None = None, init_noise: float = 0.0) -> None:
        self.env, self.task_name, self.seed = env, task_name, int(seed)
        self.task = task = load_task(task_name, env.config.layout, env.config.n_guests)
        rng = np.random.default_rng(seed)
        drawn = sample_params(task, rng)  # drawn first, always: overrides keep the rng stream
        if params is not None:
            drawn.update({k: v for k, v in params.items() if k in drawn})
        self.params = p = task.resolve(drawn)
        if bodies:  # the one world: the bodies a trial bound to the task's roles (tasks.library.bound)
            if not world:
                raise ValueError("bodies are bound only in a shared world (world=True)")
            unknown = [b for b in bodies.values() if b not in env.view.props]
            if unknown:
                raise ExpertError(f"task {task_name}: no prop named {unknown[0]!r} to bind")
            self.params = p = {**p, "bodies": dict(bodies)}
        self.world = world
        if not world:
            env.reset(seed=seed)
        self.robot_id = robot_id if robot_id is not None else pick_robot(env, task, p)
        # The instruction has its own stream, drawn before the expert exists, so that a policy-driven
        # expert is given the very instruction the episode records (and scores routing against).
        self.instruction = task.sample_instruction(np.random.default_rng([int(seed), INSTRUCTION_STREAM]), p)
        self.expert = expert_cls(env, self.robot_id, task, p, rng)
        self.expert.instruction = self.instruction
        self.precondition: str | None = None  # world: why the task cannot start from the world as it is
        if traffic is not None and not world:
            raise ValueError("traffic is shared only in a shared world (world=True)")
        self.expert.traffic = traffic
        self.expert.leaving = leaving
        if world:
            self.precondition = self.expert.bind()
        else:
            self.expert.setup()
        if init_noise:
            if world or not self.robot_id.startswith("g1"):
                raise ValueError("init_noise perturbs a G1's arms at a staged episode's start")
            perturb_arms(env, env.robots[self.robot_id], np.random.default_rng([int(seed), INIT_STREAM]), init_noise)
        task.sample_instruction(rng, p)  # the draw the instruction once took here: experts' streams stay as measured
        mujoco.mj_forward(env.model, env.data)
        route = task.route_label(p) if task.arm_mode is not None else None
        self.route = tuple(route) if route else None
        self.state = TaskState()
        # The task's failure predicates; in a shared world the common ones see only this task's own
        # props (not one another task dropped before) and this robot's contacts with guests.
        self.failures = self._world_failures() if world else task.failures
        # The task's own counters (tea, leaves, wiping, cooking): ground truth, whoever acts.
        self.counter = task.counter(env, p, self.robot_id) if task.counter is not None else None
        self.dt = env.config.control_dt
        self.budget_steps = int(round(task.time_budget / self.dt))
        self.settle_steps = int(round(SETTLE_S / self.dt))
        self.on_step = on_step
        self.stop_on_failure = stop_on_failure
        self.perturb = perturb
        self.k = 0
        self.finished = False
        self.success = False
        self.reason = "timeout"
        self.failed_predicate: str | None = None  # first failure predicate that held
        self.fatal = False  # physics failure: the episode's world cannot go on
        self._settled = 0
        if self.precondition:
            self._end(f"precondition: {self.precondition}", False)

    def step(self) -> bool:
        """Runs one control tick (the env stepped with the other robots holding); returns whether the episode has ended."""
        action = self.act()
        if action is None:
            return True
        env = self.env
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents if a != self.robot_id}
        actions[self.robot_id] = action
        env.advance(actions)  # observations are not read here: experts and policies read the state
        return self.observe()

    def act(self) -> np.ndarray | None:
        """The robot's action for this control step, or None once the episode has ended (then it holds)."""
        if self.finished:
            return None
        # In a shared world the time the task's own drives held for other robots is not the task's: it extends
        # the budget (a drive held GIVE_UP_S gives up by itself, so the budget still ends every episode).
        if self.k >= self.budget_steps + int(self.expert.held_s / self.dt):
            self._end(self.failed_predicate or "timeout", False)
            return None
        env, ex = self.env, self.expert
        action = ex.act()
        if ex.failure:
            self._end(f"expert: {ex.failure}", False)
            return None
        if self.on_step is not None:
            self.on_step(env, self.robot_id, action, ex, self.k)
        return action if self.perturb is None else self.perturb(np.array(action, copy=True), self.k)

    def observe(self) -> bool:
        """Books the control step just taken (the env stepped after :meth:`act`); returns whether the episode has ended."""
        if self.finished:
            return True
        env, ex = self.env, self.expert
        self.k += 1
        if env.failure:
            self.fatal = True
            return self._end(env.failure, False)
        ex.monitor(self.dt)
        if self.counter is not None:
            self.counter.update(env.data, self.state, self.dt)
        if self.failed_predicate is None:
            m, d, view = env.model, env.data, env.view
            self.failed_predicate = next((r for r, pred in self.failures if pred(m, d, view, self.params, self.state)),
                                         None)
            if self.failed_predicate and self.stop_on_failure:
                return self._end(self.failed_predicate, False)
        if ex.done:
            self._settled += 1
            if self._settled >= self.settle_steps:
                if self.failed_predicate:
                    return self._end(self.failed_predicate, False)
                ok = bool(self.task.success(env.model, env.data, env.view, self.params, self.state))
                return self._end("success" if ok else "not done", ok)
        return False

    def _world_failures(self) -> tuple:
        """The task's failure predicates, the common ones scoped to this episode (see ``__init__``)."""
        env, view = self.env, self.env.view
        down = set(dropped(env.data, view))
        mine = [n for n in self.task.handled_objects(view, self.params) if n not in down]
        model = env.model
        own = np.array([model.body(b).name.startswith(f"{self.robot_id}/") for b in range(model.nbody)])
        own_geom = own[model.geom_bodyid]

        def dropped_mine(m, d, v, p, st) -> bool:
            return bool(dropped(d, v, mine))

        def touches_guest(m, d, v, p, st) -> bool:
            if d.ncon == 0:
                return False
            g = d.contact.geom[:d.ncon]
            guest = (m.geom_contype & world_consts.GUEST_BIT) != 0
            return bool(np.any((guest[g[:, 0]] & own_geom[g[:, 1]]) | (guest[g[:, 1]] & own_geom[g[:, 0]])))

        scoped = {"dropped": dropped_mine, "guest_contact": touches_guest}
        return tuple((r, scoped.get(r, pred)) for r, pred in self.task.failures)

    def _end(self, reason: str, success: bool) -> bool:
        self.finished, self.reason, self.success = True, reason, success
        return True

    @property
    def sim_time(self) -> float:
        return self.k * self.dt

    def result(self) -> EpisodeResult:
        return EpisodeResult(self.task_name, self.seed, dict(self.params), self.robot_id, self.success, self.reason,
                             self.k, self.k * self.dt, self.instruction, self.route)


def run_episode(env: RestaurantEnv, task_name: str, seed: int, expert_cls: type[Expert],
                params: Mapping[str, Any] | None = None,
                on_step: Callable[[RestaurantEnv, str, np.ndarray, Expert, int], None] | None = None,
                perturb: Callable[[np.ndarray, int], np.ndarray] | None = None,
                init_noise: float = 0.0) -> EpisodeResult:
    """Runs one expert episode of ``task_name`` from ``env.reset(seed)`` and scores it from ground truth."""
    ep = EpisodeStepper(env, task_name, seed, expert_cls, params=params, on_step=on_step, perturb=perturb,
                        init_noise=init_noise)
    while not ep.step():
        pass
    return ep.result()
