"""The expert interface.

An :class:`Expert` performs one task on one robot. ``setup`` builds the episode's initial
state right after ``env.reset`` (robot at its work pose, task objects at randomised poses:
this is the only time anything is placed directly); from then on ``act`` returns the robot's
action each control tick, so the expert moves objects only through the robot's actuators,
as a policy would.

The episode that runs an expert and scores it against its task is
:func:`restaurant.episode.run_episode`.
"""

from __future__ import annotations

import abc
from typing import Any, Mapping

import mujoco
import numpy as np

from restaurant.env import RestaurantEnv
from restaurant.errors import RestaurantError
from restaurant.tasks.base import TaskSpec, surface_box
from worlds import constants as world_consts
from worlds import props


class ExpertError(RestaurantError):
    """An expert cannot set up or run its task (unknown task, missing robot)."""


class Expert(abc.ABC):
    """Scripted expert for one task on one robot.

    Args:
        env: the restaurant, already reset.
        robot_id: the robot that performs the task.
        task: the task spec.
        params: resolved task parameters.
        rng: the episode's generator (poses, timing, initial arm states).
    """

    def __init__(self, env: RestaurantEnv, robot_id: str, task: TaskSpec, params: Mapping[str, Any],
                 rng: np.random.Generator) -> None:
        self.env, self.robot_id, self.task, self.params, self.rng = env, robot_id, task, dict(params), rng
        self.robot = env.robots[robot_id]
        self.failure: str | None = None  # set when the expert cannot go on
        self.instruction: str | None = None  # the episode's instruction, set by the episode before ``setup``
        # A shared world's drives under way (robot id -> restaurant.traffic.Drive), set by the episode before
        # ``bind``: the expert's drive legs then keep the floor's rules among the other robots. None: staged.
        self.traffic: dict | None = None
        self.leaving: str | None = None  # ... and the robot it starts beside (its hand-off's partner), if any
        self._drive = None  # a shared world's restaurant.traffic.Drive of the expert's own under way, if any ...
        self._held_before = 0.0  # ... and its finished drives' time held for other robots [s] (see ``held_s``)

    @property
    def held_s(self) -> float:
        """Time its drives in a shared world have held for other robots so far [s]: the episode does not count
        it against the task's budget (a staged episode has no traffic: 0). An expert that ends a drive adds its
        ``waited_s`` to ``_held_before``."""
        return self._held_before + (self._drive.waited_s if self._drive is not None else 0.0)

    @abc.abstractmethod
    def setup(self) -> None:
        """Builds the initial state of the episode (called once, before the first tick)."""

    def bind(self) -> str | None:
        """Plans the task from the world as it stands (the one-world trial): nothing is placed, the
        robot is where it drove to and the task's bodies are where the last task left them. Returns
        why the task cannot start from there (a precondition that does not hold), or None. An expert
        that cannot work in a shared world yet says so."""
        return f"{self.task.name} is not yet performed in a shared world (its expert only stages its own scene)"

    binds_from_hand = False  # its ``bind`` takes the task on from the hand that holds its load (a retry)

    def held_side(self) -> str | None:
        """The hand that still holds what the task carries, by the robot's own feel (its jaw closed on
        something after the pick), or None: asked when the attempt failed (the robot then says so in its
        Failure, and the retry starts from its hand). Default: an expert that carries nothing."""
        return None

    @abc.abstractmethod
    def act(self) -> np.ndarray:
        """This tick's action for ``robot_id``."""

    @property
    @abc.abstractmethod
    def done(self) -> bool:
        """The expert has finished its motion."""

    def monitor(self, dt: float) -> None:
        """Updates the expert's own view of the world after a physics step (e.g. how much it has poured,
        to know when to stop); default: nothing. The task's counters (``TaskSpec.counter``) are the
        scorer's, not the expert's."""


class SkillQueueExpert(Expert):
    """An expert that runs step-wise skills in order (``skill.step(obs) -> action``, ``skill.done``).

    Subclasses fill ``self._skills`` in ``setup``. A skill that raises (an unreachable target,
    no path) ends the episode with the error as the expert's failure, never a crash.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.dt = self.env.config.control_dt
        self._skills: list = []
        self._finished = False
        self._last: np.ndarray | None = None
        self._n_skills: int | None = None  # skills queued at the first tick (for progress)

    def shape(self, action: np.ndarray) -> np.ndarray:
        """Post-processing of a running skill's action (default: none)."""
        return action

    def idle_action(self) -> np.ndarray:
        """The action once every skill is done: the last skill's final action (joint targets hold)."""
        return self._last if self._last is not None else self.robot.hold_action(self.env.data)

    @property
    def progress(self) -> float:
        """The expert's own measure of how far it is, in [0, 1]: skills finished plus the running
        skill's own share (``skill.progress``: path driven, planned move time), over the skills."""
        if self._finished:
            return 1.0
        if not self._n_skills:
            return 0.0
        running = float(getattr(self._skills[0], "progress", 0.0)) if self._skills else 0.0
        return (self._n_skills - len(self._skills) + min(max(running, 0.0), 1.0)) / self._n_skills

    def act(self) -> np.ndarray:
        obs = self.robot.observe(self.env.data)
        if self._n_skills is None:
            self._n_skills = len(self._skills)
        while self._skills:
            skill = self._skills[0]
            try:
                action = np.asarray(skill.step(obs), np.float32)
            except Exception as err:  # noqa: BLE001 - any skill error is this episode's failure reason
                self.failure = f"{type(err).__name__}: {err}"
                return self.robot.hold_action(self.env.data)
            if not skill.done:
                return self.shape(action)
            self._last = action
            self._skills.pop(0)
        self._finished = True
        return self.idle_action()

    @property
    def done(self) -> bool:
        return self._finished


ROLL_CLEAR = 0.01  # a fruit left touching another prop is moved this far clear of it [m]


def part_rolling_props(env: RestaurantEnv) -> None:
    """Moves every fruit that the scene left touching another prop clear of it, on its own surface
    (setup only).

    A sphere pressed against a bin by the contact rolls off its counter within ~15 s (restock_cups
    seed 35 ended "dropped" for a fruit on another counter). Each fruit goes along the contact
    normal, in plan, until ROLL_CLEAR from the other prop, and stays on its surface's top.
    """
    m, d, view = env.model, env.data, env.view
    bodies = {h.body: h for h in view.props.values()}
    for _ in range(3):
        mujoco.mj_forward(m, d)
        moved = False
        for c in d.contact[:d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            h1, h2 = bodies.get(b1), bodies.get(b2)
            if h1 is None or h2 is None:
                continue
            for fruit, sign in ((h1, -1.0), (h2, 1.0)):  # the normal points from geom1 to geom2
                if fruit.kind != world_consts.FRUIT or "/" in fruit.name:
                    continue
                n = sign * np.asarray(c.frame[:3])
                n[2] = 0.0
                if np.linalg.norm(n) < 1e-6:
                    continue
                n /= np.linalg.norm(n)
                q = d.qpos[fruit.qpos:fruit.qpos + 3]
                centre, half = surface_box(view, fruit.surface)
                r = props.FRUIT_SPEC.radius
                xy = q[:2] + n[:2] * (ROLL_CLEAR - c.dist)
                q[:2] = np.clip(xy, centre[:2] - half + r, centre[:2] + half - r)
                d.qvel[fruit.dof:fruit.dof + 6] = 0.0
                moved = True
        if not moved:
            break
    mujoco.mj_forward(m, d)
