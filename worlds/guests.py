"""Guests: kinematic bodies that walk in, sit, and leave.

A guest's motion is a :class:`GuestPlan`, a function of sim time only (piecewise-linear walk
along waypoints at walking speed, then seated, then the walk reversed), so guest motion is
deterministic, costs nothing to simulate, and is the same whatever the robots do. Robots feel
guests through contacts (see ``worlds.constants.GUEST_BIT``); guests do not feel robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from worlds.layout import Layout, LayoutError

WALK_SPEED = 1.0  # [m/s]
SIT_DROP = 0.28  # how far the body origin drops when seated [m]
SIT_TIME = 1.0  # time to sit down or stand up [s]


@dataclass(frozen=True)
class GuestPlan:
    """When and where one guest moves. Times are sim seconds."""

    t_arrive: float  # starts walking in from the entrance
    t_leave: float  # stands up and walks out
    waypoints: tuple[tuple[float, float], ...]  # entrance -> ... -> chair [m]
    seat_yaw: float  # heading when seated [rad]
    park: tuple[float, float]  # where the guest waits outside before and after [m]

    def __post_init__(self) -> None:
        if self.t_leave < self.t_arrive + self.walk_time + SIT_TIME:
            raise LayoutError(f"guest leaves at {self.t_leave} s before being seated "
                              f"({self.t_arrive + self.walk_time + SIT_TIME:.1f} s)")

    @property
    def walk_time(self) -> float:
        pts = np.asarray(self.waypoints)
        return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) / WALK_SPEED

    @property
    def t_seated(self) -> float:
        return self.t_arrive + self.walk_time + SIT_TIME

    @property
    def t_gone(self) -> float:
        return self.t_leave + SIT_TIME + self.walk_time

    def _along(self, s: float) -> tuple[float, float, float]:
        """Position and heading at arc length ``s`` [m] along the waypoints."""
        pts = np.asarray(self.waypoints, dtype=float)
        for a, b in zip(pts[:-1], pts[1:]):
            seg = float(np.linalg.norm(b - a))
            if s <= seg or b is pts[-1]:
                u = min(1.0, s / seg) if seg > 0 else 1.0
                p = a + u * (b - a)
                return float(p[0]), float(p[1]), math.atan2(b[1] - a[1], b[0] - a[0])
            s -= seg
        p = pts[-1]
        return float(p[0]), float(p[1]), self.seat_yaw

    def pose_at(self, t: float) -> tuple[np.ndarray, float]:
        """Body position (3,) [m] and yaw [rad] at sim time ``t`` [s]."""
        walk = self.walk_time
        if t < self.t_arrive or t >= self.t_gone:
            return np.array([self.park[0], self.park[1], 0.0]), 0.0
        if t < self.t_arrive + walk:
            x, y, yaw = self._along((t - self.t_arrive) * WALK_SPEED)
            return np.array([x, y, 0.0]), yaw
        x, y = self.waypoints[-1]
        if t < self.t_leave:
            drop = min(1.0, (t - self.t_arrive - walk) / SIT_TIME) * SIT_DROP
            return np.array([x, y, -drop]), self.seat_yaw
        if t < self.t_leave + SIT_TIME:
            drop = (1.0 - (t - self.t_leave) / SIT_TIME) * SIT_DROP
            return np.array([x, y, -drop]), self.seat_yaw
        x, y, yaw = self._along(walk * WALK_SPEED - (t - self.t_leave - SIT_TIME) * WALK_SPEED)
        return np.array([x, y, 0.0]), yaw + math.pi


def route_to_seat(layout: Layout, table: int, seat: int) -> tuple[tuple[tuple[float, float], ...], float]:
    """Waypoints from the entrance to chair ``seat`` of ``table``, kept to the aisles, and the seated yaw."""
    if not 0 <= table < len(layout.tables):
        raise LayoutError(f"no table {table}; the layout has {len(layout.tables)}")
    t = layout.tables[table]
    offsets = t.seat_offsets()
    if not 0 <= seat < len(offsets):
        raise LayoutError(f"table {table} has no seat {seat}; it has {len(offsets)}")
    dx, dy, yaw = offsets[seat]
    ex, ey = layout.entrance_point
    aisle_y = 0.0
    # Around the table's -x end: robots serve from the +x end (TableSpec.service_pose).
    corner_x = t.x - t.half_x - 0.45
    chair = (t.x + dx, t.y + dy)
    approach_y = chair[1] + math.copysign(0.45, dy)  # behind the chair, away from the table
    pts = [(ex - 0.8, ey), (ex, ey), (corner_x, aisle_y), (corner_x, approach_y), (chair[0], approach_y), chair]
    dedup = [pts[0]]
    for p in pts[1:]:
        if math.dist(p, dedup[-1]) > 1e-6:
            dedup.append(p)
    return tuple(dedup), yaw
