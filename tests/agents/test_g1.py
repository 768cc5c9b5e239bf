"""G1: builds alone and in the scene; arm IK reaches targets in physics; both grippers hold cups while the base moves."""

import math

import mujoco
import numpy as np
import pytest

from agents.g1 import constants as g1_consts
from agents.g1 import controller as g1_control
from agents.g1 import model as g1_model
from worlds import props
from worlds.geometry import yaw_matrix

DT = 0.05
PREFIX = "g1/"


def _scene_with_cups(cup_xy):
    spec = g1_model.standalone_scene()
    table = spec.worldbody.add_body(name="table", pos=[0.65, 0, 0])
    table.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.2, 0.4, 0.375], pos=[0, 0, 0.375], rgba=[0.5, 0.3, 0.2, 1])
    for i, (x, y) in enumerate(cup_xy):
        props.add_cup(spec.worldbody, f"cup_{i}", (x, y, 0.7505))
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10
    m = spec.compile()
    return m, mujoco.MjData(m)


def _run(m, d, robot, action, seconds):
    n = int(round(DT / m.opt.timestep))
    for _ in range(int(round(seconds / DT))):
        robot.apply(d, action)
        mujoco.mj_step(m, d, nstep=n)
    assert all(d.warning[i].number == 0 for i in range(len(d.warning)))


def _follow(m, d, robot, action, side, q_goal, seconds):
    q0 = robot.arm_qpos(d, side)
    for q in g1_control.interpolate_joints(q0, q_goal, seconds, DT):
        action[g1_model.ACTION_ARM[side]] = q
        _run(m, d, robot, action, DT)


def test_builds_alone_with_expected_structure():
    m = g1_model.build().compile()
    assert m.nu == 3 + 1 + 2 * (g1_consts.ARM_DOF + 2)  # base, waist lift, arms and fingers
    for side in g1_consts.SIDES:
        lo, hi = m.jnt_range[[m.joint(n).id for n in g1_consts.arm_joints(side)]].T
        np.testing.assert_allclose(np.c_[lo, hi], g1_consts.ARM_RANGES)  # radians, not degrees
    assert m.ncam == 3


def test_random_control_two_seconds_zero_warnings():
    m = g1_model.standalone_scene().compile()
    d = mujoco.MjData(m)
    robot = g1_model.G1Robot(m, PREFIX)
    robot.home(m, d, (0, 0, 0))
    rng = np.random.default_rng(0)
    robot.action_space.seed(0)
    for _ in range(int(2.0 / DT)):
        robot.apply(d, robot.action_space.sample())
        mujoco.mj_step(m, d, nstep=int(DT / m.opt.timestep))
    assert [d.warning[i].number for i in range(len(d.warning))] == [0] * len(d.warning)
    assert np.all(np.isfinite(d.qpos))


@pytest.mark.parametrize("side", g1_consts.SIDES)
def test_ik_without_a_rotation_solves_for_position_only(side):
    """rot=None leaves the hand's orientation free (it used to be replaced by the level hand)."""
    ik = g1_control.ArmIK(side)
    rng = np.random.default_rng(3)
    lo, hi = np.array(g1_consts.ARM_RANGES).T
    for _ in range(4):
        q_sample = np.clip(np.array(g1_consts.ARM_HOME) + rng.uniform(-0.6, 0.6, 7), lo, hi)
        p, r = ik.fk(q_sample)
        tilt = float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))
        assert tilt > 10.0  # this hand is far from level
        free = ik.solve(p, None, q_sample)  # started where the position already holds: nothing to do
        assert free.converged and free.position_error < ik.config.position_tolerance
        np.testing.assert_allclose(free.q, q_sample, atol=1e-9)
        np.testing.assert_allclose(ik.fk(free.q)[1], r, atol=1e-9)
        level = ik.solve(p, g1_control.LEVEL, q_sample)  # the level hand is asked for only when named
        assert level.orientation_error < free.orientation_error
        assert np.abs(level.q - q_sample).max() > 0.05


@pytest.mark.parametrize("side", g1_consts.SIDES)
def test_ik_reaches_sampled_targets_within_1cm_in_physics(side):
    m = g1_model.standalone_scene().compile()
    d = mujoco.MjData(m)
    robot = g1_model.G1Robot(m, PREFIX)
    robot.home(m, d, (0.3, -0.2, 0.4))
    ik = g1_control.ArmIK(side)
    rng = np.random.default_rng(1 if side == "left" else 2)
    lo, hi = np.array(g1_consts.ARM_RANGES).T
    action = robot.hold_action(d)
    errors = []
    for _ in range(6):
        # Reachable by construction: the FK of a joint sample near the working posture.
        q_sample = np.clip(np.array(g1_consts.ARM_HOME) + rng.uniform(-0.6, 0.6, 7), lo, hi)
        p_base, r_base = ik.fk(q_sample)
        base = robot.base_pose(d)
        target_world = g1_control.base_to_world(base, p_base)
        p, r = g1_control.world_to_base(base, target_world, yaw_matrix(base[2]) @ r_base)
        sol = ik.solve(p, r, robot.arm_qpos(d, side))
        assert sol.converged, sol
        _follow(m, d, robot, action, side, sol.q, 1.0)
        _run(m, d, robot, action, 0.5)
        errors.append(np.linalg.norm(d.site_xpos[robot.grippers[side].tcp_site_id] - target_world))
    assert max(errors) < 0.01, errors


def test_both_grippers_grasp_and_hold_cups_while_base_moves():
    cups = [(0.60, 0.17), (0.60, -0.17)]
    m, d = _scene_with_cups(cups)
    robot = g1_model.G1Robot(m, PREFIX)
    robot.home(m, d, (0, 0, 0))
    mujoco.mj_forward(m, d)
    action = robot.hold_action(d)
    iks = {s: g1_control.ArmIK(s) for s in g1_consts.SIDES}
    # Approach along +x, fingers closing along y: palm (x, y, z) = world (-z, y, x).
    grasp_rot = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=float)
    z_grasp = 0.75 + 0.05
    plan = []
    for side, (cx, cy) in zip(g1_consts.SIDES, cups):
        pre = iks[side].solve(np.array([cx - 0.12, cy, z_grasp]), grasp_rot, robot.arm_qpos(d, side))
        at = iks[side].solve(np.array([cx, cy, z_grasp]), grasp_rot, pre.q)
        up = iks[side].solve(np.array([cx, cy, z_grasp + 0.12]), grasp_rot, at.q)
        assert pre.converged and at.converged and up.converged
        plan.append((side, pre.q, at.q, up.q))
    for side, pre, _, _ in plan:
        _follow(m, d, robot, action, side, pre, 1.0)
    for side, _, at, _ in plan:
        _follow(m, d, robot, action, side, at, 1.0)
    for side in g1_consts.SIDES:
        action[g1_model.ACTION_GRIPPER[side]] = 0.0
    _run(m, d, robot, action, 0.8)
    for side, _, _, up in plan:
        _follow(m, d, robot, action, side, up, 1.0)
    cup_ids = [m.body(f"cup_{i}").id for i in range(2)]
    z_lifted = [d.xpos[c][2] for c in cup_ids]
    assert min(z_lifted) > 0.75 + 0.08, z_lifted

    def in_hand(side, cid):  # cup position in the TCP frame [m]
        sid = robot.grippers[side].tcp_site_id
        return d.site_xmat[sid].reshape(3, 3).T @ (d.xpos[cid] - d.site_xpos[sid])

    held = [in_hand(s, c) for s, c in zip(g1_consts.SIDES, cup_ids)]
    # Drive the base 0.6 m sideways and turn 0.5 rad with both cups in hand.
    base = g1_control.BaseController()
    goal = np.array([-0.6, 0.4, 0.5])
    target = robot.base_pose(d)
    for _ in range(int(3.0 / DT)):
        target = base.step(target, goal, DT)
        action[g1_model.ACTION_BASE] = target
        _run(m, d, robot, action, DT)
    _run(m, d, robot, action, 1.0)
    assert np.linalg.norm(robot.base_pose(d)[:2] - goal[:2]) < 0.03
    for side, cid, before in zip(g1_consts.SIDES, cup_ids, held):
        assert d.xpos[cid][2] > 0.75 + 0.08, f"{side} cup dropped"
        slip = np.linalg.norm(in_hand(side, cid) - before)
        assert slip < 0.01, f"{side} cup slipped {slip:.3f} m in the hand"


def test_g1_in_the_restaurant_reaches_a_target_within_1cm():
    from restaurant.env import EnvConfig, RestaurantEnv

    env = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=30.0))
    env.reset(seed=0)
    robot = env.robots["g1_1"]
    assert isinstance(robot, g1_model.G1Robot)
    ik = g1_control.ArmIK("right")
    # Above the pass counter top (0.9 m) in front of g1_1: nothing in the way.
    q_goal_sample = np.array(g1_consts.ARM_HOME) + np.array([-0.3, -0.2, 0.1, -0.2, 0.2, -0.2, 0.0])
    p_base, r_base = ik.fk(q_goal_sample)
    base = robot.base_pose(env.data)
    target = g1_control.base_to_world(base, p_base)
    sol = ik.solve(*g1_control.world_to_base(base, target, yaw_matrix(base[2]) @ r_base), robot.arm_qpos(env.data, "right"))
    assert sol.converged
    action = robot.hold_action(env.data)
    hold = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents if a.startswith("courier")}
    for q in g1_control.interpolate_joints(robot.arm_qpos(env.data, "right"), sol.q, 1.0, env.config.control_dt):
        action[g1_model.ACTION_ARM["right"]] = q
        env.step({"g1_1": action, **hold})
    for _ in range(10):
        env.step({"g1_1": action, **hold})
    assert env.failure is None
    err = np.linalg.norm(env.data.site_xpos[robot.grippers["right"].tcp_site_id] - target)
    assert err < 0.01, err
    env.close()
