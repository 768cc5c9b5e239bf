"""Stand-in robots for scheduler-only simulation and tests.

A :class:`TimedRobot` speaks the robot side of the protocol exactly as a real robot
would (over :class:`RobotClient` or a :class:`LocalRobotLink`): it drives to the
commanded station, waits for ``go``, works for a duration drawn from a per-task
distribution while publishing linearly rising progress with seeded noise, then claims
completion and repeats the claim until the scheduler's next Command acknowledges it (a
robot whose attempt failed repeats its Failure report the same way).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from scheduler.errors import SchedulerConfigError
from scheduler.protocol import Command


class RobotLink(Protocol):
    """Robot side of a bus (``RobotClient``, ``LocalRobotLink``)."""

    def poll(self, k: int) -> list[Command]: ...
    def publish_progress(self, k: int, attempt: str, p: float) -> None: ...
    def publish_claim(self, k: int, attempt: str, p: float) -> None: ...
    def publish_failure(self, k: int, attempt: str, reason: str, holds: bool = False) -> None: ...
    def publish_state(self, k: int, mode: str, attempt: str | None, xy: tuple[float, float]) -> None: ...
    def close(self) -> None: ...


FAULT_KINDS = ("stall", "silent", "die", "underclaim", "fail")


@dataclass(frozen=True)
class StandInFault:
    """A scripted misbehaviour of a :class:`TimedRobot`, on its ``on_task``-th task."""

    kind: str  # "stall": progress freezes, heartbeats go on; "silent": stops publishing;
    #            "die": closes its link (liveliness lost); "underclaim": claims below tau;
    #            "fail": knows its attempt failed and reports it (then works on, for its next job)
    at_progress: float = 0.5  # true progress at which it strikes [0, 1]
    on_task: int = 1  # which started task (1 = first)
    claim_p: float = 0.5  # progress reported in claims for "underclaim" [0, 1]

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise SchedulerConfigError(f"fault.kind: expected {'|'.join(FAULT_KINDS)}, got {self.kind!r}")
        if not (0.0 <= self.at_progress <= 1.0):
            raise SchedulerConfigError(f"fault.at_progress: must be in [0, 1], got {self.at_progress}")
        if self.on_task < 1:
            raise SchedulerConfigError(f"fault.on_task: must be >= 1, got {self.on_task}")


class TimedRobot:
    """A robot that takes a fixed-ish time per task and reports honest, noisy progress.

    Args:
        robot_id: its id (must match the link's).
        link: robot side of the bus.
        xy: start position [m].
        speed_mps: travel speed [m/s]; 0 = fixed (teleports, for station arms at home).
        durations: task name -> (lo, hi) work duration, uniform [s sim].
        default_duration: for tasks not in ``durations`` [s sim].
        rng: seeded generator (durations, progress noise).
        noise_sd: standard deviation of the published progress noise [-].
        fault: optional scripted misbehaviour.
    """

    def __init__(self, robot_id: str, link: RobotLink, *, xy: tuple[float, float], speed_mps: float = 0.5,
                 durations: Mapping[str, tuple[float, float]] | None = None,
                 default_duration: tuple[float, float] = (5.0, 10.0),
                 rng: np.random.Generator | int = 0, noise_sd: float = 0.02,
                 fault: StandInFault | None = None) -> None:
        self.robot_id = robot_id
        self.link = link
        self.xy = (float(xy[0]), float(xy[1]))
        self.speed_mps = speed_mps
        self.durations = dict(durations or {})
        self.default_duration = default_duration
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.noise_sd = noise_sd
        self.fault = fault
        self.job: Command | None = None
        self.mode = "idle"
        self._applied = 0  # newest command seq applied
        self._elapsed = 0.0  # work time on the current job [s]
        self._duration = 0.0
        self._start_xy = self.xy
        self._t_last: float | None = None
        self._started = 0  # tasks started (for the fault's on_task)
        self._faulted = False  # the fault has struck
        self.completed: list[str] = []  # attempts it claimed (for tests: who did what)
        self.failed: list[str] = []  # attempts it reported failed
        self.dead = False

    def _draw_duration(self, task: str) -> float:
        lo, hi = self.durations.get(task, self.default_duration)
        return float(self.rng.uniform(lo, hi))

    def _apply(self, cmd: Command) -> None:
        if cmd.seq <= self._applied:
            return  # duplicate or reordered older command
        self._applied = cmd.seq
        if cmd.attempt is None:
            self.job, self.mode = None, "idle"
            return
        if self.job is not None and self.job.attempt == cmd.attempt:
            self.job = cmd  # same job, maybe now with go
            return
        self.job = cmd
        self.mode = "travel"
        self._elapsed = 0.0
        self._duration = self._draw_duration(cmd.task)

    def step(self, k: int, t: float, commands: list[Command] | None = None) -> None:
        """Act for control tick ``k`` ending at sim time ``t`` [s]; publish, State last."""
        if self.dead:
            return
        cmds = self.link.poll(k) if commands is None else commands
        for c in cmds:
            self._apply(c)
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        self._t_last = t
        f = self.fault
        striking = f is not None and self._faulted
        if striking and f.kind in ("silent", "die"):
            return
        job = self.job
        if job is not None:
            if self.mode == "travel":
                self._move_towards(job.xy, dt)
                if self.xy == job.xy:
                    self.mode = "wait"
            if self.mode == "wait" and job.go:
                self.mode = "work"
                self._started += 1
                self._start_xy = self.xy
                dt = 0.0  # work starts at this tick boundary
            if self.mode == "work":
                if not (striking and f.kind == "stall"):
                    self._elapsed += dt
                frac = min(1.0, self._elapsed / self._duration) if self._duration > 0 else 1.0
                if (f is not None and not self._faulted and self._started == f.on_task and frac >= f.at_progress):
                    self._faulted = True
                    if f.kind == "die":
                        self.dead = True
                        self.link.close()
                        return
                    if f.kind == "silent":
                        return
                    if f.kind == "stall":
                        frac = f.at_progress
                        self._elapsed = frac * self._duration
                    if f.kind == "fail":
                        self.mode = "failed"
                        self.failed.append(job.attempt or "")
            if self.mode == "work":
                # A carry task moves the robot from station to destination as it works.
                self.xy = (self._start_xy[0] + (job.dest[0] - self._start_xy[0]) * frac,
                           self._start_xy[1] + (job.dest[1] - self._start_xy[1]) * frac)
                p = min(1.0, max(0.0, frac + float(self.rng.normal(0.0, self.noise_sd))))
                self.link.publish_progress(k, job.attempt or "", p)
                if frac >= 1.0:
                    self.mode = "done"
                    self.completed.append(job.attempt or "")
            if self.mode == "done":
                p = 1.0 if self.noise_sd == 0 else min(1.0, max(0.0, 1.0 + float(self.rng.normal(0.0, self.noise_sd))))
                if f is not None and f.kind == "underclaim" and self._started == f.on_task:
                    p = f.claim_p
                self.link.publish_claim(k, job.attempt or "", p)
            if self.mode == "failed":
                self.link.publish_failure(k, job.attempt or "", f"stand-in fault at progress {f.at_progress:g}")
        self.link.publish_state(k, self.mode, None if job is None else job.attempt, self.xy)

    def _move_towards(self, goal: tuple[float, float], dt: float) -> None:
        self.xy = move_towards(self.xy, goal, self.speed_mps, dt)


def move_towards(xy: tuple[float, float], goal: tuple[float, float], speed_mps: float,
                 dt: float) -> tuple[float, float]:
    """A straight step of ``speed_mps * dt`` from ``xy`` toward ``goal`` [m]; 0 speed = arrive at once."""
    goal = (float(goal[0]), float(goal[1]))
    d = math.dist(xy, goal)
    step = speed_mps * dt
    if speed_mps <= 0 or d <= step:
        return goal
    return (xy[0] + (goal[0] - xy[0]) * step / d, xy[1] + (goal[1] - xy[1]) * step / d)
