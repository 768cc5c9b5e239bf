"""Tests of agents/gripper.py: builds, maps commands, and holds a cup by friction."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from agents import gripper
from agents.errors import ModelError


def _lift_rig(with_camera: bool = False, obj: str = "cup") -> tuple[mujoco.MjSpec, gripper.GripperNames]:
    """A gripper pointing down on a z-slide 'wrist', above a cup (or bottle) on the floor."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10
    spec.visual.quality.shadowsize = 0
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    spec.worldbody.add_light(pos=[0, 0, 2])
    # Palm +z must point down: half turn about x.
    wrist = spec.worldbody.add_body(name="wrist", pos=[0, 0, 0.30], quat=[0, 1, 0, 0])
    wrist.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.03, 0.02], mass=0.5,
                   contype=2, conaffinity=1)
    wrist.add_joint(name="lift", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],  # wrist frame is flipped: +q descends
                    range=[-0.3, 0.3], damping=20.0)
    act = spec.add_actuator(name="lift_act", target="lift", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=3000.0, kv=200.0)
    names = gripper.add_parallel_gripper(
        wrist, spec, name_prefix="r_", config=gripper.GripperConfig(with_camera=with_camera))
    radius, half_h, mass = (0.04, 0.045, 0.25) if obj == "cup" else (0.0325, 0.11, 0.6)
    body = spec.worldbody.add_body(name="obj", pos=[0, 0, half_h])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[radius, half_h], mass=mass,
                  friction=[0.6, 0.01, 0.001], condim=4)
    return spec, names


def test_names_are_prefixed_and_compile() -> None:
    spec, names = _lift_rig(with_camera=True)
    model = spec.compile()
    assert names.palm_body == "r_" + gripper.PALM_BODY
    assert names.camera == "r_" + gripper.WRIST_CAMERA
    handle = gripper.GripperHandle(model, names)
    assert len(handle.actuator_ids) == 2 and handle.camera_id >= 0
    assert model.cam_resolution[handle.camera_id].tolist() == list(gripper.WRIST_CAMERA_RESOLUTION)
    # Gripper bodies that move have mass (FACTS: massless moving bodies do not compile).
    for b in names.finger_bodies:
        assert model.body(b).mass[0] > 0


def test_duplicate_prefix_is_refused() -> None:
    spec, _ = _lift_rig()
    with pytest.raises(ModelError, match="already has a gripper with prefix 'r_'"):
        gripper.add_parallel_gripper(spec.body("wrist"), spec, name_prefix="r_")


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="stroke must be > 0"):
        gripper.GripperConfig(stroke=0.0)
    with pytest.raises(ValueError, match="pad_length"):
        gripper.GripperConfig(pad_length=0.2, finger_length=0.05)


def test_command_mapping_roundtrip() -> None:
    cfg = gripper.GripperConfig()
    ctrl = gripper.command_to_ctrl(np.array([0.0, 0.5, 1.0, 2.0]), cfg)
    assert ctrl.shape == (4, 2)
    np.testing.assert_allclose(ctrl[:, 0], [0.0, cfg.stroke / 2, cfg.stroke, cfg.stroke])
    assert gripper.opening_from_qpos(np.array([cfg.stroke, cfg.stroke]), cfg) == 1.0
    # Fully open the jaws clear an 8 cm cup with margin.
    assert cfg.max_opening > 0.09


def test_open_close_reaches_targets() -> None:
    spec, names = _lift_rig()
    spec.body("obj").pos = [0.5, 0.5, 0.05]  # out of the way
    model = spec.compile()
    data = mujoco.MjData(model)
    handle = gripper.GripperHandle(model, names)
    handle.set_command(data, 1.0)
    for _ in range(300):
        mujoco.mj_step(model, data)
    assert handle.opening(data) > 0.97
    handle.set_command(data, 0.0)
    for _ in range(300):
        mujoco.mj_step(model, data)
    assert handle.opening(data) < 0.03
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0


@pytest.mark.parametrize("obj", ["cup", "bottle"])
def test_grasp_lift_hold(obj: str) -> None:
    """Open, descend around the object, close, lift 20 cm, hold 1 s: it stays in the hand."""
    spec, names = _lift_rig(obj=obj)
    model = spec.compile()
    data = mujoco.MjData(model)
    handle = gripper.GripperHandle(model, names)
    lift = model.actuator("lift_act").id
    obj_body = model.body("obj").id
    tcp = handle.tcp_site_id
    # Gripper starts 0.30 m up: the TCP sits 0.30 - tcp_offset above the floor; descend so
    # that the TCP sits at the object's grasp height.
    # The bottle (22 cm) is taken near its top so the palm clears it.
    grasp_z = 0.05 if obj == "cup" else 0.17
    z0 = 0.045 if obj == "cup" else 0.11  # resting centre height [m]
    descend = 0.30 - gripper.tcp_offset(names.config) - grasp_z
    phases = [(1.0, 0.0, 0.5), (1.0, descend, 1.0), (0.0, descend, 0.6), (0.0, descend - 0.2, 1.0),
              (0.0, descend - 0.2, 1.0)]
    z_prev = 0.0
    for cmd, z, dur in phases:
        handle.set_command(data, cmd)
        n = int(dur / model.opt.timestep)
        for i in range(n):
            # Ramp the wrist like an arm would (over 80 % of the phase); a step target
            # would accelerate the hand at hundreds of m/s^2.
            data.ctrl[lift] = z_prev + (z - z_prev) * min(1.0, (i + 1) / (0.8 * n))
            mujoco.mj_step(model, data)
        z_prev = z
    assert data.xpos[obj_body][2] > z0 + 0.19, "object slipped or was not lifted"
    assert np.linalg.norm(data.xpos[obj_body][:2] - data.site_xpos[tcp][:2]) < 0.01
    assert 0.0 < handle.opening(data) < 1.0  # the object keeps the jaws apart
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0


def test_wrist_camera_renders_64x64() -> None:
    spec, names = _lift_rig(with_camera=True)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    w, h = gripper.WRIST_CAMERA_RESOLUTION
    with mujoco.Renderer(model, height=h, width=w) as renderer:
        renderer.update_scene(data, camera=names.camera)
        image = renderer.render()
    assert image.shape == (h, w, 3) and image.dtype == np.uint8
    assert image.std() > 1.0, "wrist camera image is blank"
    # A MuJoCo camera looks along its -z: that must be (nearly) the palm's approach axis +z.
    cam_z = data.cam_xmat[model.camera(names.camera).id].reshape(3, 3)[:, 2]
    palm_z = data.xmat[model.body(names.palm_body).id].reshape(3, 3)[:, 2]
    assert float(cam_z @ palm_z) < -0.9
