"""The control loop of a trial, scheduler side only (the restaurant runs its own).

One tick k at sim time ``t_k = k * dt``::

    scheduler.advance_to(t_k)   # ingest tick k-1's messages, SimPy to t_k, Commands out
    bus.begin_tick(k, t_k)      # Clock: robots may act on tick k
    robot.step(k, t_k)          # in-process robots (a remote one steps on the Clock)
    bus.sync(k)                 # barrier: tick k's messages in, released in order
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

import numpy as np

from scheduler.config import ServiceConfig
from scheduler.core import ServiceScheduler
from scheduler.robots import RobotLink, StandInFault, TimedRobot


class TickBus(Protocol):
    def begin_tick(self, k: int, t: float) -> None: ...
    def sync(self, k: int) -> None: ...


class Steppable(Protocol):
    def step(self, k: int, t: float) -> None: ...


def run_lockstep(scheduler: ServiceScheduler, bus: TickBus, robots: Sequence[Steppable], *, dt: float,
                 max_ticks: int, start_tick: int = 0, stop_when_finished: bool = True,
                 on_tick: Callable[[int, float], bool | None] | None = None) -> int:
    """Run ticks ``start_tick ..`` until the service is finished or ``max_ticks`` ran.

    ``dt`` is the control period [s sim]. ``on_tick(k, t)`` runs after the barrier;
    returning True stops the loop. Returns the next tick number.
    """
    k = start_tick
    for k in range(start_tick, start_tick + max_ticks):
        t = k * dt
        scheduler.advance_to(t)
        if stop_when_finished and scheduler.finished:
            return k
        bus.begin_tick(k, t)
        for r in robots:
            r.step(k, t)
        bus.sync(k)
        if on_tick is not None and on_tick(k, t):
            return k + 1
    return k + 1


def standin_durations(config: ServiceConfig, lo: float = 0.3, hi: float = 0.7) -> dict[str, tuple[float, float]]:
    """Work-time distribution per task name: uniform [lo, hi] x the smallest budget [s]."""
    budget: dict[str, float] = {}
    for o in config.menu:
        for n in o.nodes:
            if n.task is not None:
                budget[n.task] = min(budget.get(n.task, n.budget_s), n.budget_s)
    return {name: (lo * b, hi * b) for name, b in sorted(budget.items())}


def build_standins(config: ServiceConfig, links: Mapping[str, RobotLink], seed: int, *,
                   durations: Mapping[str, tuple[float, float]] | None = None, noise_sd: float = 0.02,
                   faults: Mapping[str, StandInFault] | None = None) -> list[TimedRobot]:
    """One :class:`TimedRobot` per configured robot that has a link, seeded per robot."""
    durations = standin_durations(config) if durations is None else durations
    seeds = np.random.SeedSequence(seed).spawn(len(config.robots))
    out = []
    for spec, ss in zip(config.robots, seeds):
        if spec.id not in links:
            continue
        out.append(TimedRobot(spec.id, links[spec.id], xy=config.point(spec.home), speed_mps=spec.speed_mps,
                              durations=durations, rng=np.random.default_rng(ss), noise_sd=noise_sd,
                              fault=(faults or {}).get(spec.id)))
    return out
