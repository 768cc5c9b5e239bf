"""The restaurant floor plan as data: where the tables, counters and docks stand.

A :class:`Layout` is a frozen description; :func:`worlds.scene.build_restaurant` turns it into
an ``MjSpec``. Coordinates are world metres, ``x`` east, ``y`` north, yaw about ``+z`` [rad].
The default plan (12 m x 8 m): entrance in the west wall, a 2 x 2 grid of four-seat tables in
the dining room, the pass counter between dining room and kitchen, two kitchen stations and
the tea bar along the walls, the dish return in the south-east, charging docks in the
south-west.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from worlds import constants as world_consts


class LayoutError(ValueError):
    """A floor plan that cannot be built (overlap, bad size, unknown station)."""


@dataclass(frozen=True)
class TableSpec:
    """One dining table: chairs along its two long (y) sides, both short ends left free.

    Robots serve from the ``+x`` end (the service end, toward the kitchen); guests reach
    their chairs around the ``-x`` end, so the two never share a path.
    """

    x: float  # centre [m]
    y: float  # centre [m]
    half_x: float = 0.6  # top half-extent along x (long side) [m]
    half_y: float = 0.4  # top half-extent along y [m]
    height: float = 0.75  # top surface height [m]
    seats: int = 4  # chairs: 2 or 4, split between the two long sides
    service_distance: float = 0.45  # base centre of a serving robot from the service end [m]

    def __post_init__(self) -> None:
        if not (0.3 <= self.half_x <= 1.5 and 0.2 <= self.half_y <= 1.5):
            raise LayoutError(f"table half extents must be in [0.3, 1.5] x [0.2, 1.5] m, got {self.half_x}, {self.half_y}")
        if not 0.5 <= self.height <= 1.1:
            raise LayoutError(f"table height must be in [0.5, 1.1] m, got {self.height}")
        if self.seats not in (2, 4):
            raise LayoutError(f"table seats must be 2 or 4, got {self.seats}")
        if not 0.3 <= self.service_distance <= 1.5:
            raise LayoutError(f"table service_distance must be in [0.3, 1.5] m, got {self.service_distance}")

    def seat_offsets(self) -> tuple[tuple[float, float, float], ...]:
        """Chair centres relative to the table centre, and the yaw a seated guest faces [rad]."""
        d_y = self.half_y + 0.32
        xs = (-self.half_x / 2, self.half_x / 2) if self.seats == 4 else (0.0,)
        out = []
        for sy, face in ((1.0, -math.pi / 2), (-1.0, math.pi / 2)):
            out += [(x, sy * d_y, face) for x in xs]
        return tuple(out)

    def place_offsets(self) -> tuple[tuple[float, float], ...]:
        """Where each seat's dish goes on the table top, relative to the table centre [m]."""
        return tuple((dx, math.copysign(self.half_y - 0.13, dy)) for dx, dy, _ in self.seat_offsets())

    def serving_zone(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(centre offset from the table centre, half extents) [m] of the strip at the service end
        where a robot standing at :meth:`service_pose` sets dishes down for the guests."""
        return (self.half_x - 0.2, 0.0), (0.15, self.half_y - 0.08)

    def service_pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of a robot serving this table from its service end, facing the table."""
        return (self.x + self.half_x + self.service_distance, self.y, math.pi)


@dataclass(frozen=True)
class CounterSpec:
    """A counter-top station (kitchen, tea bar, pass counter, dish return)."""

    name: str  # station name, one of ``worlds.constants.COUNTER_STATIONS``
    x: float  # centre [m]
    y: float  # centre [m]
    half_x: float  # half-extent along x [m]
    half_y: float  # half-extent along y [m]
    height: float = 0.9  # working surface height [m]
    approach_yaw: float = 0.0  # direction from the counter centre to where a mobile robot stands [rad]
    approach_distance: float = 0.42  # base centre of a robot working at the counter, from its edge [m]

    def __post_init__(self) -> None:
        if self.name not in world_consts.COUNTER_STATIONS:
            raise LayoutError(f"unknown station {self.name!r}; expected one of {world_consts.COUNTER_STATIONS}")
        if self.half_x <= 0 or self.half_y <= 0:
            raise LayoutError(f"station {self.name}: half extents must be positive")
        if not 0.6 <= self.height <= 1.2:
            raise LayoutError(f"station {self.name}: height must be in [0.6, 1.2] m, got {self.height}")

    def approach_point(self) -> tuple[float, float, float]:
        """(x, y, yaw): floor pose facing the counter from its approach side."""
        c, s = math.cos(self.approach_yaw), math.sin(self.approach_yaw)
        edge = abs(c) * self.half_x + abs(s) * self.half_y
        r = edge + self.approach_distance
        return (self.x + r * c, self.y + r * s, self.approach_yaw + math.pi)


@dataclass(frozen=True)
class Layout:
    """The whole floor plan."""

    half_length: float = 6.0  # room half-extent along x [m]
    half_width: float = 4.0  # room half-extent along y [m]
    wall_height: float = 2.4  # [m]
    entrance_half_width: float = 0.9  # gap in the west wall [m]
    tables: tuple[TableSpec, ...] = (
        TableSpec(-3.2, 1.7),
        TableSpec(-0.3, 1.7),
        TableSpec(-3.2, -1.7),
        TableSpec(-0.3, -1.7),
    )
    counters: tuple[CounterSpec, ...] = (
        CounterSpec(world_consts.PASS_COUNTER, 2.3, 0.0, 0.3, 1.0, height=0.9, approach_yaw=math.pi),
        CounterSpec(world_consts.KITCHEN_0, 4.3, 2.6, 0.9, 0.35, height=0.9, approach_yaw=-math.pi / 2),
        CounterSpec(world_consts.KITCHEN_1, 4.3, -0.2, 0.9, 0.35, height=0.9, approach_yaw=math.pi / 2),
        CounterSpec(world_consts.TEA_BAR, 1.2, 3.35, 0.9, 0.35, height=0.9, approach_yaw=-math.pi / 2),
        CounterSpec(world_consts.DISH_RETURN, 3.6, -3.35, 0.7, 0.35, height=0.85, approach_yaw=math.pi / 2),
    )
    docks: tuple[tuple[float, float, float], ...] = (  # (x, y, yaw) charging dock poses
        (-5.0, -3.3, math.pi / 2),
        (-4.0, -3.3, math.pi / 2),
        (-2.6, -3.3, math.pi / 2),
        (-1.4, -3.3, math.pi / 2),
    )
    arm_mounts: tuple[tuple[str, float, float, float], ...] = (  # (station, dx, dy, yaw) arm bases on counters
        (world_consts.KITCHEN_0, 0.0, 0.05, -math.pi / 2),
        (world_consts.TEA_BAR, 0.0, 0.05, -math.pi / 2),
    )

    def __post_init__(self) -> None:
        if self.half_length < 3 or self.half_width < 3:
            raise LayoutError("room must be at least 6 m x 6 m")
        if len(self.tables) < 1:
            raise LayoutError("layout needs at least one dining table")
        names = [c.name for c in self.counters]
        if len(set(names)) != len(names):
            raise LayoutError(f"duplicate station names in {names}")
        for station, *_ in self.arm_mounts:
            if station not in names:
                raise LayoutError(f"arm mount on unknown station {station!r}; stations are {names}")
        for t in self.tables:
            if abs(t.x) + t.half_x + 0.8 > self.half_length or abs(t.y) + t.half_y + 0.8 > self.half_width:
                raise LayoutError(f"table at ({t.x}, {t.y}) does not fit in the room with its chairs")

    def counter(self, name: str) -> CounterSpec:
        for c in self.counters:
            if c.name == name:
                return c
        raise LayoutError(f"no station {name!r}; stations are {[c.name for c in self.counters]}")

    @property
    def entrance_point(self) -> tuple[float, float]:
        """Floor point just inside the entrance [m]."""
        return (-self.half_length + 0.6, 0.0)


def default_layout() -> Layout:
    return Layout()
