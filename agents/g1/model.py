"""G1 builder (``build``), the arm-only IK spec, and the env adapter :class:`G1Robot`.

Kinematics: the base is holonomic (slide x, slide y, hinge yaw on the root body, position
actuators). Each arm is a 7-DoF pitch-yaw-roll-pitch-roll-pitch-yaw chain that points along
the base's +x at zero; the left arm is the mirror image of the right one (roll and yaw axes
flipped), so equal joint values give mirror-symmetric poses. The gripper approach axis is
the flange's +x. Arm links carry gravity compensation (``gravcomp = 1``), as a real arm's
controller would, so the position actuators track targets to millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from agents import gripper
from agents.errors import ModelError
from agents.g1 import constants as g1_consts
from worlds.scene import add_test_floor, configure_physics

_ARM_RGBA = (0.88, 0.88, 0.9, 1)
_DARK = (0.2, 0.22, 0.25, 1)
# AgiBot G1 class: a 13.4 cm jaw (a 9 cm steamer basket leaves room for approach error) and a
# 40 N grip with rubber pads, enough to hold a 0.6 kg teapot cantilevered from its handle.
# The finger gain is stiff enough that a thin handle (a 7 mm finger deflection) is still
# squeezed with ~20 N; the force limit caps the squeeze on wide objects.
GRIPPER_CONFIG = gripper.GripperConfig(with_camera=True, stroke=0.065, kp=3000.0, kv=25.0, force_limit=40.0,
                                 pad_torsional_friction=0.03)


def _axes(side: str) -> dict[str, list[float]]:
    m = -1.0 if side == "left" else 1.0  # mirror roll and yaw axes on the left arm
    return {
        "shoulder_pitch": [0, 1, 0],
        "shoulder_yaw": [0, 0, m],
        "upper_arm_roll": [m, 0, 0],
        "elbow": [0, -1, 0],  # +: forearm rises
        "forearm_roll": [m, 0, 0],
        "wrist_pitch": [0, 1, 0],
        "wrist_yaw": [0, 0, m],
    }


def _add_arm(spec: mujoco.MjSpec, parent: mujoco.MjsBody, side: str, pos) -> gripper.GripperNames:
    """Adds one arm (shoulder mount at ``pos`` in ``parent``), its actuators and gripper."""
    axes = _axes(side)
    mount = parent.add_body(name=g1_consts.shoulder_body(side), pos=list(pos))
    mount.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.06, 0, 0], rgba=list(_DARK), mass=0.8,
                   contype=gripper.ROBOT_CONTYPE, conaffinity=gripper.ROBOT_CONAFFINITY)
    # (suffix, offset of the body from its parent along x, link length drawn from this body, mass)
    chain = (
        ("shoulder_pitch", 0.0, 0.0, 0.3),
        ("shoulder_yaw", 0.0, 0.0, 0.3),
        ("upper_arm_roll", 0.0, g1_consts.UPPER_ARM, g1_consts.ARM_LINK_MASS[0]),
        ("elbow", g1_consts.UPPER_ARM, 0.0, 0.3),
        ("forearm_roll", 0.0, g1_consts.FOREARM, g1_consts.ARM_LINK_MASS[2]),
        ("wrist_pitch", g1_consts.FOREARM, 0.0, g1_consts.ARM_LINK_MASS[4]),
        ("wrist_yaw", 0.0, g1_consts.WRIST_TO_FLANGE, g1_consts.ARM_LINK_MASS[5]),
    )
    body = mount
    for i, (suffix, offset, length, mass) in enumerate(chain):
        body = body.add_body(name=g1_consts.arm_name(side, suffix + "_link"), pos=[offset, 0, 0])
        body.gravcomp = 1.0
        lo, hi = g1_consts.ARM_RANGES[i]
        body.add_joint(name=g1_consts.arm_name(side, suffix), type=mujoco.mjtJoint.mjJNT_HINGE, axis=axes[suffix],
                       range=[lo, hi], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                       armature=g1_consts.ARM_ARMATURE[i], damping=0.5)
        if length > 0:
            r = 0.045 if suffix == "upper_arm_roll" else 0.038
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0.05, 0, 0, length - 0.03, 0, 0],
                          size=[r, 0, 0], rgba=list(_ARM_RGBA), mass=mass,
                          contype=gripper.ROBOT_CONTYPE, conaffinity=gripper.ROBOT_CONAFFINITY)
        else:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.045, 0, 0], rgba=list(_DARK), mass=mass,
                          contype=0, conaffinity=0)
        act = spec.add_actuator(name=g1_consts.arm_actuators(side)[i], target=g1_consts.arm_joints(side)[i],
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=g1_consts.ARM_KP[i], kv=g1_consts.ARM_KV[i])
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [lo, hi]
    flange = body.add_body(name=g1_consts.flange_body(side), pos=[g1_consts.WRIST_TO_FLANGE, 0, 0])
    flange.gravcomp = 1.0
    # Gripper approach (+z of the palm) along the flange's +x; fingers close along the flange's y.
    q = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]
    names = gripper.add_parallel_gripper(flange, spec, name_prefix=g1_consts.side_prefix(side), quat=tuple(q),
                                         config=GRIPPER_CONFIG)
    for name in (names.palm_body, *names.finger_bodies):
        spec.body(name).gravcomp = 1.0
    return names


def _new_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    return spec


def _shoulder_pos(side: str) -> tuple[float, float, float]:
    sign = 1.0 if side == "left" else -1.0
    return (g1_consts.SHOULDER_X, sign * g1_consts.SHOULDER_Y, g1_consts.SHOULDER_Z)


def build() -> mujoco.MjSpec:
    """The G1 alone: root body ``base`` at the origin on the floor, facing +x."""
    spec = _new_spec()
    spec.modelname = "g1"
    base = spec.worldbody.add_body(name=g1_consts.ROOT_BODY)
    for name, jtype, axis in zip(g1_consts.BASE_JOINTS, (mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_SLIDE,
                                                  mujoco.mjtJoint.mjJNT_HINGE), ([1, 0, 0], [0, 1, 0], [0, 0, 1])):
        base.add_joint(name=name, type=jtype, axis=axis, damping=50.0, armature=1.0)
    base.add_geom(name=g1_consts.CHASSIS_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(g1_consts.BASE_HALF),
                  pos=[0, 0, g1_consts.BASE_Z], rgba=[0.95, 0.95, 0.97, 1], mass=g1_consts.BASE_MASS,
                  contype=1, conaffinity=1)  # chassis collides with furniture and other robots
    for x, y in ((0.22, 0.2), (0.22, -0.2), (-0.22, 0.2), (-0.22, -0.2)):
        base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.06, 0.02, 0], pos=[x, y, 0.06],
                      quat=[math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0], rgba=list(_DARK), mass=1.0,
                      contype=0, conaffinity=0)
    for i, name in enumerate(g1_consts.BASE_ACTUATORS):
        act = spec.add_actuator(name=name, target=g1_consts.BASE_JOINTS[i], trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=g1_consts.BASE_KP[i], kv=g1_consts.BASE_KV[i])
    torso = base.add_body(name=g1_consts.TORSO_BODY, pos=[0, 0, 0])
    torso.add_joint(name=g1_consts.TORSO_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                    range=list(g1_consts.TORSO_LIFT_RANGE), limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=200.0,
                    armature=1.0)
    lift = spec.add_actuator(name=g1_consts.TORSO_ACTUATOR, target=g1_consts.TORSO_JOINT,
                             trntype=mujoco.mjtTrn.mjTRN_JOINT)
    lift.set_to_position(kp=g1_consts.TORSO_KP, kv=g1_consts.TORSO_KV)
    lift.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    lift.ctrlrange = list(g1_consts.TORSO_LIFT_RANGE)
    column_h = (g1_consts.TORSO_HEIGHT - 2 * g1_consts.BASE_HALF[2] - 0.02) / 2
    torso.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.12, column_h],
                   pos=[-0.05, 0, 2 * g1_consts.BASE_HALF[2] + 0.02 + column_h], rgba=list(_DARK), mass=8.0,
                   contype=gripper.ROBOT_CONTYPE, conaffinity=gripper.ROBOT_CONAFFINITY)
    torso.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.2, 0.1], pos=[0.0, 0, g1_consts.SHOULDER_Z - 0.02],
                   rgba=[0.95, 0.95, 0.97, 1], mass=6.0, contype=gripper.ROBOT_CONTYPE,
                   conaffinity=gripper.ROBOT_CONAFFINITY)
    torso.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.04, 0.08, 0], pos=[0.0, 0, g1_consts.SHOULDER_Z + 0.14],
                   rgba=list(_DARK), mass=0.5, contype=0, conaffinity=0)
    head = torso.add_body(name=g1_consts.HEAD_BODY, pos=[0.02, 0, g1_consts.HEAD_Z])
    head.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.09, 0.11, 0.1], rgba=[0.95, 0.95, 0.97, 1], mass=2.0,
                  contype=0, conaffinity=0)
    head.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.005, 0.08, 0.04], pos=[0.09, 0, 0.01],
                  rgba=[0.05, 0.05, 0.08, 1], mass=0.1, contype=0, conaffinity=0)
    # Camera looks along its -z with +y up in the image: aim it forward (+x), pitched down.
    p = g1_consts.HEAD_PITCH
    head.add_camera(name=g1_consts.HEAD_CAMERA, pos=[0.1, 0, 0.0], xyaxes=[0, -1, 0, math.sin(p), 0, math.cos(p)],
                    fovy=g1_consts.HEAD_CAMERA_FOVY,
                    resolution=list(g1_consts.POLICY_RESOLUTION))
    for side in g1_consts.SIDES:
        _add_arm(spec, torso, side, _shoulder_pos(side))
    return spec


def build_arm_ik_spec(side: str) -> mujoco.MjSpec:
    """One arm on a fixed torso, in the base frame: the kinematic model IK solves in."""
    spec = _new_spec()
    spec.modelname = f"g1_{side}_arm_ik"
    _add_arm(spec, spec.worldbody, side, _shoulder_pos(side))
    return spec


def standalone_scene() -> mujoco.MjSpec:
    """Floor, light and one G1 at the origin (names prefixed ``g1/``), for tests of the robot alone."""
    spec = _new_spec()
    configure_physics(spec)
    add_test_floor(spec, 5)
    robot = build()
    spec.worldbody.add_frame().attach_body(robot.body(g1_consts.ROOT_BODY), "g1/", "")
    return spec


GRIPPER_NAMES = {side: gripper.GripperNames(
    palm_body=g1_consts.side_prefix(side) + gripper.PALM_BODY,
    finger_bodies=tuple(g1_consts.side_prefix(side) + n for n in (gripper.LEFT_FINGER_BODY, gripper.RIGHT_FINGER_BODY)),
    finger_joints=tuple(g1_consts.side_prefix(side) + n for n in gripper.FINGER_JOINTS),
    finger_actuators=tuple(g1_consts.side_prefix(side) + n for n in gripper.FINGER_ACTUATORS),
    pad_geoms=tuple(g1_consts.side_prefix(side) + n for n in gripper.PAD_GEOMS),
    geoms=tuple(g1_consts.side_prefix(side) + n for n in (gripper.PALM_GEOM, gripper.LEFT_FINGER_GEOM,
                                                          gripper.LEFT_PAD_GEOM, gripper.RIGHT_FINGER_GEOM,
                                                          gripper.RIGHT_PAD_GEOM)),
    tcp_site=g1_consts.side_prefix(side) + gripper.TCP_SITE, camera=g1_consts.side_prefix(side) + gripper.WRIST_CAMERA,
    config=GRIPPER_CONFIG) for side in g1_consts.SIDES}

# Action layout of one G1 [20]: base target (x [m], y [m], yaw [rad]), the waist lift [m],
# then per arm (left, right) 7 joint targets [rad] and a gripper command in [0, 1] (0 close, 1 open).
ACTION_BASE = slice(0, 3)
ACTION_LIFT = 3
ACTION_ARM = {"left": slice(4, 11), "right": slice(12, 19)}
ACTION_GRIPPER = {"left": 11, "right": 19}
ACTION_DIM = 20


@dataclass(frozen=True)
class _ArmIds:
    qpos: np.ndarray
    dof: np.ndarray
    ctrl: np.ndarray


class G1Robot:
    """One G1 in a compiled model: ids resolved once, spaces, ``apply`` and ``observe``.

    Args:
        model: compiled model holding the robot.
        prefix: the scene's name prefix for this robot (``"g1_0/"``, or ``""`` alone).
        base_extent: half size of the floor the base may target [m] (x, y).
    """

    def __init__(self, model: mujoco.MjModel, prefix: str = "", control_dt: float = 0.05,
                 base_extent: tuple[float, float] = (8.0, 6.0)) -> None:
        if control_dt <= 0:
            raise ModelError(f"control_dt must be > 0, got {control_dt}")
        self.model, self.prefix = model, prefix
        # The base approaches its target at bounded speed, as the real base's planner would.
        self._max_step = g1_consts.BASE_MAX_SPEED * control_dt
        self._max_yaw_step = g1_consts.BASE_MAX_YAW_RATE * control_dt
        self._max_lift_step = g1_consts.TORSO_MAX_SPEED * control_dt
        try:
            jids = [model.joint(prefix + n).id for n in g1_consts.BASE_JOINTS]
            self.base_ctrl = np.array([model.actuator(prefix + n).id for n in g1_consts.BASE_ACTUATORS])
            self.arms = {}
            for side in g1_consts.SIDES:
                aj = [model.joint(prefix + n).id for n in g1_consts.arm_joints(side)]
                self.arms[side] = _ArmIds(qpos=model.jnt_qposadr[aj].copy(), dof=model.jnt_dofadr[aj].copy(),
                                          ctrl=np.array([model.actuator(prefix + n).id
                                                         for n in g1_consts.arm_actuators(side)]))
            self.grippers = {side: gripper.GripperHandle(model, GRIPPER_NAMES[side], prefix) for side in g1_consts.SIDES}
            self.root_body = model.body(prefix + g1_consts.ROOT_BODY).id
            self.lift_ctrl = model.actuator(prefix + g1_consts.TORSO_ACTUATOR).id
            self.lift_qpos = model.jnt_qposadr[model.joint(prefix + g1_consts.TORSO_JOINT).id]
            self.head_camera = model.camera(prefix + g1_consts.HEAD_CAMERA).id
        except KeyError as err:
            raise ModelError(f"G1 element missing from model (prefix {prefix!r}): {err}") from err
        self.base_qpos = model.jnt_qposadr[jids].copy()
        self.cameras = {"ego": self.head_camera, "left_wrist": self.grippers["left"].camera_id,
                        "right_wrist": self.grippers["right"].camera_id}
        lo = np.concatenate([[-base_extent[0], -base_extent[1], -4 * math.pi, g1_consts.TORSO_LIFT_RANGE[0]]] +
                            [np.r_[np.array(g1_consts.ARM_RANGES)[:, 0], 0.0]
                             for _ in g1_consts.SIDES]).astype(np.float32)
        hi = np.concatenate([[base_extent[0], base_extent[1], 4 * math.pi, g1_consts.TORSO_LIFT_RANGE[1]]] +
                            [np.r_[np.array(g1_consts.ARM_RANGES)[:, 1], 1.0]
                             for _ in g1_consts.SIDES]).astype(np.float32)
        self.action_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        arm_lo, arm_hi = np.array(g1_consts.ARM_RANGES, dtype=np.float32).T
        img = gym.spaces.Box(0, 255, (g1_consts.POLICY_RESOLUTION[1], g1_consts.POLICY_RESOLUTION[0], 3), dtype=np.uint8)
        state = gym.spaces.Box(np.r_[arm_lo, 0.0].astype(np.float32), np.r_[arm_hi, 1.0].astype(np.float32))
        self.proprio_space = gym.spaces.Dict({
            "base_pose": gym.spaces.Box(lo[:3], hi[:3], dtype=np.float32),
            "torso_lift": gym.spaces.Box(lo[3:4], hi[3:4], dtype=np.float32),
            "left_state": state, "right_state": state,
        })
        self.observation_space = gym.spaces.Dict({**self.proprio_space.spaces, "ego": img, "left_wrist": img,
                                                  "right_wrist": img})

    def base_pose(self, data: mujoco.MjData) -> np.ndarray:
        """(x [m], y [m], yaw [rad]) of the base."""
        return data.qpos[self.base_qpos].copy()

    def torso_lift(self, data: mujoco.MjData) -> float:
        """Waist lift above its lowest setting [m]: the shoulders are this much above SHOULDER_Z."""
        return float(data.qpos[self.lift_qpos])

    def arm_qpos(self, data: mujoco.MjData, side: str) -> np.ndarray:
        return data.qpos[self.arms[side].qpos].copy()

    def arm_state(self, data: mujoco.MjData, side: str) -> np.ndarray:
        """(8,) float32: 7 joint angles [rad] + gripper opening in [0, 1]."""
        return np.r_[data.qpos[self.arms[side].qpos], self.grippers[side].opening(data)].astype(np.float32)

    def apply(self, data: mujoco.MjData, action: np.ndarray) -> None:
        """Writes this robot's actuator targets from a (20,) action (see ACTION_* slices).

        The base target moves toward the commanded pose at most ``BASE_MAX_SPEED`` /
        ``BASE_MAX_YAW_RATE`` per control period, the waist at ``TORSO_MAX_SPEED``; arm targets
        and grippers are applied as given.
        """
        a = np.asarray(action, dtype=np.float64)
        prev = data.ctrl[self.base_ctrl]
        d = a[:2] - prev[:2]
        n = math.hypot(d[0], d[1])
        if n > self._max_step:
            d *= self._max_step / n
        # The shortest way round: a commanded yaw of pi and a current one of 2 pi are the same heading.
        dyaw = (a[2] - prev[2] + math.pi) % (2 * math.pi) - math.pi
        dyaw = min(max(dyaw, -self._max_yaw_step), self._max_yaw_step)
        data.ctrl[self.base_ctrl] = (prev[0] + d[0], prev[1] + d[1], prev[2] + dyaw)
        lift = data.ctrl[self.lift_ctrl]
        data.ctrl[self.lift_ctrl] = lift + min(max(a[ACTION_LIFT] - lift, -self._max_lift_step), self._max_lift_step)
        for side in g1_consts.SIDES:
            data.ctrl[self.arms[side].ctrl] = a[ACTION_ARM[side]]
            self.grippers[side].set_command(data, a[ACTION_GRIPPER[side]])

    def hold_action(self, data: mujoco.MjData) -> np.ndarray:
        """The action that keeps the robot where it is (current targets of every actuator)."""
        a = np.empty(ACTION_DIM, dtype=np.float32)
        a[ACTION_BASE] = data.ctrl[self.base_ctrl]
        a[ACTION_LIFT] = data.ctrl[self.lift_ctrl]
        for side in g1_consts.SIDES:
            a[ACTION_ARM[side]] = data.ctrl[self.arms[side].ctrl]
            a[ACTION_GRIPPER[side]] = data.ctrl[self.grippers[side].actuator_ids[0]] / GRIPPER_CONFIG.stroke
        return a

    def home(self, model: mujoco.MjModel, data: mujoco.MjData, pose: tuple[float, float, float] | None = None,
             lift: float = 0.0) -> None:
        """Puts the arms at ARM_HOME (grippers open), the waist at ``lift`` [m] and, if given, the
        base at ``pose``; sets ctrl to match."""
        data.qpos[self.lift_qpos] = lift
        data.ctrl[self.lift_ctrl] = lift
        if pose is not None:
            data.qpos[self.base_qpos] = pose
            data.ctrl[self.base_ctrl] = pose
        else:
            data.ctrl[self.base_ctrl] = data.qpos[self.base_qpos]
        for side in g1_consts.SIDES:
            data.qpos[self.arms[side].qpos] = g1_consts.ARM_HOME
            data.ctrl[self.arms[side].ctrl] = g1_consts.ARM_HOME
            g = self.grippers[side]
            data.qpos[g.qpos_adr] = g.config.stroke
            g.set_command(data, 1.0)

    def observe_proprio(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        return {"base_pose": self.base_pose(data).astype(np.float32),
                "torso_lift": np.array([self.torso_lift(data)], np.float32),
                "left_state": self.arm_state(data, "left"), "right_state": self.arm_state(data, "right")}
