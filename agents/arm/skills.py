"""Scripted station-arm skills: one runner of TCP moves (:class:`ArmScript`) and what is built on it.

A skill is built once with the task (where the object is, where it goes) and then called
once per control tick with the arm's observation (``ArmRobot.observe``); it returns the
arm action (7,) until ``done``. Each move solves IK once at its start (warm-started from the
previous move's joint goal, so the arm stays on one IK branch) and then follows a minimum-jerk
joint trajectory; the physics is never touched. :class:`PickPlaceSkill` is the top-down
pick-and-place as eight moves; the pouring experts write their own moves (side grasps, tips).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Callable

import numpy as np

from agents.arm import constants as arm_consts
from agents.arm.controller import ArmIK, JointInterpolator, move_duration, top_down_quat
from agents.errors import ControlError
from agents.motion import min_jerk
from agents.skills import MoveSequence, Trajectory, settle_times


@dataclasses.dataclass(frozen=True)
class PickPlaceConfig:
    """Geometry and timing of the pick-and-place primitive."""

    approach_height: float = 0.12
    """TCP height above the grasp / place point for approach and retreat [m]."""
    lift_height: float = 0.15
    """height the object is lifted before the transfer [m]."""
    place_clearance: float = 0.004
    """the object is released this far above its resting height [m]."""
    descend_time: float = 0.9
    """duration of each vertical approach / retreat segment [s]."""
    grip_time: float = 0.5
    """time the gripper gets to close or open while the arm holds still [s]."""
    settle_time: float = 0.25
    """hold at each segment end so the position loops catch up [s]."""
    max_joint_speed: float = arm_consts.MAX_JOINT_SPEED
    """peak joint speed of transfer moves [rad/s]."""

    def __post_init__(self) -> None:
        for f in ("approach_height", "lift_height", "descend_time", "grip_time",
                  "max_joint_speed"):
            if not getattr(self, f) > 0:
                raise ValueError(f"PickPlaceConfig.{f} must be > 0, got {getattr(self, f)}")
        if self.place_clearance < 0 or self.settle_time < 0:
            raise ValueError("PickPlaceConfig.place_clearance and settle_time must be >= 0")


class Phase(enum.Enum):
    APPROACH = "approach"
    DESCEND = "descend"
    CLOSE = "close"
    LIFT = "lift"
    TRANSFER = "transfer"
    LOWER = "lower"
    OPEN = "open"
    RETREAT = "retreat"
    DONE = "done"


@dataclasses.dataclass(frozen=True)
class Move:
    """One segment of an :class:`ArmScript`."""

    target: Callable[[], tuple | list[tuple]] | None
    """TCP (pos (3,) [m], quat (4,) wxyz), world frame, or a list of them passed through in turn (a
    path); evaluated when the move starts (so it can aim at what the arm sees then); None holds the joints."""
    gripper: float
    """command held during the move, in [0, 1] (0 closed)."""
    duration: float | None = None
    """[s]; None: from the joint distance at ``speed``."""
    speed: float = arm_consts.MAX_JOINT_SPEED
    """peak joint speed when ``duration`` is None [rad/s]."""
    until: Callable[[], bool] | None = None
    """a hold that ends once this holds (``duration`` caps it)."""
    label: str = ""
    wrap: bool = False
    """take the pan and wrist_3 within (-π, π] (a free hand only: they may turn a whole turn)."""


class ArmScript:
    """The station arm's skill runner: :class:`Move` s in order (``step(obs) -> action (7,)``, ``done``),
    on the sequencing model every arm shares (``agents.skills.MoveSequence``).

    Each move solves IK once at its start (warm-started from the previous move's joint goal, so the
    arm stays on one IK branch), then follows a minimum-jerk joint trajectory (through the IK
    waypoints of a path) and holds ``settle`` [s] so the position loops catch up; a hold (no
    target) keeps the joints for its duration. The gripper command is held over a move. An
    unreachable target raises :class:`ControlError`.
    """

    SETTLE = 0.15  # default hold after each move [s]

    def __init__(self, moves: list[Move], dt: float, ik: ArmIK, settle: float = SETTLE) -> None:
        if dt <= 0:
            raise ControlError(f"control period dt must be > 0 s, got {dt}")
        self.moves, self.dt, self.ik, self.settle = list(moves), float(dt), ik, float(settle)
        self._seq = MoveSequence(self.moves, self._plan)
        self._finished = False  # a call found the sequence done (the arm then holds its last goal)
        self._label: str | None = None
        self.max_ik_error = 0.0  # largest TCP position error of a move's IK [m]

    @property
    def done(self) -> bool:
        return self._finished

    @property
    def label(self) -> str:
        """The running move's label (the last executed row's), "done" once done."""
        if self._finished:
            return "done"
        return self._label if self._label is not None else (self.moves[0].label if self.moves else "done")

    @property
    def progress(self) -> float:
        """Moves finished plus the running one's share of its planned time (its motion and settle, or
        a hold's cap), over the number of moves, in [0, 1]."""
        return self._seq.progress

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (7,) float32 for this tick from an ``ArmRobot`` observation."""
        row = self._seq.step(obs, lambda: np.asarray(obs["qpos"], float).copy())
        if row is None:
            if self._seq.failed:
                raise ControlError(self._seq.failed)
            self._finished = True
            q = self._seq.goal if self._seq.goal is not None else np.asarray(obs["qpos"], float)
            return np.array([*q, self.moves[-1].gripper], np.float32)
        m, tr, k = row
        self._label = m.label
        return np.array([*tr.q[k], m.gripper], np.float32)

    def _plan(self, m: Move, q0: np.ndarray, obs: dict[str, np.ndarray]) -> Trajectory:
        if m.target is None:
            end = m.duration or 0.0
            times = settle_times(self.dt, end)
            return Trajectory(np.tile(q0, (len(times), 1)), q0, _shares(times, end), m.until)
        poses = m.target()
        if not isinstance(poses, list):
            poses = [poses]
        qs, q = [q0], q0
        for pos, quat in poses:
            res = self.ik.solve(pos, quat, q, np.asarray(obs["base_pos"], float), np.asarray(obs["base_quat"], float))
            if not res.converged:
                raise ControlError(f"{m.label}: TCP target {np.round(pos, 3).tolist()} is not reachable "
                                   f"(IK error {res.position_error * 100:.1f} cm)")
            self.max_ik_error = max(self.max_ik_error, res.position_error)
            q = res.q
            if m.wrap:
                # The same pose with the pan and wrist_3 a whole turn nearer zero: room to turn either way.
                q = q.copy()
                q[[0, 5]] = (q[[0, 5]] + math.pi) % (2 * math.pi) - math.pi
            qs.append(q)
        duration = m.duration or move_duration(q0, q, m.speed)
        interp = JointInterpolator(q0, q, duration) if len(qs) == 2 else _PathInterpolator(qs, duration)
        end = duration + self.settle
        times = settle_times(self.dt, end)
        return Trajectory(np.array([interp(t) for t in times]), q, _shares(times, end), m.until)


def _shares(times: list[float], end: float) -> np.ndarray:
    """A move's share done after each row: its time over its planned end (0 for a hold of no length)."""
    return np.array([min(1.0, t / end) if end > 0 else 0.0 for t in times])


class _PathInterpolator:
    """Minimum-jerk timing along a piecewise-linear joint path through IK waypoints (n+1, 6) [rad].

    The waypoints are close together (a TCP path, e.g. a tip that keeps the mouth on its aim),
    so following them in joint space keeps the tool near the Cartesian path between them.
    """

    def __init__(self, qs: list[np.ndarray], duration: float) -> None:
        self.qs = np.asarray(qs, float)
        seg = np.max(np.abs(np.diff(self.qs, axis=0)), axis=1)
        self.cum = np.r_[0.0, np.cumsum(seg)] / max(float(seg.sum()), 1e-9)
        self.duration = float(duration)

    def __call__(self, t: float) -> np.ndarray:
        u = float(min_jerk(min(max(t / self.duration, 0.0), 1.0)))
        i = int(np.clip(np.searchsorted(self.cum, u, side="right") - 1, 0, len(self.qs) - 2))
        w = (u - self.cum[i]) / max(self.cum[i + 1] - self.cum[i], 1e-9)
        return self.qs[i] + (self.qs[i + 1] - self.qs[i]) * min(max(w, 0.0), 1.0)


class PickPlaceSkill:
    """Top-down pick of an upright object at ``pick_pos`` and place at ``place_pos``: eight
    :class:`Move` s (approach, descend, close, lift, transfer, lower, open, retreat) run by an
    :class:`ArmScript` with ``config.settle_time``.

    Args:
      pick_pos: (3,) world position [m] where the TCP grasps (e.g. the cup's centre).
      place_pos: (3,) world position [m] where the TCP should be when the object rests at
        the goal (the same height above the counter as at the pick).
      dt: control period [s] between calls of :meth:`step`.
      yaw: TCP yaw about world z [rad] for both grasps (the fingers close along it + 90°);
        None: face away from the arm's base (radial), the most comfortable wrist pose.
      ik: an :class:`ArmIK` to reuse (each one compiles a small model).
    """

    def __init__(self, pick_pos, place_pos, dt: float, *, yaw: float | None = None,
                 config: PickPlaceConfig | None = None, ik: ArmIK | None = None) -> None:
        if dt <= 0:
            raise ControlError(f"control period dt must be > 0 s, got {dt}")
        self.config = config or PickPlaceConfig()
        self.dt = float(dt)
        self.pick_pos = np.asarray(pick_pos, float).reshape(3)
        self.place_pos = np.asarray(place_pos, float).reshape(3)
        self.yaw = yaw
        self.ik = ik or ArmIK()
        self._script: ArmScript | None = None

    def moves(self, base_pos: np.ndarray) -> list[Move]:
        """The eight moves for an arm based at ``base_pos`` (its mount: the radial yaw faces away from it)."""
        cfg = self.config
        yaw = self.yaw
        if yaw is None:
            rel = self.pick_pos[:2] - np.asarray(base_pos, float)[:2]
            yaw = float(np.arctan2(rel[1], rel[0]))
        quat = top_down_quat(yaw)
        up = np.array([0.0, 0.0, 1.0])
        release = self.place_pos + up * cfg.place_clearance
        hold = cfg.grip_time + cfg.settle_time  # a hold's settle is part of its duration

        def at(p: np.ndarray):
            return lambda: (p, quat)

        speed = cfg.max_joint_speed
        return [Move(at(self.pick_pos + up * cfg.approach_height), 1.0, None, speed, label=Phase.APPROACH.value),
                Move(at(self.pick_pos), 1.0, cfg.descend_time, speed, label=Phase.DESCEND.value),
                Move(None, 0.0, hold, label=Phase.CLOSE.value),
                Move(at(self.pick_pos + up * cfg.lift_height), 0.0, cfg.descend_time, speed, label=Phase.LIFT.value),
                Move(at(release + up * cfg.lift_height), 0.0, None, speed, label=Phase.TRANSFER.value),
                Move(at(release), 0.0, cfg.descend_time, speed, label=Phase.LOWER.value),
                Move(None, 1.0, hold, label=Phase.OPEN.value),
                Move(at(release + up * cfg.approach_height), 1.0, cfg.descend_time, speed, label=Phase.RETREAT.value)]

    @property
    def phase(self) -> Phase:
        return Phase.APPROACH if self._script is None else Phase(self._script.label)

    @property
    def done(self) -> bool:
        return self._script is not None and self._script.done

    @property
    def progress(self) -> float:
        """The script's :attr:`ArmScript.progress` (0 before the first tick)."""
        return 0.0 if self._script is None else self._script.progress

    @property
    def max_ik_error(self) -> float:
        """Largest TCP position error of a segment's IK so far [m]."""
        return 0.0 if self._script is None else self._script.max_ik_error

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (7,) float32 for this tick from an ``ArmRobot`` observation."""
        if self._script is None:
            self._script = ArmScript(self.moves(obs["base_pos"]), self.dt, self.ik, settle=self.config.settle_time)
        return self._script.step(obs)
