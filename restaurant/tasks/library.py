"""The service tasks: one factory per task, each returning a :class:`TaskSpec`.

Props are picked by the surface they start on (``started_on``), which the scene fixes
independently of the seed (``worlds.scene._surface_contents``); only their poses vary.
Where a task needs something the scene lacks (a stove, a dish rack, a cloth, liquid),
the predicate is written over what exists and the factory's ``doc`` says so.
"""

from __future__ import annotations

import math

import numpy as np

from agents.courier import constants as courier_consts
from restaurant.env import DEFAULT_ROBOTS
from restaurant.tasks.base import (SIDES, TIPPED_TOL, ParamSpec, TaskSpec, TaskState, dropped, in_container,
                                   near_site, object_in_region, on_surface, prop_pose, robot_touches_guest,
                                   started_on, surface_box, tilt, upright)
from worlds import constants as world_consts
from worlds import props
from worlds.layout import default_layout
from worlds.liquid import BottleStream, LeafModel, PourModel
from worlds.view import SceneView

# --- thresholds [m] / counts ----------------------------------------------------------------
PLACE_RADIUS = 0.12  # a served dish counts as at a place setting within this of the place site [m]
LIFT_HEIGHT = 0.05  # a grasped prop counts as lifted this far above its start surface [m]
FILL_COUNT = 15  # drops in the cup that make a served drink (150 ml)
NEAR_TABLE = 0.5  # a courier serves a table from within this of the table's approach site [m]
SEATED_RADIUS = 0.3  # a guest counts as seated within this of the seat site in plan [m]
DOCK_RADIUS = 0.1  # a docked courier's yaw axis is within this of the dock site [m]
DOCK_YAW_TOL = 0.25  # ... and its heading within this of the dock's [rad]
WIPED_FRACTION = 0.9  # fraction of the table top a wipe must cover
CANISTER_NEAR_POT = 0.12  # a canister held ready to add leaves is within this of the pot in plan [m]
# The scene has no stove: the "hot spot" is the east end of the kitchen counter, away from
# the arm's base at the counter centre (layout.arm_mounts).
COOK_SPOT_ALONG = 0.6  # the hot spot: this far along kitchen 0's top from its centre, toward the east end [m]
COOK_SPOT_EDGE = 0.15  # ... and this far in from the counter's working edge (its approach side), where a
#   G1 standing at the counter can take the cooked steamer (0.2 m deeper is beyond a G1 arm's reach) [m]
COOK_RADIUS = 0.1  # [m]
# Steaming takes time, and a steamer may start on the spot by chance: the scorer integrates
# the time on the spot into TaskState.cook_seconds, and done needs this much of it.
COOK_SECONDS = 10.0  # [s]
# Inner half extents and rim heights of the receptacle props (worlds.props.add_bin / add_tray).
BIN_INNER = ((0.15, 0.11), 0.12)
TRAY_INNER = ((0.19, 0.14), 0.03)

# Index parameters (tables, seats, docks) are written for the default floor plan; a task on another
# plan takes that plan's indexes (TaskSpec.for_layout, restaurant.tasks.registry.load(name, layout)).
_LAYOUT = default_layout()
TABLES = tuple(range(len(_LAYOUT.tables)))
SEATS = tuple(range(min(t.seats for t in _LAYOUT.tables)))
DOCKS = tuple(range(len(_LAYOUT.docks)))
COURIERS = tuple(rid for rid, rtype in DEFAULT_ROBOTS if rtype == "courier")
LEVELS = tuple(range(courier_consts.N_TRAYS))
TEAS = tuple(props.TEA_COLOURS)  # canister k has colour TEAS[k % 2] (worlds.scene._add_props)

SIDE = ParamSpec("side", SIDES, "left", "arm whose workspace holds the object (scene tasks)")
TABLE = ParamSpec("table", TABLES, 0, "dining table index", per_layout="tables")
SEAT = ParamSpec("seat", SEATS, 0, "seat index at the table", per_layout="seats")
COURIER = ParamSpec("courier", COURIERS, COURIERS[0], "courier robot id")
LEVEL = ParamSpec("level", LEVELS, 0, "courier tray, bottom (0) to top")
# A G1 reaches the middle and top trays of a courier parked ahead of it; the bottom one (0.46 m)
# lies under the middle tray, below a pitched side grasp's reach.
G1_LEVELS = tuple(k for k in LEVELS if courier_consts.TRAY_HEIGHTS[k] >= 0.7)
G1_LEVEL = ParamSpec("level", G1_LEVELS, G1_LEVELS[0], "courier tray a G1 loads or unloads: middle (1) or top (2)",
                     words=tuple({1: "middle", 2: "top"}[k] for k in G1_LEVELS))  # how an instruction names it


# --- small readers ----------------------------------------------------------------------------
def _lid(name: str) -> str:
    return f"{name}/{world_consts.STEAMER_LID_SUFFIX}"


def _lid_on(data, view: SceneView, name: str) -> bool:
    """The steamer's lid sits on its basket: dumplings neither spilled nor exposed."""
    base, _ = prop_pose(data, view, name)
    lid, q = prop_pose(data, view, _lid(name))
    return (math.hypot(*(lid[:2] - base[:2])) < 0.02 and abs(lid[2] - base[2] - props.STEAMER_SPEC.height) < 0.015
            and upright(q))


def _upright(data, view, name) -> bool:
    return upright(prop_pose(data, view, name)[1])


def _lifted(data, view, name, surface) -> bool:
    """Held above where it started: bottom at least LIFT_HEIGHT over the surface, inside its footprint + 0.3 m."""
    pos, q = prop_pose(data, view, name)
    centre, half = surface_box(view, surface)
    return bool(pos[2] >= centre[2] + LIFT_HEIGHT and object_in_region(pos[:2], centre[:2], half + 0.3) and upright(q))


def _courier_pose(model, data, rid: str) -> np.ndarray:
    """(x, y, yaw) of courier ``rid``'s base [m, m, rad] (needs mj_forward / mj_step state)."""
    b = model.body(f"{rid}/{courier_consts.ROOT_BODY}").id
    m = data.xmat[b]
    return np.array([data.xpos[b][0], data.xpos[b][1], math.atan2(m[3], m[0])])


def on_courier_tray(model, data, view, name: str, rid: str, level: int) -> bool:
    """Prop ``name`` rests on tray ``level`` of courier ``rid`` (inside the tray plate, in its frame)."""
    s = model.site(f"{rid}/{courier_consts.TRAY_SITES[level]}").id
    pos, _ = prop_pose(data, view, name)
    half = [courier_consts.TRAY_HALF[0], courier_consts.TRAY_HALF[1], 0.02]
    return object_in_region(pos, data.site_xpos[s], half, data.site_xmat[s].reshape(3, 3))


def on_any_courier(model, data, view, name: str) -> bool:
    """Prop ``name`` rests on any tray level of any courier."""
    return any(on_courier_tray(model, data, view, name, rid, k) for rid in COURIERS for k in LEVELS)


def _courier_near_table(model, data, view, rid: str, table: int) -> bool:
    """The courier stands at the table's service end (its approach site), where guests reach the trays."""
    ax, ay, _ = view.approach_pose(world_consts.table_body(table))
    x, y, _ = _courier_pose(model, data, rid)
    return math.hypot(x - ax, y - ay) <= NEAR_TABLE


# --- common failures --------------------------------------------------------------------------
def _f_dropped(model, data, view, p, s) -> bool:
    return bool(dropped(data, view))


def _f_guest(model, data, view, p, s) -> bool:
    return robot_touches_guest(model, data)


def _f_spill(model, data, view, p, s: TaskState) -> bool:
    return s.spill_count > 0


def _tipped(*targets):
    """A failure: any of the props ``targets(view, params)`` names tilted past TIPPED_TOL."""
    def pred(model, data, view, p, s) -> bool:
        return any(tilt(prop_pose(data, view, n)[1]) > TIPPED_TOL for t in targets for n in t(view, p))
    return pred


COMMON = (("dropped", _f_dropped), ("guest_contact", _f_guest))


# --- prop pickers (view, params) -> names -------------------------------------------------------
def bound(p, role: str) -> str | None:
    """The body a one-world trial bound to ``role`` for this episode (``p['bodies']``), or None: then the
    task's own parameters pick it (the staged episodes)."""
    return (p.get("bodies") or {}).get(role)


def _pass_steamer(view, p) -> str:
    return bound(p, "steamer") or started_on(view, world_consts.STEAMER, world_consts.PASS_COUNTER)[p["item"]]


def _kitchen_steamer(view, p) -> str:
    return bound(p, "steamer") or started_on(view, world_consts.STEAMER, world_consts.KITCHEN_0)[p["item"]]


def _bar_cup(view, p) -> str:
    return bound(p, "cup") or started_on(view, world_consts.CUP, world_consts.TEA_BAR)[p["item"]]


def _teapot(view, p) -> str:
    return started_on(view, world_consts.TEAPOT, world_consts.TEA_BAR)[0]


def _canister(view, p) -> str:
    return world_consts.prop_body(world_consts.TEA_CANISTER, TEAS.index(p["tea"]))


def _bar_bottle(view, p) -> str:
    return started_on(view, world_consts.BOTTLE, world_consts.TEA_BAR)[0]


def _table_plate(view, p) -> str:
    return bound(p, "dish") or started_on(view, world_consts.PLATE, world_consts.table_body(p["table"]))[0]


def _one(f):
    return lambda view, p: [f(view, p)]


# === G1 tasks ===================================================================================
def _in_serving_zone(data, view, name: str, table: int) -> bool:
    """Prop ``name`` rests in the serving strip at table ``table``'s service end."""
    t = view.layout.tables[table]
    (ox, oy), (hx, hy) = t.serving_zone()
    pos, _ = prop_pose(data, view, name)
    return (object_in_region(pos[:2], np.array([t.x + ox, t.y + oy]), np.array([hx, hy]))
            and on_surface(data, view, name, world_consts.table_body(table)))


def _steamer_delivery(side: str) -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        n = _pass_steamer(view, p)
        return _in_serving_zone(data, view, n, p["table"]) and _upright(data, view, n) and _lid_on(data, view, n)

    hand = f"{side} hand"
    return TaskSpec(
        name=f"steamer_delivery_{side}", robot_types=("g1",), arm_mode=side,
        params=(TABLE, ParamSpec("item", (0, 1), 0, "which pass-counter steamer")),
        time_budget=40.0,
        instructions=(f"with your {hand}, put the steamer on the table",
                      f"use your {side} arm to serve the dumplings at table {{table}}",
                      f"take the steamer basket to table {{table}} with your {hand}",
                      "put the steamer on the table",
                      "serve the dumplings to table {table}",
                      "deliver the steamer basket to table {table}"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_pass_steamer))),),
        target=_pass_steamer,
        doc="a pass-counter steamer stands upright, lid on, in the serving strip at the table's service end "
            "(guests pass dishes along; robots do not reach between the chairs)")


def steamer_delivery_left() -> TaskSpec:
    return _steamer_delivery("left")


def steamer_delivery_right() -> TaskSpec:
    return _steamer_delivery("right")


BOTTLE_SOURCES = (world_consts.table_body(0), world_consts.TEA_BAR)  # the two surfaces the scene puts a bottle on


def _bottle(view, p) -> str:
    return bound(p, "bottle") or started_on(view, world_consts.BOTTLE, p["source"])[0]


def bottle_grasping() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return _lifted(data, view, _bottle(view, p), p["source"])

    return TaskSpec(
        name="bottle_grasping", robot_types=("g1",), arm_mode="scene",
        params=(SIDE, ParamSpec("source", BOTTLE_SOURCES, BOTTLE_SOURCES[0], "surface the bottle stands on")),
        time_budget=20.0,
        instructions=("with your {side} hand, pick up the bottle", "grasp the bottle with your {side} arm",
                      "pick up the bottle", "grab the bottle on your {side}", "lift the bottle off the table"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_bottle))),), target=_bottle,
        doc="the bottle is held upright at least 5 cm above the surface it stood on")


def _fruit(view, p) -> str:
    return bound(p, "fruit") or started_on(view, world_consts.FRUIT, world_consts.table_body(1))[p["item"]]


def _fruit_plate(view, p) -> str:
    return bound(p, "plate") or started_on(view, world_consts.PLATE, world_consts.table_body(1))[0]


def _on_plate(data, view, item: str, plate: str) -> bool:
    pos, _ = prop_pose(data, view, item)
    ppos, _ = prop_pose(data, view, plate)
    return math.hypot(*(pos[:2] - ppos[:2])) <= 0.7 * props.PLATE_SPEC.radius and -0.005 <= pos[2] - ppos[2] <= 0.03


def fruit_grasping() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return _on_plate(data, view, _fruit(view, p), _fruit_plate(view, p))

    return TaskSpec(
        name="fruit_grasping", robot_types=("g1",), arm_mode="scene",
        params=(SIDE, ParamSpec("item", (0, 1), 0, "which fruit on table 1")),
        time_budget=20.0,
        instructions=("with your {side} hand, put the fruit on the plate", "use your {side} arm to place the fruit on the plate",
                      "put the fruit on the plate", "place the fruit on your {side} onto the plate"),
        success=success, failures=COMMON, target=_fruit,
        objects=lambda view, p: [_fruit(view, p), _fruit_plate(view, p)],
        doc="a table-1 fruit lies on the table-1 plate")


CUP_ITEM = ParamSpec("item", (0, 1), 0, "which tea-bar cup")


# --- counters: what the scene has no bodies for, counted into TaskState from the state -------------
class LiquidCounter:
    """Drops a vessel pours into its cup or spills (``worlds.liquid``) → liquid_in_cup, spill_count."""

    def __init__(self, stream: PourModel) -> None:
        self.stream = stream

    def update(self, data, state: TaskState, dt: float) -> None:
        self.stream.update(data, dt)
        state.liquid_in_cup, state.spill_count = self.stream.in_cup, self.stream.spilled


class LeafCounter:
    """Tea-leaf portions tipped into the pot or spilled (``worlds.liquid.LeafModel``) → leaves_in_pot, spill_count."""

    def __init__(self, leaves: LeafModel) -> None:
        self.leaves = leaves

    def update(self, data, state: TaskState, dt: float) -> None:
        self.leaves.update(data, dt)
        state.leaves_in_pot, state.spill_count = self.leaves.in_pot, self.leaves.spilled


def _teapot_stream(env, p, robot: str) -> LiquidCounter:
    pot, cup = _teapot(env.view, p), _bar_cup(env.view, p)
    return LiquidCounter(PourModel(env.model, env.view.props[pot].body,
                                   env.model.site(f"{pot}/{world_consts.TEAPOT_SPOUT_SUFFIX}").id,
                                   env.view.props[cup].body, props.TEAPOT_FILL_HEIGHT, fills=env.tea))


def _tea_done(data, view, p, s: TaskState, cup: str, pourer: str) -> bool:
    return (s.liquid_in_cup >= FILL_COUNT and _upright(data, view, cup) and _upright(data, view, pourer)
            and on_surface(data, view, pourer, world_consts.TEA_BAR))


def tea_pouring() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return _tea_done(data, view, p, s, _bar_cup(view, p), _teapot(view, p)) and on_surface(
            data, view, _bar_cup(view, p), world_consts.TEA_BAR)

    return TaskSpec(
        name="tea_pouring", robot_types=("g1",), arm_mode="scene", params=(SIDE, CUP_ITEM), time_budget=30.0,
        instructions=("with your {side} hand, pour tea into the cup", "use your {side} arm to pour a cup of tea",
                      "pour tea into the cup", "fill the cup on your {side} with tea"),
        success=success,
        failures=COMMON + (("spill", _f_spill), ("tipped", _tipped(_one(_teapot), _one(_bar_cup)))),
        target=_teapot, objects=lambda view, p: [_teapot(view, p), _bar_cup(view, p)], counter=_teapot_stream,
        doc="the cup holds FILL_COUNT drops of tea and teapot and cup stand upright on the bar "
            "(no liquid particles: the task's counter counts the drops into TaskState and draws the cup's fill)")


def _canister_task(tea: str, side: str) -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        c, pot = _canister(view, p), _teapot(view, p)
        return _lifted(data, view, c, world_consts.TEA_BAR) and math.hypot(
            *(prop_pose(data, view, c)[0][:2] - prop_pose(data, view, pot)[0][:2])) <= CANISTER_NEAR_POT

    return TaskSpec(
        name=f"{tea}_tea", robot_types=("g1",), arm_mode=side,
        params=(ParamSpec("tea", (tea,), tea, "tea kind, fixed by the task"),), time_budget=20.0,
        instructions=(f"with your {side} hand, bring the {tea} tea to the teapot",
                      f"use your {side} arm to pick up the {tea} tea canister",
                      f"bring the {tea} tea to the teapot", f"get the {tea} tea ready for brewing"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_canister))),), target=_canister,
        objects=lambda view, p: [_canister(view, p), _teapot(view, p)],
        doc=f"the {tea} tea canister is held upright over the teapot, ready to add leaves")


def green_tea() -> TaskSpec:
    return _canister_task("green", "left")


def black_tea() -> TaskSpec:
    return _canister_task("black", "right")


def collaborative_tea() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return _tea_done(data, view, p, s, _bar_cup(view, p), _teapot(view, p))

    return TaskSpec(
        name="collaborative_tea", robot_types=("g1",), arm_mode="dual", params=(CUP_ITEM,), time_budget=35.0,
        instructions=("use both arms to pour tea: hold the cup in one hand and pour with the other",
                      "with both hands, hold the cup and pour the tea",
                      "hold up the cup and pour tea into it", "pour a cup of tea while holding the cup"),
        success=success,
        failures=COMMON + (("spill", _f_spill), ("tipped", _tipped(_one(_teapot), _one(_bar_cup)))),
        target=_bar_cup, objects=lambda view, p: [_bar_cup(view, p), _teapot(view, p)], counter=_teapot_stream,
        doc="one arm holds the cup, the other pours: the cup holds FILL_COUNT drops, both upright, pot back on the bar")


RECEPTACLES = (world_consts.BIN,)
# What a G1 clears by hand: items one jaw (13.4 cm open) holds. A plate (22 cm) does not fit
# it and stays on the table, for the rack arm's or a courier's dish run.
CLEARED_KINDS = (world_consts.CUP, world_consts.FRUIT, world_consts.BOTTLE)
# Tables with an item for each arm: table 0 (cup, bottle), table 1 (cup, two fruits).
CLEAR_TABLES = tuple(i for i in TABLES if i in (0, 1))


def _receptacle(view, p) -> str:
    return started_on(view, world_consts.BIN, world_consts.table_body(2))[0]


def _table_items(view, p) -> list[str]:
    return [n for k in CLEARED_KINDS for n in started_on(view, k, world_consts.table_body(p["table"]))]


def _table_cleared(model, data, view, p, s) -> bool:
    """Every cup, fruit and bottle that started on the table lies inside the bussing bin."""
    r = _receptacle(view, p)
    return all(in_container(data, view, n, r, *BIN_INNER) for n in _table_items(view, p))


def _table_objects(view, p) -> list[str]:
    return [*_table_items(view, p), _receptacle(view, p)]


def desktop_organization() -> TaskSpec:
    return TaskSpec(
        name="desktop_organization", robot_types=("g1",), arm_mode="dual",
        params=(ParamSpec("table", CLEAR_TABLES, CLEAR_TABLES[0], "table to clear"),
                ParamSpec("receptacle", RECEPTACLES, world_consts.BIN, "where the items go")),
        time_budget=90.0,
        instructions=("use both arms to clear the table into the {receptacle}",
                      "with both hands, put everything on table {table} into the {receptacle}",
                      "clear table {table}", "tidy up the table: everything goes into the {receptacle}"),
        success=_table_cleared, failures=COMMON, target=lambda view, p: _table_items(view, p)[0],
        objects=_table_objects,
        doc="every cup, fruit and bottle that started on the table lies inside the bussing bin (the bin "
            "of table 2, brought to the table's service end by the episode setup); each arm clears the "
            "items on its side. Plates (22 cm) do not fit a G1 jaw and are not cleared")


SINGLE_ARM_CLEAR_TABLE = 0
"""The table of the one-arm desktop_organization modes: its two items (cup, bottle) both stand on the
working arm's side, at the near and the far spot the bimanual expert uses for an arm's second item."""


def _desktop_organization_one_arm(side: str) -> TaskSpec:
    return TaskSpec(
        name=f"desktop_organization_{side}", robot_types=("g1",), arm_mode=side,
        params=(ParamSpec("table", (SINGLE_ARM_CLEAR_TABLE,), SINGLE_ARM_CLEAR_TABLE, "table to clear"),
                ParamSpec("receptacle", RECEPTACLES, world_consts.BIN, "where the items go")),
        time_budget=90.0,
        instructions=(f"with your {side} hand, clear the table into the {{receptacle}}",
                      f"use only your {side} arm to put everything on table {{table}} into the {{receptacle}}",
                      f"with the {side} arm, tidy up the table: everything goes into the {{receptacle}}",
                      "put the cup and the bottle into the {receptacle}"),
        success=_table_cleared, failures=COMMON, target=lambda view, p: _table_items(view, p)[0],
        objects=_table_objects,
        doc=f"desktop_organization with the {side} arm alone: both items of table {SINGLE_ARM_CLEAR_TABLE} "
            f"(cup, bottle) stand on the {side} side and go into the bin. For the dual-to-single transfer "
            "study (a policy trained on the bimanual task only); kept out of `taoda demos --task all`")


def desktop_organization_left() -> TaskSpec:
    return _desktop_organization_one_arm("left")


def desktop_organization_right() -> TaskSpec:
    return _desktop_organization_one_arm("right")


def _courier_cups(view, p) -> list[str]:
    """The two tea-bar cups a courier brings to the pass counter (loaded by the episode setup)."""
    return started_on(view, world_consts.CUP, world_consts.TEA_BAR)[:2]


def take_from_courier() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return all(on_surface(data, view, n, world_consts.PASS_COUNTER) and _upright(data, view, n)
                   and not on_any_courier(model, data, view, n) for n in _courier_cups(view, p))

    return TaskSpec(
        name="take_from_courier", robot_types=("g1",), arm_mode="dual", params=(COURIER, G1_LEVEL),
        time_budget=30.0,
        # Every phrasing names the tray, as hand_to_courier's do: the scheduler knows which one it loaded.
        instructions=("use both arms to take the cups from the courier's {level} tray",
                      "with both hands, unload the courier's {level} tray",
                      "take the cups off the courier's {level} tray",
                      "unload the courier's {level} tray onto the pass counter"),
        success=success, failures=COMMON + (("tipped", _tipped(_courier_cups)),),
        target=lambda view, p: _courier_cups(view, p)[0], objects=_courier_cups,
        doc="both tea-bar cups stand upright on the pass counter, off every courier tray; one hand takes "
            "each (the episode setup loads them onto the courier's tray: a plate is too wide for one "
            "jaw, and a two-hand squeeze of one plate is fragile)")


def hand_to_courier() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        n = _pass_steamer(view, p)
        return (on_courier_tray(model, data, view, n, p["courier"], p["level"]) and _upright(data, view, n)
                and _lid_on(data, view, n))

    return TaskSpec(
        name="hand_to_courier", robot_types=("g1",), arm_mode="scene",
        params=(SIDE, COURIER, G1_LEVEL, ParamSpec("item", (0, 1), 0, "which pass-counter steamer")),
        time_budget=25.0,
        # Every phrasing names the tray: nothing in the scene tells the middle from the top one.
        instructions=("with your {side} hand, put the steamer on the courier's {level} tray",
                      "use your {side} arm to load the steamer onto the courier's {level} tray",
                      "put the steamer on the courier's {level} tray",
                      "load the steamer on your {side} onto the courier's {level} tray"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_pass_steamer))),), target=_pass_steamer,
        doc="a pass-counter steamer stands upright, lid on, on the chosen courier tray (middle or top: "
            "the courier is parked ahead of the G1, which turns to it from the pass counter)")


# A G1 at a table's service end reaches ~0.3 m into the top (base 0.45 m from the end, hand
# ~0.75 m from the base centre): it wipes the service-end strip on its acting arm's side, not
# the whole 1.2 m x 0.8 m top.
WIPE_DEPTH = 0.22  # depth of the wiped strip from the service end [m]
WIPE_LATERAL = (0.03, 0.34)  # lateral span of one arm's half of the strip, from the table's centre line [m]
WIPE_RADIUS = 0.04  # a closed gripper sweeps a disc of this radius around the TCP [m]
WIPE_HEIGHT = 0.03  # ... while its TCP is at most this high above the top [m]
WIPE_CLOSED = 0.2  # ... and its opening below this (0 closed, 1 open)
WIPE_CELL = 0.01  # coverage grid cell [m]


def wipe_area(view: SceneView, p) -> tuple[np.ndarray, np.ndarray]:
    """(x_lo, y_lo), (x_hi, y_hi) world bounds [m] of the strip that ``wipe_table`` covers.

    The robot at the service end (+x end) faces -x, so its left (+90 deg) is world -y.
    """
    t = view.layout.tables[p["table"]]
    x_hi = t.x + t.half_x
    a, b = WIPE_LATERAL
    ys = (t.y - b, t.y - a) if p["side"] == "left" else (t.y + a, t.y + b)
    return np.array([x_hi - WIPE_DEPTH, ys[0]]), np.array([x_hi, ys[1]])


class WipeCounter:
    """The acting gripper's TCP track over the strip, while closed (``WipeCoverage``) → wiped_fraction."""

    def __init__(self, env, p, robot: str) -> None:
        self.coverage = WipeCoverage(env.view, p)
        self.gripper = env.robots[robot].grippers[p["side"]]
        # What the wipe must leave on the table: what stands on it as the wipe begins. In the one world that is
        # not what the scene started there (a cup taken to the tea bar at opening, a table cleared before).
        table = world_consts.table_body(p["table"])
        self.on_table = tuple(n for n, h in env.view.props.items() if "/" not in n
                              and on_surface(env.data, env.view, n, table))

    def update(self, data, state: TaskState, dt: float) -> None:
        state.on_table = self.on_table
        closed = self.gripper.opening(data) < WIPE_CLOSED
        state.wiped_fraction = self.coverage.update(data.site_xpos[self.gripper.tcp_site_id], closed)


class WipeCoverage:
    """Coverage grid of a table's wiped strip, filled from a gripper's TCP track.

    A cell counts as wiped once a closed gripper's TCP passes within WIPE_RADIUS of it in plan
    while at most WIPE_HEIGHT above the top. ``fraction`` is what ``TaskState.wiped_fraction`` holds.
    """

    def __init__(self, view: SceneView, p) -> None:
        lo, hi = wipe_area(view, p)
        self.top = view.layout.tables[p["table"]].height
        nx, ny = (int(round(v)) for v in (hi - lo) / WIPE_CELL)
        xs = lo[0] + (np.arange(nx) + 0.5) * WIPE_CELL
        ys = lo[1] + (np.arange(ny) + 0.5) * WIPE_CELL
        self.cells = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        self.wiped = np.zeros(len(self.cells), bool)

    def update(self, tcp: np.ndarray, closed: bool) -> float:
        """Marks the cells swept by a TCP at ``tcp`` (3,) [m]; returns the wiped fraction."""
        if closed and tcp[2] - self.top <= WIPE_HEIGHT:
            d = np.hypot(self.cells[:, 0] - tcp[0], self.cells[:, 1] - tcp[1])
            self.wiped |= d <= WIPE_RADIUS
        return self.fraction

    @property
    def fraction(self) -> float:
        return float(self.wiped.mean())


def wipe_table() -> TaskSpec:
    def items(view, p):
        return [n for n, h in view.props.items() if h.surface == world_consts.table_body(p["table"]) and "/" not in n]

    def success(model, data, view, p, s) -> bool:
        kept = items(view, p) if s.on_table is None else s.on_table  # the counter's: what stood there at the start
        return s.wiped_fraction >= WIPED_FRACTION and all(
            on_surface(data, view, n, world_consts.table_body(p["table"])) for n in kept)

    return TaskSpec(
        name="wipe_table", robot_types=("g1",), arm_mode="scene", params=(SIDE, TABLE), time_budget=40.0,
        # Every phrasing names the half: the strip to wipe is bare, nothing in the scene tells the side.
        instructions=("with your {side} hand, wipe table {table}", "use your {side} arm to wipe the table",
                      "wipe the {side} half of the table", "clean the table on your {side}"),
        success=success, failures=COMMON, target=lambda view, p: None, counter=WipeCounter,
        doc="WIPED_FRACTION of the acting arm's half of the service-end strip (wipe_area) swept, nothing "
            "that stood on the table as the wipe began knocked off (no cloth in the scene: WipeCoverage counts it into TaskState from the gripper track)")


def restock_cups() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        n = _bar_cup(view, p)
        return on_surface(data, view, n, world_consts.PASS_COUNTER) and _upright(data, view, n)

    return TaskSpec(
        name="restock_cups", robot_types=("g1",), arm_mode="scene", params=(SIDE, CUP_ITEM), time_budget=30.0,
        instructions=("with your {side} hand, put a clean cup on the pass counter",
                      "use your {side} arm to restock the pass counter with a cup",
                      "restock the cups on the pass counter", "bring the cup on your {side} to the pass counter"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_bar_cup))),), target=_bar_cup,
        doc="a clean tea-bar cup stands upright on the pass counter")


# === courier tasks ==============================================================================
def guide_party() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        g = data.mocap_pos[view.guests[p["guest"]]]
        seat = data.site_xpos[view.seats[(p["table"], p["seat"])]]
        return (_courier_near_table(model, data, view, p["courier"], p["table"])
                and math.hypot(g[0] - seat[0], g[1] - seat[1]) <= SEATED_RADIUS)

    return TaskSpec(
        name="guide_party", robot_types=("courier",), arm_mode=None,
        params=(COURIER, TABLE, SEAT, ParamSpec("guest", tuple(range(8)), 0, "guest body index (a world's own: 0 .. n_guests - 1)",
                                                 per_layout="guests")),
        time_budget=60.0,
        instructions=("guide the guests to table {table}", "show the party to their table"),
        success=success, failures=COMMON,
        doc="the courier is beside the table and the guest sits at the seat")


class TrayRide:
    """Time the delivery's load rides the courier's chosen tray → carried_seconds."""

    def __init__(self, env, p, pick) -> None:
        self.model, self.view, self.item, self.courier, self.level = env.model, env.view, pick(env.view, p), \
            p["courier"], p["level"]

    def update(self, data, state: TaskState, dt: float) -> None:
        if on_courier_tray(self.model, data, self.view, self.item, self.courier, self.level):
            state.carried_seconds += dt


def _courier_delivery(name: str, pick, kind_words: str, doc: str) -> TaskSpec:
    def off_tray(model, data, view, p, s: TaskState) -> bool:  # it rode the tray, and no longer does
        return s.carried_seconds > 0 and not on_courier_tray(model, data, view, pick(view, p), p["courier"], p["level"])

    def success(model, data, view, p, s) -> bool:
        n = pick(view, p)
        return (_courier_near_table(model, data, view, p["courier"], p["table"]) and _upright(data, view, n)
                and on_courier_tray(model, data, view, n, p["courier"], p["level"]))

    return TaskSpec(
        name=name, robot_types=("courier",), arm_mode=None,
        params=(COURIER, LEVEL, TABLE, ParamSpec("item", (0, 1), 0, "which prop of the source counter")),
        time_budget=60.0,
        instructions=(f"deliver the {kind_words} to table {{table}}", f"bring the {kind_words} to table {{table}}"),
        # A load that slides off the tray on the way ends the delivery with that reason (before it hits the floor).
        success=success, failures=(("off_tray", off_tray),) + COMMON + (("tipped", _tipped(_one(pick))),),
        target=pick, counter=lambda env, p, robot: TrayRide(env, p, pick), doc=doc)


def deliver_dishes() -> TaskSpec:
    return _courier_delivery("deliver_dishes", _pass_steamer, "dishes",
                             "the courier stands beside the table with the steamer upright on its tray")


def deliver_drinks() -> TaskSpec:
    return _courier_delivery("deliver_drinks", _bar_cup, "drinks",
                             "the courier stands beside the table with the tea-bar cup upright on its tray")


def _courier_near_station(model, data, view, rid: str, station: str) -> bool:
    """The courier stands at a counter's approach site (within NEAR_TABLE), where it is unloaded."""
    ax, ay, _ = view.approach_pose(station)
    x, y, _ = _courier_pose(model, data, rid)
    return math.hypot(x - ax, y - ay) <= NEAR_TABLE


def return_dishes() -> TaskSpec:
    # A courier has no arm: it carries the used plate (loaded at the table) to the dish return,
    # where it is unloaded; done is "arrived there with the plate still upright on its tray".
    def success(model, data, view, p, s) -> bool:
        n = _table_plate(view, p)
        return (_courier_near_station(model, data, view, p["courier"], world_consts.DISH_RETURN)
                and _upright(data, view, n)
                and on_courier_tray(model, data, view, n, p["courier"], p["level"]))

    return TaskSpec(
        name="return_dishes", robot_types=("courier",), arm_mode=None, params=(COURIER, LEVEL, TABLE),
        time_budget=90.0,
        instructions=("take the dishes from table {table} to the dish return", "return the used dishes"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_table_plate))),), target=_table_plate,
        doc="the courier stands at the dish return with the table's plate upright on its tray (the episode "
            "starts with the plate loaded at the table; unloading is a G1's or the rack arm's task)")


def dock_to_charge() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        x, y, yaw = _courier_pose(model, data, p["courier"])
        dx, dy, dyaw = view.dock_pose(p["dock"])
        err = (yaw - dyaw + math.pi) % (2 * math.pi) - math.pi
        return math.hypot(x - dx, y - dy) <= DOCK_RADIUS and abs(err) <= DOCK_YAW_TOL

    return TaskSpec(
        name="dock_to_charge", robot_types=("courier",), arm_mode=None,
        # Default dock 2: couriers start on docks 0 and 1, so the default episode has work to do.
        params=(COURIER, ParamSpec("dock", DOCKS, 2, "charging dock index", per_layout="docks")), time_budget=60.0,
        instructions=("go to dock {dock} and charge", "dock to charge"),
        success=success, failures=COMMON,
        doc="the courier's yaw axis is on the dock site, heading aligned")


# === station-arm tasks ==========================================================================
# Each station task is done by the arm mounted at its station (layout.arm_mounts, taken by the
# scenario's arms in order): the "arm" parameter names it, so the episode runner picks it.
ARM_AT = {m[0]: rid for m, rid in zip(_LAYOUT.arm_mounts, (r for r, t in DEFAULT_ROBOTS if t == "arm"))}


def _arm_param(station: str) -> ParamSpec:
    return ParamSpec("arm", (ARM_AT[station],), ARM_AT[station], f"station arm of {station} (fixed by the station)")


def _tipped_resting(*targets):
    """A failure: a prop of ``targets(view, params)`` tilted past TIPPED_TOL while not lifted.

    A bottle or canister tilted to pour is held well above its surface (its bottom at least
    LIFT_HEIGHT over where it started); one lying tilted lower than that has fallen over.
    """
    def pred(model, data, view, p, s) -> bool:
        for t in targets:
            for n in t(view, p):
                pos, q = prop_pose(data, view, n)
                if tilt(q) > TIPPED_TOL and pos[2] < surface_box(view, view.props[n].surface)[0][2] + LIFT_HEIGHT:
                    return True
        return False
    return pred


def cook_spot(data, view) -> np.ndarray:
    """World point (3,) [m] of the hot spot (no stove in the scene): on kitchen 0's top, COOK_SPOT_ALONG
    toward its east end and COOK_SPOT_EDGE in from its working edge."""
    c = view.layout.counter(world_consts.KITCHEN_0)
    out = np.array([math.cos(c.approach_yaw), math.sin(c.approach_yaw)])  # from the counter toward its approach side
    depth = abs(out[0]) * c.half_x + abs(out[1]) * c.half_y
    along = np.array([-out[1], out[0]])
    along = along if along[0] >= 0 else -along  # toward the east end (+x), or north on a counter along y
    xy = COOK_SPOT_ALONG * along + (depth - COOK_SPOT_EDGE) * out
    return data.site_xpos[view.station_tops[world_consts.KITCHEN_0]] + np.array([xy[0], xy[1], 0.0])


class CookTimer:
    """Time the steamer stands upright on the hot spot → cook_seconds."""

    def __init__(self, view: SceneView, p) -> None:
        self.view, self.steamer = view, _kitchen_steamer(view, p)

    def update(self, data, state: TaskState, dt: float) -> None:
        if (near_site(data, self.view, self.steamer, cook_spot(data, self.view), COOK_RADIUS)
                and upright(prop_pose(data, self.view, self.steamer)[1])):
            state.cook_seconds += dt


def cook_dumplings() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        n = _kitchen_steamer(view, p)
        spot = cook_spot(data, view)
        return (s.cook_seconds >= COOK_SECONDS and near_site(data, view, n, spot, COOK_RADIUS)
                and _upright(data, view, n) and _lid_on(data, view, n))

    return TaskSpec(
        name="cook_dumplings", robot_types=("arm",), arm_mode=None,
        params=(ParamSpec("item", (0, 1), 0, "which kitchen-0 steamer"), _arm_param(world_consts.KITCHEN_0)),
        time_budget=40.0,
        instructions=("cook the dumplings", "put the steamer on the stove"),
        success=success, failures=COMMON + (("tipped", _tipped(_one(_kitchen_steamer))),), target=_kitchen_steamer,
        counter=lambda env, p, robot: CookTimer(env.view, p),
        doc="the steamer has stood COOK_SECONDS, lid on, on the hot spot (no stove in the scene: the spot is the "
            "counter's east end; the task's counter counts the time on it into TaskState)")


def brew_tea() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        c, pot = _canister(view, p), _teapot(view, p)
        return (s.leaves_in_pot >= 1 and on_surface(data, view, c, world_consts.TEA_BAR) and _upright(data, view, c)
                and on_surface(data, view, pot, world_consts.TEA_BAR) and _upright(data, view, pot))

    return TaskSpec(
        name="brew_tea", robot_types=("arm",), arm_mode=None,
        params=(ParamSpec("tea", TEAS, TEAS[0], "tea kind"), _arm_param(world_consts.TEA_BAR)), time_budget=40.0,
        instructions=("brew a pot of {tea} tea", "add {tea} tea leaves to the teapot"),
        success=success,
        failures=COMMON + (("spill", _f_spill), ("tipped", _tipped_resting(_one(_teapot), _one(_canister)))),
        target=_canister,
        counter=lambda env, p, robot: LeafCounter(LeafModel(env.view.props[_canister(env.view, p)].body,
                                                            env.view.props[_teapot(env.view, p)].body)),
        doc="leaves are in the pot and canister and pot stand upright on the bar (no leaf particles: a "
            "portion falls from the canister's mouth when it is tilted past the pour angle, counted into "
            "TaskState as in the pot or spilled)")


def _k0_plate(view, p) -> str:
    return started_on(view, world_consts.PLATE, world_consts.KITCHEN_0)[0]


def plate_fruit() -> TaskSpec:
    def fruits(view, p):
        return started_on(view, world_consts.FRUIT, world_consts.KITCHEN_0)

    def success(model, data, view, p, s) -> bool:
        plate = _k0_plate(view, p)
        return all(_on_plate(data, view, f, plate) for f in fruits(view, p))

    return TaskSpec(
        name="plate_fruit", robot_types=("arm",), arm_mode=None, params=(_arm_param(world_consts.KITCHEN_0),),
        time_budget=40.0,
        instructions=("plate the fruit", "put the fruit on the plate"),
        success=success, failures=COMMON, target=lambda view, p: fruits(view, p)[0],
        doc="both kitchen-0 fruits lie on the kitchen-0 plate (kitchen 0 has the kitchen's station arm)")


def dispense_drink() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return _tea_done(data, view, p, s, _bar_cup(view, p), _bar_bottle(view, p)) and on_surface(
            data, view, _bar_cup(view, p), world_consts.TEA_BAR)

    return TaskSpec(
        name="dispense_drink", robot_types=("arm",), arm_mode=None, params=(CUP_ITEM, _arm_param(world_consts.TEA_BAR)),
        time_budget=30.0,
        instructions=("pour a drink into the cup", "dispense a drink"),
        success=success,
        failures=COMMON + (("spill", _f_spill),
                           ("tipped", _tipped_resting(_one(_bar_bottle), _one(_bar_cup)))),
        target=_bar_bottle,
        counter=lambda env, p, robot: LiquidCounter(BottleStream(env.model, env.view.props[_bar_bottle(env.view, p)].body,
                                                                 env.view.props[_bar_cup(env.view, p)].body,
                                                                 fills=env.tea)),
        doc="the cup on the bar holds FILL_COUNT drops from the bottle, both upright, bottle back on the bar "
            "(no liquid particles: the task's counter counts drops from the bottle's mouth into TaskState "
            "and draws the cup's fill)")


def _rack(view) -> str:
    return started_on(view, world_consts.BIN, world_consts.KITCHEN_0)[0]


def _table_cup(view, p) -> str:
    return started_on(view, world_consts.CUP, world_consts.table_body(p["table"]))[0]


def load_dish_rack() -> TaskSpec:
    def success(model, data, view, p, s) -> bool:
        return in_container(data, view, _table_cup(view, p), _rack(view), *BIN_INNER)

    return TaskSpec(
        name="load_dish_rack", robot_types=("arm",), arm_mode=None, params=(TABLE, _arm_param(world_consts.KITCHEN_0)),
        time_budget=30.0,
        instructions=("load the cup into the rack", "put the used cup in the rack"),
        success=success, failures=COMMON, target=_table_cup,
        doc="the used cup from the table lies in the kitchen-0 bin (the scene's stand-in for a rack; the "
            "episode starts with the cup brought back to the kitchen-0 counter, where the arm reaches)")
