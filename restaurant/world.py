"""The restaurant at opening: one world for a whole trial (issue 11, under way).

A staged task episode builds its own scene around its robot; the one-world trial instead opens
the restaurant once and every task starts from the world as the previous ones left it. The
scene's reset draws every prop's pose on its surface at random (``worlds.scene.sample_placements``):
good clutter for staged episodes, but a station's props may then stand where its robot cannot
work on them (a pass-counter steamer at the kitchen-side edge, beyond a G1's reach). Opening the
restaurant is the staff's mise en place after that reset: :func:`open_restaurant` lays out the
props of the stations whose tasks work from the world (the pass counter, kitchen 0, the tea bar and
the tables' serving ends) where those tasks take them, and puts the G1s at their parks; with a pour on the menu
(``tea``) it also sets the teapot and a cup out where a G1 pours and the bar again around them. Nothing of it touches the staged episodes (their reset and draws are unchanged).
"""

from __future__ import annotations

import math
import weakref

import mujoco
import numpy as np

from restaurant.diners import Dishes
from restaurant.env import RestaurantEnv
from agents.courier import constants as courier_consts
from restaurant.experts.base import ExpertError
from restaurant.experts.courier import static_grid
from restaurant.experts.g1_common import clear_work_area, place_prop, prop_work_pose, work_to_world
from restaurant.experts.g1_paper import SERVING_CLEAR
from restaurant.experts.g1_service import (RESTOCK_DEPTH, RESTOCK_LATERAL, HandToCourierExpert, counter_offset,
                                           counter_point, counter_work_pose)
from restaurant.tasks.base import on_surface, started_on, surface_box
from restaurant.tasks.library import cook_spot, on_courier_tray
from restaurant.traffic import APPROACH_M
from worlds import constants as world_consts
from worlds import props

OPENING_STREAM = 11  # the opening's layout is drawn from default_rng([seed, OPENING_STREAM])
PASS_DEPTH = (0.52, 0.56)  # a pass steamer's centre ahead of the counter's approach line [m] (a G1 takes it at 0.5-0.58)
PASS_ALONG = 0.42  # ... and this far either side of the approach point along the counter [m]
PASS_JITTER = 0.04  # ... give or take this much [m]


_DISHES: "weakref.WeakKeyDictionary[RestaurantEnv, Dishes]" = weakref.WeakKeyDictionary()


def dishes_of(env: RestaurantEnv) -> Dishes:
    """The steamers' dumplings of ``env`` (eaten ones hidden; every one refilled at opening)."""
    d = _DISHES.get(env)
    if d is None:
        d = _DISHES[env] = Dishes(env)
    return d


def open_restaurant(env: RestaurantEnv, seed: int, *, tea: bool = False, canisters: bool = False,
                    fruit: bool = False, bottle: bool = False, clear: bool = False) -> None:
    """Resets ``env`` with ``seed`` and lays out the stations for service (see the module docstring); every
    steamer holds its dumplings again. ``tea``: the menu has a pour (tea_pouring), so the teapot and a cup are
    set out where a G1 pours (:func:`_lay_out_pour`, from its own stream: without it the opening is as before);
    ``canisters`` (with ``tea``): the menu brings a tea canister to the pot (green_tea, black_tea), so both stand
    where a G1 at the pot takes them (``CANISTER_SPOT``; without it they stand where the bar's layout put them);
    ``fruit``: the menu plates a fruit (fruit_grasping), so kitchen 1's plate and fruits are set out where a G1
    plates them (:func:`_lay_out_fruit`, from its own stream); ``bottle``: the menu lifts the bar's bottle
    (bottle_grasping), so the drink's setup is drawn again until a G1 can take the bottle (:func:`bottle_side`);
    ``clear``: the menu clears a table (desktop_organization), so ``CLEAR_TABLE``'s items and the bussing bin stand
    at its serving end as a staged clearing sets them out (:func:`_lay_out_clear`, from its own stream)."""
    dishes_of(env).refill()
    env.reset(seed=seed)
    rng = np.random.default_rng([int(seed), OPENING_STREAM])
    _g1s_to_parks(env)
    _lay_out_pass(env, rng)
    _lay_out_arm_station(env, rng, world_consts.KITCHEN_0)
    accept = bottle_side if bottle else None
    _lay_out_tea_bar(env, rng, accept)
    _lay_out_tables(env)
    if tea:
        _lay_out_pour(env, np.random.default_rng([int(seed), POUR_STREAM]), canisters=canisters, accept=accept)
        mujoco.mj_forward(env.model, env.data)
    if fruit:
        _lay_out_fruit(env, np.random.default_rng([int(seed), FRUIT_STREAM]))
    if clear:
        _lay_out_clear(env, np.random.default_rng([int(seed), CLEAR_STREAM]))


def _g1s_to_parks(env: RestaurantEnv) -> None:
    """The G1s open standing at their parks (``park_spots``), where an idle G1 waits: not at the counters the
    reset puts them at, from where they would cross the dining room as the first party is guided in."""
    types = dict(env.config.robots)
    for rid, pose in park_spots(env).items():
        if types[rid] == "g1":
            env.robots[rid].home(env.model, env.data, tuple(float(v) for v in pose))
    mujoco.mj_forward(env.model, env.data)


def station_arm(env: RestaurantEnv, station: str) -> str | None:
    """The scenario's arm mounted at ``station`` (its arms take the layout's mounts in order), or None."""
    mounts = [m[0] for m in env.config.layout.arm_mounts]
    arms = [rid for rid, rtype in env.config.robots if rtype == "arm"]
    if station not in mounts or mounts.index(station) >= len(arms):
        return None
    return arms[mounts.index(station)]


KITCHEN_REACH = (0.35, 0.6)  # a station arm's props stand this far from its base, as the arm's tasks stage them [m]
KITCHEN_GAP = 0.03  # ... this far apart [m]
HOT_SPOT_CLEAR = 0.06  # ... and this far clear of the hot spot's steamer [m]


def _lay_out_arm_station(env: RestaurantEnv, rng: np.random.Generator, station: str) -> None:
    """A station arm's props within its reach, apart, and (kitchen 0) the hot spot free: what the arm's
    tasks start from. The scenario's arms take the layout's mounts in order; a station without an arm is left."""
    view, d = env.view, env.data
    arm = station_arm(env, station)
    if arm is None:
        return
    bx, by = env.robots[arm].base_pose(d)[0][:2]
    centre, half = surface_box(view, station)
    names = sorted((n for n, h in view.props.items() if "/" not in n and h.surface == station),
                   key=lambda n: -props.SPECS[view.props[n].kind].radius)
    taken = []
    if station == world_consts.KITCHEN_0:
        spot = cook_spot(d, view)
        taken.append((spot[0], spot[1], props.STEAMER_SPEC.radius + HOT_SPOT_CLEAR))
    for n in names:
        r = props.SPECS[view.props[n].kind].radius
        reach = KITCHEN_REACH if view.props[n].kind != world_consts.BIN else (0.3, 0.9)
        for _ in range(5000):
            rho, a = rng.uniform(*reach), rng.uniform(-np.pi, np.pi)
            x, y = bx + rho * np.cos(a), by + rho * np.sin(a)
            if abs(x - centre[0]) > half[0] - r - 0.02 or abs(y - centre[1]) > half[1] - r - 0.02:
                continue
            if all(np.hypot(x - ox, y - oy) > r + orad + KITCHEN_GAP for ox, oy, orad in taken):
                place_prop(env, n, np.array([x, y, centre[2]]), float(rng.uniform(-np.pi, np.pi)))
                if not _touches(env, n, arm):
                    break
        else:
            raise RuntimeError(f"the opening found no place for {n} on {station}")
        taken.append((x, y, r))


def _touches(env: RestaurantEnv, prop: str, robot: str) -> bool:
    """Whether prop ``prop`` (and its lid), where it stands, is in contact with a body of ``robot``. The footprint
    discs keep props apart, not off a station arm's links over the counter: the bin set down under arm_0's upper
    arm (13 of 101 one_world_service openings) was pushed up by it and crept toward the hot spot, where the next
    cooked steamer was set down on its rim and tipped (one_world_service trial 5)."""
    m, d = env.model, env.data
    mujoco.mj_forward(m, d)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
    mine = {b for b, nm in enumerate(names) if nm == prop or nm.startswith(prop + "/")}
    theirs = {b for b, nm in enumerate(names) if nm == robot or nm.startswith(robot + "/")}
    for i in range(d.ncon):
        b1, b2 = m.geom_bodyid[d.contact.geom1[i]], m.geom_bodyid[d.contact.geom2[i]]
        if (b1 in mine and b2 in theirs) or (b2 in mine and b1 in theirs):
            return True
    return False


BAR_CUP = 0  # the bar cup the opening sets out for a drink (the world's dispense_drink pours into it)


def _lay_out_tea_bar(env: RestaurantEnv, rng: np.random.Generator, accept=None) -> None:
    """The tea bar's props within its arm's reach, then the drink's cup and bottle set out as the arm's
    dispense_drink stages them (the cup within its reach, the bottle beside it, their ways in and the pour
    clear): the staged expert's own mise en place, drawn from the opening's stream (``accept``: see
    :func:`_set_out_drink`)."""
    _lay_out_arm_station(env, rng, world_consts.TEA_BAR)
    if _set_out_drink(env, rng, accept=accept):
        _lay_out_restock_cup(env, rng)


def _set_out_drink(env: RestaurantEnv, rng: np.random.Generator, hold: frozenset[str] = frozenset(),
                   reserve: tuple = (), accept=None) -> bool:
    """The drink's cup and bottle set out by the bar arm's own dispense_drink setup, leaving ``hold`` where they
    stand and the discs ``reserve`` free (the pour's); with ``accept`` (``accept(env)`` true for a layout to keep:
    :func:`bottle_side`) drawn again, up to ``BOTTLE_TRIES`` times, until it holds (else the last draw stays: the
    task that needs it starts from there or fails its precondition). False where the bar has no arm."""
    from restaurant.experts.arm import DispenseDrink
    from restaurant.tasks.registry import load as load_task

    arm = station_arm(env, world_consts.TEA_BAR)
    if arm is None:
        return False
    task = load_task("dispense_drink", env.config.layout)
    for _ in range(BOTTLE_TRIES if accept else DRINK_TRIES if hold else 1):  # a draw may leave the bottle no spot
        expert = DispenseDrink(env, arm, task, task.resolve({"arm": arm, "item": BAR_CUP}), rng)
        expert.hold, expert.reserve = hold, reserve
        try:
            expert.setup()
        except ExpertError:
            if not (hold or accept):
                raise
            continue
        mujoco.mj_forward(env.model, env.data)
        if accept is None or accept(env):
            break
    else:
        if hold and not accept:
            raise RuntimeError(f"the opening found no place for the drink on the {world_consts.TEA_BAR} off the pour")
    mujoco.mj_forward(env.model, env.data)
    return True


RESTOCK_CUP = 1  # the bar cup the opening sets out for restock_cups (a G1 takes it to the pass counter)
RESTOCK_ALONG = 0.5  # ... where a G1 takes it standing this far along the tea bar from its centre [m], off the arm


def restock_cup(env: RestaurantEnv) -> str | None:
    """The bar cup restock_cups takes in the one world (the ``RESTOCK_CUP``-th the scene puts on the tea bar), or
    None where the scene has no such cup."""
    cups = started_on(env.view, world_consts.CUP, world_consts.TEA_BAR)
    return cups[RESTOCK_CUP] if len(cups) > RESTOCK_CUP else None


def _lay_out_restock_cup(env: RestaurantEnv, rng: np.random.Generator, avoid=None) -> None:
    """The restock cup where a G1 takes it (restock_cups), as its staged episodes put it: in from the bar's
    edge, to the hand's side of a G1 standing ``RESTOCK_ALONG`` off the bar's centre (its left end first,
    then its right), clear of every other prop on the bar; where neither end has room it is left. With ``avoid``
    (the pour's zone, ``avoid(xy, r)``) the spot keeps off it too and up to ``RESTOCK_TRIES`` rounds of draws are
    tried (one_world_service trials 65 and 81: one round left the cup where the pour's zone had moved it, out of
    a G1's reach)."""
    view, bar, cup = env.view, world_consts.TEA_BAR, restock_cup(env)
    if cup is None:
        return
    r = props.CUP_SPEC.radius
    others = [(env.data.xpos[h.body][:2], props.SPECS[h.kind].radius) for n, h in view.props.items()
              if "/" not in n and n != cup and on_surface(env.data, view, n, bar)]
    for _ in range(1 if avoid is None else RESTOCK_TRIES):
        for sign in (1.0, -1.0):
            pose = counter_work_pose(view, bar, sign * RESTOCK_ALONG)
            xy = counter_point(view, bar, pose, float(rng.uniform(*RESTOCK_DEPTH)),
                               sign * float(rng.uniform(*RESTOCK_LATERAL)))
            if all(np.linalg.norm(xy - oxy) > r + orad + KITCHEN_GAP for oxy, orad in others) and (
                    avoid is None or not avoid(xy, r)):
                place_prop(env, cup, np.r_[xy, env.config.layout.counter(bar).height], float(rng.uniform(-np.pi, np.pi)))
                mujoco.mj_forward(env.model, env.data)
                return


RESTOCK_TRIES = 50  # rounds of draws for the restock cup's spot around the pour (open_restaurant's ``tea``)


POUR_STREAM = 12  # the pour's layout is drawn from default_rng([seed, POUR_STREAM]) (open_restaurant's ``tea``)
POUR_ALONG = 0.42  # the pot stands where a G1 this far along the tea bar from its centre pours with its right hand [m]
#   (the pot then 0.45-0.55 m from the bar arm's base: within its reach, to brew in it)
POUR_ZONE = ((0.3, 0.72), (-0.1, 0.3))  # (depth ahead of the pouring G1, lateral to its right of the pot) of the pour's
#   work [m]: the pot, the cup's spot to its right and the hand's way in; kept free of the bar's other props
DRINK_TRIES = 20  # draws of the drink's setup around the pour before the opening gives up
BOTTLE_TRIES = 100  # ... and until a G1 hand can lift its bottle (bottle_side; 20 left 4 of 101 one_world_service
#   openings without one)
POUR_GAP = 0.03  # a prop moved out of the pour's zone keeps this clear of the others [m]


def tea_cup(env: RestaurantEnv) -> str | None:
    """The cup a G1 pours tea into in the one world: the last table's cup, which the opening (``tea``) sets out at the
    tea bar (the bar's own two cups are the drink's and the restock's), or None where that table has no cup."""
    cups = started_on(env.view, world_consts.CUP, world_consts.table_body(len(env.config.layout.tables) - 1))
    return cups[0] if cups else None


def _lay_out_pour(env: RestaurantEnv, rng: np.random.Generator, canisters: bool = False, accept=None) -> None:
    """The teapot and the tea cup where a G1 pours (tea_pouring), as its staged episodes set them out, and the
    bar set out again around them: the pot ``POUR_ALONG`` off the bar's centre (its right end for a G1 facing
    it, away from the restock cup's first choice), its handle toward the G1, the cup at its spout side; the
    bar's props in the pour's zone (``POUR_ZONE``) move off it within the bar arm's reach, then the drink's cup
    and bottle and the restock cup are set out again as the plain opening sets them, the pot, the tea cup and
    the zone left as they are. With ``canisters`` each tea canister stands where a G1 bringing it to the pot
    takes it (``g1_paper.CANISTER_SPOT`` of its hand: green left of the pot, black beyond the cup), and the
    zone holds their spots too. Where the bar has no room for it (or the scene has no tea cup) nothing is laid
    out and a pour fails its precondition. Called after the plain opening, from its own stream."""
    from restaurant.experts.g1_paper import (CANISTER_SPOT, CUP_GAP, POUR_DEPTH, POUR_LATERAL, SPOUT_OUT,
                                             canister_pose, pour_pose)
    from restaurant.tasks.library import TEAS, _canister, _teapot

    view, bar = env.view, world_consts.TEA_BAR
    cup = tea_cup(env)
    if cup is None:
        return
    pot = _teapot(view, {})
    c = env.config.layout.counter(bar)
    top, lo, hi = c.height, np.array([c.x - c.half_x, c.y - c.half_y]), np.array([c.x + c.half_x, c.y + c.half_y])
    for sign in (-1.0, 1.0):
        g1 = counter_work_pose(view, bar, sign * POUR_ALONG)
        yaw = float(g1[2] - np.pi / 2)
        fwd, left = np.array([np.cos(g1[2]), np.sin(g1[2])]), np.array([-np.sin(g1[2]), np.cos(g1[2])])
        pot_xy = g1[:2] + POUR_DEPTH * fwd + POUR_LATERAL["right"] * left
        cup_xy = pot_xy - (SPOUT_OUT + CUP_GAP) * left
        margin = props.CUP_SPEC.radius + 0.02
        if all(np.all(xy >= lo + margin) and np.all(xy <= hi - margin) for xy in (pot_xy, cup_xy)):
            break
    else:
        return

    (d0, d1), (l0, l1) = POUR_ZONE
    # The canisters' spots (x, y, r): each where a G1 at the pot's work pose for its hand takes it.
    spots = {}
    if canisters:
        for tea in TEAS:
            side = canister_side(tea)
            spot = work_to_world(canister_pose(pot_xy, yaw, side), np.r_[CANISTER_SPOT[side], 0.0])[:2]
            spots[_canister(view, {"tea": tea})] = (spot[0], spot[1], props.CANISTER_SPEC.radius + CANISTER_CLEAR)

    def in_zone(xy, r=0.0) -> bool:
        rel = np.asarray(xy[:2], float) - pot_xy
        depth, right = float(rel @ fwd) + POUR_DEPTH, -float(rel @ left)
        return (d0 - r <= depth <= d1 + r and l0 - r <= right <= l1 + r) or any(
            math.hypot(xy[0] - x, xy[1] - y) <= r + rr for x, y, rr in spots.values())

    place_prop(env, pot, np.r_[pot_xy, top], yaw)
    place_prop(env, cup, np.r_[cup_xy, top], float(rng.uniform(-np.pi, np.pi)))
    for n, (x, y, _) in spots.items():
        place_prop(env, n, np.array([x, y, top]), float(rng.uniform(-np.pi, np.pi)))
    mujoco.mj_forward(env.model, env.data)
    assert np.allclose(pour_pose(pot_xy, yaw, "right")[:2], g1[:2])  # the G1's pose is the pot's
    _clear_pour_zone(env, rng, {pot, cup, *spots}, in_zone, lo, hi)
    # The zone as discs (x, y, r) the drink's setup keeps free: a 5 cm grid of 4 cm discs over it.
    discs = tuple((*(pot_xy + (dd - POUR_DEPTH) * fwd - ll * left), 0.04)
                  for dd in np.arange(d0, d1 + 1e-9, 0.05) for ll in np.arange(l0, l1 + 1e-9, 0.05))
    if _set_out_drink(env, rng, hold=frozenset({pot, cup, *spots}), reserve=discs + tuple(spots.values()), accept=accept):
        _lay_out_restock_cup(env, rng, avoid=in_zone)


FRUIT_STREAM = 13  # kitchen 1's fruit plating is drawn from default_rng([seed, FRUIT_STREAM]) (open_restaurant's ``fruit``)


def fruit_props(env: RestaurantEnv) -> tuple[str, list[str]] | None:
    """(plate, fruits) a G1 plates in the one world (fruit_grasping at ``g1_paper.FRUIT_STATION``): the counter's
    first plate and its fruits, or None where the scene puts no plate or no fruit there."""
    from restaurant.experts.g1_paper import FRUIT_STATION

    plates = started_on(env.view, world_consts.PLATE, FRUIT_STATION)
    fruits = started_on(env.view, world_consts.FRUIT, FRUIT_STATION)
    return (plates[0], list(fruits)) if plates and fruits else None


def _lay_out_fruit(env: RestaurantEnv, rng: np.random.Generator) -> None:
    """Kitchen 1's plate ahead of a G1 at ``g1_paper.fruit_pose`` and its fruits to either hand's side (the first
    left, the second right), as a staged fruit_grasping sets them out on table 1 in the robot's work frame."""
    from restaurant.experts.g1_paper import FRUIT_AT, FRUIT_PLATE, FRUIT_STATION, fruit_pose

    got = fruit_props(env)
    if got is None:
        return
    plate, fruits = got
    pose, top = fruit_pose(env), env.config.layout.counter(FRUIT_STATION).height
    (d0, d1), (l0, l1) = FRUIT_PLATE
    place_prop(env, plate, work_to_world(pose, np.array([rng.uniform(d0, d1), rng.uniform(l0, l1), top])))
    (d0, d1), (l0, l1) = FRUIT_AT
    for k, name in enumerate(fruits[:2]):
        lateral = (1.0 if k == 0 else -1.0) * rng.uniform(l0, l1)
        place_prop(env, name, work_to_world(pose, np.array([rng.uniform(d0, d1), lateral, top])))
    mujoco.mj_forward(env.model, env.data)


CLEAR_STREAM = 14  # the clearing's layout is drawn from default_rng([seed, CLEAR_STREAM]) (open_restaurant's ``clear``)
CLEAR_TABLE = 0
"""The table whose serving end the opening sets for a clearing (desktop_organization in the one world): the first
party's (the scheduler seats parties in arrival order, first table first), whose items (a cup and a bottle)
one per arm is what the staged clearing of this table clears."""


def _lay_out_clear(env: RestaurantEnv, rng: np.random.Generator) -> None:
    """``CLEAR_TABLE``'s items and the bussing bin at its serving end, as a staged desktop_organization sets them out in
    the work frame of a G1 at the table's service pose: the bin ``BIN_AT`` ahead, the first item at its lone-item
    spot to the left, the second to the right (what the guests leave there; the table has these two)."""
    from restaurant.experts.g1_service import BIN_AT, ITEM_DEPTH, ITEM_LATERAL
    from restaurant.tasks.library import _receptacle, _table_items

    view, p = env.view, {"table": CLEAR_TABLE}
    items, binn = _table_items(view, p), _receptacle(view, p)
    t = env.config.layout.tables[CLEAR_TABLE]
    pose = np.asarray(t.service_pose(), float)
    place_prop(env, binn, work_to_world(pose, np.array([BIN_AT[0] + rng.uniform(-0.01, 0.01),
                                                        BIN_AT[1] + rng.uniform(-0.01, 0.01), t.height])),
               float(pose[2] + rng.uniform(-0.05, 0.05)))
    for name, s in zip(items, (1.0, -1.0)):
        xy = (rng.uniform(*ITEM_DEPTH), s * rng.uniform(*ITEM_LATERAL))
        place_prop(env, name, work_to_world(pose, np.array([*xy, t.height])), float(rng.uniform(-np.pi, np.pi)))
    mujoco.mj_forward(env.model, env.data)


BOTTLE_DEPTH = (0.46, 0.62)  # a G1 takes the bar's bottle this far ahead of its base (staged: 0.5-0.6) [m] ...
BOTTLE_WAY = 0.15  # ... its hand coming in from this far behind it, toward the base [m] ...
BOTTLE_CLEAR = 0.05  # ... along a way the bar's other props keep this clear of [m]


def bottle_side(env: RestaurantEnv) -> str | None:
    """The hand a G1 lifts the tea bar's bottle with (bottle_grasping in the one world): the first of left and right
    for which, standing at the work pose the bottle sets for it (``prop_work_pose``), the bottle stands
    ``BOTTLE_DEPTH`` ahead and the hand's side offset is not cut short by the bar's end, the pose can be driven to
    with a guest on every chair (``traffic.drivable_with_every_seat_taken``, from the bar's approach point:
    one_world_service trial 23's right-hand pose at the bar's west end, by table 1's chairs, could not once its
    guests sat) and the way in (from ``BOTTLE_WAY`` behind the bottle, toward the base) keeps ``BOTTLE_CLEAR`` off
    every other prop on the bar; None where neither hand can."""
    from restaurant.experts.g1_common import HAND_LATERAL, lateral_sign
    from restaurant.traffic import drivable_with_every_seat_taken
    from restaurant.tasks.library import _bar_bottle
    from worlds.geometry import yaw_matrix

    view, d, bar = env.view, env.data, world_consts.TEA_BAR
    bottle = _bar_bottle(view, {})
    if not on_surface(d, view, bottle, bar):
        return None
    xy = d.xpos[view.props[bottle].body][:2].copy()
    others = [(d.xpos[h.body][:2], props.SPECS[h.kind].radius) for n, h in view.props.items()
              if "/" not in n and n != bottle and on_surface(d, view, n, bar)]
    r = props.BOTTLE_SPEC.radius
    for side in ("left", "right"):
        pose = prop_work_pose(env, bar, bottle, side)
        rel = yaw_matrix(-float(pose[2])) @ np.r_[xy - pose[:2], 0.0]
        if not (BOTTLE_DEPTH[0] <= rel[0] <= BOTTLE_DEPTH[1] and abs(lateral_sign(side) * rel[1] - HAND_LATERAL) < 0.01):
            continue
        back = xy - BOTTLE_WAY * (xy - pose[:2]) / np.linalg.norm(xy - pose[:2])
        if not all(_to_segment(oxy, back, xy) > orad + r + BOTTLE_CLEAR for oxy, orad in others):
            continue
        if drivable_with_every_seat_taken(env, env.config.layout.counter(bar).approach_point()[:2], pose[:2]):
            return side
    return None


def _to_segment(p, a, b) -> float:
    """Distance from point ``p`` to the segment ``a``-``b`` (2-D) [m]."""
    ab = np.asarray(b) - a
    t = float(np.clip((np.asarray(p) - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(np.asarray(p) - (a + t * ab)))


def canister_side(tea: str) -> str:
    """The hand a G1 brings the ``tea`` canister to the pot with: its task's arm (green_tea: left, black_tea: right)."""
    from restaurant.tasks.registry import load as load_task

    return load_task(f"{tea}_tea").arm_mode


CANISTER_CLEAR = 0.05  # the opening keeps the bar's other props this far clear of a canister's spot [m]


def _clear_pour_zone(env: RestaurantEnv, rng: np.random.Generator, pour: set[str], in_zone, lo, hi) -> None:
    """Moves the tea bar's props in the pour's zone (``in_zone``) to free spots off it within the bar arm's reach."""
    view, d, bar = env.view, env.data, world_consts.TEA_BAR
    on_bar = sorted(n for n, h in view.props.items() if "/" not in n and on_surface(d, view, n, bar))
    arm = station_arm(env, bar)
    base = env.robots[arm].base_pose(d)[0][:2] if arm is not None else (lo + hi) / 2
    for n in on_bar:
        r = props.SPECS[view.props[n].kind].radius
        if n in pour or not in_zone(d.xpos[view.props[n].body], r):
            continue
        others = [(d.xpos[view.props[o].body][:2], props.SPECS[view.props[o].kind].radius) for o in on_bar if o != n]
        for _ in range(5000):
            rho, a = rng.uniform(*KITCHEN_REACH), rng.uniform(-np.pi, np.pi)
            xy = np.asarray(base) + rho * np.array([np.cos(a), np.sin(a)])
            if (np.all(xy >= lo + r + 0.02) and np.all(xy <= hi - r - 0.02) and not in_zone(xy, r)
                    and all(np.linalg.norm(xy - oxy) > r + orad + POUR_GAP for oxy, orad in others)):
                break
        else:
            raise RuntimeError(f"the opening found no place for {n} on {bar} off the pour")
        place_prop(env, n, np.r_[xy, env.config.layout.counter(bar).height], float(rng.uniform(-np.pi, np.pi)))
        mujoco.mj_forward(env.model, env.data)


def restock_side(env: RestaurantEnv, cup: str) -> str:
    """The hand a G1 restocks bar cup ``cup`` with: the one on the cup's side of the tea bar's centre."""
    centre = counter_work_pose(env.view, world_consts.TEA_BAR, 0.0)
    return "left" if counter_offset(env.view, world_consts.TEA_BAR, centre, env.data.xpos[env.view.props[cup].body])[1] > 0 else "right"


def _lay_out_tables(env: RestaurantEnv) -> None:
    """Every table's props at its guests' end: the serving end, where a G1 or a courier serves, is clear."""
    for i, table in enumerate(env.config.layout.tables):
        clear_work_area(env, world_consts.table_body(i), np.array(table.service_pose()), keep=set(), reach=SERVING_CLEAR)


def _lay_out_pass(env: RestaurantEnv, rng: np.random.Generator) -> None:
    """The pass counter's steamers at its dining-side edge, one each side of its approach point, where a
    G1 standing on the approach line takes them; the counter's tray stays on the kitchen side."""
    c = env.config.layout.counter(world_consts.PASS_COUNTER)
    x, y, yaw = c.approach_point()
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    top = c.height
    steamers = started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER)
    for k, name in enumerate(steamers):
        along = PASS_ALONG * (1 if k % 2 == 0 else -1) + float(rng.uniform(-PASS_JITTER, PASS_JITTER))
        xy = np.array([x, y]) + float(rng.uniform(*PASS_DEPTH)) * fwd + along * left
        place_prop(env, name, np.r_[xy, top], float(rng.uniform(-np.pi, np.pi)))
    depth = 2 * (abs(np.cos(c.approach_yaw)) * c.half_x + abs(np.sin(c.approach_yaw)) * c.half_y)
    for name in started_on(env.view, world_consts.TRAY, world_consts.PASS_COUNTER):
        r = props.SPECS[world_consts.TRAY].radius
        xy = np.array([x, y]) + (c.approach_distance + depth - r - 0.02) * fwd
        place_prop(env, name, np.r_[xy, top], float(rng.uniform(-0.2, 0.2)) + yaw)
    mujoco.mj_forward(env.model, env.data)


def handoff_poses(env: RestaurantEnv, station: str, steamer: str, side: str) -> tuple[np.ndarray, np.ndarray]:
    """(G1 work pose, courier waiting pose) for handing ``steamer`` from counter ``station`` to a courier with
    the ``side`` hand: where the trial sends the two robots before the hand-off binds
    (``HandToCourierExpert.bind`` checks them). The G1 turns to whichever side leaves the courier's spot
    and its straight approach leg (``traffic.APPROACH_M``) clear of furniture and walls."""
    g1 = prop_work_pose(env, station, steamer, side)
    grid = static_grid(env)
    need = courier_consts.FOOTPRINT_RADIUS + 0.05
    for turn in (1.0, -1.0):
        cp = HandToCourierExpert.courier_pose(g1, turn)
        pre = cp[:2] - APPROACH_M * np.array([np.cos(cp[2]), np.sin(cp[2])])
        if grid.clearance_at(cp[:2]) >= need and grid.clearance_at(pre) >= need:
            return g1, cp
    raise RuntimeError(f"no room for a courier beside a G1 at {np.round(g1, 2).tolist()} ({station})")



def park_spots(env: RestaurantEnv) -> dict[str, np.ndarray]:
    """Where each mobile robot waits when it has no job (x, y, yaw): a courier on the dock the opening put it
    on; a G1 on its park of the floor plan (``Layout.parks``, in fleet order), else where it opened."""
    from restaurant.traffic import mobile_robots, robot_pose

    parks = list(env.config.layout.parks)
    out: dict[str, np.ndarray] = {}
    for rid in mobile_robots(env):
        if dict(env.config.robots)[rid] == "g1" and parks:
            out[rid] = np.array(parks.pop(0), dtype=float)
        else:
            out[rid] = robot_pose(env, rid).copy()
    return out


TAKE_IN_M = 0.5  # a courier this close to the dish return's approach pose is unloaded there [m]
RETURN_MARGIN = 0.12  # a returned steamer is set down this far in from the dish return's edges [m]
RETURN_GAP = 0.03  # ... and this far clear of every prop already on it [m]


def take_in_returned(env: RestaurantEnv, courier: str, level: int) -> list[str]:
    """The dish return's staff take the dishes a courier brought (no robot task does yet: load_dish_rack does
    not bind to the world): each steamer riding tray ``level`` of ``courier``, standing at the dish return, is
    set down on the dish-return counter at the free spot nearest the courier. Returns the steamers taken in.
    Without it a returned steamer rode its courier for the rest of the service and the next hand-off to that
    courier found its tray taken (one_world trial 3)."""
    ax, ay, _ = env.view.approach_pose(world_consts.DISH_RETURN)
    x, y, _ = env.robots[courier].pose(env.data)
    if np.hypot(x - ax, y - ay) > TAKE_IN_M:
        return []
    loads = [p.name for p in env.view.props_of(world_consts.STEAMER)
             if on_courier_tray(env.model, env.data, env.view, p.name, courier, level)]
    c = env.config.layout.counter(world_consts.DISH_RETURN)
    gx, gy = np.meshgrid(np.arange(c.x - c.half_x + RETURN_MARGIN, c.x + c.half_x - RETURN_MARGIN + 1e-9, 0.02),
                         np.arange(c.y - c.half_y + RETURN_MARGIN, c.y + c.half_y - RETURN_MARGIN + 1e-9, 0.02))
    spots = np.stack([gx.ravel(), gy.ravel()], axis=1)
    spots = spots[np.argsort(np.hypot(spots[:, 0] - ax, spots[:, 1] - ay), kind="stable")]
    r = props.SPECS[world_consts.STEAMER].radius
    taken = []
    for name in loads:
        there = [(env.view.prop_pos(env.data, p.name)[:2], props.SPECS[p.kind].radius) for p in env.view.props.values()
                 if "/" not in p.name and p.name != name and on_surface(env.data, env.view, p.name, world_consts.DISH_RETURN)]
        free = next((s for s in spots if all(np.hypot(*(s - xy)) >= r + pr + RETURN_GAP for xy, pr in there)), None)
        if free is None:
            break  # the counter is full: the rest stays on the tray
        place_prop(env, name, np.r_[free, c.height], 0.0)
        mujoco.mj_forward(env.model, env.data)
        taken.append(name)
    return taken
