"""MJCF names and physical parameters of the G1 dual-arm wheeled humanoid (AgiBot G1 class).

All names are unprefixed; in a scene they become ``f"{robot_id}/{NAME}"``. Arm element names
are built by :func:`arm_name` so the left and right arms differ only by their side prefix.
"""

from __future__ import annotations

import math

ROOT_BODY = "base"
BASE_JOINTS = ("base_x", "base_y", "base_yaw")  # slide x, slide y, hinge z of the holonomic base
BASE_ACTUATORS = ("base_x_act", "base_y_act", "base_yaw_act")
TORSO_BODY = "torso"
TORSO_JOINT = "torso_lift"  # slide z: the waist lift raises shoulders, head and arms together
TORSO_ACTUATOR = "torso_lift_act"
HEAD_BODY = "head"
HEAD_CAMERA = "head_cam"
CHASSIS_GEOM = "chassis"

SIDES = ("left", "right")
ARM_JOINT_SUFFIXES = (
    "shoulder_pitch", "shoulder_yaw", "upper_arm_roll", "elbow", "forearm_roll", "wrist_pitch", "wrist_yaw",
)
ARM_DOF = 7


def side_prefix(side: str) -> str:
    """Name prefix of one arm's elements (also the gripper's ``name_prefix``)."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    return f"{side}_"


def arm_name(side: str, suffix: str) -> str:
    return side_prefix(side) + suffix


def arm_joints(side: str) -> tuple[str, ...]:
    return tuple(arm_name(side, s) for s in ARM_JOINT_SUFFIXES)


def arm_actuators(side: str) -> tuple[str, ...]:
    return tuple(arm_name(side, s + "_act") for s in ARM_JOINT_SUFFIXES)


def shoulder_body(side: str) -> str:
    return arm_name(side, "shoulder_mount")


def flange_body(side: str) -> str:
    return arm_name(side, "flange")


# Geometry [m]. Shoulder height puts a 0.75 m table top and a 0.9 m counter mid-workspace.
BASE_HALF = (0.32, 0.26, 0.14)  # chassis half extents
BASE_Z = 0.16  # chassis centre height
TORSO_HEIGHT = 0.92  # top of the torso column above the floor
SHOULDER_Z = 1.02  # shoulder joint height: the waist lift set for table and counter work
SHOULDER_X = 0.06  # shoulder forward offset from the base centre
SHOULDER_Y = 0.21  # lateral offset of each shoulder
UPPER_ARM = 0.32  # shoulder to elbow
FOREARM = 0.28  # elbow to wrist
WRIST_TO_FLANGE = 0.07
HEAD_Z = 1.32
HEAD_PITCH = math.radians(50)  # head camera looks down toward the work surface
HEAD_CAMERA_FOVY = 70.0  # [deg]
POLICY_RESOLUTION = (64, 64)  # (width, height) of the three policy views [px]

# Joint ranges [rad], in ARM_JOINT_SUFFIXES order; the same for both arms (yaw mirrored in model.py).
ARM_RANGES = (
    (-2.0, 2.6),  # shoulder pitch (+: arm down)
    (-0.6, 2.0),  # shoulder yaw (+: toward the body midline for the left arm after mirroring)
    (-2.8, 2.8),  # upper arm roll
    (-0.1, 2.8),  # elbow (+: flex)
    (-2.8, 2.8),  # forearm roll
    (-1.8, 1.8),  # wrist pitch
    (-1.6, 1.6),  # wrist yaw
)
# Position gains [N m / rad] and damping [N m s / rad]; links carry gravity compensation, as a
# real arm controller does, so position error comes from held loads and dynamics only.
ARM_KP = (400.0, 400.0, 200.0, 300.0, 80.0, 80.0, 60.0)
ARM_KV = (40.0, 40.0, 20.0, 30.0, 6.0, 6.0, 5.0)
ARM_ARMATURE = (0.1, 0.1, 0.05, 0.08, 0.02, 0.02, 0.02)
ARM_LINK_MASS = (1.6, 1.2, 1.1, 0.9, 0.6, 0.4)  # upper arm ... wrist links [kg]
ARM_HOME = (0.85, 0.0, 0.0, 2.6, 0.0, 1.6, 0.0)  # tucked: hands 0.38 m ahead at 1.05 m, clear of table and counter tops
BASE_MASS = 60.0  # [kg]
BASE_KP = (30000.0, 30000.0, 8000.0)
BASE_KV = (5000.0, 5000.0, 1500.0)
TORSO_LIFT_RANGE = (0.0, 0.3)  # waist lift above the lowest setting [m]
TORSO_KP, TORSO_KV = 20000.0, 2500.0  # [N/m], [N s/m]
TORSO_MAX_SPEED = 0.15  # [m/s]
COUNTER_LIFT = 0.15  # lift for counter work (0.9 m tops); tables (0.75 m) work at 0 [m]
BASE_MAX_SPEED = 0.6  # [m/s]
BASE_MAX_YAW_RATE = 1.0  # [rad/s]
ROBOT_RADIUS = 0.42  # footprint radius for planning [m]
