"""MJCF builder and env adapter of the tray courier.

``build()`` returns a standalone spec: worldbody → ``constants.ROOT_BODY`` with planar
joints (slide x, slide y, hinge yaw) and every geom of the robot (one rigid body: the trays
are part of it, props ride on them by friction only).
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np

from worlds.scene import add_test_floor, configure_physics
from agents.courier import constants as courier_consts
from agents.errors import ControlError, ModelError

_BODY_RGBA = [0.95, 0.95, 0.97, 1.0]
_ACCENT_RGBA = [0.95, 0.55, 0.2, 1.0]
_TRAY_RGBA = [0.25, 0.25, 0.28, 1.0]


def build() -> mujoco.MjSpec:
    """Standalone spec of the courier at the origin (yaw 0 = facing +x), names unprefixed."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.modelname = "courier"
    base = spec.worldbody.add_body(name=courier_consts.ROOT_BODY)
    base.add_joint(name=courier_consts.BASE_X_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0],
                   damping=1.0)
    base.add_joint(name=courier_consts.BASE_Y_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0],
                   damping=1.0)
    base.add_joint(name=courier_consts.BASE_YAW_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                   damping=0.5)
    half_h = (courier_consts.CHASSIS_TOP - courier_consts.CHASSIS_BOTTOM) / 2
    base.add_geom(name=courier_consts.CHASSIS_GEOM, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                  size=[courier_consts.CHASSIS_RADIUS, half_h, 0], pos=[0, 0, courier_consts.CHASSIS_BOTTOM + half_h],
                  mass=courier_consts.CHASSIS_MASS, rgba=_BODY_RGBA)
    col_half = courier_consts.COLUMN_HALF
    base.add_geom(name=courier_consts.COLUMN_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(col_half),
                  pos=[courier_consts.COLUMN_X, 0, courier_consts.CHASSIS_TOP + col_half[2]],
                  mass=courier_consts.COLUMN_MASS,
                  rgba=_BODY_RGBA)
    base.add_geom(name=courier_consts.HEAD_GEOM, type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                  size=[0.09, 0.15, courier_consts.HEIGHT - courier_consts.HEAD_HEIGHT],
                  pos=[courier_consts.COLUMN_X + 0.02, 0, courier_consts.HEAD_HEIGHT],
                  mass=courier_consts.HEAD_MASS, rgba=_ACCENT_RGBA)
    tx, ty, tz = courier_consts.TRAY_HALF
    rim_z = courier_consts.RIM_HEIGHT / 2
    for i, top in enumerate(courier_consts.TRAY_HEIGHTS):
        base.add_geom(name=courier_consts.TRAY_GEOMS[i], type=mujoco.mjtGeom.mjGEOM_BOX, size=[tx, ty, tz],
                      pos=[courier_consts.TRAY_CENTRE_X, 0, top - tz], mass=courier_consts.TRAY_MASS, rgba=_TRAY_RGBA,
                      friction=[courier_consts.TRAY_FRICTION, 0.01, 0.001], condim=4)
        front, left, right = courier_consts.TRAY_RIM_GEOMS[i]
        t = courier_consts.RIM_HALF_THICKNESS
        base.add_geom(name=front, type=mujoco.mjtGeom.mjGEOM_BOX, size=[t, ty, rim_z],
                      pos=[courier_consts.TRAY_CENTRE_X + tx - t, 0, top + rim_z], mass=0.05, rgba=_ACCENT_RGBA)
        for name, sign in ((left, 1), (right, -1)):
            base.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[tx, t, rim_z],
                          pos=[courier_consts.TRAY_CENTRE_X, sign * (ty - t), top + rim_z], mass=0.05,
                          rgba=_ACCENT_RGBA)
        base.add_site(name=courier_consts.TRAY_SITES[i], pos=[courier_consts.TRAY_CENTRE_X, 0, top], size=[0.01, 0, 0],
                      group=4)
    for name, sign in zip(courier_consts.WHEEL_GEOMS, (1, -1)):
        # Visual only (contype/conaffinity 0): the planar joints carry the weight.
        base.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.07, 0.02, 0],
                      pos=[0, sign * 0.2, 0.07], quat=[math.sqrt(0.5), math.sqrt(0.5), 0, 0],
                      contype=0, conaffinity=0, mass=0.0, density=0.0, rgba=[0.1, 0.1, 0.1, 1])
    base.add_site(name=courier_consts.BASE_SITE, pos=[0, 0, 0], size=[0.01, 0, 0], group=4)
    base.add_camera(name=courier_consts.FRONT_CAMERA, pos=[0.05, 0, courier_consts.HEAD_HEIGHT + 0.02],
                    xyaxes=[0, -1, 0, 0.35, 0, 0.94], fovy=70.0)

    for name, joint, kv, limit in (
        (courier_consts.BASE_X_ACTUATOR, courier_consts.BASE_X_JOINT, courier_consts.LINEAR_KV,
         courier_consts.LINEAR_FORCE_LIMIT),
        (courier_consts.BASE_Y_ACTUATOR, courier_consts.BASE_Y_JOINT, courier_consts.LINEAR_KV,
         courier_consts.LINEAR_FORCE_LIMIT),
        (courier_consts.BASE_YAW_ACTUATOR, courier_consts.BASE_YAW_JOINT, courier_consts.YAW_KV,
         courier_consts.YAW_TORQUE_LIMIT),
    ):
        act = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=kv)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]
        # ctrl = joint velocity target; generous bounds so the controller's limits govern.
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        bound = 2 * (courier_consts.MAX_YAW_RATE if joint == courier_consts.BASE_YAW_JOINT else courier_consts.MAX_SPEED)
        act.ctrlrange = [-bound, bound]
    return spec


def standalone_scene() -> mujoco.MjSpec:
    """Floor, light and the courier at the origin; for tests and viewing only."""
    spec = build()
    configure_physics(spec)
    add_test_floor(spec, 10, courier_consts.FLOOR_GEOM)
    return spec


def _box(low, high) -> gym.spaces.Box:
    return gym.spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32)


class CourierRobot:
    """Env adapter of one courier inside a compiled (scene) model.

    Action, shape (2,) float32: ``(v, omega)``, forward speed along the heading [m/s] in
    [-MAX_SPEED, MAX_SPEED] and yaw rate [rad/s] in [-MAX_YAW_RATE, MAX_YAW_RATE].

    Observation (dict of float32 arrays): ``pose`` (3,) = (x [m], y [m], yaw [rad]) in the
    world, ``velocity`` (2,) = (v [m/s] along the heading, omega [rad/s]).
    """

    def __init__(self, model: mujoco.MjModel, prefix: str = "") -> None:
        self.prefix = prefix
        try:
            jids = [model.joint(prefix + j).id for j in courier_consts.BASE_JOINTS]
            self.actuator_ids = np.array([model.actuator(prefix + a).id for a in courier_consts.ACTUATORS])
            self.base_body_id = model.body(prefix + courier_consts.ROOT_BODY).id
            self.tray_geom_ids = np.array([model.geom(prefix + g).id for g in courier_consts.TRAY_GEOMS])
            self.tray_site_ids = np.array([model.site(prefix + s).id for s in courier_consts.TRAY_SITES])
        except KeyError as err:
            raise ModelError(f"courier element missing (prefix {prefix!r}): {err}") from err
        if model.body_parentid[self.base_body_id] != 0:
            raise ModelError("courier root body must be a child of the world body")
        self.qpos_adr = model.jnt_qposadr[jids].copy()
        self.dof_adr = model.jnt_dofadr[jids].copy()
        self.geom_ids = np.flatnonzero(model.geom_bodyid == self.base_body_id)
        # The slides' world axes follow the root body's placement quaternion (the slides
        # come before the hinge, so they do not turn with the yaw). Map a world planar
        # velocity to slide velocities with the inverse of that 2×2 axis matrix.
        axes = np.zeros((2, 3))
        for k in range(2):
            mujoco.mju_rotVecQuat(axes[k], model.jnt_axis[jids[k]], model.body_quat[self.base_body_id])
        self._world_to_slide = np.linalg.inv(axes[:, :2].T)
        self._slide_to_world = axes[:, :2].T
        self._placement_xy = model.body_pos[self.base_body_id][:2].copy()
        bq = model.body_quat[self.base_body_id]
        self._placement_yaw = math.atan2(2 * (bq[0] * bq[3] + bq[1] * bq[2]),
                                         1 - 2 * (bq[2] ** 2 + bq[3] ** 2))
        self.action_space = _box([-courier_consts.MAX_SPEED, -courier_consts.MAX_YAW_RATE],
                                 [courier_consts.MAX_SPEED, courier_consts.MAX_YAW_RATE])
        self.observation_space = gym.spaces.Dict({
            "pose": _box([-np.inf, -np.inf, -np.pi], [np.inf, np.inf, np.pi]),
            "velocity": _box([-np.inf, -np.inf], [np.inf, np.inf]),
        })

    def heading(self, data: mujoco.MjData) -> float:
        """Current yaw of the base in the world [rad], in [-pi, pi]."""
        m = data.xmat[self.base_body_id]
        return math.atan2(m[3], m[0])

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """(3,) world pose (x [m], y [m], yaw [rad]) of the yaw axis on the floor."""
        p = data.xpos[self.base_body_id]
        return np.array([p[0], p[1], self.heading(data)])

    def apply(self, data: mujoco.MjData, action: np.ndarray) -> None:
        """Write this courier's ctrl from ``(v, omega)``, shape (2,); values are clipped."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ControlError(f"courier action must have shape (2,), got {a.shape}")
        v = min(max(a[0], -courier_consts.MAX_SPEED), courier_consts.MAX_SPEED)
        w = min(max(a[1], -courier_consts.MAX_YAW_RATE), courier_consts.MAX_YAW_RATE)
        yaw = self.heading(data)
        # Velocity along the heading only: the lateral velocity target is always zero.
        slide = self._world_to_slide @ np.array([v * math.cos(yaw), v * math.sin(yaw)])
        data.ctrl[self.actuator_ids] = (slide[0], slide[1], w)

    def hold_action(self, data: mujoco.MjData) -> np.ndarray:
        """The action that keeps the courier where it is: zero speed and yaw rate, shape (2,)."""
        return np.zeros(2, np.float32)

    def velocity(self, data: mujoco.MjData) -> np.ndarray:
        """(2,) forward speed along the heading [m/s] and yaw rate [rad/s]."""
        world = self._slide_to_world @ data.qvel[self.dof_adr[:2]]
        yaw = self.heading(data)
        return np.array([world[0] * math.cos(yaw) + world[1] * math.sin(yaw),
                         data.qvel[self.dof_adr[2]]])

    def observe(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Fresh float32 arrays (never views into ``data``); see the class docstring."""
        return {"pose": self.pose(data).astype(np.float32),
                "velocity": self.velocity(data).astype(np.float32)}

    def set_pose(self, data: mujoco.MjData, x: float, y: float, yaw: float) -> None:
        """Teleport the base to a world pose (x [m], y [m], yaw [rad]) at rest; resets only.

        Call ``mujoco.mj_forward`` afterwards before reading poses.
        """
        q_xy = self._world_to_slide @ (np.array([x, y]) - self._placement_xy)
        data.qpos[self.qpos_adr] = (q_xy[0], q_xy[1],
                                    (yaw - self._placement_yaw + math.pi) % (2 * math.pi) - math.pi)
        data.qvel[self.dof_adr] = 0.0
        data.ctrl[self.actuator_ids] = 0.0
