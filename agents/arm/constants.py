"""Names and physical parameters of the fixed 6-DoF station arm (UR5e class).

Kinematics follow a UR5e body chain (shoulder 0.163 m above the mount, 0.425 m upper arm,
0.392 m forearm, three wrist joints), which gives the flange a reach of ~0.85 m; the shared
parallel gripper (``agents.gripper``) sits on the flange with its approach axis along the
last joint axis. All names are unprefixed; the scene adds ``"<robot_id>/"`` on attach.
"""

from __future__ import annotations

import math

from agents import gripper as _gripper

# --- bodies ---------------------------------------------------------------------------
ROOT_BODY = "base"            # mounting base; the scene places it on a counter top
SHOULDER_BODY = "shoulder_link"
UPPER_ARM_BODY = "upper_arm_link"
FOREARM_BODY = "forearm_link"
WRIST_1_BODY = "wrist_1_link"
WRIST_2_BODY = "wrist_2_link"
WRIST_3_BODY = "wrist_3_link"  # flange; the gripper palm is its child
LINK_BODIES = (SHOULDER_BODY, UPPER_ARM_BODY, FOREARM_BODY, WRIST_1_BODY, WRIST_2_BODY,
               WRIST_3_BODY)

# --- joints and actuators (ordered: this order is the action order) --------------------
SHOULDER_PAN_JOINT = "shoulder_pan"
SHOULDER_LIFT_JOINT = "shoulder_lift"
ELBOW_JOINT = "elbow"
WRIST_1_JOINT = "wrist_1"
WRIST_2_JOINT = "wrist_2"
WRIST_3_JOINT = "wrist_3"
ARM_JOINTS = (SHOULDER_PAN_JOINT, SHOULDER_LIFT_JOINT, ELBOW_JOINT, WRIST_1_JOINT,
              WRIST_2_JOINT, WRIST_3_JOINT)
ARM_ACTUATORS = tuple(f"{j}_act" for j in ARM_JOINTS)

# --- gripper (names from the shared builder; the arm uses no extra prefix) ---------------
GRIPPER_PREFIX = ""
TCP_SITE = GRIPPER_PREFIX + _gripper.TCP_SITE
GRIPPER_ACTUATORS = tuple(GRIPPER_PREFIX + a for a in _gripper.FINGER_ACTUATORS)
GRIPPER_JOINTS = tuple(GRIPPER_PREFIX + j for j in _gripper.FINGER_JOINTS)
ACTUATORS = ARM_ACTUATORS + GRIPPER_ACTUATORS

# --- sites and cameras ----------------------------------------------------------------
BASE_SITE = "base_site"        # on the mounting face (z = 0), for the scene to align to
OVERVIEW_CAMERA = "overview_cam"  # fixed view of the work area, on the base
FLOOR_GEOM = "floor"           # only in standalone_scene()

# --- kinematics [m] --------------------------------------------------------------------
SHOULDER_HEIGHT = 0.163
SHOULDER_OFFSET = 0.138
UPPER_ARM_LENGTH = 0.425
ELBOW_OFFSET = 0.131
FOREARM_LENGTH = 0.392
WRIST_1_OFFSET = 0.127
WRIST_2_LENGTH = 0.100
FLANGE_OFFSET = 0.100
REACH = UPPER_ARM_LENGTH + FOREARM_LENGTH  # shoulder to wrist centre, ~0.82 m

# --- masses [kg] (UR5e datasheet split) ------------------------------------------------
BASE_MASS = 4.0
LINK_MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1889)

# --- joint limits [rad] and control ---------------------------------------------------
# UR joints turn ±360°, the elbow ±180°; the pan is kept to ±350° so IK never sits on a
# wrap-around seam.
JOINT_RANGES = (
    (-6.1, 6.1), (-2 * math.pi, 2 * math.pi), (-math.pi, math.pi),
    (-2 * math.pi, 2 * math.pi), (-2 * math.pi, 2 * math.pi), (-2 * math.pi, 2 * math.pi))
# Position gains: UR5e-class "size 3" joints (base, shoulder, elbow) and "size 1" wrists,
# as in MuJoCo Menagerie's universal_robots_ur5e; kv lower than Menagerie so tracking lag
# (kv/kp * velocity) stays small while implicitfast keeps it stable.
KP = (2000.0, 2000.0, 2000.0, 500.0, 500.0, 500.0)          # [N·m/rad]
KV = (200.0, 200.0, 200.0, 50.0, 50.0, 50.0)                 # [N·m·s/rad]
FORCE_LIMITS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)       # [N·m]
ARMATURE = 0.1                                               # reflected rotor inertia [kg·m²]
JOINT_DAMPING = 1.0                                          # [N·m·s/rad]
MAX_JOINT_SPEED = 1.5                                        # used by interpolation [rad/s]

# UR "home": upper arm up, forearm forward, tool pointing straight down.
HOME_QPOS = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
