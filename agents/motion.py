"""Motion profiles shared by every scripted arm (the G1's arms and the station arms)."""

from __future__ import annotations

import numpy as np


def min_jerk(s):
    """The minimum-jerk blend s^3 (10 - 15 s + 6 s^2) of a normalised time ``s`` in [0, 1] (a float or an
    array): 0 at s = 0, 1 at s = 1, zero velocity and acceleration at both ends; peak rate 1.875."""
    s = np.asarray(s, dtype=float)
    return s ** 3 * (10 - 15 * s + 6 * s * s)
