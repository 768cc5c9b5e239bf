"""One skill-sequencing model for every scripted arm: the G1's two arms and the station arms.

A skill is a list of moves run in order, one control step per call of :meth:`MoveSequence.step`.
When a move starts, the arm's own planner turns it into a :class:`Trajectory` from where the last
move left the joints (the measured joints for the first): IK solved once, warm-started from that
goal so the arm stays on one IK branch, and per-step joint targets on the minimum-jerk profile
(:func:`agents.motion.min_jerk`). A move ends when its rows are used up, or before a step once
its ``until`` holds; the next call starts the next move from the state then. A planner that
cannot reach a target raises :class:`~agents.errors.ControlError`: the sequence stops and keeps
the reason (:attr:`MoveSequence.failed`).

What differs between the robots is only what is theirs: the planner (the frame a target is given
in, how long a move takes) and how a row becomes the robot's action (the G1's gripper ramps over
a move; a station arm's is held). ``agents.g1.skills.ArmScript`` runs one sequence per arm;
``agents.arm.skills.ArmScript`` runs one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.errors import ControlError


@dataclass(frozen=True)
class Trajectory:
    """A started move: its rows, where it leaves the joints, and what its progress is after each row."""

    q: np.ndarray  # (n, dof) joint targets [rad], one row per control step, n >= 1
    goal: np.ndarray  # (dof,) the joint goal the next move starts from (the IK solution, not the last row)
    share: np.ndarray | None = None  # (n,) share of the move done after each row; None: rows done / n
    until: Callable[[], bool] | None = None  # the move ends before a step once this holds

    def __post_init__(self) -> None:
        if self.q.ndim != 2 or self.q.shape[0] < 1:
            raise ControlError(f"a trajectory needs at least one row of joint targets, got shape {self.q.shape}")


def settle_times(dt: float, end: float) -> list[float]:
    """The times [s] of a move's rows at control period ``dt`` until ``end``: dt, 2 dt, ... summed one
    period at a time, the first at or past ``end`` the last (at least one row)."""
    t, out = 0.0, []
    while True:
        t += dt
        out.append(t)
        if t >= end:
            return out


class MoveSequence:
    """Runs ``moves`` in order with ``plan(move, q_start, state) -> Trajectory``.

    :meth:`step` gives the row to execute now as ``(move, trajectory, k)``, or None once the
    sequence is done or has failed. ``state`` is what the robot reads this step (the G1's MjData, a
    station arm's observation), handed to the planner when a move starts; ``q_now()`` is read only when
    the first move starts.
    """

    def __init__(self, moves: Sequence[Any], plan: Callable[[Any, np.ndarray, Any], Trajectory]) -> None:
        self.moves = list(moves)
        self.plan = plan
        self.index = 0  # the current move
        self.k = 0  # rows of the current move executed
        self.trajectory: Trajectory | None = None
        self.goal: np.ndarray | None = None
        self.failed: str | None = None

    @property
    def done(self) -> bool:
        return self.index >= len(self.moves)

    @property
    def label(self) -> str:
        return "done" if self.done else str(getattr(self.moves[self.index], "label", ""))

    @property
    def progress(self) -> float:
        """Moves finished plus the current one's share, over the number of moves, in [0, 1]."""
        if self.done or not self.moves:
            return 1.0
        tr = self.trajectory
        if tr is None or self.k == 0:
            part = 0.0
        else:
            part = float(tr.share[self.k - 1]) if tr.share is not None else self.k / tr.q.shape[0]
        return (self.index + part) / len(self.moves)

    def step(self, state: Any, q_now: Callable[[], np.ndarray]) -> tuple[Any, Trajectory, int] | None:
        if self.failed or self.done:
            return None
        tr = self.trajectory
        if tr is not None and tr.until is not None and tr.until():
            self._end_move()
            if self.done:
                return None
        if self.trajectory is None:
            start = self.goal if self.goal is not None else np.asarray(q_now(), float)
            try:
                self.trajectory = self.plan(self.moves[self.index], start, state)
            except ControlError as err:
                self.failed = str(err)
                return None
            self.goal = self.trajectory.goal
            self.k = 0
        move, tr, k = self.moves[self.index], self.trajectory, self.k
        self.k += 1
        if self.k >= tr.q.shape[0]:
            self._end_move()
        return move, tr, k

    def _end_move(self) -> None:
        self.index += 1
        self.trajectory = None
        self.k = 0
