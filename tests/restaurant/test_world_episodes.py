"""Tasks in one shared world (the one-world trial's episodes): no reset, nothing staged, several robots at once."""

from __future__ import annotations

import numpy as np

from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.episode import EpisodeStepper
from restaurant.experts.registry import load
from restaurant.traffic import Drive, Separation


def _world():
    return RestaurantEnv(EnvConfig(cameras=False, n_guests=0, episode_seconds=600), render_mode=None)


def _run(env, eps, drives=(), max_s=60.0):
    """Steps ``env`` once per control step with every episode's and drive's action (the others hold)."""
    sep, t = Separation(env), 0.0
    while not (all(e.finished for e in eps) and all(d.done or d.failure for d in drives)) and t < max_s:
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        for e in eps:
            a = e.act()
            if a is not None:
                actions[e.robot_id] = a
        actions.update({d.id: d.act() for d in drives})
        env.advance(actions)
        t += env.config.control_dt
        for e in eps:
            e.observe()
        sep.update(t)
    return sep


def test_three_robots_work_at_once_in_one_world_and_a_missing_load_is_a_precondition():
    env = _world()
    env.reset(seed=2)  # the opening: every prop where the scene put it; from here on nothing is placed
    before = env.data.qpos.copy()
    jobs = [("plate_fruit", "arm_0", {"arm": "arm_0"}), ("dispense_drink", "arm_1", {"arm": "arm_1"}),
            ("dock_to_charge", "courier_1", {"courier": "courier_1", "dock": 3}),
            ("deliver_dishes", "courier_0", {"courier": "courier_0"})]
    eps = [EpisodeStepper(env, task, 100 + i, load(task), robot_id=rid, params=p, world=True, stop_on_failure=False)
           for i, (task, rid, p) in enumerate(jobs)]
    np.testing.assert_array_equal(env.data.qpos, before)  # binding moved nothing
    drive = Drive(env, "g1_1", env.config.layout.tables[3].service_pose())
    sep = _run(env, eps, [drive])
    reasons = {e.task_name: e.reason for e in eps}
    assert reasons == {"plate_fruit": "success", "dispense_drink": "success", "dock_to_charge": "success",
                       "deliver_dishes": "precondition: steamer_0 is not on courier_0's tray 0"}, reasons
    assert drive.done and sep.min_gap > 0.15
    # One world, one clock: the episodes ran side by side from the opening, not one after another.
    longest = max(e.sim_time for e in eps[:3])
    assert abs(env.data.time - longest) < 1e-6 and longest < 0.6 * sum(e.sim_time for e in eps[:3])


def test_a_prop_another_task_dropped_does_not_fail_this_one():
    """In a shared world the common 'dropped' failure counts this task's own props, not what lay on the floor."""
    env = _world()
    env.reset(seed=2)
    cup = next(n for n in env.view.props if n.startswith("cup_") and "/" not in n)
    h = env.view.props[cup]
    env.data.qpos[h.qpos:h.qpos + 3] = (-2.0, -2.6, 0.04)  # someone dropped it on the floor
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    ep = EpisodeStepper(env, "dock_to_charge", 7, load("dock_to_charge"), robot_id="courier_1",
                        params={"courier": "courier_1", "dock": 3}, world=True, stop_on_failure=False)
    _run(env, [ep])
    assert ep.reason == "success"
    staged = EpisodeStepper(env, "dock_to_charge", 7, load("dock_to_charge"), robot_id="courier_1",
                            params={"courier": "courier_1", "dock": 3})  # staged: a fresh reset, all props judged
    assert [r for r, _ in staged.failures] == [r for r, _ in ep.failures]


def test_the_steamer_the_g1_hands_over_is_the_one_the_courier_delivers():
    """State carries: at opening the steamer stands on the pass; the G1 drives to it, the courier drives up
    beside the G1, the G1 sets the steamer on the tray (nothing staged), and the courier carries that very
    body to the table. A courier that is not at the hand-off spot is a failed precondition."""
    import mujoco

    from restaurant.experts.g1_common import place_prop
    from restaurant.experts.g1_service import courier_tray_spot
    from restaurant.tasks.base import prop_pose, started_on
    from restaurant.traffic import drive_all
    from restaurant.world import handoff_poses, open_restaurant
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 1)
    steamer = started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER)[0]
    body = env.view.props[steamer].body
    g1_pose, courier_pose = handoff_poses(env, world_consts.PASS_COUNTER, steamer, "right")
    assert drive_all(env, {"g1_1": g1_pose})["g1_1"].arrived
    hand = dict(side="right", courier="courier_0", level=1, item=0)
    early = EpisodeStepper(env, "hand_to_courier", 5, load("hand_to_courier"), robot_id="g1_1", params=hand,
                           world=True, stop_on_failure=False)
    assert early.reason == "precondition: courier_0 is not waiting at the hand-off spot beside g1_1"
    assert drive_all(env, {"courier_0": courier_pose}, partners={"courier_0": "g1_1"})["courier_0"].arrived
    # A courier whose tray level already carries a steamer takes no second one.
    other = next(n for n in started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER) if n != steamer)
    was = prop_pose(env.data, env.view, other)[0].copy()
    place_prop(env, other, courier_tray_spot(env.robots["courier_0"].pose(env.data), 1, 0.12, 0.0))
    mujoco.mj_forward(env.model, env.data)
    full = EpisodeStepper(env, "hand_to_courier", 5, load("hand_to_courier"), robot_id="g1_1", params=hand,
                          world=True, stop_on_failure=False)
    assert full.reason == f"precondition: courier_0's tray 1 already holds {other}"
    place_prop(env, other, was)
    mujoco.mj_forward(env.model, env.data)
    ep = EpisodeStepper(env, "hand_to_courier", 5, load("hand_to_courier"), robot_id="g1_1", params=hand,
                        world=True, stop_on_failure=False)
    assert ep.precondition is None
    _run(env, [ep])
    assert ep.reason == "success", ep.reason
    deliver = EpisodeStepper(env, "deliver_dishes", 6, load("deliver_dishes"), robot_id="courier_0",
                             params=dict(courier="courier_0", level=1, item=0, table=2), world=True, stop_on_failure=False)
    assert deliver.task.target(env.view, deliver.params) == steamer and env.view.props[steamer].body == body
    _run(env, [deliver])
    assert deliver.reason == "success", deliver.reason
    table = env.view.approach_pose(world_consts.table_body(2))
    assert np.linalg.norm(prop_pose(env.data, env.view, steamer)[0][:2] - np.asarray(table[:2])) < 0.6


def test_a_load_that_slides_off_the_tray_fails_the_delivery_with_that_reason(env):
    """The steamer is knocked toward the tray's open back on the way (a bump): it leaves the tray, and
    the delivery ends 'off_tray' (the rims hold it on the other three sides)."""
    from restaurant.episode import run_episode

    def shove(env_, rid, action, expert, k):
        if k == 40:  # under way
            name = expert.task.target(env_.view, expert.params)
            h = env_.view.props[name]
            yaw = env_.robots[rid].pose(env_.data)[2]
            env_.data.qvel[h.dof:h.dof + 3] = (-1.5 * np.cos(yaw), -1.5 * np.sin(yaw), 0.5)

    plain = run_episode(env, "deliver_dishes", 3, load("deliver_dishes"))
    bumped = run_episode(env, "deliver_dishes", 3, load("deliver_dishes"), on_step=shove)
    assert plain.reason == "success" and bumped.reason == "off_tray", (plain, bumped)
    assert bumped.steps < plain.steps


def test_a_g1_carries_a_steamer_from_the_pass_to_a_table_in_the_world():
    """The paper's steamer delivery from the world as opened: the G1 drives to the steamer's work pose at the
    pass, raises its waist there, takes the steamer, drives to the table and serves it; bound to the
    steamer standing there, nothing staged. Elsewhere than its work pose the task does not start."""
    from restaurant.experts.g1_common import prop_work_pose
    from restaurant.experts.g1_paper import SERVING_CLEAR
    from restaurant.tasks.base import on_surface, prop_pose, started_on
    from restaurant.traffic import drive_all
    from restaurant.world import open_restaurant
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 4)
    table = env.config.layout.tables[2]
    on_table = [n for n in env.view.props if "/" not in n and on_surface(env.data, env.view, n, world_consts.table_body(2))]
    assert on_table and all(np.linalg.norm(prop_pose(env.data, env.view, n)[0][:2] - np.asarray(table.service_pose()[:2]))
                            >= SERVING_CLEAR for n in on_table), "the opening clears every table's serving end"
    steamer = started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER)[1]
    task = "steamer_delivery_right"
    away = EpisodeStepper(env, task, 9, load(task), robot_id="g1_0", params={"item": 1, "table": 2}, world=True)
    assert away.reason == f"precondition: g1_0 is not at the pass_counter's work pose for {steamer}"
    assert drive_all(env, {"g1_1": prop_work_pose(env, world_consts.PASS_COUNTER, steamer, "right")})["g1_1"].arrived
    ep = EpisodeStepper(env, task, 9, load(task), robot_id="g1_1", params={"item": 1, "table": 2}, world=True,
                        stop_on_failure=False)
    _run(env, [ep])
    assert ep.reason == "success", ep.reason
    assert on_surface(env.data, env.view, steamer, world_consts.table_body(2))


def test_a_steamer_delivery_whose_drive_failed_with_the_steamer_in_hand_goes_on_from_the_hand():
    """g1_0 stands on table 2's service end and never leaves: g1_1's drive there with the steamer gives up
    (one_world_guided trial 22 at 7d6ba33), its expert feels the steamer in its hand, which it did not before the
    pick; once g1_0 has gone, a new attempt binds from the hand (the steamer off the pass is no failed precondition
    now), drives on and serves it."""
    import mujoco

    from restaurant.experts.g1_common import prop_work_pose
    from restaurant.tasks.base import on_surface, started_on
    from restaurant.traffic import drive_all
    from restaurant.world import open_restaurant, park_spots
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 4)
    steamer = started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER)[1]
    task, p = "steamer_delivery_right", {"item": 1, "table": 2}
    assert drive_all(env, {"g1_0": env.config.layout.tables[2].service_pose()})["g1_0"].arrived
    assert drive_all(env, {"g1_1": prop_work_pose(env, world_consts.PASS_COUNTER, steamer, "right")})["g1_1"].arrived
    ep = EpisodeStepper(env, task, 9, load(task), robot_id="g1_1", params=p, world=True, stop_on_failure=False,
                        traffic={})
    assert ep.precondition is None and ep.expert.held_side() is None
    _run(env, [ep], max_s=90.0)
    assert ep.reason.startswith("expert: drive: blocked by g1_0"), ep.reason
    assert ep.expert.held_side() == "right" and not on_surface(env.data, env.view, steamer, world_consts.PASS_COUNTER)
    env.robots["g1_0"].home(env.model, env.data, tuple(park_spots(env)["g1_0"]))  # gone (g1_1 is in its way out)
    mujoco.mj_forward(env.model, env.data)
    retry = EpisodeStepper(env, task, 10, load(task), robot_id="g1_1", params=p, world=True, stop_on_failure=False,
                           traffic={})
    assert retry.precondition is None and len(retry.expert.stages) == 2  # the drive to the table, the place
    _run(env, [retry], max_s=60.0)
    assert retry.reason == "success", retry.reason
    assert on_surface(env.data, env.view, steamer, world_consts.table_body(2))


def test_the_steamer_that_reaches_the_table_is_the_one_the_arm_cooked():
    """The dumplings order in one world, every step bound to the body: arm_0 cooks a kitchen steamer on
    the hot spot (and stows its arm), g1_0 drives to it and courier_0 up beside g1_0, g1_0 sets that
    steamer on the tray, courier_0 carries it to table 2. The tasks name it by the trial's binding, not
    by where the opening put it (it is no 'pass steamer')."""
    from restaurant.tasks.base import prop_pose, started_on
    from restaurant.traffic import drive_all
    from restaurant.world import handoff_poses, open_restaurant
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 1)
    steamer = started_on(env.view, world_consts.STEAMER, world_consts.KITCHEN_0)[0]
    bodies = {"steamer": steamer}
    cook = EpisodeStepper(env, "cook_dumplings", 81, load("cook_dumplings"), robot_id="arm_0", params={"arm": "arm_0"},
                          world=True, stop_on_failure=False, bodies=bodies)
    _run(env, [cook])
    assert cook.reason == "success" and cook.state.cook_seconds > 0
    g1_pose, courier_pose = handoff_poses(env, world_consts.KITCHEN_0, steamer, "right")
    assert drive_all(env, {"g1_0": g1_pose})["g1_0"].arrived
    assert drive_all(env, {"courier_0": courier_pose}, partners={"courier_0": "g1_0"})["courier_0"].arrived
    hand = EpisodeStepper(env, "hand_to_courier", 91, load("hand_to_courier"), robot_id="g1_0",
                          params={"side": "right", "courier": "courier_0", "level": 1}, world=True,
                          stop_on_failure=False, bodies=bodies)
    assert hand.task.target(env.view, hand.params) == steamer
    _run(env, [hand])
    assert hand.reason == "success", hand.reason
    deliver = EpisodeStepper(env, "deliver_dishes", 96, load("deliver_dishes"), robot_id="courier_0",
                             params={"courier": "courier_0", "level": 1, "table": 2}, world=True,
                             stop_on_failure=False, bodies=bodies)
    _run(env, [deliver])
    assert deliver.reason == "success", deliver.reason
    table = env.view.approach_pose(world_consts.table_body(2))
    assert np.linalg.norm(prop_pose(env.data, env.view, steamer)[0][:2] - np.asarray(table[:2])) < 0.6


def test_bodies_are_bound_only_in_a_shared_world_and_must_exist(env):
    import pytest

    from restaurant.experts.base import ExpertError

    with pytest.raises(ValueError, match="only in a shared world"):
        EpisodeStepper(env, "deliver_dishes", 1, load("deliver_dishes"), bodies={"steamer": "steamer_0"})
    with pytest.raises(ExpertError, match="no prop named 'steamer_9' to bind"):
        EpisodeStepper(env, "deliver_dishes", 1, load("deliver_dishes"), world=True, bodies={"steamer": "steamer_9"})


def test_a_g1_wipes_the_table_it_drove_to_and_a_prop_on_the_strip_is_a_precondition():
    """wipe_table from the world as it stands: the G1 drives to the table's service end (a traffic drive)
    and wipes its arm's half of the strip; with a cup standing on that strip it does not start."""
    import mujoco

    from restaurant.traffic import drive_all
    from restaurant.world import open_restaurant
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 3)  # every table's serving end clear
    table = env.config.layout.tables[2]
    params = dict(side="right", table=2)
    away = EpisodeStepper(env, "wipe_table", 11, load("wipe_table"), robot_id="g1_1", params=params, world=True,
                          stop_on_failure=False)
    assert away.reason == "precondition: g1_1 is not at table_2's service end"
    assert drive_all(env, {"g1_1": np.asarray(table.service_pose())})["g1_1"].arrived
    before = env.data.qpos.copy()
    ep = EpisodeStepper(env, "wipe_table", 11, load("wipe_table"), robot_id="g1_1", params=params, world=True,
                        stop_on_failure=False)
    assert ep.precondition is None
    np.testing.assert_array_equal(env.data.qpos, before)  # binding placed nothing
    _run(env, [ep])
    assert ep.reason == "success", ep.reason
    # A cup left on the strip (a guest's): the wipe does not start.
    from restaurant.tasks.library import wipe_area

    lo, hi = wipe_area(env.view, params)
    cup = next(n for n, h in env.view.props.items() if h.kind == world_consts.CUP and "/" not in n)
    h = env.view.props[cup]
    env.data.qpos[h.qpos:h.qpos + 3] = (*(lo + hi) / 2, table.height + 0.001)
    env.data.qvel[h.dof:h.dof + 6] = 0.0
    mujoco.mj_forward(env.model, env.data)
    again = EpisodeStepper(env, "wipe_table", 12, load("wipe_table"), robot_id="g1_1", params=params, world=True,
                           stop_on_failure=False)
    assert again.reason == f"precondition: table_2's right wipe strip holds {cup}"


def test_a_bound_wipe_from_a_pose_off_the_service_end_covers_its_strip():
    """A bound wipe starts where its G1 stands, up to 8 cm off the table's service pose (``at_work_pose``); its
    strokes, planned from the strip in the world, must still cover it with a margin over WIPED_FRACTION
    (one_world_service trial 72: a G1 2.7 cm back and 2.1 cm aside wiped 0.891, the cells along the strip's
    near edge and inner side missed: the hand falls short of its track there). Both arms, from four offsets."""
    from restaurant.traffic import drive_all
    from restaurant.world import open_restaurant

    env = _world()
    open_restaurant(env, 3)
    table = env.config.layout.tables[2]
    fractions = []
    for k, (dx, dy) in enumerate([(0.03, 0.03), (0.03, -0.03), (-0.03, 0.03), (-0.03, -0.03)]):
        for side in ("left", "right"):
            goal = np.asarray(table.service_pose()) + [dx, dy, 0.0]
            assert drive_all(env, {"g1_1": goal})["g1_1"].arrived
            ep = EpisodeStepper(env, "wipe_table", 20 + k, load("wipe_table"), robot_id="g1_1",
                                params=dict(side=side, table=2), world=True, stop_on_failure=False)
            assert ep.precondition is None
            _run(env, [ep])
            assert ep.reason == "success", (dx, dy, side, ep.state.wiped_fraction)
            fractions.append(ep.state.wiped_fraction)
    assert min(fractions) >= 0.95, fractions  # (0.91-0.99 with the inset on every edge)


def test_a_courier_guides_from_the_entrance_and_waits_at_the_table_until_the_guest_sits():
    """guide_party from the world: a courier away from the entrance does not start; from the entrance it drives
    to the table's service end and waits there, not done, until the guest it leads sits on its chair."""
    import mujoco

    from restaurant.experts.courier import entrance_pose, park_guests
    from restaurant.world import open_restaurant

    env = RestaurantEnv(EnvConfig(cameras=False, n_guests=2, episode_seconds=600), render_mode=None)
    open_restaurant(env, 3)
    park_guests(env)
    params = dict(courier="courier_0", table=1, seat=0, guest=0)

    def guide(seed):
        return EpisodeStepper(env, "guide_party", seed, load("guide_party"), robot_id="courier_0", params=params,
                              world=True, stop_on_failure=False)

    away = guide(5)
    assert away.reason.startswith("precondition: courier_0 is not at the entrance"), away.reason
    env.robots["courier_0"].set_pose(env.data, *entrance_pose(env.config.layout))
    mujoco.mj_forward(env.model, env.data)
    ep = guide(6)
    assert ep.precondition is None
    _run(env, [ep], max_s=30.0)
    assert not ep.finished  # at the table, waiting for the guest
    at = env.view.approach_pose("table_1")
    assert np.hypot(*(env.robots["courier_0"].pose(env.data)[:2] - np.asarray(at[:2]))) < 0.15
    seat = env.data.site_xpos[env.view.seats[(1, 0)]]
    env.data.mocap_pos[env.view.guests[0]] = (seat[0], seat[1], env.data.mocap_pos[env.view.guests[0]][2])
    _run(env, [ep], max_s=5.0)
    assert ep.finished and ep.reason == "success", ep.reason
    env.close()


def test_a_station_arm_that_poured_rises_clear_of_the_bottle_before_it_stows():
    """One_world trial 30: dispense_drink poured and put the bar's bottle back, then the arm stowed along a
    joint-space way home that swept its hand through that bottle and knocked it over ("tipped"). From the
    trial's own opening and with its episode seed, the arm now lifts its hand straight up (``STOW_RISE``)
    first: the pour succeeds (without the rise this episode fails "tipped")."""
    from restaurant.scenario import load_scenario, scenario_path
    from restaurant.world import open_restaurant

    env = _world()
    open_restaurant(env, load_scenario(scenario_path("one_world")).trial_seed(30))
    ep = EpisodeStepper(env, "dispense_drink", 2659519821, load("dispense_drink"), robot_id="arm_1",
                        params={"arm": "arm_1", "item": 0}, world=True, stop_on_failure=False)
    assert ep.precondition is None
    _run(env, [ep], max_s=60.0)
    assert ep.finished and ep.reason == "success", ep.reason


def test_a_g1_restocks_the_bar_cup_from_where_the_opening_put_it_and_a_taken_spot_is_a_precondition():
    """restock_cups from the world as opened: the opening sets the restock cup out at the tea bar's end, off the
    station arm; a G1 elsewhere than its work pose for it does not start; one at it, with the cup's spot at the
    pass counter's north end taken by a steamer, fails with that reason and moves nothing; with the spot free it
    takes the cup, drives to the pass counter and sets it down there upright. Nothing staged."""
    import mujoco

    from restaurant.experts.g1_common import place_prop
    from restaurant.experts.g1_service import (RESTOCK_DEPTH, RESTOCK_LATERAL, RESTOCK_PASS_ALONG, RESTOCK_PLACE,
                                               counter_offset, counter_point, counter_work_pose, restock_work_pose)
    from restaurant.tasks.base import on_surface, prop_pose, started_on
    from restaurant.tasks.library import _upright
    from restaurant.traffic import drive_all
    from restaurant.world import RESTOCK_CUP, open_restaurant, restock_side
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 4)
    cup = started_on(env.view, world_consts.CUP, world_consts.TEA_BAR)[RESTOCK_CUP]
    side = restock_side(env, cup)
    arm_xy = env.robots["arm_1"].base_pose(env.data)[0][:2]
    assert np.linalg.norm(prop_pose(env.data, env.view, cup)[0][:2] - arm_xy) > 0.6  # off the arm's work
    p = {"side": side}
    away = EpisodeStepper(env, "restock_cups", 5, load("restock_cups"), robot_id="g1_1", params=p,
                          bodies={"cup": cup}, world=True)
    assert away.reason == f"precondition: g1_1 is not at the tea_bar's work pose for {cup}"
    work = restock_work_pose(env, cup, side)
    taken_from = counter_offset(env.view, world_consts.TEA_BAR, work, prop_pose(env.data, env.view, cup)[0])
    assert drive_all(env, {"g1_1": work})["g1_1"].arrived
    # A steamer over the whole of the cup's draw at the pass counter's north end.
    s = 1.0 if side == "left" else -1.0
    goal = counter_work_pose(env.view, world_consts.PASS_COUNTER, float(np.mean(RESTOCK_PASS_ALONG)))
    (d0, d1), (l0, l1) = RESTOCK_PLACE
    spot = counter_point(env.view, world_consts.PASS_COUNTER, goal, (d0 + d1) / 2, s * (l0 + l1) / 2)
    steamer = started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER)[0]
    was = prop_pose(env.data, env.view, steamer)[0].copy()
    place_prop(env, steamer, np.r_[spot, was[2]])
    mujoco.mj_forward(env.model, env.data)
    before = env.data.qpos.copy()
    taken = EpisodeStepper(env, "restock_cups", 5, load("restock_cups"), robot_id="g1_1", params=p,
                           bodies={"cup": cup}, world=True)
    assert taken.reason == f"precondition: the pass_counter's spot for {cup} is taken by {steamer}"
    np.testing.assert_array_equal(env.data.qpos, before)
    place_prop(env, steamer, was)
    mujoco.mj_forward(env.model, env.data)
    ep = EpisodeStepper(env, "restock_cups", 5, load("restock_cups"), robot_id="g1_1", params=p,
                        bodies={"cup": cup}, world=True, stop_on_failure=False, traffic={})
    sep = _run(env, [ep], max_s=60)
    assert ep.reason == "success", ep.reason
    assert on_surface(env.data, env.view, cup, world_consts.PASS_COUNTER) and _upright(env.data, env.view, cup)
    assert sep.min_gap > 0.15
    # The opening stood the cup where a staged episode does: in from the bar's edge and outboard of the hand.
    depth, s_lat = taken_from[0], (1.0 if side == "left" else -1.0) * taken_from[1]
    assert RESTOCK_DEPTH[0] - 0.01 <= depth <= RESTOCK_DEPTH[1] + 0.01, taken_from
    assert RESTOCK_LATERAL[0] - 0.01 <= s_lat <= RESTOCK_LATERAL[1] + 0.01, taken_from


def _restock_with_g1_1_in_the_way():
    """The world as opened (seed 4), g1_0 at its work pose for the restock cup, g1_1 standing on the pass
    counter's north end, where the cup goes down: (env, cup, side)."""
    from restaurant.experts.g1_service import RESTOCK_PASS_ALONG, counter_work_pose, restock_work_pose
    from restaurant.tasks.base import started_on
    from restaurant.traffic import drive_all
    from restaurant.world import RESTOCK_CUP, open_restaurant, restock_side
    from worlds import constants as world_consts

    env = _world()
    open_restaurant(env, 4)
    cup = started_on(env.view, world_consts.CUP, world_consts.TEA_BAR)[RESTOCK_CUP]
    side = restock_side(env, cup)
    in_the_way = counter_work_pose(env.view, world_consts.PASS_COUNTER, float(np.mean(RESTOCK_PASS_ALONG)))
    assert drive_all(env, {"g1_0": restock_work_pose(env, cup, side)})["g1_0"].arrived
    assert drive_all(env, {"g1_1": in_the_way})["g1_1"].arrived
    return env, cup, side


def test_the_time_a_tasks_drive_holds_for_another_robot_does_not_count_against_its_budget():
    """restock_cups in the world with g1_1 standing on the pass counter's north end, where g1_0 sets the cup
    down: g1_0's drive there holds for it (16 s, until g1_1 drives off to its park); the episode runs past the
    task's 30 s budget by that wait and succeeds, its expert's ``held_s`` counting the wait."""
    from restaurant.tasks.base import on_surface
    from restaurant.tasks.registry import load as load_task
    from restaurant.world import park_spots
    from worlds import constants as world_consts

    env, cup, side = _restock_with_g1_1_in_the_way()
    traffic: dict = {}
    ep = EpisodeStepper(env, "restock_cups", 5, load("restock_cups"), robot_id="g1_0", params={"side": side},
                        bodies={"cup": cup}, world=True, stop_on_failure=False, traffic=traffic)
    budget = load_task("restock_cups", env.config.layout).time_budget
    leave, t, away = None, 0.0, park_spots(env)["g1_1"]
    while not ep.finished and t < 90.0:
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        a = ep.act()
        if a is not None:
            actions["g1_0"] = a
        if leave is None and ep.expert.held_s >= 16.0:
            leave = Drive(env, "g1_1", away, traffic=traffic)
        if leave is not None:
            actions["g1_1"] = leave.act()
        env.advance(actions)
        ep.observe()
        t += env.config.control_dt
    assert leave is not None and ep.reason == "success", ep.reason
    assert ep.sim_time > budget and ep.expert.held_s >= 16.0
    assert on_surface(env.data, env.view, cup, world_consts.PASS_COUNTER)


def test_a_restock_whose_drive_failed_with_the_cup_in_hand_goes_on_from_the_hand():
    """g1_1 stands on the pass counter's north end and never leaves: g1_0's drive there with the cup gives up
    (one_world_service trials 1 and 68), and its expert feels the cup still in the hand (``held_side``: the jaw
    closed on something), which it did not before the pick. Once g1_1 has gone, a new attempt binds from the hand
    (no cup on the bar is no failed precondition now) and drives on and sets the cup down on the pass."""
    from restaurant.tasks.base import on_surface
    from restaurant.tasks.library import _upright
    from restaurant.traffic import drive_all
    from restaurant.world import park_spots
    from worlds import constants as world_consts

    env, cup, side = _restock_with_g1_1_in_the_way()
    ep = EpisodeStepper(env, "restock_cups", 5, load("restock_cups"), robot_id="g1_0", params={"side": side},
                        bodies={"cup": cup}, world=True, stop_on_failure=False, traffic={})
    assert ep.precondition is None and ep.expert.held_side() is None  # nothing picked yet
    _run(env, [ep], max_s=90.0)
    assert ep.reason.startswith("expert: drive: blocked by g1_1"), ep.reason
    assert ep.expert.held_side() == side and not on_surface(env.data, env.view, cup, world_consts.TEA_BAR)
    assert drive_all(env, {"g1_1": park_spots(env)["g1_1"]})["g1_1"].arrived  # g1_0 holds meanwhile
    retry = EpisodeStepper(env, "restock_cups", 6, load("restock_cups"), robot_id="g1_0", params={"side": side},
                           bodies={"cup": cup}, world=True, stop_on_failure=False, traffic={})
    assert retry.precondition is None and retry.expert._from_hand
    _run(env, [retry], max_s=60.0)
    assert retry.reason == "success", retry.reason
    assert on_surface(env.data, env.view, cup, world_consts.PASS_COUNTER) and _upright(env.data, env.view, cup)
    # A hand that holds nothing is not taken for one that holds the cup: the cup, back on a counter, binds as before.
    again = EpisodeStepper(env, "restock_cups", 7, load("restock_cups"), robot_id="g1_0", params={"side": side},
                           bodies={"cup": cup}, world=True)
    assert again.reason == f"precondition: {cup} is not standing on the tea_bar"


def test_a_g1_pours_tea_at_the_bar_from_the_world_as_the_opening_set_it_out():
    """tea_pouring in the one world: with ``tea`` the opening sets the teapot and the last table's cup out where a
    staged pour has them (pot handle to the G1, cup at its spout side, nothing else of the bar in the pour's zone,
    the pot within the bar arm's reach) and the bar's other props again around them; nothing off the bar differs
    from the plain opening. The bar arm dispenses its drink from there; a G1 away from the pot's work pose does
    not start; from there it pours the cup full; the full cup is a failed precondition."""
    import math

    import mujoco

    from restaurant.experts.g1_paper import POUR_CUP_LATERAL, POUR_DEPTH, POUR_LATERAL, pour_pose, yaw_of
    from restaurant.tasks import library as task_library
    from restaurant.tasks.base import on_surface, prop_pose
    from restaurant.traffic import drive_all
    from restaurant.world import BAR_CUP, POUR_ZONE, open_restaurant, tea_cup
    from worlds import constants as world_consts
    from worlds import props
    from worlds.geometry import yaw_matrix

    env = _world()
    open_restaurant(env, 2)
    plain = env.data.qpos.copy()
    open_restaurant(env, 2, tea=True)
    view, d = env.view, env.data
    pot, cup = task_library._teapot(view, {}), tea_cup(env)
    assert cup is not None and on_surface(d, view, cup, world_consts.TEA_BAR)
    moved = {n for n, h in view.props.items() if not np.array_equal(d.qpos[h.qpos:h.qpos + 7], plain[h.qpos:h.qpos + 7])}
    on_bar = {n for n in view.props if "/" not in n and on_surface(d, view, n, world_consts.TEA_BAR)}
    assert {pot, cup} <= moved <= on_bar, moved
    others = [i for i in range(env.model.njnt) if env.model.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE]
    free = {int(env.model.jnt_qposadr[i]) + k for i in others for k in range(7)}
    rest = [i for i in range(env.model.nq) if i not in free]
    np.testing.assert_array_equal(d.qpos[rest], plain[rest])  # robots and guests as the plain opening left them
    arm_xy = env.robots["arm_1"].base_pose(d)[0][:2]
    pos, quat = prop_pose(d, view, pot)
    assert 0.42 <= np.linalg.norm(pos[:2] - arm_xy) <= 0.55  # where the bar's arm reaches (to brew in it)
    side = "left"
    work = pour_pose(pos[:2], yaw_of(quat), side)
    rel = yaw_matrix(-work[2]) @ np.r_[d.xpos[view.props[cup].body][:2] - work[:2], 0.0]
    assert abs(rel[0] - POUR_DEPTH) < 0.01 and POUR_CUP_LATERAL[0] <= POUR_LATERAL[side] - rel[1] <= POUR_CUP_LATERAL[1]
    right = pour_pose(pos[:2], yaw_of(quat), "right")
    (d0, d1), (l0, l1) = POUR_ZONE
    for n in on_bar - {pot, cup}:  # nothing else in the pour's zone
        q = yaw_matrix(-right[2]) @ np.r_[d.xpos[view.props[n].body][:2] - right[:2], 0.0]
        r = props.SPECS[view.props[n].kind].radius
        assert not (d0 - r <= q[0] <= d1 + r and l0 - r <= POUR_LATERAL["right"] - q[1] <= l1 + r), n
    drink = EpisodeStepper(env, "dispense_drink", 3, load("dispense_drink"), robot_id="arm_1",
                           params={"arm": "arm_1", "item": BAR_CUP}, world=True, stop_on_failure=False)
    _run(env, [drink], max_s=40)
    assert drink.reason == "success", drink.reason
    p, bodies = {"side": side}, {"cup": cup}
    away = EpisodeStepper(env, "tea_pouring", 5, load("tea_pouring"), robot_id="g1_1", params=p, bodies=bodies,
                          world=True)
    assert away.reason == f"precondition: g1_1 is not at the tea_bar's work pose for {pot}"
    assert drive_all(env, {"g1_1": work})["g1_1"].arrived
    ep = EpisodeStepper(env, "tea_pouring", 5, load("tea_pouring"), robot_id="g1_1", params=p, bodies=bodies,
                        world=True, stop_on_failure=False, traffic={})
    sep = _run(env, [ep], max_s=60)
    assert ep.reason == "success", ep.reason
    assert ep.state.liquid_in_cup >= task_library.FILL_COUNT and ep.state.spill_count == 0
    assert env.tea[view.props[cup].body] >= task_library.FILL_COUNT and sep.min_gap > 0.15
    assert math.dist(prop_pose(d, view, pot)[0][:2], pos[:2]) < 0.03  # the pot back where it stood
    again = EpisodeStepper(env, "tea_pouring", 6, load("tea_pouring"), robot_id="g1_1", params=p, bodies=bodies,
                           world=True)
    assert again.reason == f"precondition: {cup} already holds tea"


def test_a_wipe_in_the_world_leaves_on_the_table_what_stood_there_as_it_began():
    """wipe_table judges "nothing knocked off" on what stood on the table as the wipe began: in the one world with
    ``tea`` the last table's cup is at the tea bar from opening, and a wipe of that table succeeds (it failed,
    "not done", for every wipe of it while the predicate wanted every prop the scene started there)."""
    from restaurant.traffic import drive_all
    from restaurant.world import open_restaurant, tea_cup

    env = _world()
    open_restaurant(env, 1, tea=True)
    table = len(env.config.layout.tables) - 1
    assert tea_cup(env) is not None
    assert drive_all(env, {"g1_1": np.asarray(env.config.layout.tables[table].service_pose(), float)})["g1_1"].arrived
    ep = EpisodeStepper(env, "wipe_table", 5, load("wipe_table"), robot_id="g1_1", params={"table": table, "side": "left"},
                        world=True, stop_on_failure=False, traffic={})
    _run(env, [ep], max_s=60)
    assert ep.reason == "success", ep.reason
    assert tea_cup(env) not in ep.state.on_table


def test_around_the_pour_the_restock_cup_still_opens_within_a_g1s_reach():
    """one_world_service trials 65 and 81 (the run of 101 at 387f7ec): the opening's one round of draws for the
    restock cup found no spot at either end of the bar around the pour, and left the cup where the pour's zone had
    moved it, out of reach ("cup_5 is out of the right hand's reach" three times). With up to RESTOCK_TRIES
    rounds it stands where a G1 takes it."""
    from restaurant.experts.g1_common import lateral_sign
    from restaurant.experts.g1_service import RESTOCK_REACH, counter_offset, restock_work_pose
    from restaurant.scenario import load_scenario, scenario_path
    from restaurant.world import open_restaurant, restock_cup, restock_side

    scenario = load_scenario(scenario_path("one_world_service"))
    env = _world()
    for index in (65, 81):
        open_restaurant(env, scenario.trial_seed(index), tea=True)
        cup = restock_cup(env)
        side = restock_side(env, cup)
        depth, lateral = counter_offset(env.view, "tea_bar", restock_work_pose(env, cup, side),
                                        env.data.xpos[env.view.props[cup].body])
        (d0, d1), (l0, l1) = RESTOCK_REACH
        assert d0 <= depth <= d1 and l0 <= lateral_sign(side) * lateral <= l1, (index, depth, lateral)


def test_a_g1_brings_each_tea_canister_to_the_pot_from_where_the_opening_set_it_out():
    """green_tea and black_tea in the one world: with ``canisters`` the opening stands each canister where a G1 at
    the pot's work pose for its hand (left: green, right: black) takes it as a staged episode does, clear of the
    bar's other props, the pour laid out as without them; a G1 away from that pose does not start; from it, it
    brings the canister over the pot and holds it there (the pot and the tea cup unmoved)."""
    import math

    from restaurant.experts.g1_paper import CANISTER_SPOT, canister_pose, pour_pose, yaw_of
    from restaurant.experts.g1_common import work_to_world
    from restaurant.tasks import library as task_library
    from restaurant.tasks.base import on_surface, prop_pose, upright
    from restaurant.traffic import drive_all
    from restaurant.world import CANISTER_CLEAR, canister_side, open_restaurant, tea_cup
    from worlds import constants as world_consts
    from worlds import props

    env = _world()
    open_restaurant(env, 2, tea=True)
    view, d = env.view, env.data
    pot, cup = task_library._teapot(view, {}), tea_cup(env)
    pour = {n: prop_pose(d, view, n)[0].copy() for n in (pot, cup)}
    open_restaurant(env, 2, tea=True, canisters=True)
    for n, p in pour.items():
        np.testing.assert_array_equal(prop_pose(d, view, n)[0], p)  # the pour as without the canisters
    pot_pos, pot_quat = prop_pose(d, view, pot)
    on_bar = {n for n in view.props if "/" not in n and on_surface(d, view, n, world_consts.TEA_BAR)}
    for tea, side in ((t, canister_side(t)) for t in task_library.TEAS):
        can = task_library._canister(view, {"tea": tea})
        work = canister_pose(pot_pos[:2], yaw_of(pot_quat), side)
        spot = work_to_world(work, np.r_[CANISTER_SPOT[side], 0.0])
        pos = prop_pose(d, view, can)[0]
        assert can in on_bar and math.dist(pos[:2], spot[:2]) < 1e-6, (can, pos, spot)
        for n in on_bar - {can}:
            r = props.SPECS[view.props[n].kind].radius
            assert math.dist(d.xpos[view.props[n].body][:2], spot[:2]) > props.CANISTER_SPEC.radius + r, (can, n)
        near = [n for n in on_bar - {can, pot, cup} if math.dist(d.xpos[view.props[n].body][:2], spot[:2])
                <= props.CANISTER_SPEC.radius + props.SPECS[view.props[n].kind].radius + CANISTER_CLEAR]
        assert not near, (can, near)
    assert not np.allclose(canister_pose(pot_pos[:2], yaw_of(pot_quat), "left"), pour_pose(pot_pos[:2], yaw_of(pot_quat), "left"))
    for task, tea in (("green_tea", "green"), ("black_tea", "black")):
        can = task_library._canister(view, {"tea": tea})
        away = EpisodeStepper(env, task, 5, load(task), robot_id="g1_1", params={}, world=True)
        assert away.reason == f"precondition: g1_1 is not at the tea_bar's work pose for {can}", away.reason
        work = canister_pose(pot_pos[:2], yaw_of(pot_quat), canister_side(tea))
        assert drive_all(env, {"g1_1": work})["g1_1"].arrived
        ep = EpisodeStepper(env, task, 5, load(task), robot_id="g1_1", params={}, world=True, stop_on_failure=False,
                            traffic={})
        _run(env, [ep], max_s=40)
        assert ep.reason == "success", (task, ep.reason)
        assert math.dist(prop_pose(d, view, pot)[0][:2], pot_pos[:2]) < 0.01
        assert math.dist(prop_pose(d, view, cup)[0][:2], pour[cup][:2]) < 0.01 and upright(prop_pose(d, view, cup)[1])
        assert not on_surface(d, view, can, world_consts.TEA_BAR)  # held over the pot
        open_restaurant(env, 2, tea=True, canisters=True)  # the next task from the opening (the hand let go here)


def test_a_g1_plates_a_fruit_at_kitchen_1_from_where_the_opening_set_it_out():
    """fruit_grasping in the one world: with ``fruit`` the opening sets kitchen 1's plate ahead of a G1 at its work
    pose and a fruit to each hand's side (the rest of the opening as without it); a G1 away from the pose does not
    start, nor one whose fruit is off the counter; from the pose each hand puts its fruit on the plate."""
    import math

    from restaurant.experts.g1_paper import FRUIT_AT, FRUIT_PLATE, FRUIT_STATION, fruit_pose
    from restaurant.experts.g1_common import lateral_sign, place_prop
    from restaurant.tasks.base import prop_pose
    from restaurant.traffic import drive_all
    from restaurant.world import fruit_props, open_restaurant
    from worlds.geometry import yaw_matrix

    env = _world()
    open_restaurant(env, 3)
    view, d = env.view, env.data
    plate, fruits = fruit_props(env)
    others = {n: d.qpos[h.qpos:h.qpos + 7].copy() for n, h in view.props.items() if n not in {plate, *fruits}}
    open_restaurant(env, 3, fruit=True)
    for n, q in others.items():  # the rest of the opening as without it
        np.testing.assert_array_equal(d.qpos[view.props[n].qpos:view.props[n].qpos + 7], q)
    work = fruit_pose(env)

    def rel(n):
        return yaw_matrix(-float(work[2])) @ np.r_[d.xpos[view.props[n].body][:2] - work[:2], 0.0]

    (d0, d1), (l0, l1) = FRUIT_PLATE
    assert d0 <= rel(plate)[0] <= d1 and l0 <= rel(plate)[1] <= l1
    (d0, d1), (l0, l1) = FRUIT_AT
    for fruit, side in zip(fruits, ("left", "right")):
        assert d0 <= rel(fruit)[0] <= d1 and l0 <= lateral_sign(side) * rel(fruit)[1] <= l1, (fruit, rel(fruit))
    task = load("fruit_grasping")
    away = EpisodeStepper(env, "fruit_grasping", 5, task, robot_id="g1_1", params={"side": "left"}, world=True,
                          bodies={"plate": plate, "fruit": fruits[0]})
    assert away.reason == f"precondition: g1_1 is not at the {FRUIT_STATION}'s work pose", away.reason
    assert drive_all(env, {"g1_1": work})["g1_1"].arrived
    for fruit, side in zip(fruits, ("left", "right")):
        ep = EpisodeStepper(env, "fruit_grasping", 5, task, robot_id="g1_1", params={"side": side}, world=True,
                            stop_on_failure=False, traffic={}, bodies={"plate": plate, "fruit": fruit})
        _run(env, [ep], max_s=30)
        assert ep.reason == "success", (side, ep.reason)
        pos, ppos = prop_pose(d, view, fruit)[0], prop_pose(d, view, plate)[0]
        assert math.dist(pos[:2], ppos[:2]) < 0.07  # on the plate, by the scene's own poses
        place_prop(env, fruit, np.r_[pos[:2], -1.0])  # off the counter, out of the next one's way
        env.advance({a: env.robots[a].hold_action(d) for a in env.agents})
    gone = EpisodeStepper(env, "fruit_grasping", 5, task, robot_id="g1_1", params={"side": "left"}, world=True,
                          bodies={"plate": plate, "fruit": fruits[0]})
    assert gone.reason == f"precondition: {fruits[0]} is not on the {FRUIT_STATION}", gone.reason


def test_a_g1_clears_the_first_partys_table_from_where_the_opening_set_it_out():
    """desktop_organization in the one world: with ``clear`` the opening sets CLEAR_TABLE's items and the bussing bin
    out at its serving end as a staged clearing has them (the rest of the opening as without it); a G1 away from the
    service end does not start; from poses 3 cm off it the G1 clears both items into the bin, each drop over the
    bin where it stands; a bin taken off the table and an item knocked over are failed preconditions."""
    import mujoco

    from restaurant.experts.g1_common import place_prop
    from restaurant.experts.g1_service import BIN_AT, BIN_REACH
    from restaurant.tasks.base import prop_pose
    from restaurant.tasks.base import on_surface
    from restaurant.tasks.library import _receptacle, _table_items
    from restaurant.traffic import drive_all
    from restaurant.world import CLEAR_TABLE, open_restaurant
    from worlds.geometry import yaw_matrix

    env = _world()
    view, d = env.view, env.data
    p = {"table": CLEAR_TABLE}
    items, binn = _table_items(view, p), _receptacle(view, p)
    assert len(items) == 2
    open_restaurant(env, 3)
    others = {n: d.qpos[h.qpos:h.qpos + 7].copy() for n, h in view.props.items() if n not in {binn, *items}}
    open_restaurant(env, 3, clear=True)
    for n, q in others.items():  # the rest of the opening as without it
        np.testing.assert_array_equal(d.qpos[view.props[n].qpos:view.props[n].qpos + 7], q)
    service = np.asarray(env.config.layout.tables[CLEAR_TABLE].service_pose(), float)
    rel = yaw_matrix(-float(service[2])) @ np.r_[d.xpos[view.props[binn].body][:2] - service[:2], 0.0]
    assert np.abs(rel[:2] - BIN_AT).max() <= 0.011
    task = load("desktop_organization")

    def episode(seed):
        return EpisodeStepper(env, "desktop_organization", seed, task, robot_id="g1_1", params=p, world=True,
                              stop_on_failure=False)

    assert episode(5).reason == "precondition: g1_1 is not at table_0's service end"
    for k, (dx, dy) in enumerate([(0.03, -0.03), (-0.03, 0.03)]):
        if k:
            open_restaurant(env, 4 + k, clear=True)
        assert drive_all(env, {"g1_1": service + [dx, dy, 0.0]})["g1_1"].arrived
        ep = episode(5 + k)
        assert ep.precondition is None
        _run(env, [ep], max_s=60)
        assert ep.reason == "success", (dx, dy, ep.reason)
    # Preconditions, from the pose: the bin off the table; an item lying on its side.
    open_restaurant(env, 7, clear=True)
    assert drive_all(env, {"g1_1": service})["g1_1"].arrived
    # Twice BIN_REACH farther in along the table, upright on it (clear of the items, which stand nearer the G1).
    bin_xy = d.xpos[view.props[binn].body][:2].copy()
    farther = bin_xy + 2 * BIN_REACH * (bin_xy - service[:2]) / np.linalg.norm(bin_xy - service[:2])
    place_prop(env, binn, np.r_[farther, env.config.layout.tables[CLEAR_TABLE].height], float(service[2]))
    mujoco.mj_forward(env.model, env.data)
    assert on_surface(d, view, binn, "table_0")  # still on the table: the reach is what refuses it
    assert episode(8).reason == f"precondition: {binn} is not at table_0's service end"
    open_restaurant(env, 7, clear=True)
    assert drive_all(env, {"g1_1": service})["g1_1"].arrived
    h = view.props[items[0]]
    pos = prop_pose(d, view, items[0])[0]
    d.qpos[h.qpos:h.qpos + 7] = (*pos[:2], pos[2] + 0.05, np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0)
    for _ in range(20):  # it falls onto its side on the table
        env.advance({a: env.robots[a].hold_action(d) for a in env.agents})
    # Its body origin (the bottom centre) now stands a radius above the top: off the table's surface.
    assert episode(9).reason == f"precondition: {items[0]} is not on the table_0"


def test_a_g1_lifts_the_bar_bottle_from_where_the_opening_set_it_out():
    """bottle_grasping in the one world: with ``bottle`` the opening draws the drink's setup until a G1 can take the
    bar's bottle (``bottle_side``: within reach at its work pose, a clear way in); a G1 away from that pose does not
    start, nor one whose bottle lies on its side; from the pose the G1 lifts it, nothing else on the bar moved."""
    from restaurant.experts.g1_common import place_prop, prop_work_pose
    from restaurant.tasks.base import on_surface, prop_pose
    from restaurant.tasks.library import _bar_bottle
    from restaurant.traffic import drive_all
    from restaurant.world import bottle_side, open_restaurant
    from worlds import constants as world_consts

    env = _world()
    sides = []
    for seed in range(6):  # unconstrained, the bar's bottle is often where no G1 hand can take it
        open_restaurant(env, seed, tea=True, canisters=True)
        sides.append(bottle_side(env))
    assert None in sides, sides
    open_restaurant(env, 2, tea=True, canisters=True, bottle=True)
    view, d, bar = env.view, env.data, world_consts.TEA_BAR
    side, bottle = bottle_side(env), _bar_bottle(view, {})
    assert side is not None
    task, params = load("bottle_grasping"), {"side": side, "source": bar}
    away = EpisodeStepper(env, "bottle_grasping", 5, task, robot_id="g1_0", params=params, world=True,
                          bodies={"bottle": bottle})
    assert away.reason == f"precondition: g1_0 is not at the {bar}'s work pose for {bottle}", away.reason
    work = prop_work_pose(env, bar, bottle, side)
    assert drive_all(env, {"g1_0": work})["g1_0"].arrived
    others = {n: d.xpos[h.body].copy() for n, h in view.props.items() if "/" not in n and n != bottle
              and on_surface(d, view, n, bar)}
    ep = EpisodeStepper(env, "bottle_grasping", 5, task, robot_id="g1_0", params=params, world=True,
                        stop_on_failure=False, traffic={}, bodies={"bottle": bottle})
    _run(env, [ep], max_s=30)
    assert ep.reason == "success", ep.reason
    for n, p in others.items():
        assert np.linalg.norm(d.xpos[view.props[n].body][:2] - p[:2]) < 0.01, n
    open_restaurant(env, 2, tea=True, canisters=True, bottle=True)
    assert drive_all(env, {"g1_0": work})["g1_0"].arrived
    pos, _ = prop_pose(d, view, bottle)
    place_prop(env, bottle, pos, 0.0)
    h = view.props[bottle]
    d.qpos[h.qpos + 3:h.qpos + 7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]  # on its side
    env.advance({a: env.robots[a].hold_action(d) for a in env.agents})
    down = EpisodeStepper(env, "bottle_grasping", 5, task, robot_id="g1_0", params=params, world=True,
                          bodies={"bottle": bottle})
    assert down.reason == f"precondition: {bottle} is not standing on the {bar}", down.reason


def test_the_opening_sets_no_prop_down_touching_a_station_arm(monkeypatch):
    """The opening's footprint discs keep a station's props apart, not off its arm's links over the counter: without
    the contact check some openings set kitchen 0's bin down under arm_0's upper arm (13 of 101 one_world_service
    openings; one pushed it toward the hot spot, trial 5); with it none does."""
    import mujoco

    from restaurant import world
    from restaurant.world import open_restaurant

    env = _world()
    m, d = env.model, env.data
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
    arms = {b for b, n in enumerate(names) if n.startswith(("arm_0/", "arm_1/"))}
    props = {h.body for h in env.view.props.values()}

    def touching(seeds) -> int:
        count = 0
        for seed in seeds:
            open_restaurant(env, seed)
            mujoco.mj_forward(m, d)
            pairs = {(m.geom_bodyid[d.contact.geom1[i]], m.geom_bodyid[d.contact.geom2[i]]) for i in range(d.ncon)}
            count += any((a in arms and b in props) or (b in arms and a in props) for a, b in pairs)
        return count

    seeds = range(30)
    with monkeypatch.context() as mp:
        mp.setattr(world, "_touches", lambda env, prop, robot: False)
        assert touching(seeds) > 0
    assert touching(seeds) == 0


def test_every_opening_with_the_bottle_on_the_menu_leaves_a_g1_hand_a_pose_it_can_drive_to():
    """one_world_service, the run of 101 at 876f846: trial 23's bottle set the right hand a work pose at the bar's
    west end, by table 1's chairs, that no path reached once its guests sat ("goal ... is blocked", three attempts;
    trial 33 the same); trials 28, 60, 63 and 69 found no layout in 20 draws of the drink's setup that a hand could
    lift the bottle from. ``bottle_side`` now asks the planner with every chair taken, and the drink's setup is
    drawn up to BOTTLE_TRIES times: each has a hand and a pose a G1 can drive to."""
    from restaurant.experts.g1_common import prop_work_pose
    from restaurant.scenario import load_scenario, scenario_path
    from restaurant.tasks.library import _bar_bottle
    from restaurant.traffic import drivable_with_every_seat_taken
    from restaurant.world import bottle_side, open_restaurant

    scenario = load_scenario(scenario_path("one_world_service"))
    env = _world()
    bar = env.config.layout.counter("tea_bar").approach_point()[:2]
    assert not drivable_with_every_seat_taken(env, bar, [0.571, 2.58])  # trial 23's pose
    for index in (23, 28, 33, 60, 63, 69):
        open_restaurant(env, scenario.trial_seed(index), tea=True, canisters=True, bottle=True)
        side = bottle_side(env)
        assert side is not None, index
        pose = prop_work_pose(env, "tea_bar", _bar_bottle(env.view, {}), side)
        assert drivable_with_every_seat_taken(env, bar, pose[:2]), (index, side, pose)
