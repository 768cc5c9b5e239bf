"""Robots sharing the floor of one restaurant: drives planned on the floor plan, negotiated, kept apart."""

from __future__ import annotations

import math

import numpy as np
import pytest

from restaurant.traffic import SAFETY_M, Drive, Separation, drive_all, robot_pose


def _place(env, poses: dict[str, tuple[float, float, float]]) -> None:
    """The test's initial state: robots put at these floor poses, at rest (then the others where reset left them)."""
    import mujoco

    env.reset(seed=0)
    for rid, (x, y, yaw) in poses.items():
        robot = env.robots[rid]
        if rid.startswith("g1"):
            robot.home(env.model, env.data, (x, y, yaw))
        else:
            robot.set_pose(env.data, x, y, yaw)
    mujoco.mj_forward(env.model, env.data)


def _drive_past_seated(env, drive: Drive, guests: list, max_s: float) -> float:
    """Runs ``drive`` alone (the other robots hold) until it ends or ``max_s``; returns the smallest centre distance
    from its robot to any of the seated ``guests`` on the way [m]."""
    closest, t = math.inf, 0.0
    while not (drive.done or drive.failure) and t < max_s:
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions[drive.id] = drive.act()
        env.advance(actions)
        t += env.config.control_dt
        closest = min(closest, min(float(np.linalg.norm(robot_pose(env, drive.id)[:2] - w.xy)) for w in guests))
    return closest


def _seated_guest(env, k: int, chair_xy):
    """Guest ``k`` (its body moved there) seated at the chair whose seat is at ``chair_xy`` [m]."""
    from worlds.guests import GuestPlan, GuestWalker, route_to_seat

    lay = env.config.layout
    seat = next((t, s) for t in range(len(lay.tables)) for s in range(4)
                if np.allclose(route_to_seat(lay, t, s)[0][-1], chair_xy, atol=0.01))
    wps, yaw = route_to_seat(lay, *seat)
    guest = GuestWalker(k, GuestPlan(0.0, math.inf, wps, yaw, (-9.0, 0.0)), clock=100.0)
    assert guest.seated
    env.data.mocap_pos[env.view.guests[k]] = guest.pose()[0]
    return guest


def _crosses(a0, a1, b0, b1) -> bool:
    """Whether segments a0-a1 and b0-b1 intersect (plan view)."""
    def side(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
    return side(a0, a1, b0) != side(a0, a1, b1) and side(b0, b1, a0) != side(b0, b1, a1)


def test_two_robots_meeting_head_on_pass_each_other_apart(env):
    """A G1 and a courier swap ends of the aisle between the tables: one waits, goes round, both arrive,
    and their footprints never come within the safety distance."""
    _place(env, {"courier_0": (-2.0, 0.0, 0.0), "g1_1": (1.0, 0.0, math.pi)})
    sep = Separation(env)
    res = drive_all(env, {"g1_1": (-2.3, 0.0, math.pi), "courier_0": (1.0, 0.0, 0.0)}, max_s=60, separation=sep)
    assert all(r.arrived for r in res.values()), res
    assert sum(r.replans for r in res.values()) >= 1 and max(r.waited_s for r in res.values()) > 0
    assert sep.pair == ("g1_1", "courier_0") and SAFETY_M <= sep.min_gap < 1.0, (sep.min_gap, sep.pair)
    np.testing.assert_allclose(robot_pose(env, "courier_0")[:2], (1.0, 0.0), atol=0.06)
    np.testing.assert_allclose(robot_pose(env, "g1_1")[:2], (-2.3, 0.0), atol=0.06)


def test_paths_that_cross_keep_the_safety_distance(env):
    """Two couriers whose straight lines cross in the dining room at the same time: neither touches the other."""
    starts = {"courier_0": (-3.9, 0.0, 0.0), "courier_1": (-1.75, -2.3, math.pi / 2)}
    goals = {"courier_0": (0.4, 0.0, 0.0), "courier_1": (-1.75, 2.5, math.pi / 2)}
    assert _crosses(starts["courier_0"][:2], goals["courier_0"][:2], starts["courier_1"][:2], goals["courier_1"][:2])
    _place(env, starts)
    sep = Separation(env)
    res = drive_all(env, goals, max_s=60, separation=sep)
    assert all(r.arrived for r in res.values()), res
    assert sep.pair == ("courier_0", "courier_1") and SAFETY_M <= sep.min_gap < 1.0, (sep.min_gap, sep.pair)


def test_a_robot_whose_goal_is_taken_waits_then_says_why(env):
    """The goal stands occupied by a robot that does not move: no detour reaches it, the drive fails, with the reason."""
    _place(env, {"g1_1": (0.6, 0.0, math.pi), "courier_1": (-1.6, 0.0, 0.0)})
    res = drive_all(env, {"g1_1": (-1.6, 0.0, math.pi)}, max_s=40)
    assert not res["g1_1"].arrived and res["g1_1"].reason.startswith("blocked by courier_1 for 20 s"), res
    assert res["g1_1"].waited_s == pytest.approx(20.0, abs=0.06)


def test_only_a_mobile_robot_drives(env):
    with pytest.raises(ValueError, match="'arm_0' is not a mobile robot"):
        Drive(env, "arm_0", (0.0, 0.0, 0.0))


def test_two_g1s_in_a_lane_one_g1_wide_make_way(env):
    """Seen in a one-world trial: g1_1 at table 1's service end sets off south-west for its park while g1_0
    comes north through the same lane (between table 1 and the pass, one G1 wide) for kitchen 0. Neither can
    go round: the later one in the fleet order steps aside, g1_0 passes, then g1_1 goes on; both arrive."""
    _place(env, {"g1_1": (0.76, 1.71, math.pi), "g1_0": (0.67, 0.5, math.pi / 2)})
    sep = Separation(env)
    park = env.config.layout.parks[1]
    res = drive_all(env, {"g1_0": (4.74, 1.43, math.pi / 2), "g1_1": park}, max_s=120, separation=sep)
    assert all(r.arrived for r in res.values()), res
    assert sep.min_gap >= SAFETY_M - 0.02, (sep.min_gap, sep.pair, sep.t)


def test_a_courier_that_left_its_partner_keeps_its_distance_from_it_later(env):
    """Seen in a one-world trial: a courier set off from beside the G1 that loaded its tray, and its next drive
    still left that G1 out of the rules; the G1 came into its way and it drove into it. Leaving, the partner is
    out of the rules only until the courier is clear of it: a partner standing in its way later stops it."""
    import mujoco

    from restaurant.traffic import RobotContacts

    _place(env, {"g1_0": (-2.0, 0.0, 0.0), "courier_1": (-2.0, 0.75, 0.0)})  # beside, closer than the safety gap
    traffic: dict = {}
    drive = Drive(env, "courier_1", (0.3, 0.0, 0.0), traffic=traffic, partner="g1_0", partner_mode="leave")

    def step() -> None:
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions["courier_1"] = drive.act()
        env.advance(actions)

    assert drive.blocker() is None  # beside its partner at the start: not in its way
    for _ in range(200):
        step()
        if drive.partner is None:
            break
    assert drive.partner is None and not drive.done, "it never cleared its partner"
    # The G1 now stands on the courier's way ahead, where its first plan did not see it.
    xy, ahead = robot_pose(env, "courier_1")[:2], drive.ahead(1.3)[-1]
    env.robots["g1_0"].home(env.model, env.data, (float(ahead[0]), float(ahead[1]), 0.0))
    mujoco.mj_forward(env.model, env.data)
    assert np.linalg.norm(ahead - xy) > 1.0
    sep, contacts = Separation(env), RobotContacts(env)
    for k in range(600):
        step()
        sep.update(k * env.config.control_dt)
        contacts.update(k * env.config.control_dt)
        if drive.done or drive.failure:
            break
    assert contacts.count == 0 and sep.min_gap >= SAFETY_M - 0.02, (sep.min_gap, contacts.first)


def test_a_robot_and_a_guest_walking_at_each_other_keep_apart(env):
    """A G1 drives down the aisle toward the entrance while a guest walks in along it to table 0: the robot
    holds and goes round (a guest goes first), nobody touches anybody, the guest sits and the robot arrives."""
    import mujoco

    from restaurant.traffic import RobotContacts
    from worlds.guests import GUEST_RADIUS, GuestPlan, GuestWalker, route_to_seat

    _place(env, {"g1_1": (-1.0, 0.0, math.pi)})
    from restaurant.experts.courier import park_guests

    park_guests(env)
    lay = env.config.layout
    wps, yaw = route_to_seat(lay, 0, 2)  # along the aisle at y 0, then into the lane between the tables
    walker = GuestWalker(0, GuestPlan(0.0, math.inf, wps, yaw, tuple(env.model.body_pos[env.view.guest_bodies[0]][:2])))
    traffic = {walker.id: walker}
    drive = Drive(env, "g1_1", (-4.9, 0.0, math.pi), traffic=traffic)
    contacts = RobotContacts(env)
    closest, t = math.inf, 0.0
    from restaurant.traffic import RADIUS, mobile_robots

    while not (drive.done and walker.seated) and t < 60.0:
        walker.step(env.config.control_dt, [(r, robot_pose(env, r)[:2], RADIUS[dict(env.config.robots)[r]])
                                            for r in mobile_robots(env)])
        pos, wyaw = walker.pose()
        env.data.mocap_pos[env.view.guests[0]] = pos
        env.data.mocap_quat[env.view.guests[0]] = (math.cos(wyaw / 2), 0, 0, math.sin(wyaw / 2))
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions["g1_1"] = drive.act()
        env.advance(actions)
        t += env.config.control_dt
        contacts.update(t)
        if walker.walking:
            closest = min(closest, float(np.linalg.norm(robot_pose(env, "g1_1")[:2] - walker.xy)))
    assert drive.done and walker.seated, (drive.result(), walker.clock)
    assert contacts.guest_count == 0 and drive.waited_s > 0
    assert closest - RADIUS["g1"] - GUEST_RADIUS >= SAFETY_M - 0.02, closest
    mujoco.mj_forward(env.model, env.data)


def test_a_robot_passing_seated_guests_keeps_its_distance_and_is_not_held_for_good(env):
    """Seated guests do not move: a drive plans round them from the start, and a step that would close the gap
    to one counts as waiting (it plans round, it is not held for good). Trial 29 of one_world: g1_1, on its way
    from (-2.14, 0.69) to the pass, stopped 0.74 m from a guest seated at table 1's south chair (1 cm over the
    safety distance), its next step closer, and held without ever replanning until the scheduler took the
    steamer delivery back (without the fix this drive never arrives: waited 0 s, no replan)."""
    from restaurant.traffic import RADIUS
    from worlds.guests import GUEST_RADIUS, GuestPlan, GuestWalker, route_to_seat

    _place(env, {"g1_1": (-2.14, 0.69, 0.0)})
    lay = env.config.layout
    traffic = {}
    for g, seat in ((0, 2), (1, 3)):  # table 1's two south chairs, at y 0.98
        wps, yaw = route_to_seat(lay, 1, seat)
        w = GuestWalker(g, GuestPlan(0.0, math.inf, wps, yaw, (-9.0, 0.0)), clock=100.0)
        assert w.seated
        traffic[w.id] = w
        env.data.mocap_pos[env.view.guests[g]] = w.pose()[0]
    guests = list(traffic.values())
    drive = Drive(env, "g1_1", (1.58, 0.57, 0.0), traffic=traffic)  # to the pass, as in trial 29
    closest = _drive_past_seated(env, drive, guests, 30.0)
    assert drive.done, drive.result()
    assert closest - RADIUS["g1"] - GUEST_RADIUS >= SAFETY_M - 0.02, closest


def test_a_robot_standing_in_a_guests_way_steps_aside_and_comes_back(env):
    """A G1 stands on the lane a guest takes to table 1 (x -1.35); the guest waits for it; the G1 steps aside off
    the rest of the guest's way (``step_aside_for``, what a world trial's idle or waiting robot does after
    MAKE_WAY_S), the guest walks by and sits, and the G1 drives back to where it stood; nobody touches."""
    from restaurant.traffic import RADIUS, RobotContacts, mobile_robots
    from worlds.guests import GuestPlan, GuestWalker, route_to_seat

    spot = (-1.35, 1.4, math.pi / 2)
    _place(env, {"g1_1": spot})
    lay = env.config.layout
    wps, yaw = route_to_seat(lay, 1, 0)
    walker = GuestWalker(0, GuestPlan(0.0, math.inf, wps, yaw, (-9.0, 0.0)))
    traffic = {walker.id: walker}
    contacts = RobotContacts(env)
    drive, t = None, 0.0
    while t < 60.0 and not (walker.seated and drive is not None and drive.done):
        walker.step(env.config.control_dt, [(r, robot_pose(env, r)[:2], RADIUS[dict(env.config.robots)[r]])
                                            for r in mobile_robots(env)])
        pos, wyaw = walker.pose()
        env.data.mocap_pos[env.view.guests[0]] = pos
        env.data.mocap_quat[env.view.guests[0]] = (math.cos(wyaw / 2), 0, 0, math.sin(wyaw / 2))
        if drive is None and walker.blocked_by == "g1_1" and walker.waited_s >= 1.0:
            drive = Drive(env, "g1_1", robot_pose(env, "g1_1").copy(), traffic=traffic)
            assert drive.step_aside_for(walker.id)
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        if drive is not None:
            actions["g1_1"] = drive.act()
        env.advance(actions)
        t += env.config.control_dt
        contacts.update(t)
    assert drive is not None and walker.seated and drive.done, (t, walker.clock, drive and drive.result())
    assert contacts.guest_count == 0
    np.testing.assert_allclose(robot_pose(env, "g1_1")[:2], spot[:2], atol=0.06)



def test_a_robot_held_at_the_gap_of_one_that_holds_for_it_too_does_not_hold_for_ever(env):
    """The keep-the-gap rule toward a robot holds without counting as a wait while the other moves on; when the
    other's drive holds at this one's gap too (one_world trial 20: neither could take a step without closing on
    the other), the later one in the fleet order steps aside after ASIDE_S if it can, and a drive still held so
    after GIVE_UP_S fails with the reason (before, both held until the scheduler wrote the courier off as stalled)."""
    from restaurant.traffic import ASIDE_S, GIVE_UP_S

    def drives():  # a G1 and a courier 0.13 m apart, setting off away from each other
        _place(env, {"g1_1": (-1.0, 0.0, math.pi), "courier_1": (-0.17, 0.0, 0.0)})
        traffic: dict = {}
        return (Drive(env, "g1_1", (-2.3, 0.0, math.pi), traffic=traffic),
                Drive(env, "courier_1", (1.0, 0.0, 0.0), traffic=traffic))

    g1, courier = drives()
    steps = int(round(GIVE_UP_S / courier.dt)) + 1
    assert g1.blocker() is None and courier.blocker() is None  # the G1 moves on: the courier holds, does not give up
    for _ in range(steps):
        courier._gap_hold("g1_1")
    assert not courier.failure and courier._aside_of is None and courier._waiting == 0.0
    g1._gap_for = "courier_1"  # the G1 holds at the courier's gap too
    for k in range(steps):
        courier._gap_hold("g1_1")
        if courier._aside_of is not None or courier.failure:
            break
    # The later one steps aside once ASIDE_S has passed, to a spot off the rest of the G1's way.
    assert courier._aside_of == "g1_1" and not courier.failure and k + 1 == pytest.approx(ASIDE_S / courier.dt, abs=1)
    route = np.vstack([g1.ahead(g1.length + 1.0), g1.goal[None, :2]])
    assert np.linalg.norm(route - courier.goal[:2], axis=1).min() >= courier._reach("g1_1")
    g1, courier = drives()  # the earlier one in the fleet order does not step aside: it gives up
    courier._gap_for = "g1_1"
    for _ in range(steps):
        g1._gap_hold("courier_1")
    assert g1._aside_of is None and g1.failure == f"held at the gap to courier_1 for {GIVE_UP_S:g} s"


def test_a_robot_making_way_for_a_party_in_single_file_reaches_a_spot_and_lets_them_all_by(env):
    """One_world trials 28 and 39: g1_1, crossing the lane to table 1 (x -1.35) as a party of three walked in
    along the aisle in single file, stepped aside for the first guest to the spot nearest to it, beside the
    aisle the second guest waited in; the second guest stood in its way there, so it held, still in the first
    guest's way, and the first guest waited for it until the diners gave up. Now the spot keeps clear of where
    the other guests stand, the way to it goes round them, and a robot held on its way aside while the guest
    waits for it chooses another spot: all three sit, the robot arrives, nobody touches anybody."""
    from restaurant.traffic import RADIUS, RobotContacts, mobile_robots
    from worlds.guests import GUEST_GAP, GUEST_RADIUS, GuestPlan, GuestWalker, route_to_seat

    _place(env, {"g1_1": (-1.44, 1.22, -math.pi / 2)})
    from restaurant.experts.courier import park_guests

    park_guests(env)
    lay = env.config.layout
    walkers = []
    for g, (seat, walked) in enumerate(((0, 4.0), (1, 2.9), (2, 1.4))):  # table 1's seats; metres in from the door
        wps, yaw = route_to_seat(lay, 1, seat)
        walkers.append(GuestWalker(g, GuestPlan(0.0, math.inf, wps, yaw, (-9.0, 0.0)), clock=walked))
    traffic = {w.id: w for w in walkers}
    drive = Drive(env, "g1_1", (4.73, 1.43, math.pi / 2), traffic=traffic)  # to the pass, as in trial 28
    contacts = RobotContacts(env)
    closest, t, dt = math.inf, 0.0, env.config.control_dt
    while not (drive.done and all(w.seated for w in walkers)) and not drive.failure and t < 60.0:
        robots = [(r, robot_pose(env, r)[:2], RADIUS[dict(env.config.robots)[r]]) for r in mobile_robots(env)]
        walking = [w for w in walkers if w.walking]
        for w in walkers:
            w.step(dt, robots, walking)
            pos, wyaw = w.pose()
            env.data.mocap_pos[env.view.guests[w.index]] = pos
            env.data.mocap_quat[env.view.guests[w.index]] = (math.cos(wyaw / 2), 0, 0, math.sin(wyaw / 2))
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions["g1_1"] = drive.act()
        env.advance(actions)
        t += dt
        contacts.update(t)
        closest = min([closest] + [float(np.linalg.norm(robot_pose(env, "g1_1")[:2] - w.xy)) for w in walkers if w.walking])
    assert all(w.seated for w in walkers) and drive.done, (t, [w.clock for w in walkers], drive.result())
    assert drive.replans >= 1 and contacts.guest_count == 0
    # A guest walks by a robot standing aside at its own gap (people pass closer than robots keep from them).
    assert closest - RADIUS["g1"] - GUEST_RADIUS >= GUEST_GAP - 0.01, closest


def test_a_courier_making_way_turns_in_place_beside_the_one_it_makes_way_for(env):
    """One_world trial 45, in the dock row: courier_0 leaving dock 0 along the row and courier_1 coming down to
    dock 1 stopped 0.70 m apart (centres; 14 cm between footprints), each in the other's way. courier_1, later
    in the fleet order, steps aside to a spot 8 cm behind it, which means turning round first: its footprint is
    a disc, so turning in place closes no gap, but the gap rule read its few mm/s of residual speed as a step
    toward courier_0 and held it, and both waited until courier_1 was written off as stalled. Now it turns,
    courier_0 goes by, and both arrive apart."""
    _place(env, {"courier_0": (-4.29, -3.2, 0.13), "courier_1": (-4.24, -2.5, -1.5)})
    traffic: dict = {}
    drives = [Drive(env, "courier_0", (-2.6, -3.0, math.pi / 2), traffic=traffic),  # to dock 2's approach
              Drive(env, "courier_1", (-4.0, -3.3, math.pi / 2), traffic=traffic)]  # into dock 1
    sep = Separation(env)
    t = 0.0
    while t < 40.0 and not all(d.done or d.failure for d in drives):
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        for d in drives:
            actions[d.id] = d.act()
        env.advance(actions)
        t += env.config.control_dt
        sep.update(t)
    assert all(d.done for d in drives), [d.result() for d in drives]
    assert drives[1].replans >= 1  # it stepped aside
    assert sep.min_gap >= SAFETY_M - 0.02, sep.min_gap


def test_a_courier_come_to_its_safety_distance_from_a_seated_guest_goes_round_it(env):
    """One_world trial 32: courier_1, on its way to dock 1 along a path planned before guest_8 sat down at table
    2's north chair, braked to a stop 0.59 m from the seated guest (its safety distance, centre to centre). The
    detour planned from there slid along that distance, each step a millimetre closer, so the gap rule held it
    for good, and guest_6 later waited 60 s for it. A seated guest does not move off: the wait and gap rules
    keep only the guests' own gap (``GUEST_GAP``) from it; plans keep the safety gap. Without that the courier
    never arrives ("blocked by guest_0 for 20 s"); now it goes round, never nearer than the guests' own gap."""
    from restaurant.traffic import RADIUS
    from worlds.guests import GUEST_GAP, GUEST_RADIUS

    _place(env, {"courier_1": (-3.46, -0.39, -2.77)})
    guest = _seated_guest(env, 0, (-3.5, -0.98))
    drive = Drive(env, "courier_1", (-4.0, -3.3, math.pi / 2), traffic={guest.id: guest})
    closest = _drive_past_seated(env, drive, [guest], 40.0)
    assert drive.done, drive.result()
    assert closest - RADIUS["courier"] - GUEST_RADIUS >= GUEST_GAP, closest


def test_a_courier_setting_off_at_the_distance_it_keeps_from_a_seated_guest_is_not_held_for_good(env):
    """one_world_service trial 15 (the run of 101 at a362eca): courier_0 set off from (-0.51, -2.95), 0.3 mm outside
    the distance its rules keep from guest_6 seated at table 2's south chair; its plan, whose start the grid must
    leave free, came a few mm inside it, so the wait rule held it for good, three attempts ("blocked by guest_6 for
    20 s"). A plan made that close to a seated guest may now come ``SEATED_SLACK_M`` closer than the robot stood,
    never under ``SEATED_FLOOR_M``: it arrives, and the gap to the guest stays above that floor."""
    from restaurant.traffic import RADIUS, SEATED_FLOOR_M, SEATED_SLACK_M
    from worlds.guests import GUEST_GAP, GUEST_RADIUS

    _place(env, {"courier_0": (-0.5056, -2.952, 2.9679)})
    guest = _seated_guest(env, 6, (-0.6, -2.42))
    start = float(np.linalg.norm(robot_pose(env, "courier_0")[:2] - guest.xy)) - RADIUS["courier"] - GUEST_RADIUS
    assert GUEST_GAP <= start < GUEST_GAP + 0.001  # as in the trial: just outside what the rules keep
    drive = Drive(env, "courier_0", (-2.6, -3.0, math.pi / 2), traffic={guest.id: guest})
    closest = _drive_past_seated(env, drive, [guest], 40.0) - RADIUS["courier"] - GUEST_RADIUS
    assert drive.done, drive.result()
    assert closest >= max(SEATED_FLOOR_M, start - SEATED_SLACK_M) - 1e-9, closest


def test_a_g1_drives_to_a_work_pose_at_the_distance_it_keeps_from_a_seated_guest(env):
    """one_world_service with the canisters, trial 38: the restock cup's work pose at the tea bar's west end,
    (0.661, 2.58), stands 0.68 m from the north-east chair of table 1, just the distance the wait rule keeps from
    a seated guest there; a G1 sent to it was held 20 s short of it, three attempts ("blocked by guest_2"). A plan
    whose goal lies that close may come to ``GOAL_SLACK_M`` inside the goal's distance (never under
    ``SEATED_FLOOR_M``): it arrives, and the gap stays above that."""
    from restaurant.traffic import GOAL_SLACK_M, RADIUS, SEATED_FLOOR_M
    from worlds.guests import GUEST_GAP, GUEST_RADIUS

    _place(env, {"g1_0": (0.661, 2.18, math.pi / 2)})
    guest = _seated_guest(env, 2, (0.0, 2.42))
    goal = np.array([0.661, 2.58, math.pi / 2])
    at_goal = float(np.linalg.norm(goal[:2] - guest.xy)) - RADIUS["g1"] - GUEST_RADIUS
    assert GUEST_GAP - 0.001 <= at_goal <= GUEST_GAP + 0.001  # as in the trial
    drive = Drive(env, "g1_0", goal, traffic={guest.id: guest})
    closest = _drive_past_seated(env, drive, [guest], 30.0) - RADIUS["g1"] - GUEST_RADIUS
    assert drive.done, drive.result()
    assert closest >= max(SEATED_FLOOR_M, at_goal - GOAL_SLACK_M) - 1e-9, closest


def test_a_drives_look_ahead_is_kept_for_its_control_step_only(env):
    """``Drive.ahead`` is kept for the step's sim time and path (every drive asks for every other's within a step):
    the same points while nothing moves, new ones once the robot has moved or the drive has planned again."""
    _place(env, {"courier_0": (-2.0, 0.0, 0.0)})
    drive = Drive(env, "courier_0", (1.0, 0.0, 0.0))
    first = drive.ahead(1.0)
    np.testing.assert_array_equal(drive.ahead(1.0), first)
    np.testing.assert_array_equal(drive._ahead(1.0), first)  # what it would compute anew
    first[0] = 99.0  # a caller's copy: the kept points are not changed through it
    assert drive.ahead(1.0)[0, 0] != 99.0
    for _ in range(10):
        env.advance({**{a: env.robots[a].hold_action(env.data) for a in env.agents}, "courier_0": drive.act()})
    moved = drive.ahead(1.0)
    np.testing.assert_array_equal(moved, drive._ahead(1.0))
    assert not np.array_equal(moved[0], first[0])  # it has moved: the points start where it stands now
    drive.goal = np.array([-2.0, 2.0, 0.0])
    assert drive._plan(around_all=False)  # a new path at the same sim time
    np.testing.assert_array_equal(drive.ahead(1.0), drive._ahead(1.0))
    assert not np.array_equal(drive.ahead(1.0), moved)


def test_where_the_later_robot_has_no_spot_to_step_aside_the_earlier_one_makes_way(env):
    """Two G1s in the one-G1 lane between table 1's service end and the pass counter (one_world with a restock,
    trial 0): g1_0 leaves the table for the kitchen, g1_1 below the tea bar heads for the pass counter's north
    end (and then on to its park, as a G1 that set a cup down there does). Each is in the other's way; g1_1, the
    later in the fleet order, is boxed in by the tea bar and finds no spot off g1_0's way, and says so: g1_0
    then steps aside for it, and both arrive, never closer than the safety gap (before: both held until g1_1
    gave up, "blocked by g1_0 for 20 s")."""
    table = env.config.layout.tables[1].service_pose()
    _place(env, {"g1_0": tuple(table), "g1_1": (1.49, 2.43, 0.2)})
    sep, traffic, t = Separation(env), {}, 0.0
    kitchen = Drive(env, "g1_0", (4.74, 1.43, 0.0), traffic=traffic)
    restock = Drive(env, "g1_1", (1.58, 0.55, 0.0), traffic=traffic)
    park, stepped_aside = None, False
    while t < 120.0 and not (kitchen.done and park is not None and park.done):
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions["g1_0"] = kitchen.act()
        stepped_aside |= kitchen._aside_of == "g1_1"
        if park is None and restock.done:
            park = Drive(env, "g1_1", env.config.layout.parks[1], traffic=traffic)
        actions["g1_1"] = (park or restock).act()
        env.advance(actions)
        t += env.config.control_dt
        sep.update(t)
        assert not (kitchen.failure or restock.failure or (park is not None and park.failure)), (
            kitchen.failure, restock.failure, park and park.failure)
    assert restock.done and kitchen.done and park is not None and park.done
    assert stepped_aside
    assert sep.min_gap >= SAFETY_M - 0.005, sep.min_gap


def test_a_drive_reports_its_progress_along_its_detours(env):
    """What a drive publishes of itself (``Drive.fraction``) is the share of its own plan behind it: it never
    falls, rises whenever the robot drives on (a detour round another robot included: read as the straight
    distance to the goal it stayed flat for a whole detour, one_world trial 21), and ends at 1."""
    _place(env, {"courier_0": (-2.0, 0.0, 0.0), "g1_1": (1.0, 0.0, math.pi)})
    traffic: dict = {}
    drives = {rid: Drive(env, rid, g, traffic=traffic)
              for rid, g in {"g1_1": (-2.3, 0.0, math.pi), "courier_0": (1.0, 0.0, 0.0)}.items()}
    seen = {rid: [] for rid in drives}  # (driven distance so far [m], fraction)
    last = {rid: robot_pose(env, rid)[:2].copy() for rid in drives}
    odo = dict.fromkeys(drives, 0.0)
    for _ in range(int(60 / env.config.control_dt)):
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        for rid, d in drives.items():
            if not d.done:
                actions[rid] = d.act()
        env.advance(actions)
        for rid, d in drives.items():
            xy = robot_pose(env, rid)[:2]
            odo[rid] += float(np.linalg.norm(xy - last[rid]))
            last[rid] = xy.copy()
            seen[rid].append((odo[rid], d.fraction))
        if all(d.done for d in drives.values()):
            break
    assert all(d.done for d in drives.values()) and sum(d.replans for d in drives.values()) >= 1
    for rid, rows in seen.items():
        dist, frac = np.array(rows).T
        assert np.all(np.diff(frac) >= -1e-9), f"{rid}: its progress fell"
        assert frac[-1] == 1.0
        # Every 0.5 m driven raises it (the robot's own path share, so by about 0.5 m / path length).
        marks = np.searchsorted(dist, np.arange(0.5, dist[-1] - 0.5, 0.5))
        assert np.all(np.diff(frac[marks]) > 0.02), f"{rid}: driving on without progress"


def test_a_robot_waiting_for_one_boxed_in_by_a_guest_makes_room(env):
    """A G1 stands on the lane a guest takes to table 1 and has found no spot to step aside to (the others stand
    round it: one_world_guided trial 54); a courier waits behind it for the spot it stands on. The courier then
    drives off where the G1 stands, ROOM_M beyond the safety gap (it stood 1.2 m off, already clear of the G1's
    own way: the make-way rule alone would have left it there), so the G1 can make way, and keeps its own goal
    to come back to."""
    from restaurant.traffic import RADIUS, ROOM_M, mobile_robots
    from worlds.guests import GuestPlan, GuestWalker, route_to_seat

    g1_spot, courier_spot = (-1.35, 1.4, math.pi / 2), (-1.35, 0.2, math.pi / 2)
    _place(env, {"g1_1": g1_spot, "courier_1": courier_spot})
    wps, yaw = route_to_seat(env.config.layout, 1, 0)
    walker = GuestWalker(0, GuestPlan(0.0, math.inf, wps, yaw, (-9.0, 0.0)))
    traffic = {walker.id: walker}
    for _ in range(int(30.0 / env.config.control_dt)):  # the guest walks in until the G1 holds it up
        walker.step(env.config.control_dt, [(r, robot_pose(env, r)[:2], RADIUS[dict(env.config.robots)[r]])
                                            for r in mobile_robots(env)])
        if walker.blocked_by:
            break
    assert walker.walking and walker.blocked_by in ("g1_1", "courier_1"), walker.blocked_by
    g1 = Drive(env, "g1_1", g1_spot, traffic=traffic)
    courier = Drive(env, "courier_1", g1_spot, traffic=traffic)  # its goal: where the G1 stands
    assert not g1.boxed_for_guest()
    g1.no_aside_for, g1._waiting = walker.id, 1.0  # the G1's search for a spot off the guest's way came up empty
    assert g1.boxed_for_guest()
    assert courier.step_aside_for("g1_1")
    reach = courier._reach("g1_1")
    assert float(np.linalg.norm(courier.goal[:2] - np.array(g1_spot[:2]))) >= reach + ROOM_M
    np.testing.assert_allclose(courier._resume_goal[:2], g1_spot[:2])  # and back to its own goal after
    g1.no_aside_for = None
    assert not g1.boxed_for_guest()


def test_a_robot_held_at_the_gap_of_one_standing_aside_for_it_goes_round_it_or_gives_up(env):
    """A robot standing aside for another waits for it to come by and will not move off; its spot is clear of the
    other's path, but the other, a corner cut off that path, can still be held by the keep-the-gap rule toward it
    (one_world_service trial 82: a G1 held 33 s by a courier 0.87 m off that waited aside for it, until the scheduler
    took the courier for stalled). The held one plans round it after REPLAN_S (a detour that keeps its distance),
    and a drive still held so after GIVE_UP_S fails with the reason; toward a robot that is not aside for it the
    hold stays uncounted (the other moves on)."""
    from restaurant.traffic import GIVE_UP_S, REPLAN_S

    def drives():  # a G1 driving east, a courier 0.82 m off its way (within the safety distance of its footprint)
        _place(env, {"g1_1": (-2.0, 0.0, 0.0), "courier_1": (-1.0, 0.82, 0.0)})
        traffic: dict = {}
        g1 = Drive(env, "g1_1", (0.5, 0.0, 0.0), traffic=traffic)
        courier = Drive(env, "courier_1", (-1.0, 0.82, 0.0), traffic=traffic)
        return g1, courier

    g1, courier = drives()
    straight = np.vstack([g1.ahead(g1.length + 1.0)])
    c = robot_pose(env, "courier_1")[:2]
    assert np.linalg.norm(straight - c, axis=1).min() < g1._reach("courier_1")  # its first plan passes too close
    steps = int(round(GIVE_UP_S / g1.dt)) + 1
    for _ in range(steps):  # not aside for it: uncounted, no detour, no failure
        g1._gap_hold("courier_1")
    assert not g1.failure and g1.replans == 0
    g1, courier = drives()
    courier._aside_of, courier._resume_goal = "g1_1", np.array([-3.0, 0.82, 0.0])
    for _ in range(int(round(REPLAN_S / g1.dt))):
        g1._gap_hold("courier_1")
    assert g1.replans == 1 and not g1.failure
    detour = g1.ahead(g1.length + 1.0)
    assert np.linalg.norm(detour - c, axis=1).min() >= g1._reach("courier_1")  # round it, at its distance
    for _ in range(steps):
        g1._gap_hold("courier_1")
    assert g1.failure.startswith(f"held at the gap to courier_1, which stood aside for it, for {GIVE_UP_S:g} s")
    # Driven for real, the G1 goes round the courier standing aside and arrives, the gap kept all the way.
    g1, courier = drives()
    courier._aside_of, courier._resume_goal = "g1_1", np.array([-3.0, 0.82, 0.0])
    closest = math.inf
    for _ in range(int(round(30.0 / g1.dt))):
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions["g1_1"] = g1.act()
        env.advance(actions)
        gap = float(np.linalg.norm(robot_pose(env, "g1_1")[:2] - robot_pose(env, "courier_1")[:2]))
        closest = min(closest, gap - g1._reach("courier_1") + SAFETY_M)
        if g1.done or g1.failure:
            break
    assert g1.done and not g1.failure
    assert closest >= SAFETY_M - 0.005
