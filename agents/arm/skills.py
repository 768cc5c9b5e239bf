"""Scripted pick-and-place for the station arm, as a step-wise controller.

A skill is built once with the task (where the object is, where it goes) and then called
once per control tick with the arm's observation (``ArmRobot.observe``); it returns the
arm action (7,) until ``done``. Each motion segment solves IK once at its start (warm-started
from the previous segment's joint goal, so the arm stays on one IK branch) and then follows a
minimum-jerk joint trajectory; the physics is never touched.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from agents.arm import constants as arm_consts
from agents.arm.controller import ArmIK, JointInterpolator, move_duration, top_down_quat
from agents.errors import ControlError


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
class _Segment:
    phase: Phase
    tcp_pos: np.ndarray | None   # world target of the TCP [m]; None: hold the arm
    gripper: float               # command held during the segment, in [0, 1]
    duration: float | None       # [s]; None: from the joint distance


class PickPlaceSkill:
    """Top-down pick of an upright object at ``pick_pos`` and place at ``place_pos``.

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
        self.config = cfg = config or PickPlaceConfig()
        self.dt = float(dt)
        self.pick_pos = np.asarray(pick_pos, float).reshape(3)
        self.place_pos = np.asarray(place_pos, float).reshape(3)
        self.yaw = yaw
        self.ik = ik or ArmIK()
        up = np.array([0.0, 0.0, 1.0])
        place_release = self.place_pos + up * cfg.place_clearance
        self._segments = [
            _Segment(Phase.APPROACH, self.pick_pos + up * cfg.approach_height, 1.0, None),
            _Segment(Phase.DESCEND, self.pick_pos, 1.0, cfg.descend_time),
            _Segment(Phase.CLOSE, None, 0.0, cfg.grip_time),
            _Segment(Phase.LIFT, self.pick_pos + up * cfg.lift_height, 0.0, cfg.descend_time),
            _Segment(Phase.TRANSFER, place_release + up * cfg.lift_height, 0.0, None),
            _Segment(Phase.LOWER, place_release, 0.0, cfg.descend_time),
            _Segment(Phase.OPEN, None, 1.0, cfg.grip_time),
            _Segment(Phase.RETREAT, place_release + up * cfg.approach_height, 1.0,
                     cfg.descend_time),
        ]
        self._index = -1
        self._t = 0.0
        self._interp: JointInterpolator | None = None
        self._q_goal: np.ndarray | None = None
        self._hold_until = 0.0
        self.max_ik_error = 0.0   # largest TCP position error of a segment's IK [m]

    @property
    def phase(self) -> Phase:
        return Phase.DONE if self.done else (
            self._segments[max(self._index, 0)].phase)

    @property
    def done(self) -> bool:
        return self._index >= len(self._segments)

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (7,) float32 for this tick from an ``ArmRobot`` observation."""
        if self._q_goal is None:
            # First tick: start from the measured joints.
            self._q_goal = np.asarray(obs["qpos"], float).copy()
            self._start_next(obs)
        elif not self.done and self._t >= self._hold_until:
            self._start_next(obs)
        if self.done:
            return np.array([*self._q_goal, self._segments[-1].gripper], np.float32)
        seg = self._segments[self._index]
        self._t += self.dt
        return np.array([*self._interp(self._t), seg.gripper], np.float32)

    def _start_next(self, obs: dict[str, np.ndarray]) -> None:
        self._index += 1
        self._t = 0.0
        if self.done:
            return
        seg = self._segments[self._index]
        q0 = self._q_goal
        if seg.tcp_pos is None:
            q1 = q0
        else:
            base_pos = np.asarray(obs["base_pos"], float)
            base_quat = np.asarray(obs["base_quat"], float)
            yaw = self.yaw
            if yaw is None:
                rel = self.pick_pos[:2] - base_pos[:2]
                yaw = float(np.arctan2(rel[1], rel[0]))
            res = self.ik.solve(seg.tcp_pos, top_down_quat(yaw), q0, base_pos, base_quat)
            if not res.converged:
                raise ControlError(
                    f"{seg.phase.value}: TCP target {np.round(seg.tcp_pos, 3).tolist()} is not "
                    f"reachable (IK error {res.position_error * 100:.1f} cm)")
            self.max_ik_error = max(self.max_ik_error, res.position_error)
            q1 = res.q
        duration = seg.duration or move_duration(q0, q1, self.config.max_joint_speed)
        self._interp = JointInterpolator(q0, q1, duration)
        self._hold_until = duration + self.config.settle_time
        self._q_goal = q1

