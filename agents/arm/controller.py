"""Cartesian IK (mink) and joint-space interpolation for the station arm.

The IK runs on a private kinematic model compiled from ``model.build()`` (the arm alone,
mounted at the origin), so it never touches the scene's other joints; world targets are
first expressed in the arm's base frame.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from agents.arm import constants as arm_consts
from agents.arm import model as arm_model
from agents.errors import ControlError
from agents.motion import min_jerk
from agents.ik import ChainIK, IKConfig, IKResult
from worlds.geometry import pose_in_frame


ARM_IK = IKConfig(iterations=150, step=0.5, position_tolerance=5e-4, orientation_tolerance=5e-3, accept_factor=10.0,
                  orientation_cost=0.5, posture_cost=1e-3, damping=1e-3, gain=0.5, frame_damping=1e-3, posture="start")
"""The station arm's IK settings: a Gauss-Newton-like step of 0.5 s at half gain (it does not overshoot into
joint limits from a far start), tight tolerances, the posture pulled toward the warm start (same IK branch)."""


def top_down_quat(yaw: float) -> np.ndarray:
    """TCP orientation (wxyz) approaching straight down, fingers closing along (-sin, cos) of yaw."""
    # R = Rz(yaw) · Rx(pi): approach +z of the tool points along world -z.
    return np.array([0.0, np.cos(yaw / 2), np.sin(yaw / 2), 0.0])


class ArmIK(ChainIK):
    """Solves TCP pose → joint targets on a private copy of the arm's kinematics (:class:`agents.ik.ChainIK`)."""

    def __init__(self, config: IKConfig | None = None) -> None:
        super().__init__(arm_model.build().compile(), arm_consts.TCP_SITE, arm_consts.ARM_JOINTS, config or ARM_IK)

    def forward(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose in the base frame for joint positions (6,) [rad]: (pos (3,), quat (4,))."""
        pos, rot = self.fk(np.asarray(qpos, float))
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.reshape(9))
        return pos, quat

    def solve(self, target_pos: np.ndarray, target_quat: np.ndarray, q_init: np.ndarray,
              base_pos: np.ndarray | None = None, base_quat: np.ndarray | None = None) -> IKResult:
        """Joint positions (6,) [rad] that put the TCP at a target pose.

        Args:
          target_pos: (3,) TCP position [m], world frame if a base pose is given else base frame.
          target_quat: (4,) TCP orientation (w, x, y, z), same frame.
          q_init: (6,) warm start [rad], usually the current joint targets (keeps the branch).
          base_pos, base_quat: world pose of the arm's mounting base.
        """
        q_init = np.asarray(q_init, float)
        if q_init.shape != (6,):
            raise ControlError(f"q_init must have shape (6,), got {q_init.shape}")
        if base_pos is not None:
            target_pos, target_quat = pose_in_frame(
                target_pos, target_quat, np.asarray(base_pos, float),
                np.asarray(base_quat if base_quat is not None else (1, 0, 0, 0), float))
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3(np.asarray(target_quat, float) / np.linalg.norm(target_quat)),
            np.asarray(target_pos, float))
        return self.solve_target(target, self.seed(target_pos, q_init))

    @staticmethod
    def seed(target_pos: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        """Warm start with the pan joint turned toward a base-frame target (6,) [rad].

        Gradient IK from far away wanders into joint limits; the pan angle that faces the
        target is known in closed form (the links' net lateral offset is
        ``SHOULDER_OFFSET - ELBOW_OFFSET + WRIST_1_OFFSET``), so set it and let the
        iterations do the rest. The pan moves by the shortest turn from q_init.
        """
        q = np.array(q_init, float)
        x, y = float(target_pos[0]), float(target_pos[1])
        lateral = arm_consts.SHOULDER_OFFSET - arm_consts.ELBOW_OFFSET + arm_consts.WRIST_1_OFFSET
        rho2 = x * x + y * y - lateral * lateral
        if rho2 <= 1e-6:
            return q
        pan = np.arctan2(y, x) - np.arctan2(lateral, np.sqrt(rho2))
        delta = (pan - q[0] + np.pi) % (2 * np.pi) - np.pi
        q[0] += delta
        # Keep the wrist_3 in step with the pan so a top-down yaw needs little wrist turn.
        q[5] += delta
        return q


class JointInterpolator:
    """Minimum-jerk interpolation between joint targets, one control tick at a time."""

    def __init__(self, q_start: np.ndarray, q_goal: np.ndarray, duration: float) -> None:
        """q_start, q_goal: (n,) [rad]; duration [s] (> 0)."""
        if duration <= 0:
            raise ControlError(f"interpolation duration must be > 0 s, got {duration}")
        self.q_start = np.asarray(q_start, float).copy()
        self.q_goal = np.asarray(q_goal, float).copy()
        self.duration = float(duration)

    def __call__(self, t: float) -> np.ndarray:
        """Target (n,) [rad] at time t [s] since the start (held at the goal after duration)."""
        return self.q_start + (self.q_goal - self.q_start) * min_jerk(np.clip(t / self.duration, 0.0, 1.0))


def move_duration(q_start: np.ndarray, q_goal: np.ndarray, max_speed: float = arm_consts.MAX_JOINT_SPEED,
                  min_duration: float = 0.4) -> float:
    """Duration [s] of a min-jerk move whose peak joint speed stays under max_speed [rad/s]."""
    # Min-jerk peak speed is 1.875 × the mean speed.
    dist = float(np.max(np.abs(np.asarray(q_goal) - np.asarray(q_start))))
    return max(min_duration, 1.875 * dist / max_speed)
