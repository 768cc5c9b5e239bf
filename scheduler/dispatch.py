"""Dispatch policies: which robot gets a task.

A policy sees only a :class:`TaskRequest` and :class:`RobotView` s built from what the
robots published (position, progress-based estimates); it never sees simulator state.
The scheduler has already filtered the candidates to live robots that are capable of
the task and have room in their queue, so a policy only ranks. Returning ``None`` means
"wait": the task stays pending and is offered again at the next dispatch pass.

Registry: :data:`DISPATCHERS` maps a name to a factory; :func:`load_dispatcher` looks
one up and names the valid ones (with a close match) for a typo.
"""

from __future__ import annotations

import difflib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from scheduler.errors import UnknownNameError


@dataclass(frozen=True)
class TaskRequest:
    """A task looking for a robot."""

    task_id: str  # "p3.cook"
    name: str  # task-library name
    xy: tuple[float, float]  # where it happens [m]
    budget_s: float  # time budget [s]
    ready: bool  # dependencies done (False: a pre-dispatch past tau_pre)


@dataclass(frozen=True)
class RobotView:
    """A candidate robot as the scheduler knows it from published messages."""

    id: str
    type: str
    xy: tuple[float, float]  # last published position [m]
    speed_mps: float  # nominal speed [m/s]; 0 for a fixed robot
    idle: bool  # no current task and nothing queued
    free_at_s: float  # estimated sim time it finishes current + queued work [s]
    queue_len: int  # tasks queued behind the current one
    busy_s: float  # total time it has spent on tasks so far [s]

    def travel_s(self, xy: tuple[float, float]) -> float:
        """Estimated travel time to a point [s] (0 for a fixed robot)."""
        return 0.0 if self.speed_mps <= 0 else math.dist(self.xy, xy) / self.speed_mps


@dataclass(frozen=True)
class Choice:
    robot: str
    reason: str  # goes into the DISPATCHED event


class Dispatcher(ABC):
    """A dispatch policy. Must be deterministic: ties break on robot id."""

    name: str = ""

    def __init_subclass__(cls, **kw: object) -> None:
        super().__init_subclass__(**kw)
        if not cls.name:
            raise TypeError(f"{cls.__name__} must set a class attribute 'name'")

    @abstractmethod
    def choose(self, request: TaskRequest, candidates: Sequence[RobotView], now: float) -> Choice | None:
        """Pick a robot among ``candidates`` (non-empty) at sim time ``now`` [s]."""


class NearestIdle(Dispatcher):
    """The idle robot closest to the task's station; wait if none is idle."""

    name = "nearest_idle"

    def choose(self, request: TaskRequest, candidates: Sequence[RobotView], now: float) -> Choice | None:
        idle = [r for r in candidates if r.idle]
        if not idle:
            return None
        best = min(idle, key=lambda r: (math.dist(r.xy, request.xy), r.id))
        return Choice(best.id, f"nearest idle: {math.dist(best.xy, request.xy):.1f} m")


class EarliestFinish(Dispatcher):
    """The robot expected to finish the task first, busy ones included (queued).

    Finish = when the robot is free (from its published progress: elapsed * (1-p)/p
    left on the current task) + travel + the task's budget.
    """

    name = "earliest_finish"

    def choose(self, request: TaskRequest, candidates: Sequence[RobotView], now: float) -> Choice | None:
        def finish(r: RobotView) -> float:
            return max(now, r.free_at_s) + r.travel_s(request.xy) + request.budget_s

        best = min(candidates, key=lambda r: (finish(r), r.id))
        return Choice(best.id, f"earliest finish: t={finish(best):.1f} s")


class LeastBusy(Dispatcher):
    """The idle robot that has worked least so far (spreads wear and battery drain)."""

    name = "least_busy"

    def choose(self, request: TaskRequest, candidates: Sequence[RobotView], now: float) -> Choice | None:
        idle = [r for r in candidates if r.idle]
        if not idle:
            return None
        best = min(idle, key=lambda r: (round(r.busy_s, 6), math.dist(r.xy, request.xy), r.id))
        return Choice(best.id, f"least busy: {best.busy_s:.1f} s worked")


DISPATCHERS: dict[str, Callable[[], Dispatcher]] = {
    NearestIdle.name: NearestIdle,
    EarliestFinish.name: EarliestFinish,
    LeastBusy.name: LeastBusy,
}


def load_dispatcher(name: str) -> Dispatcher:
    """A new dispatcher by registry name."""
    try:
        return DISPATCHERS[name]()
    except KeyError:
        close = difflib.get_close_matches(name, DISPATCHERS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownNameError(f"unknown dispatcher {name!r}; valid names are {sorted(DISPATCHERS)}{hint}") from None
