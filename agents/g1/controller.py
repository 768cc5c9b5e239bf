"""G1 low-level controllers: base go-to-pose, arm Cartesian IK (mink), gripper open/close.

Arm IK runs on a small kinematic model of one arm on a fixed torso (``build_arm_ik_spec``),
in the base frame, so it never touches the scene's other joints and costs ~0.3 ms an
iteration. Targets arrive in the world frame and are moved into the base frame with the
base's current pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mink
import numpy as np

from agents import gripper
from agents.errors import ControlError
from agents.motion import min_jerk
from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from agents.ik import ChainIK, IKConfig, IKResult
from worlds.geometry import wrap_angle, yaw_matrix


LEVEL = np.eye(3)
"""The level hand: the TCP frame aligned with the base frame (what a segment without a rotation asks for)."""


def world_to_base(base_pose: np.ndarray, pos: np.ndarray, rot: np.ndarray | None = None, lift: float = 0.0):
    """Express a world position [m] (and rotation matrix) in the base frame of ``base_pose`` (x, y, yaw).

    ``lift`` [m] is the waist lift: the arm IK models have their shoulders at the lowest waist
    setting, so a raised waist lowers the target in their frame.
    """
    r = yaw_matrix(float(base_pose[2]))
    p = r.T @ (np.asarray(pos, dtype=float) - np.array([base_pose[0], base_pose[1], lift]))
    return p, (None if rot is None else r.T @ rot)


def base_to_world(base_pose: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return yaw_matrix(float(base_pose[2])) @ np.asarray(pos, dtype=float) + np.array([base_pose[0], base_pose[1], 0.0])


G1_IK = IKConfig()
"""The G1 arms' IK settings (agents.ik's defaults)."""


class ArmIK(ChainIK):
    """Cartesian IK for one G1 arm in the base frame (:class:`agents.ik.ChainIK`), posture pulled toward home."""

    def __init__(self, side: str, config: IKConfig | None = None) -> None:
        self.side = side
        super().__init__(g1_model.build_arm_ik_spec(side).compile(), g1_consts.side_prefix(side) + gripper.TCP_SITE,
                         g1_consts.arm_joints(side), config or G1_IK, bounds=np.array(g1_consts.ARM_RANGES),
                         home=np.array(g1_consts.ARM_HOME))

    def solve(self, pos: np.ndarray, rot: np.ndarray | None, q_init: np.ndarray) -> IKResult:
        """Joint targets putting the TCP at ``pos`` (base frame, [m]) with rotation ``rot`` (3x3, or None:
        position only, the hand's orientation free; :data:`LEVEL` asks for the level hand)."""
        target_rot = LEVEL if rot is None else np.asarray(rot, dtype=float)  # any rotation: its cost is 0
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(target_rot), np.asarray(pos))
        return self.solve_target(target, q_init, position_only=rot is None)


@dataclass(frozen=True)
class BaseConfig:
    max_speed: float = g1_consts.BASE_MAX_SPEED  # [m/s]
    max_yaw_rate: float = g1_consts.BASE_MAX_YAW_RATE  # [rad/s]
    position_tolerance: float = 0.02  # [m]
    yaw_tolerance: float = 0.03  # [rad]

    def __post_init__(self) -> None:
        if self.max_speed <= 0 or self.max_yaw_rate <= 0:
            raise ValueError("BaseConfig speeds must be > 0")


class BaseController:
    """Go-to-pose for the holonomic base: moves the position target toward the goal at bounded speed.

    The base's position actuators track the moving target; ``step`` returns the next target
    (x, y, yaw) given the current target and the control period ``dt`` [s].
    """

    def __init__(self, config: BaseConfig | None = None) -> None:
        self.config = config or BaseConfig()

    def step(self, target: np.ndarray, goal: np.ndarray, dt: float) -> np.ndarray:
        cfg = self.config
        out = np.array(target, dtype=float)
        d = np.asarray(goal[:2], dtype=float) - out[:2]
        dist = float(np.linalg.norm(d))
        stepsize = cfg.max_speed * dt
        out[:2] = goal[:2] if dist <= stepsize else out[:2] + d / dist * stepsize
        dyaw = wrap_angle(float(goal[2]) - float(out[2]))
        out[2] = out[2] + float(np.clip(dyaw, -cfg.max_yaw_rate * dt, cfg.max_yaw_rate * dt))
        return out

    def arrived(self, pose: np.ndarray, goal: np.ndarray) -> bool:
        cfg = self.config
        return (float(np.linalg.norm(np.asarray(pose[:2]) - goal[:2])) < cfg.position_tolerance
                and abs(wrap_angle(float(pose[2] - goal[2]))) < cfg.yaw_tolerance)


def interpolate_joints(q_from: np.ndarray, q_to: np.ndarray, duration: float, dt: float) -> np.ndarray:
    """(N, 7) minimum-jerk joint trajectory from ``q_from`` to ``q_to`` over ``duration`` [s] at period ``dt``."""
    if duration <= 0 or dt <= 0:
        raise ControlError(f"duration and dt must be > 0, got {duration}, {dt}")
    n = max(1, int(round(duration / dt)))
    s = np.linspace(1.0 / n, 1.0, n)[:, None]
    return q_from + (q_to - q_from) * min_jerk(s)


class BasePathFollower:
    """Follows a planar waypoint path with the holonomic base: the base target slides along it.

    The target advances along the polyline ``path`` (N, 2) [m] at a speed that ramps up and
    down with ``accel`` [m/s²] to at most ``speed`` [m/s] (a held object rides by friction),
    while the heading turns from ``start_yaw`` to ``goal_yaw`` [rad] in proportion to the
    distance covered. ``step()`` returns the next (x, y, yaw) base target each control period
    ``dt`` [s]; ``done`` once the target has reached the path's end.
    """

    def __init__(self, path: np.ndarray, start_yaw: float, goal_yaw: float, dt: float,
                 speed: float = 0.4, accel: float = 0.5) -> None:
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
            raise ControlError(f"path must be (N >= 2, 2) waypoints, got shape {path.shape}")
        if not (0 < speed <= g1_consts.BASE_MAX_SPEED and accel > 0 and dt > 0):
            raise ControlError(f"need 0 < speed <= {g1_consts.BASE_MAX_SPEED}, accel > 0, dt > 0")
        self.path, self.dt, self.speed, self.accel = path, dt, speed, accel
        self.start_yaw = float(start_yaw)
        self.dyaw = wrap_angle(float(goal_yaw) - float(start_yaw))
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        self.cum = np.r_[0.0, np.cumsum(seg)]
        self.length = float(self.cum[-1])
        # Turning at the yaw-rate limit may need longer than driving at full speed.
        self.yaw_time = abs(self.dyaw) / (0.8 * g1_consts.BASE_MAX_YAW_RATE)
        self.s, self.v = 0.0, 0.0

    @property
    def done(self) -> bool:
        return self.s >= self.length - 1e-9 and self._yaw_frac() >= 1.0 - 1e-9

    @property
    def progress(self) -> float:
        """Share of the path the target has covered, in [0, 1]."""
        return 1.0 if self.done else self._yaw_frac()

    def _yaw_frac(self) -> float:
        if self.length <= 1e-9:
            return 1.0
        return min(1.0, self.s / self.length)

    def point(self, s: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.path) - 2))
        u = (s - self.cum[i]) / max(self.cum[i + 1] - self.cum[i], 1e-12)
        return self.path[i] + min(max(u, 0.0), 1.0) * (self.path[i + 1] - self.path[i])

    def step(self) -> np.ndarray:
        remaining = self.length - self.s
        vmax = self.speed
        if self.yaw_time > 0 and self.length > 1e-9:  # slow down so the turn keeps pace
            vmax = min(vmax, self.length / self.yaw_time)
        v_stop = math.sqrt(max(2.0 * self.accel * remaining, 0.0))
        self.v = min(self.v + self.accel * self.dt, vmax, v_stop if remaining > 0 else 0.0)
        self.s = min(self.length, self.s + (max(self.v, 0.01) if remaining > 0 else 0.0) * self.dt)
        xy = self.point(self.s)
        return np.array([xy[0], xy[1], self.start_yaw + self._yaw_frac() * self.dyaw])


TCP_POSE_DIM = 9
"""Width of a TCP pose in the task-space interface: position [m] + the first two columns of the
rotation matrix (the continuous 6-D rotation representation), in the torso frame."""


def pose9(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(3,) position [m] and (3, 3) rotation → (9,) float32 task-space pose."""
    return np.r_[pos, rot[:, 0], rot[:, 1]].astype(np.float32)


def rotation_from6(r6: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest the two (unnormalised) columns ``r6`` (6,) (Gram-Schmidt)."""
    a, b = np.asarray(r6[:3], float), np.asarray(r6[3:6], float)
    x = a / max(np.linalg.norm(a), 1e-9)
    b = b - x * float(x @ b)
    y = b / max(np.linalg.norm(b), 1e-9)
    return np.stack([x, y, np.cross(x, y)], axis=1)


class TcpKinematics:
    """Both arms' TCP poses in the torso frame, and back to joint targets (the task-space interface).

    The torso frame is the base frame raised by the waist lift: the frame of the arm IK models,
    whose shoulders sit at the lowest waist setting. ``pose`` is forward kinematics of 7 joints;
    ``joints`` solves the IK (mink) for a commanded pose, warm-started from ``q_init`` so a
    slowly moving target costs a few iterations.
    """

    def __init__(self, config: IKConfig | None = None) -> None:
        self.ik = {side: ArmIK(side, config or IKConfig(iterations=30)) for side in g1_consts.SIDES}

    def pose(self, side: str, q: np.ndarray) -> np.ndarray:
        """(7,) joints [rad] → (9,) TCP pose (position [m] + 6-D rotation) in the torso frame."""
        return pose9(*self.ik[side].fk(np.asarray(q, float)[:7]))

    def joints(self, side: str, pose: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """(9,) commanded TCP pose → (7,) joint targets [rad]; the best iterate where the pose is out of reach."""
        pose = np.asarray(pose, float)
        return self.ik[side].solve(pose[:3], rotation_from6(pose[3:9]), np.asarray(q_init, float)[:7]).q
