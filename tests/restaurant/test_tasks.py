"""Contracts of the service-task library, over every registered task.

Success and failure predicates are checked on ground truth written straight into the sim
(teleported props, courier poses, guests, TaskState counters) then ``mj_forward``: a
hand-made success must read as success and each hand-made failure as that failure.
"""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from restaurant.errors import RestaurantError
from restaurant.tasks import library as task_library
from restaurant.tasks.base import ParamSpec, TaskSpec, TaskState, robot_touches_guest, started_on, upright
from restaurant.tasks.registry import TASKS, UnknownTaskError, load, task_table
from worlds import constants as world_consts
from worlds import props
from worlds.geometry import yaw_quat

EXPLICIT = re.compile(r"left hand|left arm|right hand|right arm|both arms|both hands", re.I)
NAMES = sorted(TASKS)
SCHEDULER_NAMES = {
    "steamer_delivery_left", "steamer_delivery_right", "bottle_grasping", "fruit_grasping", "tea_pouring",
    "green_tea", "black_tea", "collaborative_tea", "desktop_organization", "take_from_courier",
    "hand_to_courier", "wipe_table", "restock_cups", "guide_party", "deliver_dishes", "deliver_drinks",
    "return_dishes", "dock_to_charge", "cook_dumplings", "brew_tea", "plate_fruit", "dispense_drink",
    "load_dish_rack"}
ROUTES = {"left": {(1, 0)}, "right": {(0, 1)}, "dual": {(1, 1)}, "scene": {(1, 0), (0, 1)}}


@pytest.fixture
def fresh(env):
    env.reset(seed=7)
    return env


# --- sim writers ---------------------------------------------------------------------------------
def put(env, name: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Teleports a prop (and a steamer's lid with it, on top) to ``pos`` [m] at rest."""
    h = env.view.props[name]
    env.data.qpos[h.qpos:h.qpos + 7] = [*pos, *quat]
    env.data.qvel[h.dof:h.dof + 6] = 0.0
    lid = f"{name}/{world_consts.STEAMER_LID_SUFFIX}"
    if lid in env.view.props:
        put(env, lid, (pos[0], pos[1], pos[2] + props.STEAMER_SPEC.height + 0.001), quat)


def pos_of(env, name: str) -> np.ndarray:
    a = env.view.props[name].qpos
    return env.data.qpos[a:a + 3].copy()


def site(env, sid: int) -> np.ndarray:
    return env.data.site_xpos[sid].copy()


def top(env, surface: str) -> np.ndarray:
    return site(env, env.view.station_tops[surface])


def table_top(env, i: int) -> np.ndarray:
    return site(env, env.view.table_tops[i])


def courier_tray(env, rid: str, level: int) -> np.ndarray:
    from agents.courier import constants as courier_consts
    return site(env, env.model.site(f"{rid}/{courier_consts.TRAY_SITES[level]}").id)


def courier_to_table(env, rid: str, table: int) -> None:
    x, y, yaw = env.view.approach_pose(world_consts.table_body(table))
    env.robots[rid].set_pose(env.data, x, y, yaw)
    mujoco.mj_forward(env.model, env.data)


# --- hand-made successes: (task, params, state) -> writes the done state into the sim ----------------
def _s_steamer(env, t, p, s):
    tb = env.view.layout.tables[p["table"]]
    (ox, oy), _ = tb.serving_zone()
    put(env, t.target(env.view, p), np.array([tb.x + ox, tb.y + oy, tb.height + 0.0005]))


def _s_bottle(env, t, p, s):
    put(env, t.target(env.view, p), pos_of(env, t.target(env.view, p)) + [0, 0, 0.12])


def _s_fruit(env, t, p, s):
    plate = started_on(env.view, world_consts.PLATE, world_consts.table_body(1))[0]
    put(env, t.target(env.view, p), pos_of(env, plate) + [0.01, 0, 0.009])


def _s_fill(env, t, p, s):
    s.liquid_in_cup = task_library.FILL_COUNT


def _s_canister(env, t, p, s):
    pot = started_on(env.view, world_consts.TEAPOT, world_consts.TEA_BAR)[0]
    put(env, t.target(env.view, p), pos_of(env, pot) + [0.05, 0.0, 0.2])


def _s_desk(env, t, p, s):
    binn = started_on(env.view, world_consts.BIN, world_consts.table_body(2))[0]
    for k, n in enumerate(task_library._table_items(env.view, p)):
        put(env, n, pos_of(env, binn) + [0.03 * k - 0.03, 0, 0.01])


def _s_on(surface):
    def f(env, t, p, s):
        put(env, t.target(env.view, p), top(env, surface) + [0.1, 0, 0.0005])
    return f


def _s_take(env, t, p, s):
    for k, n in enumerate(task_library._courier_cups(env.view, p)):
        put(env, n, top(env, world_consts.PASS_COUNTER) + [0.1, 0.15 * k - 0.075, 0.0005])


def _s_hand_to_courier(env, t, p, s):
    put(env, t.target(env.view, p), courier_tray(env, p["courier"], p["level"]) + [0, 0, 0.001])


def _s_wipe(env, t, p, s):
    s.wiped_fraction = 1.0


def _s_guide(env, t, p, s):
    courier_to_table(env, p["courier"], p["table"])
    env.data.mocap_pos[env.view.guests[p["guest"]]] = site(env, env.view.seats[(p["table"], p["seat"])])


def _s_deliver(env, t, p, s):
    courier_to_table(env, p["courier"], p["table"])
    put(env, t.target(env.view, p), courier_tray(env, p["courier"], p["level"]) + [0, 0, 0.001])


def _s_return(env, t, p, s):
    x, y, yaw = env.view.approach_pose(world_consts.DISH_RETURN)
    env.robots[p["courier"]].set_pose(env.data, x, y, yaw)
    mujoco.mj_forward(env.model, env.data)
    put(env, t.target(env.view, p), courier_tray(env, p["courier"], p["level"]) + [0, 0, 0.001])


def _s_dock(env, t, p, s):
    env.robots[p["courier"]].set_pose(env.data, *env.view.dock_pose(p["dock"]))


def _s_cook(env, t, p, s):
    put(env, t.target(env.view, p), task_library.cook_spot(env.data, env.view) + [0.0, 0.0, 0.0005])
    s.cook_seconds = task_library.COOK_SECONDS


def _s_leaves(env, t, p, s):
    s.leaves_in_pot = 1


def _s_plate_fruit(env, t, p, s):
    plate = started_on(env.view, world_consts.PLATE, world_consts.KITCHEN_0)[0]
    for k, f in enumerate(started_on(env.view, world_consts.FRUIT, world_consts.KITCHEN_0)):
        put(env, f, pos_of(env, plate) + [0.03 * k - 0.015, 0, 0.009])


def _s_rack(env, t, p, s):
    binn = started_on(env.view, world_consts.BIN, world_consts.KITCHEN_0)[0]
    put(env, t.target(env.view, p), pos_of(env, binn) + [0, 0, 0.01])


SUCCESS = {
    "steamer_delivery_left": _s_steamer, "steamer_delivery_right": _s_steamer, "bottle_grasping": _s_bottle,
    "fruit_grasping": _s_fruit, "tea_pouring": _s_fill, "green_tea": _s_canister, "black_tea": _s_canister,
    "collaborative_tea": _s_fill, "desktop_organization": _s_desk, "desktop_organization_left": _s_desk,
    "desktop_organization_right": _s_desk, "take_from_courier": _s_take,
    "hand_to_courier": _s_hand_to_courier, "wipe_table": _s_wipe, "restock_cups": _s_on(world_consts.PASS_COUNTER),
    "guide_party": _s_guide, "deliver_dishes": _s_deliver, "deliver_drinks": _s_deliver,
    "return_dishes": _s_return, "dock_to_charge": _s_dock, "cook_dumplings": _s_cook,
    "brew_tea": _s_leaves, "plate_fruit": _s_plate_fruit, "dispense_drink": _s_fill, "load_dish_rack": _s_rack,
}
# Tasks whose success is only a TaskState counter plus props at rest where they start.
STATE_ONLY = {"tea_pouring", "collaborative_tea", "wipe_table", "brew_tea", "dispense_drink"}


def make_success(env, name):
    t, s = load(name), TaskState()
    p = t.resolve()
    SUCCESS[name](env, t, p, s)
    mujoco.mj_forward(env.model, env.data)
    return t, p, s


# --- registry --------------------------------------------------------------------------------------
def test_registry_holds_the_scheduler_names():
    assert SCHEDULER_NAMES <= set(TASKS) and len(TASKS) >= 20
    assert set(SUCCESS) == set(TASKS)  # every task has a hand-made success below


def test_unknown_task_message_word_for_word():
    with pytest.raises(UnknownTaskError) as err:
        load("steamer_delivery_lft")
    assert str(err.value) == (f"unknown task 'steamer_delivery_lft': expected one of {sorted(TASKS)}; "
                              "did you mean 'steamer_delivery_left'?")
    assert isinstance(err.value, RestaurantError)
    with pytest.raises(UnknownTaskError) as err:
        load("zzz")
    assert str(err.value) == f"unknown task 'zzz': expected one of {sorted(TASKS)}"


def test_task_table_rows():
    rows = task_table()
    assert [r["name"] for r in rows] == list(TASKS)
    assert all(set(r) == {"name", "robot_types", "arm_mode", "instructions", "time_budget"} for r in rows)


def test_cli_prints_every_task(capsys):
    import argparse

    from restaurant.tasks import cli
    parser = argparse.ArgumentParser()
    cli.add_subcommand(parser.add_subparsers())
    args = parser.parse_args(["tasks"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in TASKS) and "budget [s]" in out


# --- spec contracts --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_spec_is_valid(name):
    t = load(name)
    assert isinstance(t, TaskSpec) and t.name == name and t.time_budget > 0
    assert t.resolve() == t.default_params()
    pool = t.instruction_pool()
    assert pool and all(s.strip() and "{" not in s for s in pool)
    if "g1" in t.robot_types:
        for side_params in ([{"side": "left"}, {"side": "right"}] if t.arm_mode == "scene" else [{}]):
            pool = t.instruction_pool(side_params)
            explicit = [s for s in pool if EXPLICIT.search(s)]
            assert explicit and len(explicit) < len(pool), pool
            route = t.route_label(side_params)
            assert route in ROUTES[t.arm_mode]
            # An explicit phrasing names exactly the arm(s) of the route label.
            for s in explicit:
                said = (int(bool(re.search(r"left (hand|arm)|both", s))), int(bool(re.search(r"right (hand|arm)|both", s))))
                assert said == route, (s, route)
    else:
        assert t.arm_mode is None
        with pytest.raises(ValueError, match="not a G1 task"):
            t.route_label()


def test_scene_route_follows_the_side_parameter():
    t = load("bottle_grasping")
    assert t.route_label({"side": "left"}) == (1, 0) and t.route_label({"side": "right"}) == (0, 1)
    assert load("collaborative_tea").route_label() == (1, 1)
    with pytest.raises(ValueError, match="parameter side='up' is not one of"):
        t.route_label({"side": "up"})


def _spec(**kw):
    base = dict(name="x_task", robot_types=("g1",), arm_mode="left", params=(), time_budget=10.0,
                instructions=("with your left hand, do it", "do it"), success=lambda *a: False, failures=())
    base.update(kw)
    return TaskSpec(**base)


@pytest.mark.parametrize("kw, field", [
    (dict(name="Bad Name"), "TaskSpec.name"),
    (dict(robot_types=("dog",)), "TaskSpec.robot_types"),
    (dict(arm_mode="both"), "TaskSpec.arm_mode"),
    (dict(robot_types=("arm",)), "TaskSpec.arm_mode"),
    (dict(arm_mode="scene"), "TaskSpec.params"),
    (dict(time_budget=0.0), "TaskSpec.time_budget"),
    (dict(instructions=("do it",)), "TaskSpec.instructions"),
    (dict(instructions=("with your left hand, do it",)), "TaskSpec.instructions"),
    (dict(instructions=("with your left hand, go to {table}", "go")), "TaskSpec.instructions"),
    (dict(success=None), "TaskSpec.success"),
    (dict(failures=(("x", None),)), "TaskSpec.failures"),
])
def test_spec_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        _spec(**kw)


def test_param_spec_validation():
    with pytest.raises(ValueError, match=r"ParamSpec.default of 'table': 9 is not one of \(0, 1\)"):
        ParamSpec("table", (0, 1), 9)
    with pytest.raises(ValueError, match=r"ParamSpec.words of 'level' must name each of its 2 choices"):
        ParamSpec("level", (1, 2), 1, words=("top",))


def test_param_words_fill_the_instructions():
    t = _spec(params=(ParamSpec("level", (1, 2), 1, words=("middle", "top")),),
              instructions=("with your left hand, use the {level} tray", "use the {level} tray"))
    assert t.instruction_pool({"level": 2}) == ("with your left hand, use the top tray", "use the top tray")
    assert t.resolve({"level": 2}) == {"level": 2}  # the value, not the word, is the episode's parameter


@pytest.mark.parametrize("name, param", [("hand_to_courier", "level"), ("wipe_table", "side"),
                                         ("take_from_courier", "level")])
def test_every_phrasing_names_what_the_scene_does_not_show(name, param):
    # Nothing in the scene tells the courier's middle tray from its top one (hand_to_courier: the
    # success predicate wants the steamer on the drawn one), nor which half of a bare table is to be
    # wiped: every phrasing must say it, or a policy can only guess (it put the steamer on the wrong
    # tray in closed loop). So the pools of two values share no phrasing. take_from_courier's cups
    # show their tray, but the scheduler knows which one it loaded, and the instruction says so.
    t = load(name)
    spec = next(p for p in t.params if p.name == param)
    pools = [set(t.instruction_pool({param: v})) for v in spec.choices]
    assert all(len(p) == len(t.instructions) for p in pools)
    assert not set.intersection(*pools), pools


# --- predicates on ground truth -------------------------------------------------------------------
def test_predicate_helpers():
    q90 = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]
    assert upright([1, 0, 0, 0]) and upright(yaw_quat(2.0)) and not upright(q90)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 7])
def test_fresh_reset_is_neither_done_nor_failed(env, seed):
    # Several seeds: props land at random, and none may land "done" by chance.
    env.reset(seed=seed)
    for name in NAMES:
        t = load(name)
        assert not t.is_success(env.model, env.data, env.view), name
        assert t.failure(env.model, env.data, env.view) is None, name


def test_settled_physics_is_neither_done_nor_failed(env):
    # Two seconds of holding still: props settle on their surfaces without reading as dropped,
    # tipped or done (predicates must not depend on the exact spawn height).
    env.reset(seed=3)
    hold = {}
    for a in env.agents:
        if a.startswith("g1"):
            hold[a] = env.robots[a].hold_action(env.data)
        elif a.startswith("arm"):
            obs = env.robots[a].observe(env.data)
            hold[a] = np.r_[obs["qpos"], 1.0].astype(np.float32)
        else:
            hold[a] = np.zeros(2, np.float32)
    for _ in range(40):
        env.step(hold)
    assert env.failure is None
    for name in NAMES:
        t = load(name)
        assert not t.is_success(env.model, env.data, env.view) and t.failure(env.model, env.data, env.view) is None, name


@pytest.mark.parametrize("name", NAMES)
def test_hand_made_success(fresh, name):
    t, p, s = make_success(fresh, name)
    assert t.is_success(fresh.model, fresh.data, fresh.view, p, s)
    assert t.failure(fresh.model, fresh.data, fresh.view, p, s) is None


@pytest.mark.parametrize("name", sorted(set(NAMES) - STATE_ONLY - {"guide_party", "dock_to_charge"}))
def test_target_on_the_wrong_table_is_not_success(fresh, name):
    t, p, s = make_success(fresh, name)
    wrong = 3 if p.get("table", 0) != 3 else 0
    for n in ([t.target(fresh.view, p)] if not name.startswith("desktop_organization")
              else task_library._table_items(fresh.view, p)):
        put(fresh, n, table_top(fresh, wrong) + [0, 0, 0.0005])
    mujoco.mj_forward(fresh.model, fresh.data)
    assert not t.is_success(fresh.model, fresh.data, fresh.view, p, s)


@pytest.mark.parametrize("name", NAMES)
def test_prop_on_the_floor_is_dropped(fresh, name):
    t = load(name)
    p = t.resolve()
    victim = t.target(fresh.view, p) or next(iter(fresh.view.props))
    put(fresh, victim, (0.8, 0.0, 0.0005))
    mujoco.mj_forward(fresh.model, fresh.data)
    assert t.failure(fresh.model, fresh.data, fresh.view, p) == "dropped"
    assert not t.is_success(fresh.model, fresh.data, fresh.view, p)


@pytest.mark.parametrize("name", sorted(n for n in NAMES if "tipped" in dict(load(n).failures)))
def test_target_tilted_90_degrees_is_tipped(fresh, name):
    t, p, s = make_success(fresh, name)
    n = t.target(fresh.view, p)
    put(fresh, n, pos_of(fresh, n), [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0])
    mujoco.mj_forward(fresh.model, fresh.data)
    assert t.failure(fresh.model, fresh.data, fresh.view, p, s) == "tipped"
    assert not t.is_success(fresh.model, fresh.data, fresh.view, p, s)


@pytest.mark.parametrize("name", sorted(n for n in NAMES if "spill" in dict(load(n).failures)))
def test_spill_counter_fails(fresh, name):
    t, p, s = make_success(fresh, name)
    s.spill_count = 1
    assert t.failure(fresh.model, fresh.data, fresh.view, p, s) == "spill"


def test_spill_is_a_failure_of_the_pouring_tasks():
    assert {"tea_pouring", "collaborative_tea", "dispense_drink"} <= {
        n for n in NAMES if "spill" in dict(load(n).failures)}


def test_guest_contact_fails_every_task(fresh):
    assert not robot_touches_guest(fresh.model, fresh.data)
    x, y, _ = fresh.robots["g1_0"].base_pose(fresh.data)
    fresh.data.mocap_pos[fresh.view.guests[0]] = (x, y, 0.0)
    mujoco.mj_forward(fresh.model, fresh.data)
    assert robot_touches_guest(fresh.model, fresh.data)
    for name in NAMES:
        assert load(name).failure(fresh.model, fresh.data, fresh.view) == "guest_contact", name


COUNTED = {"cook_dumplings": "cook_seconds", "brew_tea": "leaves_in_pot", "dispense_drink": "liquid_in_cup",
           "tea_pouring": "liquid_in_cup", "collaborative_tea": "liquid_in_cup", "wipe_table": "wiped_fraction",
           "deliver_dishes": "carried_seconds", "deliver_drinks": "carried_seconds"}


def test_tasks_that_count_have_their_own_counter():
    """What decides these tasks is counted by the task, not by whoever acts (an expert, TAO-DA, a py: policy)."""
    assert {n for n in NAMES if load(n).counter is not None} == set(COUNTED)


def test_a_counter_counts_with_no_expert_behind_it(env):
    from restaurant.experts.g1_common import place_prop

    t = load("cook_dumplings")
    p = t.resolve()
    env.reset(seed=0)
    counter = t.counter(env, p, p["arm"])
    s = TaskState()
    steamer = t.target(env.view, p)
    place_prop(env, steamer, task_library.cook_spot(env.data, env.view))
    for _ in range(40):  # nobody acts: the steamer just stands on the hot spot, 2 s of physics
        mujoco.mj_step(env.model, env.data, nstep=25)
        counter.update(env.data, s, 0.05)
    assert s.cook_seconds == pytest.approx(2.0)
    assert (s.liquid_in_cup, s.leaves_in_pot, s.wiped_fraction) == (0, 0, 0.0)


def test_the_guided_guest_is_any_guest_body_the_world_has():
    """guide_party's ``guest`` indexes the world's guest bodies: the staged scene's eight by default, all twelve
    of a world of twelve (a one-world trial's party may start with body 8: once "guest=8 is not one of (0, ..., 7)").
    """
    from restaurant.env import EnvConfig, RestaurantEnv
    from restaurant.episode import EpisodeStepper
    from restaurant.experts.registry import EXPERTS

    assert dict((p.name, p.choices) for p in load("guide_party").params)["guest"] == tuple(range(8))
    with pytest.raises(ValueError, match="guest=10 is not one of"):
        load("guide_party").resolve({"guest": 10})
    assert load("guide_party", n_guests=12).resolve({"guest": 10})["guest"] == 10
    assert load("guide_party", n_guests=0).params == load("guide_party").params  # no guests known: as written
    big = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=100, n_guests=12), render_mode=None)
    try:
        ep = EpisodeStepper(big, "guide_party", 3, EXPERTS["guide_party"], params={"guest": 10})
        assert ep.params["guest"] == 10
    finally:
        big.close()
