"""The restaurant scene: compiles, runs under pseudo-random control with zero warnings, is seeded, reads as a plan."""

import math

import mujoco
import numpy as np
import pytest

from worlds import constants as world_consts
from worlds.guests import GuestPlan, route_to_seat
from worlds.layout import LAYOUTS, CounterSpec, Layout, LayoutError, TableSpec, default_layout, layout_by_name
from worlds.scene import build_restaurant, sample_placements
from worlds.view import SceneView


def _compiled(seed=0):
    spec, manifest = build_restaurant(default_layout(), seed)
    m = spec.compile()
    return m, mujoco.MjData(m), manifest


def test_floor_plan_has_every_station_and_prop_kind():
    m, d, manifest = _compiled()
    lay = default_layout()
    view = SceneView(m, lay, manifest)
    assert len(lay.tables) >= 4 and len(view.seats) >= 16
    assert set(view.station_tops) == set(world_consts.COUNTER_STATIONS)
    assert len(view.docks) >= 2
    kinds = {p.kind for p in view.props.values()}
    assert set(world_consts.PROP_KINDS) <= kinds
    assert len(view.props_of(world_consts.STEAMER)) == 4 and sum("/lid" in n for n in view.props) == 4
    # Realistic masses [kg]
    assert 0.2 < m.body_subtreemass[m.body(view.props_of(world_consts.CUP)[0].name).id] < 0.3
    assert 0.4 < m.body_subtreemass[m.body(view.props_of(world_consts.BOTTLE)[0].name).id] < 0.6


def test_two_seconds_of_physics_with_zero_warnings_and_props_at_rest():
    m, d, manifest = _compiled()
    view = SceneView(m, default_layout(), manifest)
    mujoco.mj_forward(m, d)
    p0 = view.prop_positions(d)
    mujoco.mj_step(m, d, nstep=1000)
    assert [d.warning[i].number for i in range(len(d.warning))] == [0] * len(d.warning)
    moved = np.linalg.norm(view.prop_positions(d) - p0, axis=1)
    assert moved.max() < 0.01, "props must rest where they were placed, not fall or slide"


def test_overview_camera_renders_the_scene():
    m, d, manifest = _compiled()
    mujoco.mj_forward(m, d)
    r = mujoco.Renderer(m, 120, 160)
    r.update_scene(d, camera=world_consts.OVERVIEW_CAMERA)
    img = r.render()
    assert img.std() > 20, "overview must show a scene, not a flat colour"
    r.close()


def test_placement_is_seeded_and_never_overlaps():
    lay = default_layout()
    a = sample_placements(lay, np.random.default_rng(1))
    b = sample_placements(lay, np.random.default_rng(1))
    c = sample_placements(lay, np.random.default_rng(2))
    assert a == b and a != c
    by_surface = {}
    for p in a:
        by_surface.setdefault(p.surface, []).append(p)
    from worlds.props import SPECS
    for items in by_surface.values():
        for i, p in enumerate(items):
            for q in items[i + 1:]:
                assert math.dist(p.pos[:2], q.pos[:2]) >= SPECS[p.kind].radius + SPECS[q.kind].radius


@pytest.mark.parametrize("make, message", [
    (lambda: TableSpec(0, 0, height=2.0), "table height must be in [0.5, 1.1] m, got 2.0"),
    (lambda: CounterSpec("bar", 0, 0, 0.5, 0.5), "unknown station 'bar'; expected one of"),
    (lambda: Layout(tables=()), "layout needs 3 to 16 dining tables (the scene's table props stand on tables 0-2), got 0"),
    (lambda: Layout(tables=(TableSpec(5.8, 0.0),) * 3), "table at (5.8, 0.0) does not fit in the room with its chairs"),
    (lambda: Layout(tables=(TableSpec(-3.2, 1.7), TableSpec(-2.8, 1.7), TableSpec(-0.3, -1.7))),
     "table_0 overlaps table_1"),
    (lambda: Layout(counters=default_layout().counters[1:]), "layout lacks the counter station(s) pass_counter"),
    (lambda: Layout(arm_mounts=default_layout().arm_mounts[::-1]),
     "arm_mounts must be on kitchen_0, then tea_bar in that order (the station tasks' counters), got tea_bar, kitchen_0"),
    (lambda: Layout(docks=()), "layout needs at least one charging dock"),
    (lambda: Layout(docks=((5.9, 0.0, 0.0),)), "dock 0 (5.90, 0.00) lies outside the room or against a wall"),
    (lambda: Layout(docks=((2.3, 0.3, 0.0),)), "dock 0 (2.30, 0.30) is within 0.3 m of pass_counter"),
    (lambda: Layout(partitions=((-3.2, 1.7, 0.1, 0.1),)), "table_0 overlaps partition 0"),
    (lambda: Layout(dining_area=(1.0, 0.0, 0.0, 1.0)), "dining_area (1.0, 0.0, 0.0, 1.0) must be a non-empty box"),
    (lambda: layout_by_name("attic"), "unknown layout 'attic' (shipped: default, north_kitchen)"),
])
def test_bad_layouts_are_rejected(make, message):
    with pytest.raises(LayoutError) as err:
        make()
    assert str(err.value).startswith(message)


def test_guest_walks_in_sits_and_leaves():
    lay = default_layout()
    wps, yaw = route_to_seat(lay, 1, 2)
    plan = GuestPlan(t_arrive=5.0, t_leave=60.0, waypoints=wps, seat_yaw=yaw, park=(-9.0, 0.0))
    assert np.allclose(plan.pose_at(0.0)[0][:2], (-9.0, 0.0))
    seated, _ = plan.pose_at(30.0)
    assert np.allclose(seated[:2], wps[-1]) and seated[2] < 0
    mid, _ = plan.pose_at(5.0 + plan.walk_time / 2)
    assert -lay.half_length < mid[0] < lay.half_length
    assert np.allclose(plan.pose_at(plan.t_gone + 1)[0][:2], (-9.0, 0.0))
    with pytest.raises(LayoutError, match="before being seated"):
        GuestPlan(t_arrive=5.0, t_leave=6.0, waypoints=wps, seat_yaw=yaw, park=(-9.0, 0.0))


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_shipped_layouts_build_with_their_walls_and_stations(name):
    """Each shipped plan compiles; its interior walls, counters and table sites stand where the plan
    says (the scene reads the plan, nothing of the default is hard-wired)."""
    import mujoco

    lay = layout_by_name(name)
    spec, manifest = build_restaurant(lay, seed=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    walls = [model.geom(i) for i in range(model.ngeom) if model.geom(i).name.startswith("wall_kitchen")]
    assert len(walls) == len(lay.partitions)
    for g, (x, y, hx, hy) in zip(walls, lay.partitions):
        assert np.allclose(data.geom_xpos[g.id][:2], (x, y)) and np.allclose(g.size[:2], (hx, hy))
    for c in lay.counters:
        assert np.allclose(data.site(world_consts.station_site(c.name)).xpos, (c.x, c.y, c.height))
    assert len([b for b in manifest.props if b.startswith("table_")]) == len(lay.tables)


def test_the_teapot_faces_the_robot_at_any_tea_bar():
    """The teapot's spout points away from the robot that works the tea bar, its handle to the robot's
    right, whichever way the bar faces (the default bar is worked from the south)."""
    from dataclasses import replace

    lay = default_layout()
    east = replace(lay.counter("tea_bar"), x=5.45, y=1.1, half_x=0.35, half_y=0.9, approach_yaw=math.pi)
    turned = replace(lay, counters=tuple(east if c.name == "tea_bar" else c for c in lay.counters),
                     arm_mounts=((lay.arm_mounts[0]),))
    for plan in (lay, turned):
        c = plan.counter("tea_bar")
        pot = next(p for p in sample_placements(plan, np.random.default_rng(3)) if p.kind == "teapot")
        robot_facing = c.approach_yaw + math.pi  # the robot faces the counter
        spout = np.array([math.cos(pot.yaw), math.sin(pot.yaw)])
        assert spout @ np.array([math.cos(robot_facing), math.sin(robot_facing)]) > math.cos(0.41)


def test_a_walking_guest_waits_for_a_robot_in_its_way_then_sits_and_leaves_when_told():
    """GuestWalker: the plan's walk on the guest's own clock, which stops while a robot's footprint would
    come within GUEST_GAP on its way ahead (not for one it walks away from); seated for good until ``leave``."""
    import math

    from worlds.guests import GUEST_GAP, GUEST_RADIUS, GuestWalker

    lay = default_layout()
    wps, yaw = route_to_seat(lay, 0, 0)
    w = GuestWalker(0, GuestPlan(0.0, math.inf, wps, yaw, (-9.0, 0.0)))
    dt = 0.05
    for _ in range(20):  # 1 s in: on the aisle (x about -5.2), heading +x
        w.step(dt, [])
    x0 = w.xy.copy()
    robot = ("g1_0", x0 + (GUEST_RADIUS + 0.4 + GUEST_GAP - 0.05, 0.0), 0.4)  # just ahead on its way
    for _ in range(20):
        w.step(dt, [robot])
    assert np.allclose(w.xy, x0) and w.blocked_by == "g1_0" and w.waited_s == pytest.approx(1.0)
    behind = ("g1_0", x0 - (GUEST_RADIUS + 0.4 + GUEST_GAP - 0.05, 0.0), 0.4)  # close, but behind it
    w.step(dt, [behind])
    assert w.xy[0] > x0[0] and w.waited_s == 0.0
    for _ in range(400):
        w.step(dt, [])
    assert w.seated and not w.walking and np.allclose(w.xy, wps[-1])
    w.leave()
    for _ in range(400):
        w.step(dt, [])
    assert w.gone and np.allclose(w.xy, (-9.0, 0.0))


def test_two_guests_crossing_each_in_the_others_way_do_not_wait_for_each_other_for_good():
    """Two walking guests whose ways cross at an acute angle, each within the other's way ahead (one_world_service
    with the canisters, trial 79: one leaving, one walking in, each "waited 60 s" for the other): a guest does not
    wait for one that waits for it, so the later one in the step order walks on, then the other; both get on."""
    import math

    from worlds.guests import GuestWalker

    a = GuestWalker(0, GuestPlan(0.0, math.inf, ((0.0, 0.0), (3.0, 0.0)), 0.0, (-9.0, 0.0)))
    b = GuestWalker(1, GuestPlan(0.0, math.inf, ((0.2, -0.2), (0.2 + 3 * math.cos(1.22), -0.2 + 3 * math.sin(1.22))),
                                 0.0, (-9.0, 0.0)))
    dt = 0.05
    a.step(dt, [], [a, b])
    b.step(dt, [], [a, b])
    assert a.blocked_by == b.id and b.blocked_by == ""  # a waits for b; b, seeing that, walks on
    for _ in range(60):  # 3 s
        a.step(dt, [], [a, b])
        b.step(dt, [], [a, b])
    assert a.clock > 1.5 and b.clock > 2.5, (a.clock, b.clock)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_the_guests_lanes_keep_clear_of_every_dock_and_park(name):
    """A one-world trial's guests walk to their chairs (restaurant.diners.seat_route) clear of the couriers on
    their docks and the G1s at their parks, by the gap a guest keeps: none would wait for a robot at rest."""
    from agents.courier import constants as courier_consts
    from agents.g1 import constants as g1_consts
    from restaurant.diners import _polyline_distance, seat_route
    from worlds.guests import GUEST_GAP, GUEST_RADIUS

    lay = layout_by_name(name)
    spots = [(d[:2], courier_consts.FOOTPRINT_RADIUS) for d in lay.docks] + [(p[:2], g1_consts.ROBOT_RADIUS)
                                                                             for p in lay.parks]
    for i, t in enumerate(lay.tables):
        for s in range(t.seats):
            route = np.asarray(seat_route(lay, i, s)[0])
            for c, r in spots:
                assert _polyline_distance(np.asarray(c), route) >= r + GUEST_RADIUS + GUEST_GAP, (i, s, c)
