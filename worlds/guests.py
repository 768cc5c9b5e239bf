"""Guests: kinematic bodies that walk in, sit, and leave.

A guest's motion is a :class:`GuestPlan`, a function of sim time only (piecewise-linear walk
along waypoints at walking speed, then seated, then the walk reversed), so guest motion is
deterministic, costs nothing to simulate, and is the same whatever the robots do. Robots feel
guests through contacts (see ``worlds.constants.GUEST_BIT``); guests do not feel robots.
"""

from __future__ import annotations

import functools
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

    @functools.cached_property
    def walk_time(self) -> float:
        # Cached: a one-world trial asks every guest's plan for it several times a control step (its walker,
        # every drive's look at the guests), and the waypoints never change (the dataclass is frozen).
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


BEHIND_CHAIR_M = 0.45  # a guest walks to its chair along a lane this far behind the chairs [m]


def route_to_seat(layout: Layout, table: int, seat: int,
                  behind: float = BEHIND_CHAIR_M) -> tuple[tuple[tuple[float, float], ...], float]:
    """Waypoints from the entrance to chair ``seat`` of ``table``, kept to the aisles, and the seated yaw;
    ``behind``: how far behind the chairs the last lane runs [m]."""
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
    approach_y = chair[1] + math.copysign(behind, dy)  # behind the chair, away from the table
    pts = [(ex - 0.8, ey), (ex, ey), (corner_x, aisle_y), (corner_x, approach_y), (chair[0], approach_y), chair]
    dedup = [pts[0]]
    for p in pts[1:]:
        if math.dist(p, dedup[-1]) > 1e-6:
            dedup.append(p)
    return tuple(dedup), yaw


GUEST_RADIUS = 0.16  # plan-view footprint of a standing guest: its torso capsule's radius (worlds.scene) [m]
GUEST_LOOK_S = 0.6  # a walking guest looks this far ahead along its way [s of walking]
GUEST_GAP = 0.1  # ... and waits while a robot's footprint would come this close to its own [m]


class GuestWalker:
    """A guest of a one-world trial: :class:`GuestPlan`'s walk, on the guest's own clock.

    The clock runs with sim time except while the guest waits: walking, it stops while a robot's footprint
    comes within ``GUEST_GAP`` of its own anywhere on the next ``GUEST_LOOK_S`` of its way (people wait for
    a robot in their way; they do not walk into it). The plan is made seated for good (``t_leave`` infinite)
    and :meth:`leave` sets when the guest gets up. Deterministic: a function of the robots' positions only.
    """

    radius = GUEST_RADIUS

    def __init__(self, index: int, plan: GuestPlan, clock: float | None = None) -> None:
        from worlds.constants import guest_body

        self.index, self.id = index, guest_body(index)
        self.plan = plan
        self.clock = plan.t_arrive if clock is None else clock  # the plan's own time [s] (outside before t_arrive)
        self.waited_s = 0.0  # this wait [s]
        self.blocked_by = ""
        self._ahead_memo: tuple | None = None
        self._pose_memo: tuple | None = None

    @property
    def walking(self) -> bool:
        p, c = self.plan, self.clock
        return (p.t_arrive <= c < p.t_arrive + p.walk_time) or (p.t_leave + SIT_TIME <= c < p.t_gone)

    @property
    def gone(self) -> bool:
        return self.clock >= self.plan.t_gone

    @property
    def seated(self) -> bool:
        return self.plan.t_seated <= self.clock < self.plan.t_leave

    def pose(self) -> tuple[np.ndarray, float]:
        # Read by every other guest (who walks ahead of whom) and every drive each control step: computed once
        # per clock reading of the same plan (``leave`` and ``Diners.guide`` replace the plan).
        memo = self._pose_memo
        if memo is None or memo[0] != self.clock or memo[1] is not self.plan:
            memo = self._pose_memo = (self.clock, self.plan, self.plan.pose_at(self.clock))
        return memo[2]

    @property
    def xy(self) -> np.ndarray:
        return self.pose()[0][:2]

    def sweep(self, look_s: float = GUEST_LOOK_S) -> np.ndarray:
        """(N, 2) where the guest will be over its next ``look_s`` of walking (its position alone when it
        stands still: seated, sitting down, getting up, or waiting)."""
        if not self.walking or self.waited_s > 0:
            return self.xy[None]
        return self._ahead(look_s)

    def _ahead(self, look_s: float) -> np.ndarray:
        # Read by the guest itself and by every drive each control step: computed once per clock reading.
        key = (self.clock, look_s)
        memo = self._ahead_memo
        if memo is None or memo[0] != key or memo[1] is not self.plan:
            ts = self.clock + np.arange(0.0, look_s + 1e-9, 0.1)
            memo = self._ahead_memo = (key, self.plan, np.array([self.plan.pose_at(float(t))[0][:2] for t in ts]))
        return memo[2]

    def route_ahead(self) -> np.ndarray:
        """(N, 2) the rest of the way it is walking now, every 0.1 s of it (where a robot must not stand)."""
        p = self.plan
        end = p.t_arrive + p.walk_time if self.clock < p.t_leave else p.t_gone
        ts = np.arange(self.clock, max(end, self.clock) + 1e-9, 0.1)
        return np.array([p.pose_at(float(t))[0][:2] for t in ts])

    def leave(self) -> None:
        """The guest gets up now (or once seated, if still on the way in) and walks out."""
        if math.isinf(self.plan.t_leave):
            from dataclasses import replace

            self.plan = replace(self.plan, t_leave=max(self.clock, self.plan.t_seated))

    def heading(self) -> float:
        return self.pose()[1]

    def step(self, dt: float, robots: list[tuple[str, np.ndarray, float]],
             guests: list["GuestWalker"] = ()) -> None:
        """One control step: ``robots`` are (id, centre (2,), footprint radius) of the mobile robots;
        ``guests`` the other guests: it also waits behind a walking guest ahead of it going its way (a party
        walks in single file; guests walking toward each other pass, they do not collide)."""
        if self.gone:
            return
        if self.walking:
            ahead, here = self._ahead(GUEST_LOOK_S), self.xy
            mine = self.heading()
            # Not one that waits for this guest: two crossing at an acute angle, each in the other's way, waited
            # for each other for good (one_world_service with the canisters, trial 79: one leaving, one walking in).
            followed = [(g.id, g.xy, g.radius - GUEST_GAP) for g in guests if g is not self and g.walking
                        and math.cos(g.heading() - mine) > 0.0 and g.blocked_by != self.id]
            for rid, centre, r in [*robots, *followed]:
                reach = self.radius + r + GUEST_GAP
                d_ahead = float(np.linalg.norm(ahead - centre, axis=1).min())
                d_here = float(np.linalg.norm(here - centre))
                # In its way, and coming closer along it (a robot it is already walking away from is not).
                if d_ahead < reach and not (d_here < reach and d_ahead >= d_here - 1e-6):
                    self.waited_s += dt
                    self.blocked_by = rid
                    return
        self.waited_s, self.blocked_by = 0.0, ""
        self.clock += dt
