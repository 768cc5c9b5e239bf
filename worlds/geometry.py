"""Geometry every package shares: angles, yaw rotations, yaw quaternions, a pose in another frame.

One definition each, so that a convention (MuJoCo's w-x-y-z quaternions, angles wrapped to
[-pi, pi)) is changed in one place. Everything here is plain numpy / math on small inputs.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def yaw_matrix(yaw: float) -> np.ndarray:
    """(3, 3) rotation about world z by ``yaw`` [rad]."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quat(yaw: float) -> list[float]:
    """Unit quaternion (w, x, y, z), MuJoCo's order, of a rotation about z by ``yaw`` [rad]."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def pose_in_frame(pos: np.ndarray, quat: np.ndarray, frame_pos: np.ndarray,
                  frame_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A world pose (pos (3,) [m], quat (4,) w-x-y-z) expressed in the frame at (frame_pos, frame_quat):
    e.g. a station arm's TCP target in its base frame. (A G1's planar base: ``agents.g1.controller.world_to_base``.)"""
    inv = np.zeros(4)
    mujoco.mju_negQuat(inv, frame_quat)
    p = np.zeros(3)
    mujoco.mju_rotVecQuat(p, np.asarray(pos, float) - frame_pos, inv)
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, inv, np.asarray(quat, float))
    return p, q
