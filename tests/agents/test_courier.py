"""Tests of agents/courier: build, grid + A*, a collision-free crossing of a furnished room,
docking tolerance, and a cup that stays on its tray during a delivery run."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from worlds.scene import add_test_floor, configure_physics
from agents.courier import constants as courier_consts
from agents.courier import model as courier_model
from agents.courier.controller import (GridConfig, PathTracker, astar, build_occupancy_grid, grid_graph,
                                       plan_path, reachable, segment_clear)
from agents.courier.skills import DockSkill, GoToSkill
from agents.errors import ControlError, PlanningError
from worlds.geometry import wrap_angle

CONTROL_DT = 0.02   # [s]
ROOM = (6.0, 5.0)   # [m] interior size (x, y), centred at the origin
START = (-2.3, -1.8, 0.0)
GOAL = (2.3, 1.8, math.pi / 2)
CUP_RADIUS, CUP_HALF_HEIGHT, CUP_MASS = 0.04, 0.045, 0.25


def _room(cup_on_tray: int | None = None) -> mujoco.MjSpec:
    """A 6 m × 5 m walled room with tables, chairs (legs), a counter and a pillar."""
    spec = mujoco.MjSpec()
    configure_physics(spec)  # the restaurant's own physics options
    add_test_floor(spec, 5)
    wb = spec.worldbody
    box = mujoco.mjtGeom.mjGEOM_BOX
    hx, hy = ROOM[0] / 2, ROOM[1] / 2
    for name, pos, size in (("wall_n", (0, hy + 0.05, 0.5), (hx + 0.1, 0.05, 0.5)),
                            ("wall_s", (0, -hy - 0.05, 0.5), (hx + 0.1, 0.05, 0.5)),
                            ("wall_e", (hx + 0.05, 0, 0.5), (0.05, hy, 0.5)),
                            ("wall_w", (-hx - 0.05, 0, 0.5), (0.05, hy, 0.5))):
        wb.add_geom(name=name, type=box, pos=list(pos), size=list(size))
    # Two tables as bodies (top + four thin legs), welded to the world.
    for k, (tx, ty) in enumerate(((-0.9, -0.2), (1.0, 0.6))):
        table = wb.add_body(name=f"table_{k}", pos=[tx, ty, 0], quat=[math.cos(0.2), 0, 0, math.sin(0.2)])
        table.add_geom(type=box, pos=[0, 0, 0.74], size=[0.45, 0.45, 0.02])
        for sx in (-1, 1):
            for sy in (-1, 1):
                table.add_geom(type=box, pos=[sx * 0.4, sy * 0.4, 0.36], size=[0.02, 0.02, 0.36])
        # A chair: seat on legs beside the table.
        table.add_geom(type=box, pos=[0.75, 0, 0.45], size=[0.2, 0.2, 0.02])
        table.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0.75, 0, 0.22], size=[0.03, 0.22, 0])
    wb.add_geom(name="counter", type=box, pos=[0.2, -2.1, 0.45], size=[1.2, 0.3, 0.45])
    wb.add_geom(name="pillar", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[-0.2, 1.5, 1.0],
                size=[0.15, 1.0, 0])
    wb.add_geom(name="lamp", type=box, pos=[2.0, -0.8, 2.4], size=[0.3, 0.3, 0.05])  # overhead
    frame = wb.add_frame(pos=[START[0], START[1], 0])
    frame.attach_body(courier_model.build().body(courier_consts.ROOT_BODY), prefix="c0/")
    if cup_on_tray is not None:
        top = courier_consts.TRAY_HEIGHTS[cup_on_tray]
        cup = wb.add_body(name="cup", pos=[START[0] + courier_consts.TRAY_CENTRE_X, START[1], top + CUP_HALF_HEIGHT])
        cup.add_freejoint()
        cup.add_geom(name="cup_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                     size=[CUP_RADIUS, CUP_HALF_HEIGHT, 0], mass=CUP_MASS,
                     friction=[0.6, 0.01, 0.001], condim=4)
    return spec


def _courier_static_contacts(model, data, courier_geoms: set[int]) -> list[tuple[str, str]]:
    hits = []
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        for a, b in ((g1, g2), (g2, g1)):
            if a in courier_geoms and model.body_weldid[model.geom_bodyid[b]] == 0:
                hits.append((model.geom(a).name, model.geom(b).name))
    return hits


def _run(model, data, robot, skill, max_time: float, courier_geoms=None, on_step=None) -> float:
    """Run a skill until done; returns the sim time used [s]. Asserts no warnings/contacts."""
    n_sub = int(round(CONTROL_DT / model.opt.timestep))
    t = 0.0
    while not skill.done and t < max_time:
        robot.apply(data, skill.step(robot.observe(data)))
        for _ in range(n_sub):
            mujoco.mj_step(model, data)
            if courier_geoms is not None:
                hits = _courier_static_contacts(model, data, courier_geoms)
                assert not hits, f"courier touched furniture at t={t:.2f} s: {hits[:3]}"
        if on_step is not None:
            on_step(t)
        t += CONTROL_DT
    assert data.warning.number.sum() == 0
    return t


def test_build_alone_and_random_control_zero_warnings() -> None:
    spec = courier_model.build()
    assert spec.compiler.degree is False
    assert [b.name for b in spec.worldbody.bodies] == [courier_consts.ROOT_BODY]
    model = courier_model.standalone_scene().compile()
    data = mujoco.MjData(model)
    robot = courier_model.CourierRobot(model)
    assert 30.0 < model.body(courier_consts.ROOT_BODY).mass[0] < 70.0
    rng = np.random.default_rng(0)
    for _ in range(20):  # 2 s, a new random command every 0.1 s
        robot.apply(data, rng.uniform(robot.action_space.low, robot.action_space.high))
        for _ in range(50):
            mujoco.mj_step(model, data)
    assert data.warning.number.sum() == 0
    assert np.all(np.isfinite(data.qpos))


def test_grid_never_misses_a_geom_thinner_than_a_cell() -> None:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.013, 0.027, 0.4],
                            size=[0.008, 0.008, 0.4])   # a 1.6 cm pole, off the cell centres
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grid = build_occupancy_grid(model, data, GridConfig(resolution=0.05), bounds=(-1, -1, 1, 1))
    assert grid.clearance_at((0.013, 0.027)) == 0.0
    # Clearance never overestimates the true distance to the pole's footprint.
    for x in np.linspace(-0.8, 0.8, 9):
        true = max(np.hypot(max(abs(x - 0.013) - 0.008, 0), max(abs(0.5 - 0.027) - 0.008, 0)), 0)
        assert grid.clearance_at((x, 0.5)) <= true + 0.05


def test_footprint_radius_covers_every_geom() -> None:
    model = courier_model.build().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for g in range(model.ngeom):
        if not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        size = model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            pts = data.geom_xpos[g] + (signs * size) @ data.geom_xmat[g].reshape(3, 3).T
            r = np.max(np.linalg.norm(pts[:, :2], axis=1))
        else:  # upright cylinder (radius size[0]) or ellipsoid (semi-axes size[:2])
            ax = size[:2] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_ELLIPSOID else size[[0, 0]]
            phi = np.linspace(0, 2 * np.pi, 73)
            pts = data.geom_xpos[g][:2] + np.stack([ax[0] * np.cos(phi), ax[1] * np.sin(phi)], 1)
            r = np.max(np.linalg.norm(pts, axis=1))
        assert r <= courier_consts.FOOTPRINT_RADIUS + 1e-6, (model.geom(g).name, r)


def test_adapter_is_non_holonomic_and_observations_fresh() -> None:
    model = _room().compile()
    data = mujoco.MjData(model)
    robot = courier_model.CourierRobot(model, "c0/")
    robot.set_pose(data, 0.0, -1.0, 0.7)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(robot.pose(data), [0.0, -1.0, 0.7], atol=1e-9)
    for _ in range(500):
        robot.apply(data, np.array([0.4, 0.0]))
        mujoco.mj_step(model, data)
    v, w = robot.velocity(data)
    assert abs(v - 0.4) < 0.01 and abs(w) < 1e-3
    moved = robot.pose(data)[:2] - np.array([0.0, -1.0])
    assert abs(math.atan2(moved[1], moved[0]) - 0.7) < 0.01   # straight along the heading
    assert abs(robot.pose(data)[2] - 0.7) < 0.01
    obs = robot.observe(data)
    assert robot.observation_space.contains(obs)
    obs["pose"][:] = 0.0
    assert robot.observe(data)["pose"][1] != 0.0
    with pytest.raises(ControlError, match=r"courier action must have shape \(2,\), got \(3,\)"):
        robot.apply(data, np.zeros(3))


def test_grid_marks_furniture_and_ignores_overhead_and_floor() -> None:
    model = _room().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grid = build_occupancy_grid(model, data)
    blocked = grid.blocked()
    assert blocked[grid.to_cell((-0.2, 1.5))]           # pillar
    assert blocked[grid.to_cell((0.2, -2.1))]           # counter
    # The overhead lamp at (2.0, -0.8, 2.4) does not block; the pillar's surroundings are tight.
    assert grid.clearance_at((2.0, -0.8)) > courier_consts.FOOTPRINT_RADIUS
    assert grid.clearance_at((-0.2, 1.5 + 0.15 + 0.1)) < 0.15
    assert not segment_clear(grid, (-1.5, 1.5), (1.5, 1.5), courier_consts.FOOTPRINT_RADIUS)  # through the pillar
    with_robot = grid.with_circles(np.array([[2.0, -0.8]]), np.array([0.3]))
    assert with_robot.blocked()[grid.to_cell((2.0, -0.8))]
    with pytest.raises(PlanningError, match="is outside the grid"):
        plan_path(grid, (-2.0, -1.5), (9.0, 0.0))
    with pytest.raises(PlanningError, match="is blocked"):
        plan_path(grid, (-2.0, -1.5), (-0.2, 1.5))


def test_search_graph_is_the_free_lattice_shared_with_added_robots() -> None:
    """networkx A* on the free cells' 8-connected lattice; another robot hides cells, not the graph."""
    model = _room().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grid = build_occupancy_grid(model, data)
    graph = grid_graph(grid)
    free = ~grid.blocked()
    assert graph.number_of_nodes() <= int(free.sum()) and all(free[n] for n in graph.nodes)
    for (r, c), (r2, c2), step in graph.edges(data="step"):
        assert max(abs(r - r2), abs(c - c2)) == 1 and step == pytest.approx(np.hypot(r - r2, c - c2))
        if r != r2 and c != c2:  # a diagonal never cuts the corner of a blocked cell
            assert free[r, c2] and free[r2, c]
    straight = astar(grid, START[:2], GOAL[:2])
    robot_xy = straight[len(straight) // 2]  # another robot stands in the middle of the free path
    with_robot = grid.with_circles(np.array([robot_xy]), np.array([0.3]))
    assert grid_graph(with_robot) is graph  # no rebuild for a grid with other robots on it
    around = astar(with_robot, START[:2], GOAL[:2])
    blocked = with_robot.blocked()
    assert not any(blocked[with_robot.to_cell(p)] for p in around[1:-1])
    assert min(np.hypot(*(around - robot_xy).T)) > 0.3 + courier_consts.FOOTPRINT_RADIUS - with_robot.resolution
    walled = grid.with_circles(np.array([GOAL[:2]]), np.array([1.0]))  # the goal buried inside another robot
    with pytest.raises(PlanningError, match="is blocked"):
        astar(walled, START[:2], GOAL[:2])


def test_reachable_cells_are_those_a_path_reaches() -> None:
    """``reachable``: the free cells connected to the start's; ringed in by another robot, nothing beyond it."""
    model = _room().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grid = build_occupancy_grid(model, data)
    ok = reachable(grid, START[:2])
    assert ok[grid.to_cell(GOAL[:2])] and not ok[grid.to_cell((-0.2, 1.5))]  # the goal yes, inside the pillar no
    assert not (ok & grid.blocked()).any()
    plan_path(grid, START[:2], GOAL[:2])
    centre = np.asarray(START[:2], float)
    ring = grid.with_circles(centre + 0.8 * np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 60)]),
                             np.full(60, 0.1))  # a fence of discs round the start
    fenced = reachable(ring, START[:2])
    assert fenced[ring.to_cell(START[:2])] and not fenced[ring.to_cell(GOAL[:2])]
    with pytest.raises(PlanningError):
        plan_path(ring, START[:2], GOAL[:2])
    assert not reachable(grid, (9.0, 0.0)).any()  # off the grid


def test_path_is_collision_free_on_the_grid() -> None:
    model = _room().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grid = build_occupancy_grid(model, data)
    path = plan_path(grid, START[:2], GOAL[:2])
    assert len(path) >= 2
    for a, b in zip(path[:-1], path[1:]):
        assert segment_clear(grid, a, b, courier_consts.FOOTPRINT_RADIUS)


def test_go_to_across_the_room_without_touching_furniture() -> None:
    model = _room().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = courier_model.CourierRobot(model, "c0/")
    grid = build_occupancy_grid(model, data)
    skill = GoToSkill(GOAL, grid, CONTROL_DT)
    t = _run(model, data, robot, skill, 40.0, courier_geoms=set(robot.geom_ids.tolist()))
    assert skill.done, f"goal not reached in {t:.1f} s"
    pose = robot.pose(data)
    assert np.linalg.norm(pose[:2] - np.array(GOAL[:2])) < 0.06
    assert abs(wrap_angle(pose[2] - GOAL[2])) < 0.06


def test_dock_within_tolerance() -> None:
    model = _room().compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = courier_model.CourierRobot(model, "c0/")
    grid = build_occupancy_grid(model, data)
    # Dock facing the counter's front face, 5 cm closer than the planner's margin allows.
    dock = (0.5, -2.1 + 0.3 + courier_consts.FOOTPRINT_RADIUS + 0.08, -math.pi / 2)
    skill = DockSkill(dock, grid, CONTROL_DT)
    _run(model, data, robot, skill, 40.0, courier_geoms=set(robot.geom_ids.tolist()))
    assert skill.done
    pose = robot.pose(data)
    assert np.linalg.norm(pose[:2] - np.array(dock[:2])) < 0.02
    assert abs(wrap_angle(pose[2] - dock[2])) < 0.03


@pytest.mark.parametrize("tray", [0, 2])
def test_cup_stays_on_tray_during_delivery(tray: int) -> None:
    model = _room(cup_on_tray=tray).compile()
    data = mujoco.MjData(model)
    robot = courier_model.CourierRobot(model, "c0/")
    for _ in range(100):   # let the cup settle
        mujoco.mj_step(model, data)
    grid = build_occupancy_grid(model, data)
    skill = GoToSkill(GOAL, grid, CONTROL_DT)
    cup = model.body("cup").id
    site = robot.tray_site_ids[tray]

    def check(t: float) -> None:
        rel = data.xpos[cup] - data.site_xpos[site]
        local = data.site_xmat[site].reshape(3, 3).T @ rel
        assert (abs(local[0]) < courier_consts.TRAY_HALF[0]
                and abs(local[1]) < courier_consts.TRAY_HALF[1]), f"cup off tray at {t:.2f} s"
        assert abs(local[2] - CUP_HALF_HEIGHT) < 0.01, f"cup lifted or tipped at {t:.2f} s"

    _run(model, data, robot, skill, 40.0, on_step=check)
    assert skill.done
    assert data.xmat[cup].reshape(3, 3)[2, 2] > math.cos(math.radians(5))


def test_tracker_validation() -> None:
    with pytest.raises(ControlError, match=r"path must have shape \(N, 2\) with N >= 1, got \(3,\)"):
        PathTracker(np.zeros(3), CONTROL_DT)
    with pytest.raises(ValueError, match="GridConfig.resolution must be > 0, got 0.0"):
        GridConfig(resolution=0.0)


def _restaurant():
    """The restaurant from ``worlds.scene`` with two couriers on the first two docks."""
    scene = pytest.importorskip("worlds.scene")
    from worlds import layout as world_layout
    lay = world_layout.default_layout()
    mounts = tuple(scene.RobotMount(f"courier_{i}", courier_model.build(), courier_consts.ROOT_BODY, (x, y, 0.0), yaw)
                   for i, (x, y, yaw) in enumerate(lay.docks[:2]))
    spec, _ = scene.build_restaurant(lay, 0, mounts, n_guests=0)
    return lay, spec.compile()


@pytest.mark.timeout(60)
def test_courier_in_restaurant_dock_to_pass_counter() -> None:
    """Full scene: the courier leaves its dock and reaches the pass counter without contact."""
    lay, model = _restaurant()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = courier_model.CourierRobot(model, "courier_0/")
    other = courier_model.CourierRobot(model, "courier_1/")
    grid = build_occupancy_grid(model, data).with_circles(
        other.pose(data)[None, :2], np.array([courier_consts.FOOTPRINT_RADIUS]))
    goal = lay.counter("pass_counter").approach_point()
    skill = GoToSkill(goal, grid, CONTROL_DT)
    t = _run(model, data, robot, skill, 40.0, courier_geoms=set(robot.geom_ids.tolist()))
    assert skill.done, f"not at the pass counter after {t:.1f} s"
    assert np.linalg.norm(robot.pose(data)[:2] - np.array(goal[:2])) < 0.06
