"""Shared parallel-jaw gripper: a palm, two slide fingers and a TCP site.

Used by the G1 arms and the station arm. The gripper is built into an existing
:class:`mujoco.MjSpec` under a parent body (the wrist flange). In the parent's frame the
**approach axis is +z**: the palm sits at the flange, the fingers extend along +z and close
along ±y. The TCP site lies between the fingertip pads, with the same orientation as the
palm, so a target TCP pose means "pads centred here, approaching along the site's +z".

Both finger joints are driven by position actuators that receive the same target; the
force limit (±20 N, see shared/FACTS.md) sets the grip force because a closed command asks
for the fingers to meet in the middle and the object stops them. Objects are held by
contact and friction only.

Names: every element is named ``name_prefix + <constant>``; the scene later adds the robot
prefix (``"<robot_id>/"``) on attach, so at run time a joint is
``f"{robot_id}/{name_prefix}{LEFT_FINGER_JOINT}"``. :func:`add_parallel_gripper` returns the
full (pre-robot-prefix) names in a :class:`GripperNames`; :class:`GripperHandle` resolves ids
once from a compiled model.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from agents.errors import ModelError

# --- MJCF names (unprefixed; add_parallel_gripper prepends name_prefix) -----------------
PALM_BODY = "gripper_palm"
LEFT_FINGER_BODY = "gripper_left_finger"
RIGHT_FINGER_BODY = "gripper_right_finger"
LEFT_FINGER_JOINT = "gripper_left_finger_joint"
RIGHT_FINGER_JOINT = "gripper_right_finger_joint"
LEFT_FINGER_ACTUATOR = "gripper_left_finger_act"
RIGHT_FINGER_ACTUATOR = "gripper_right_finger_act"
PALM_GEOM = "gripper_palm_geom"
LEFT_FINGER_GEOM = "gripper_left_finger_geom"
RIGHT_FINGER_GEOM = "gripper_right_finger_geom"
LEFT_PAD_GEOM = "gripper_left_pad"
RIGHT_PAD_GEOM = "gripper_right_pad"
TCP_SITE = "gripper_tcp"
WRIST_CAMERA = "gripper_wrist_cam"

# Ordered tuples so adapters index both fingers the same way everywhere.
FINGER_JOINTS = (LEFT_FINGER_JOINT, RIGHT_FINGER_JOINT)
FINGER_ACTUATORS = (LEFT_FINGER_ACTUATOR, RIGHT_FINGER_ACTUATOR)
PAD_GEOMS = (LEFT_PAD_GEOM, RIGHT_PAD_GEOM)

# Policy wrist camera resolution [px] (width, height); the renderer uses this size.
WRIST_CAMERA_RESOLUTION = (64, 64)

# Contact bits: robot geoms use contype 2 / conaffinity 1 so that they collide with the
# world and with props (contype 1 / conaffinity 1, MuJoCo's default) but not with one
# another -- self-collision of a stiff position-controlled arm only adds jitter here.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1


@dataclasses.dataclass(frozen=True)
class GripperConfig:
    """Physical parameters of the parallel-jaw gripper (SI units)."""

    stroke: float = 0.05
    """travel of each finger from closed to open [m]; the jaw gap is 2*stroke + closed_gap."""
    closed_gap: float = 0.004
    """gap left between the pads at full close [m], so the pads never touch each other."""
    kp: float = 400.0
    """position gain of each finger actuator [N/m]."""
    kv: float = 10.0
    """velocity gain of each finger actuator [N·s/m]."""
    force_limit: float = 20.0
    """finger actuator force limit [N]; sets the grip force on a held object."""
    finger_length: float = 0.075
    """finger length along the approach axis [m] (cups are ~9 cm tall)."""
    pad_length: float = 0.04
    """length of the friction pad at the fingertip along the approach axis [m]."""
    pad_friction: float = 1.5
    """sliding friction coefficient of the pads [-]."""
    pad_torsional_friction: float = 0.02
    """torsional friction of the pads [m] (condim 4): with the grip force it sets the torque a
    held object can exert about the closing axis, e.g. a pot held by its handle."""
    palm_mass: float = 0.35
    """palm mass [kg]."""
    finger_mass: float = 0.05
    """mass of each finger [kg]."""
    with_camera: bool = False
    """add a wrist camera on the palm looking along the approach axis."""
    camera_fovy: float = 75.0
    """vertical field of view of the wrist camera [deg] (MuJoCo cameras take degrees)."""

    def __post_init__(self) -> None:
        positive = ("stroke", "kp", "force_limit", "finger_length", "pad_length",
                    "pad_friction", "pad_torsional_friction", "palm_mass", "finger_mass", "camera_fovy")
        for field in positive:
            if not getattr(self, field) > 0:
                raise ValueError(f"GripperConfig.{field} must be > 0, got {getattr(self, field)}")
        if self.closed_gap < 0 or self.kv < 0:
            raise ValueError("GripperConfig.closed_gap and kv must be >= 0")
        if self.pad_length > self.finger_length:
            raise ValueError(
                f"GripperConfig.pad_length ({self.pad_length}) must be <= finger_length "
                f"({self.finger_length})")

    @property
    def max_opening(self) -> float:
        """Jaw gap between the pads when fully open [m]."""
        return 2.0 * self.stroke + self.closed_gap


# Palm geometry [m]: half sizes of the palm box (x depth, y width, z thickness).
_PALM_HALF = (0.035, 0.07, 0.02)
_FINGER_HALF_X = 0.012   # finger half width across the closing direction [m]
_FINGER_HALF_Y = 0.006   # finger link half thickness along the closing direction [m]
_PAD_HALF_Y = 0.003      # pad half thickness [m]


@dataclasses.dataclass(frozen=True)
class GripperNames:
    """Full element names of one gripper inside its spec (before any robot prefix)."""

    palm_body: str
    finger_bodies: tuple[str, str]
    finger_joints: tuple[str, str]
    finger_actuators: tuple[str, str]
    pad_geoms: tuple[str, str]
    geoms: tuple[str, ...]
    """every geom of the gripper (palm, fingers, pads)."""
    tcp_site: str
    camera: str | None
    config: GripperConfig


def tcp_offset(config: GripperConfig | None = None) -> float:
    """Distance from the palm origin to the TCP along the approach axis [m]."""
    cfg = config or GripperConfig()
    return 2 * _PALM_HALF[2] + cfg.finger_length - cfg.pad_length / 2


def add_parallel_gripper(
    parent_body: mujoco.MjsBody,
    spec: mujoco.MjSpec,
    *,
    name_prefix: str = "",
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
    config: GripperConfig | None = None,
) -> GripperNames:
    """Add a palm, two actuated slide fingers, pads, a TCP site (and a camera) to ``spec``.

    Args:
      parent_body: body the palm is welded to (the wrist flange).
      spec: the spec that owns ``parent_body``; actuators are added to it.
      name_prefix: prepended to every element name, e.g. ``"left_"`` for a dual-arm robot.
      pos: palm position in the parent frame [m], shape (3,).
      quat: palm orientation in the parent frame (w, x, y, z), shape (4,). The approach
        axis is the palm's +z.
      config: physical parameters; ``GripperConfig()`` when None.

    Returns:
      the full names of the added elements.
    """
    cfg = config or GripperConfig()
    p = name_prefix
    if spec.body(p + PALM_BODY) is not None:
        raise ModelError(f"spec already has a gripper with prefix {name_prefix!r}")

    palm = parent_body.add_body(name=p + PALM_BODY, pos=list(pos), quat=list(quat))
    palm.add_geom(
        name=p + PALM_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(_PALM_HALF),
        pos=[0, 0, _PALM_HALF[2]], mass=cfg.palm_mass, rgba=[0.25, 0.25, 0.28, 1],
        contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)

    finger_z0 = 2 * _PALM_HALF[2]
    half_len = cfg.finger_length / 2
    pad_z = cfg.finger_length - cfg.pad_length / 2
    bodies, joints, acts, pads, geoms = [], [], [], [], [p + PALM_GEOM]
    for side, sign, body_name, joint_name, act_name, geom_name, pad_name in (
        ("left", 1.0, LEFT_FINGER_BODY, LEFT_FINGER_JOINT, LEFT_FINGER_ACTUATOR,
         LEFT_FINGER_GEOM, LEFT_PAD_GEOM),
        ("right", -1.0, RIGHT_FINGER_BODY, RIGHT_FINGER_JOINT, RIGHT_FINGER_ACTUATOR,
         RIGHT_FINGER_GEOM, RIGHT_PAD_GEOM),
    ):
        # At q = 0 the pad's inner face sits closed_gap/2 from the centre plane; q opens.
        finger = palm.add_body(name=p + body_name,
                               pos=[0, sign * cfg.closed_gap / 2, finger_z0])
        finger.add_joint(
            name=p + joint_name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, sign, 0],
            range=[0.0, cfg.stroke], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=1.0, armature=0.01)
        finger.add_geom(
            name=p + geom_name, type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[_FINGER_HALF_X, _FINGER_HALF_Y, half_len],
            pos=[0, sign * (2 * _PAD_HALF_Y + _FINGER_HALF_Y), half_len],
            mass=cfg.finger_mass * 0.8, rgba=[0.35, 0.35, 0.4, 1],
            contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)
        finger.add_geom(
            name=p + pad_name, type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[_FINGER_HALF_X, _PAD_HALF_Y, cfg.pad_length / 2],
            pos=[0, sign * _PAD_HALF_Y, pad_z], mass=cfg.finger_mass * 0.2,
            rgba=[0.1, 0.1, 0.1, 1], condim=4,
            friction=[cfg.pad_friction, cfg.pad_torsional_friction, 0.001],
            contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)
        act = spec.add_actuator(name=p + act_name, target=p + joint_name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=cfg.kp, kv=cfg.kv)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [0.0, cfg.stroke]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-cfg.force_limit, cfg.force_limit]
        bodies.append(p + body_name)
        joints.append(p + joint_name)
        acts.append(p + act_name)
        pads.append(p + pad_name)
        geoms += [p + geom_name, p + pad_name]

    palm.add_site(name=p + TCP_SITE, pos=[0, 0, tcp_offset(cfg)], size=[0.006, 0, 0],
                  rgba=[1, 0.2, 0.2, 0.6], group=4)
    camera = None
    if cfg.with_camera:
        # Beside the palm (so the fingers frame the view rather than fill it), looking
        # along +z: a MuJoCo camera looks along its own -z, hence the half turn about x,
        # tilted ~15 deg toward the TCP.
        tilt = np.deg2rad(15.0)
        q_flip = np.array([0.0, 1.0, 0.0, 0.0])
        q_tilt = np.array([np.cos(tilt / 2), 0.0, -np.sin(tilt / 2), 0.0])
        q_cam = np.zeros(4)
        mujoco.mju_mulQuat(q_cam, q_flip, q_tilt)
        camera = p + WRIST_CAMERA
        palm.add_camera(name=camera, pos=[_PALM_HALF[0] + 0.01, 0, 0.02],
                        quat=q_cam.tolist(), fovy=cfg.camera_fovy,
                        resolution=list(WRIST_CAMERA_RESOLUTION))
    return GripperNames(
        palm_body=p + PALM_BODY, finger_bodies=tuple(bodies), finger_joints=tuple(joints),
        finger_actuators=tuple(acts), pad_geoms=tuple(pads), geoms=tuple(geoms),
        tcp_site=p + TCP_SITE, camera=camera, config=cfg)


def command_to_ctrl(command: float | np.ndarray, config: GripperConfig | None = None) -> np.ndarray:
    """Map a gripper command in [0, 1] (0 close, 1 open) to finger ctrl targets [m].

    Returns shape ``(..., 2)``: the same target for the left and right finger. Commands
    outside [0, 1] are clipped.
    """
    cfg = config or GripperConfig()
    q = np.clip(np.asarray(command, dtype=float), 0.0, 1.0) * cfg.stroke
    return np.stack([q, q], axis=-1)


def opening_from_qpos(finger_qpos: np.ndarray, config: GripperConfig | None = None) -> float:
    """Opening in [0, 1] (0 closed, 1 fully open) from the two finger positions [m], shape (2,)."""
    cfg = config or GripperConfig()
    return float(np.clip(np.mean(finger_qpos) / cfg.stroke, 0.0, 1.0))


class GripperHandle:
    """Ids of one gripper in a compiled model, resolved once; fast ctrl writes and reads.

    Args:
      model: compiled model holding the gripper.
      names: names returned by :func:`add_parallel_gripper` (pre-robot-prefix).
      prefix: robot prefix the scene added on attach (``"<robot_id>/"``, or ``""``).
    """

    def __init__(self, model: mujoco.MjModel, names: GripperNames, prefix: str = "") -> None:
        self.config = names.config
        try:
            self.actuator_ids = np.array(
                [model.actuator(prefix + n).id for n in names.finger_actuators])
            jids = [model.joint(prefix + n).id for n in names.finger_joints]
            self.tcp_site_id = model.site(prefix + names.tcp_site).id
            self.pad_geom_ids = np.array([model.geom(prefix + n).id for n in names.pad_geoms])
            self.geom_ids = np.array([model.geom(prefix + n).id for n in names.geoms])
            self.camera_id = (model.camera(prefix + names.camera).id
                              if names.camera is not None else -1)
        except KeyError as err:
            raise ModelError(f"gripper element missing from model (prefix {prefix!r}): {err}") from err
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in jids])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in jids])

    def set_command(self, data: mujoco.MjData, command: float) -> None:
        """Write finger targets for a command in [0, 1] (0 close, 1 open)."""
        data.ctrl[self.actuator_ids] = np.clip(command, 0.0, 1.0) * self.config.stroke

    def opening(self, data: mujoco.MjData) -> float:
        """Current opening in [0, 1] from the finger joint positions."""
        return opening_from_qpos(data.qpos[self.qpos_adr], self.config)

    def gap(self, data: mujoco.MjData) -> float:
        """Current gap between the pads [m]."""
        return float(np.sum(data.qpos[self.qpos_adr]) + self.config.closed_gap)
