"""Planar geometry every package shares: angles, yaw rotations, yaw quaternions.

One definition each, so that a convention (MuJoCo's w-x-y-z quaternions, angles wrapped to
[-pi, pi)) is changed in one place. Everything here is plain numpy / math on small inputs.
"""

from __future__ import annotations

import math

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
