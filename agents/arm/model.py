"""MJCF builder and env adapter of the station arm.

``build()`` returns a standalone spec: worldbody → ``constants.ROOT_BODY`` (the mounting
base, bottom face at z = 0) → six revolute links → the shared gripper. Links carry
``gravcomp = 1``: like a UR controller, the arm compensates its own weight, so the position
loops only see dynamics and payload.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np

from worlds.scene import add_test_floor, configure_physics
from agents import gripper
from agents.arm import constants as arm_consts
from agents.errors import ControlError, ModelError

_S2 = math.sqrt(0.5)
_ROBOT_RGBA = (0.75, 0.78, 0.82, 1.0)
_JOINT_RGBA = (0.2, 0.35, 0.6, 1.0)


def _capsule(body: mujoco.MjsBody, p0, p1, radius: float, mass: float, rgba=_ROBOT_RGBA) -> None:
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*p0, *p1], size=[radius, 0, 0],
                  mass=mass, rgba=list(rgba), contype=gripper.ROBOT_CONTYPE,
                  conaffinity=gripper.ROBOT_CONAFFINITY)


def _revolute(body: mujoco.MjsBody, name: str, axis, index: int) -> None:
    body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(axis),
                   range=list(arm_consts.JOINT_RANGES[index]), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                   armature=arm_consts.ARMATURE, damping=arm_consts.JOINT_DAMPING)
    body.gravcomp = 1.0


def build(gripper_config: gripper.GripperConfig | None = None) -> mujoco.MjSpec:
    """Standalone spec of the arm + gripper, mount face at the origin, names unprefixed."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.modelname = "station_arm"
    base = spec.worldbody.add_body(name=arm_consts.ROOT_BODY)
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.075, 0.045, 0], pos=[0, 0, 0.045],
                  mass=arm_consts.BASE_MASS, rgba=list(_JOINT_RGBA), contype=gripper.ROBOT_CONTYPE,
                  conaffinity=gripper.ROBOT_CONAFFINITY)
    base.add_site(name=arm_consts.BASE_SITE, pos=[0, 0, 0], size=[0.01, 0, 0], group=4)
    base.add_camera(name=arm_consts.OVERVIEW_CAMERA, pos=[-0.4, 0, 1.1], xyaxes=[0, -1, 0, 0.8, 0, 0.6],
                    fovy=70.0)

    m = arm_consts.LINK_MASSES
    shoulder = base.add_body(name=arm_consts.SHOULDER_BODY, pos=[0, 0, arm_consts.SHOULDER_HEIGHT])
    _revolute(shoulder, arm_consts.SHOULDER_PAN_JOINT, (0, 0, 1), 0)
    _capsule(shoulder, (0, 0, -0.07), (0, 0, 0.03), 0.06, m[0], _JOINT_RGBA)

    upper = shoulder.add_body(name=arm_consts.UPPER_ARM_BODY, pos=[0, arm_consts.SHOULDER_OFFSET, 0],
                              quat=[_S2, 0, _S2, 0])
    _revolute(upper, arm_consts.SHOULDER_LIFT_JOINT, (0, 1, 0), 1)
    _capsule(upper, (0, -0.07, 0), (0, 0.03, 0), 0.06, 0.3 * m[1], _JOINT_RGBA)
    _capsule(upper, (0, 0, 0.05), (0, 0, arm_consts.UPPER_ARM_LENGTH - 0.03), 0.05, 0.7 * m[1])

    fore = upper.add_body(name=arm_consts.FOREARM_BODY, pos=[0, -arm_consts.ELBOW_OFFSET, arm_consts.UPPER_ARM_LENGTH])
    _revolute(fore, arm_consts.ELBOW_JOINT, (0, 1, 0), 2)
    _capsule(fore, (0, -0.03, 0), (0, 0.06, 0), 0.05, 0.3 * m[2], _JOINT_RGBA)
    _capsule(fore, (0, 0, 0.05), (0, 0, arm_consts.FOREARM_LENGTH - 0.03), 0.038, 0.7 * m[2])

    w1 = fore.add_body(name=arm_consts.WRIST_1_BODY, pos=[0, 0, arm_consts.FOREARM_LENGTH], quat=[_S2, 0, _S2, 0])
    _revolute(w1, arm_consts.WRIST_1_JOINT, (0, 1, 0), 3)
    _capsule(w1, (0, 0.0, 0), (0, 0.09, 0), 0.04, m[3], _JOINT_RGBA)

    w2 = w1.add_body(name=arm_consts.WRIST_2_BODY, pos=[0, arm_consts.WRIST_1_OFFSET, 0])
    _revolute(w2, arm_consts.WRIST_2_JOINT, (0, 0, 1), 4)
    _capsule(w2, (0, 0, 0.0), (0, 0, 0.07), 0.04, m[4], _JOINT_RGBA)

    w3 = w2.add_body(name=arm_consts.WRIST_3_BODY, pos=[0, 0, arm_consts.WRIST_2_LENGTH])
    _revolute(w3, arm_consts.WRIST_3_JOINT, (0, 1, 0), 5)
    _capsule(w3, (0, 0.0, 0), (0, 0.08, 0), 0.035, m[5])

    for name, kp, kv, limit in zip(arm_consts.ARM_JOINTS, arm_consts.KP, arm_consts.KV, arm_consts.FORCE_LIMITS):
        act = spec.add_actuator(name=f"{name}_act", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = list(arm_consts.JOINT_RANGES[arm_consts.ARM_JOINTS.index(name)])
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]

    # Flange: the palm's +z (approach) along wrist_3's +y, as the UR tool flange.
    names = gripper.add_parallel_gripper(
        w3, spec, name_prefix=arm_consts.GRIPPER_PREFIX, pos=(0, arm_consts.FLANGE_OFFSET, 0),
        quat=(_S2, -_S2, 0, 0), config=gripper_config)
    for body_name in (names.palm_body, *names.finger_bodies):
        spec.body(body_name).gravcomp = 1.0
    key = spec.add_key(name="home")
    key.qpos = list(arm_consts.HOME_QPOS) + [gripper.GripperConfig().stroke] * 2
    key.ctrl = list(arm_consts.HOME_QPOS) + [gripper.GripperConfig().stroke] * 2
    return spec


def standalone_scene(gripper_config: gripper.GripperConfig | None = None) -> mujoco.MjSpec:
    """Floor, light and the arm mounted at the origin; for tests and viewing only."""
    # The robot's own spec plus a floor: no attach, so no empty-prefix warning.
    spec = build(gripper_config)
    configure_physics(spec)
    add_test_floor(spec, 3, arm_consts.FLOOR_GEOM)
    return spec


def _box(low, high) -> gym.spaces.Box:
    return gym.spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32)


class ArmRobot:
    """Env adapter of one station arm inside a compiled (scene) model.

    Action, shape (7,) float32: 6 joint position targets [rad] in ``ARM_JOINTS`` order,
    then the gripper command in [0, 1] (0 close, 1 open).

    Observation (dict of float32 arrays): ``qpos`` (6,) [rad], ``qvel`` (6,) [rad/s],
    ``gripper`` (1,) opening in [0, 1], ``tcp_pos`` (3,) world [m], ``tcp_quat`` (4,) world
    (w, x, y, z), ``base_pos`` (3,) [m] and ``base_quat`` (4,) of the mounting base.
    """

    def __init__(self, model: mujoco.MjModel, prefix: str = "",
                 gripper_config: gripper.GripperConfig | None = None) -> None:
        self.prefix = prefix
        self.gripper_config = gripper_config or gripper.GripperConfig()
        try:
            jids = [model.joint(prefix + j).id for j in arm_consts.ARM_JOINTS]
            self.arm_actuator_ids = np.array([model.actuator(prefix + a).id for a in arm_consts.ARM_ACTUATORS])
            self.gripper_actuator_ids = np.array(
                [model.actuator(prefix + a).id for a in arm_consts.GRIPPER_ACTUATORS])
            gjids = [model.joint(prefix + j).id for j in arm_consts.GRIPPER_JOINTS]
            self.tcp_site_id = model.site(prefix + arm_consts.TCP_SITE).id
            self.base_body_id = model.body(prefix + arm_consts.ROOT_BODY).id
        except KeyError as err:
            raise ModelError(f"station arm element missing (prefix {prefix!r}): {err}") from err
        self.qpos_adr = model.jnt_qposadr[jids].copy()
        self.dof_adr = model.jnt_dofadr[jids].copy()
        self.gripper_qpos_adr = model.jnt_qposadr[gjids].copy()
        self.joint_low = model.jnt_range[jids, 0].astype(np.float32)
        self.joint_high = model.jnt_range[jids, 1].astype(np.float32)
        # Every geom of the robot's subtree, for contact checks by the env or tests.
        root = self.base_body_id
        sub = [b for b in range(model.nbody) if _is_descendant(model, b, root)]
        self.body_ids = np.array(sub)
        self.geom_ids = np.flatnonzero(np.isin(model.geom_bodyid, self.body_ids))
        self.action_space = _box([*self.joint_low, 0.0], [*self.joint_high, 1.0])
        inf = np.inf
        self.observation_space = gym.spaces.Dict({
            "qpos": _box(self.joint_low, self.joint_high),
            "qvel": _box([-inf] * 6, [inf] * 6),
            "gripper": _box([0.0], [1.0]),
            "tcp_pos": _box([-inf] * 3, [inf] * 3),
            "tcp_quat": _box([-1.0] * 4, [1.0] * 4),
            "base_pos": _box([-inf] * 3, [inf] * 3),
            "base_quat": _box([-1.0] * 4, [1.0] * 4),
        })

    def apply(self, data: mujoco.MjData, action: np.ndarray) -> None:
        """Write this arm's ctrl from an action of shape (7,); out-of-range values are clipped."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (7,):
            raise ControlError(f"arm action must have shape (7,), got {a.shape}")
        data.ctrl[self.arm_actuator_ids] = np.clip(a[:6], self.joint_low, self.joint_high)
        data.ctrl[self.gripper_actuator_ids] = np.clip(a[6], 0.0, 1.0) * self.gripper_config.stroke

    def hold_action(self, data: mujoco.MjData) -> np.ndarray:
        """The action that keeps the arm where it is commanded now, shape (7,)."""
        return np.r_[data.ctrl[self.arm_actuator_ids],
                     data.ctrl[self.gripper_actuator_ids[0]] / self.gripper_config.stroke].astype(np.float32)

    def set_joint_state(self, data: mujoco.MjData, qpos: np.ndarray, gripper_cmd: float = 1.0) -> None:
        """Teleport the arm's joints (reset only, not during an episode) and hold them there."""
        data.qpos[self.qpos_adr] = qpos
        data.qvel[self.dof_adr] = 0.0
        data.qpos[self.gripper_qpos_adr] = gripper_cmd * self.gripper_config.stroke
        self.apply(data, np.array([*qpos, gripper_cmd]))

    def opening(self, data: mujoco.MjData) -> float:
        """Gripper opening in [0, 1]."""
        return gripper.opening_from_qpos(data.qpos[self.gripper_qpos_adr], self.gripper_config)

    def base_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the mounting base: position (3,) [m] and quaternion (4,) (w, x, y, z)."""
        return data.xpos[self.base_body_id].copy(), data.xquat[self.base_body_id].copy()

    def observe(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Fresh float32 arrays (never views into ``data``); see the class docstring."""
        tcp_quat = np.zeros(4)
        mujoco.mju_mat2Quat(tcp_quat, data.site_xmat[self.tcp_site_id])
        return {
            "qpos": data.qpos[self.qpos_adr].astype(np.float32),
            "qvel": data.qvel[self.dof_adr].astype(np.float32),
            "gripper": np.array([self.opening(data)], np.float32),
            "tcp_pos": data.site_xpos[self.tcp_site_id].astype(np.float32),
            "tcp_quat": tcp_quat.astype(np.float32),
            "base_pos": data.xpos[self.base_body_id].astype(np.float32),
            "base_quat": data.xquat[self.base_body_id].astype(np.float32),
        }


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return root == 0
