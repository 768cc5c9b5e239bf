"""Tests of agents/arm: build, IK accuracy, and a cup moved between two counter spots."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from worlds.scene import add_test_floor, configure_physics
from agents import gripper
from agents.arm import constants as arm_consts
from agents.arm import model as arm_model
from agents.arm.controller import ArmIK, JointInterpolator, top_down_quat
from agents.ik import IKConfig
from agents.arm.skills import Phase, PickPlaceSkill
from agents.errors import ControlError

COUNTER_HEIGHT = 0.90   # [m]
CUP_RADIUS = 0.04       # [m], 8 cm cup
CUP_HALF_HEIGHT = 0.045  # [m], 9 cm tall
CUP_MASS = 0.25         # [kg]
CONTROL_DT = 0.02       # [s], 10 physics steps of 2 ms


def _counter_scene(cup_xy: tuple[float, float], base_yaw: float = 0.0) -> mujoco.MjSpec:
    """A counter with the arm mounted on it and a free cup standing on it."""
    spec = mujoco.MjSpec()
    configure_physics(spec)  # the restaurant's own physics options
    add_test_floor(spec, 3)
    counter = spec.worldbody.add_body(name="counter", pos=[0.3, 0, COUNTER_HEIGHT / 2])
    counter.add_geom(name="counter_top", type=mujoco.mjtGeom.mjGEOM_BOX,
                     size=[0.6, 0.8, COUNTER_HEIGHT / 2], friction=[0.6, 0.01, 0.001])
    frame = spec.worldbody.add_frame(pos=[0, 0, COUNTER_HEIGHT],
                                     quat=[np.cos(base_yaw / 2), 0, 0, np.sin(base_yaw / 2)])
    frame.attach_body(arm_model.build().body(arm_consts.ROOT_BODY), prefix="arm0/")
    cup = spec.worldbody.add_body(name="cup", pos=[*cup_xy, COUNTER_HEIGHT + CUP_HALF_HEIGHT])
    cup.add_freejoint(name="cup_free")
    cup.add_geom(name="cup_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                 size=[CUP_RADIUS, CUP_HALF_HEIGHT, 0], mass=CUP_MASS,
                 friction=[0.6, 0.01, 0.001], condim=4, rgba=[0.9, 0.9, 0.85, 1])
    return spec


def _step_checked(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> None:
    for _ in range(n):
        mujoco.mj_step(model, data)
    assert data.warning.number.sum() == 0, "MuJoCo warning during stepping"


def test_build_names_and_masses() -> None:
    spec = arm_model.build()
    assert spec.compiler.degree is False
    bodies = [b for b in spec.worldbody.bodies]
    assert [b.name for b in bodies] == [arm_consts.ROOT_BODY]
    model = spec.compile()
    assert [model.actuator(i).name for i in range(model.nu)] == list(arm_consts.ACTUATORS)
    for name in arm_consts.LINK_BODIES:
        assert model.body(name).mass[0] > 0.1
    np.testing.assert_allclose(model.jnt_range[model.joint(arm_consts.ELBOW_JOINT).id], [-np.pi, np.pi])


def test_random_control_zero_warnings() -> None:
    """2 s of pseudo-random targets in the standalone scene: no warning, no NaN."""
    model = arm_model.standalone_scene().compile()
    data = mujoco.MjData(model)
    robot = arm_model.ArmRobot(model)
    robot.set_joint_state(data, np.array(arm_consts.HOME_QPOS))
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = robot.action_space.sample() * 0 + rng.uniform(
            robot.action_space.low, robot.action_space.high).astype(np.float32)
        action[:6] = np.clip(np.array(arm_consts.HOME_QPOS) + rng.uniform(-0.5, 0.5, 6), -6, 6)
        robot.apply(data, action)
        _step_checked(model, data, 50)
    assert np.all(np.isfinite(data.qpos))


def test_adapter_spaces_and_fresh_observations() -> None:
    model = _counter_scene((0.45, 0.0)).compile()
    data = mujoco.MjData(model)
    robot = arm_model.ArmRobot(model, "arm0/")
    robot.set_joint_state(data, np.array(arm_consts.HOME_QPOS))
    mujoco.mj_forward(model, data)
    obs = robot.observe(data)
    assert robot.observation_space.contains(obs)
    assert robot.action_space.shape == (7,)
    obs["qpos"][:] = 99.0
    assert robot.observe(data)["qpos"][0] != 99.0, "observation shares memory with data"
    np.testing.assert_allclose(obs["base_pos"], [0, 0, COUNTER_HEIGHT], atol=1e-6)
    with pytest.raises(ControlError, match=r"arm action must have shape \(7,\), got \(6,\)"):
        robot.apply(data, np.zeros(6))


def test_ik_reaches_sampled_targets_within_1cm() -> None:
    """Targets sampled from forward kinematics of random joint sets: IK from home hits them."""
    ik = ArmIK()
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(40):
        # Reachable by construction: the pose of a random configuration near the work area.
        q = np.array(arm_consts.HOME_QPOS) + rng.uniform(-0.8, 0.8, 6)
        pos, quat = ik.forward(q)
        res = ik.solve(pos, quat, np.array(arm_consts.HOME_QPOS))
        errors.append(res.position_error)
        ik_pos, _ = ik.forward(res.q)
        assert np.linalg.norm(ik_pos - pos) < 0.01
        assert np.all(res.q >= ik.model.jnt_range[:6, 0] - 1e-9)
        assert np.all(res.q <= ik.model.jnt_range[:6, 1] + 1e-9)
    assert max(errors) < 0.01, f"max IK error {max(errors):.4f} m"


def test_ik_top_down_targets_in_the_workspace() -> None:
    ik = ArmIK()
    rng = np.random.default_rng(2)
    for _ in range(40):
        r, th, z = rng.uniform(0.3, 0.75), rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 0.5)
        target = np.array([r * np.cos(th), r * np.sin(th), z])
        res = ik.solve(target, top_down_quat(th), np.array(arm_consts.HOME_QPOS))
        assert res.converged and res.position_error < 0.01


def test_ik_in_world_frame_with_rotated_base() -> None:
    """A base yawed by 90° and raised: world targets still land within 1 cm in the scene."""
    spec = _counter_scene((0.0, 0.45), base_yaw=np.pi / 2)
    model = spec.compile()
    data = mujoco.MjData(model)
    robot = arm_model.ArmRobot(model, "arm0/")
    robot.set_joint_state(data, np.array(arm_consts.HOME_QPOS))
    mujoco.mj_forward(model, data)
    base_pos, base_quat = robot.base_pose(data)
    target = np.array([0.1, 0.5, COUNTER_HEIGHT + 0.2])
    res = ArmIK().solve(target, top_down_quat(np.pi / 2), np.array(arm_consts.HOME_QPOS), base_pos, base_quat)
    data.qpos[robot.qpos_adr] = res.q
    mujoco.mj_forward(model, data)
    assert np.linalg.norm(data.site_xpos[robot.tcp_site_id] - target) < 0.01


def test_interpolator_and_config_validation() -> None:
    interp = JointInterpolator(np.zeros(2), np.ones(2), 2.0)
    np.testing.assert_allclose(interp(0.0), 0.0)
    np.testing.assert_allclose(interp(1.0), 0.5)
    np.testing.assert_allclose(interp(5.0), 1.0)
    with pytest.raises(ControlError, match="interpolation duration must be > 0 s, got 0.0"):
        JointInterpolator(np.zeros(2), np.ones(2), 0.0)
    with pytest.raises(ValueError, match="IKConfig.iterations must be >= 1, got 0"):
        IKConfig(iterations=0)


def run_pick_place(pick_xy, place_xy, seed: int = 0) -> tuple[np.ndarray, np.ndarray, PickPlaceSkill]:
    """Run the pick-place skill in the counter scene; returns (cup pos, cup z axis, skill)."""
    rng = np.random.default_rng(seed)
    spec = _counter_scene(pick_xy)
    model = spec.compile()
    data = mujoco.MjData(model)
    robot = arm_model.ArmRobot(model, "arm0/")
    home = np.array(arm_consts.HOME_QPOS) + rng.uniform(-0.1, 0.1, 6)
    robot.set_joint_state(data, home)
    mujoco.mj_forward(model, data)
    z = COUNTER_HEIGHT + CUP_HALF_HEIGHT
    skill = PickPlaceSkill([*pick_xy, z], [*place_xy, z], CONTROL_DT)
    n_sub = int(round(CONTROL_DT / model.opt.timestep))
    for _ in range(int(25.0 / CONTROL_DT)):
        robot.apply(data, skill.step(robot.observe(data)))
        _step_checked(model, data, n_sub)
        if skill.done:
            break
    _step_checked(model, data, 250)  # let the cup settle after release
    cup = model.body("cup").id
    return data.xpos[cup].copy(), data.xmat[cup].reshape(3, 3)[:, 2].copy(), skill


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", [0, 1])
def test_pick_place_cup_between_counter_spots(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    pick = (rng.uniform(0.40, 0.55), rng.uniform(-0.35, -0.15))
    place = (rng.uniform(0.40, 0.55), rng.uniform(0.15, 0.35))
    cup_pos, cup_z, skill = run_pick_place(pick, place, seed)
    assert skill.done and skill.phase is Phase.DONE
    err = np.linalg.norm(cup_pos[:2] - np.array(place))
    assert err < 0.02, f"cup ended {err * 100:.1f} cm from the goal spot"
    assert cup_z[2] > np.cos(np.deg2rad(10)), "cup is not upright"
    assert abs(cup_pos[2] - (COUNTER_HEIGHT + CUP_HALF_HEIGHT)) < 0.01
    assert skill.max_ik_error < 0.01


@pytest.mark.timeout(60)
def test_arm_in_restaurant_reaches_counter_target() -> None:
    """Full scene (``worlds.scene``): the mounted arm puts its TCP over its counter within 1 cm."""
    scene = pytest.importorskip("worlds.scene")
    from worlds import layout as world_layout
    lay = world_layout.default_layout()
    mounts = []
    for i, (station, dx, dy, yaw) in enumerate(lay.arm_mounts):
        c = lay.counter(station)
        mounts.append(scene.RobotMount(f"arm_{i}", arm_model.build(), arm_consts.ROOT_BODY,
                                       (c.x + dx, c.y + dy, c.height), yaw))
    spec, _ = scene.build_restaurant(lay, 0, tuple(mounts), n_guests=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    robot = arm_model.ArmRobot(model, "arm_0/")
    robot.set_joint_state(data, np.array(arm_consts.HOME_QPOS))
    mujoco.mj_forward(model, data)
    base_pos, base_quat = robot.base_pose(data)
    station, _, _, yaw = lay.arm_mounts[0]
    # 0.35 m in front of the base and 0.15 m to its side, 0.2 m above the counter top.
    fwd, side = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    target = np.array([*(base_pos[:2] + 0.35 * fwd + 0.15 * side), base_pos[2] + 0.2])
    res = ArmIK().solve(target, top_down_quat(yaw), np.array(arm_consts.HOME_QPOS), base_pos, base_quat)
    assert res.converged
    interp = JointInterpolator(np.array(arm_consts.HOME_QPOS), res.q, 1.5)
    for k in range(100):   # 2 s at 50 Hz
        robot.apply(data, np.array([*interp((k + 1) * CONTROL_DT), 1.0], np.float32))
        _step_checked(model, data, 10)
    assert np.linalg.norm(data.site_xpos[robot.tcp_site_id] - target) < 0.01
