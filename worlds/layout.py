"""The restaurant floor plan as data: where the tables, counters and docks stand.

A :class:`Layout` is a frozen description; :func:`worlds.scene.build_restaurant` turns it into
an ``MjSpec``. Coordinates are world metres, ``x`` east, ``y`` north, yaw about ``+z`` [rad].
The default plan (12 m x 8 m): entrance in the west wall, a 2 x 2 grid of four-seat tables in
the dining room, the pass counter between dining room and kitchen, two kitchen stations and
the tea bar along the walls, the dish return in the south-east, charging docks in the
south-west. :data:`LAYOUTS` names the shipped plans (a scenario's ``layout`` key picks one or
writes its own): ``default`` and ``north_kitchen`` (three tables, the kitchen behind a pass
along the north wall, the dish return on the east wall, the docks in the south-east).

What every plan must hold (checked here, one :class:`LayoutError` naming the part): the five
counter stations (the task library works at each), at least three tables (the scene's
table props stand on tables 0-2), station arms on kitchen_0 then tea_bar (the station tasks'
counters, in the order the scenario's arms take the mounts), nothing overlapping, every robot work pose (a table's
service pose, a counter's approach point, a dock) inside the room and clear of furniture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from worlds import constants as world_consts


class LayoutError(ValueError):
    """A floor plan that cannot be built (overlap, bad size, unknown station)."""


MIN_TABLES = 3  # the scene's table props: a bottle on table 0, fruit on table 1, a bussing bin on table 2
MAX_TABLES = 16
ARM_STATIONS = (world_consts.KITCHEN_0, world_consts.TEA_BAR)  # where the station tasks work
POSE_CLEARANCE = 0.3  # a work pose keeps this from furniture and walls [m] (a G1's footprint radius ~0.3)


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
    # (x, y, yaw) where an idle G1 waits in a one-world trial, one per G1 in fleet order (a G1 without one
    # waits where the restaurant opened it): off the ways between stations and the guests' (their lane behind
    # table 0's and table 1's north chairs runs at y 2.87, and up x -4.25 and -1.35 to it). Here the north
    # wall's corridor, which no station's work needs.
    parks: tuple[tuple[float, float, float], ...] = ((-4.8, 3.45, 0.0), (-1.95, 3.45, 0.0))
    # Interior walls (x, y, half_x, half_y) [m], floor to wall height: the kitchen partition north of the pass.
    partitions: tuple[tuple[float, float, float, float], ...] = ((3.0, 3.1, 0.06, 0.9),)
    # (xmin, ymin, xmax, ymax) [m] of the dining room's open floor: where a courier may be anywhere
    # (dock_to_charge starts from a random pose in it).
    dining_area: tuple[float, float, float, float] = (-5.2, -2.6, 1.2, 2.8)

    def __post_init__(self) -> None:
        if not (3 <= self.half_length <= 30 and 3 <= self.half_width <= 30):
            raise LayoutError("room must be at least 6 m x 6 m and at most 60 m x 60 m")
        if not 0.3 <= self.entrance_half_width < self.half_width - 0.5:
            raise LayoutError(f"entrance_half_width must be in [0.3, {self.half_width - 0.5:g}) m, "
                              f"got {self.entrance_half_width}")
        if not MIN_TABLES <= len(self.tables) <= MAX_TABLES:
            raise LayoutError(f"layout needs {MIN_TABLES} to {MAX_TABLES} dining tables (the scene's table props "
                              f"stand on tables 0-2), got {len(self.tables)}")
        names = [c.name for c in self.counters]
        if len(set(names)) != len(names):
            raise LayoutError(f"duplicate station names in {names}")
        missing = [n for n in world_consts.COUNTER_STATIONS if n not in names]
        if missing:
            raise LayoutError(f"layout lacks the counter station(s) {', '.join(missing)} (every task station "
                              f"must exist: {', '.join(world_consts.COUNTER_STATIONS)})")
        for station, *_ in self.arm_mounts:
            if station not in names:
                raise LayoutError(f"arm mount on unknown station {station!r}; stations are {names}")
        mounted = [m[0] for m in self.arm_mounts]
        if mounted != list(ARM_STATIONS[:len(mounted)]):
            # The station tasks name their arm by mount order (the scenario's arms take the mounts in order).
            raise LayoutError(f"arm_mounts must be on {', then '.join(ARM_STATIONS)} in that order "
                              f"(the station tasks' counters), got {', '.join(mounted) or 'none'}")
        for t in self.tables:
            if abs(t.x) + t.half_x + 0.8 > self.half_length or abs(t.y) + t.half_y + 0.8 > self.half_width:
                raise LayoutError(f"table at ({t.x}, {t.y}) does not fit in the room with its chairs")
        if not self.docks:
            raise LayoutError("layout needs at least one charging dock")
        x0, y0, x1, y1 = self.dining_area
        if not (x0 < x1 and y0 < y1 and -self.half_length < x0 and x1 < self.half_length
                and -self.half_width < y0 and y1 < self.half_width):
            raise LayoutError(f"dining_area {self.dining_area} must be a non-empty box inside the room")
        boxes = self.footprints()
        for i, (a, ba) in enumerate(boxes):
            for b, bb in boxes[i + 1:]:
                if _overlap(ba, bb, 0.0):
                    raise LayoutError(f"{a} overlaps {b}")
        poses = [(f"table_{i} service pose", t.service_pose()) for i, t in enumerate(self.tables)]
        poses += [(f"{c.name} approach point", c.approach_point()) for c in self.counters]
        poses += [(f"dock {i}", d) for i, d in enumerate(self.docks)]
        poses += [(f"park {i}", p) for i, p in enumerate(self.parks)]
        for what, (x, y, _) in poses:
            m = POSE_CLEARANCE
            if abs(x) > self.half_length - m or abs(y) > self.half_width - m:
                raise LayoutError(f"{what} ({x:.2f}, {y:.2f}) lies outside the room or against a wall")
            hit = next((n for n, box in boxes if _overlap((x, y, 0.0, 0.0), box, m)), None)
            if hit is not None:
                raise LayoutError(f"{what} ({x:.2f}, {y:.2f}) is within {m} m of {hit}")

    def footprints(self) -> list[tuple[str, tuple[float, float, float, float]]]:
        """(name, (x, y, half_x, half_y)) of every piece of furniture on the floor [m]: table tops
        with their chairs, counters, interior walls."""
        out = []
        for i, t in enumerate(self.tables):
            out.append((f"table_{i}", (t.x, t.y, t.half_x, t.half_y + 0.52)))  # chairs 0.32 out, 0.2 deep
        out += [(c.name, (c.x, c.y, c.half_x, c.half_y)) for c in self.counters]
        out += [(f"partition {i}", tuple(p)) for i, p in enumerate(self.partitions)]
        return out

    def counter(self, name: str) -> CounterSpec:
        for c in self.counters:
            if c.name == name:
                return c
        raise LayoutError(f"no station {name!r}; stations are {[c.name for c in self.counters]}")

    @property
    def entrance_point(self) -> tuple[float, float]:
        """Floor point just inside the entrance [m]."""
        return (-self.half_length + 0.6, 0.0)


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float], margin: float) -> bool:
    """Whether two axis-aligned boxes (x, y, half_x, half_y) come closer than ``margin`` [m]."""
    return abs(a[0] - b[0]) < a[2] + b[2] + margin and abs(a[1] - b[1]) < a[3] + b[3] + margin


def default_layout() -> Layout:
    return Layout()


def north_kitchen_layout() -> Layout:
    """The second shipped plan: three tables (two four-seat, one two-seat) in other places, the
    kitchen along the north wall behind a long pass counter, the tea bar beside it east of the
    kitchen's wall, the dish return on the east wall and the docks along the south wall's east half."""
    return Layout(
        tables=(TableSpec(-3.4, -1.5), TableSpec(-0.4, -1.9), TableSpec(2.4, -1.5, seats=2)),
        counters=(
            CounterSpec(world_consts.PASS_COUNTER, -1.2, 1.55, 1.0, 0.3, height=0.9, approach_yaw=-math.pi / 2),
            # 0.65 m clear of the north wall: the kitchen arm swings its load behind its base (a counter
            # against the wall had its wrist hit the wall: cook_dumplings 16/20 against 20/20).
            CounterSpec(world_consts.KITCHEN_0, -3.2, 3.0, 0.9, 0.35, height=0.9, approach_yaw=-math.pi / 2),
            CounterSpec(world_consts.KITCHEN_1, -0.9, 3.0, 0.9, 0.35, height=0.9, approach_yaw=-math.pi / 2),
            CounterSpec(world_consts.TEA_BAR, 1.3, 3.35, 0.9, 0.35, height=0.9, approach_yaw=-math.pi / 2),
            CounterSpec(world_consts.DISH_RETURN, 5.35, -0.6, 0.35, 0.7, height=0.85, approach_yaw=math.pi),
        ),
        docks=((1.8, -3.3, math.pi / 2), (2.9, -3.3, math.pi / 2), (4.0, -3.3, math.pi / 2), (5.1, -3.3, math.pi / 2)),
        # The kitchen's east wall: between the kitchen counters and the tea bar.
        partitions=((0.2, 3.0, 0.06, 1.0),),
        parks=((4.6, 2.6, 0.0), (3.2, 2.9, 0.0)),  # the open north-east, east of the tea bar
        dining_area=(-5.2, -2.6, 4.6, 0.6),
    )


# Shipped floor plans by name (a scenario's ``layout: NAME``): the whole list, nothing registers itself.
LAYOUTS = {"default": default_layout, "north_kitchen": north_kitchen_layout}


def layout_by_name(name: str) -> Layout:
    """A shipped floor plan; an unknown name raises :class:`LayoutError` listing the names."""
    try:
        return LAYOUTS[name]()
    except KeyError:
        raise LayoutError(f"unknown layout {name!r} (shipped: {', '.join(sorted(LAYOUTS))})") from None
