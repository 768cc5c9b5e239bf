"""Robot types of the restaurant: an explicit registry from type name to builder and adapter.

This is where ``worlds`` and ``agents`` meet: each entry knows how to build a robot spec,
where the scene mounts it, and how to bind its env adapter to the compiled model.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Callable

import mujoco

from restaurant.errors import ScenarioError
from worlds import constants as world_consts
from worlds.layout import Layout


@dataclass(frozen=True)
class RobotType:
    """How to build, mount and adapt one robot type."""

    name: str  # type name used in scenarios ("g1", "courier", "arm")
    build: Callable[[], mujoco.MjSpec]  # standalone robot spec
    root_body: str  # root body name inside the spec
    adapter: Callable[..., object]  # (model, prefix, control_dt) -> adapter with apply/observe/spaces
    mobile: bool  # drives on the floor (mounted at a floor pose) vs. fixed on a counter


def _g1() -> RobotType:
    from agents.g1 import constants as g1_consts
    from agents.g1 import model as g1_model
    return RobotType("g1", g1_model.build, g1_consts.ROOT_BODY,
                     lambda m, p, dt: g1_model.G1Robot(m, p, control_dt=dt), True)


def _courier() -> RobotType:
    from agents.courier import constants as courier_consts
    from agents.courier import model as courier_model
    return RobotType("courier", courier_model.build, courier_consts.ROOT_BODY,
                     lambda m, p, dt: courier_model.CourierRobot(m, p), True)


def _arm() -> RobotType:
    from agents.arm import constants as arm_consts
    from agents.arm import model as arm_model
    return RobotType("arm", arm_model.build, arm_consts.ROOT_BODY, lambda m, p, dt: arm_model.ArmRobot(m, p), False)


ROBOT_TYPES: dict[str, Callable[[], RobotType]] = {"g1": _g1, "courier": _courier, "arm": _arm}


def load(name: str) -> RobotType:
    """The robot type called ``name``; an unknown name raises with the valid names."""
    try:
        return ROBOT_TYPES[name]()
    except KeyError:
        close = difflib.get_close_matches(name, ROBOT_TYPES, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ScenarioError(f"unknown robot type {name!r}: expected one of {sorted(ROBOT_TYPES)}{hint}") from None


def start_poses(layout: Layout, robots: list[tuple[str, str]]) -> dict[str, tuple[tuple[float, float, float], float]]:
    """Where each robot starts: (position, yaw) per robot id.

    Mobile robots take, in order, the approach points of the tea bar and the pass counter
    (G1) or the charging docks (couriers); station arms take the layout's arm mounts in order.
    """
    out = {}
    g1_spots = [layout.counter(world_consts.TEA_BAR).approach_point(),
                layout.counter(world_consts.PASS_COUNTER).approach_point()]
    docks = list(layout.docks)
    mounts = list(layout.arm_mounts)
    for robot_id, rtype in robots:
        if rtype == "g1":
            if not g1_spots:
                raise ScenarioError(f"robots: no start spot left for {robot_id} (at most 2 G1s in this layout)")
            x, y, yaw = g1_spots.pop(0)
            out[robot_id] = ((x, y, 0.0), yaw)
        elif rtype == "courier":
            if not docks:
                raise ScenarioError(f"robots: no dock left for {robot_id} (layout has {len(layout.docks)})")
            x, y, yaw = docks.pop(0)
            out[robot_id] = ((x, y, 0.0), yaw)
        elif rtype == "arm":
            if not mounts:
                raise ScenarioError(f"robots: no arm mount left for {robot_id} (layout has {len(layout.arm_mounts)})")
            station, dx, dy, yaw = mounts.pop(0)
            c = layout.counter(station)
            out[robot_id] = ((c.x + dx, c.y + dy, c.height), yaw)
        else:
            load(rtype)
    return out
