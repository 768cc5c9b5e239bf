"""Names and physical parameters of the tray courier (BellaBot-class delivery robot).

A differential-drive base (~0.5 m footprint) with a rear column, a head display and three
stacked trays with low rims open to the front. The base is modelled as planar joints
(slide x, slide y, hinge yaw) driven by velocity actuators; the adapter only ever commands
velocity along the heading plus a yaw rate, so the motion stays non-holonomic. All names
are unprefixed; the scene adds ``"<robot_id>/"`` on attach.
"""

from __future__ import annotations

# --- bodies, joints, actuators ---------------------------------------------------------
ROOT_BODY = "base"
BASE_X_JOINT = "base_x"
BASE_Y_JOINT = "base_y"
BASE_YAW_JOINT = "base_yaw"
BASE_JOINTS = (BASE_X_JOINT, BASE_Y_JOINT, BASE_YAW_JOINT)
BASE_X_ACTUATOR = "base_x_vel"
BASE_Y_ACTUATOR = "base_y_vel"
BASE_YAW_ACTUATOR = "base_yaw_vel"
ACTUATORS = (BASE_X_ACTUATOR, BASE_Y_ACTUATOR, BASE_YAW_ACTUATOR)

# --- geoms, sites, cameras -------------------------------------------------------------
CHASSIS_GEOM = "chassis"
COLUMN_GEOM = "column"
HEAD_GEOM = "head"
N_TRAYS = 3
TRAY_GEOMS = tuple(f"tray_{i}" for i in range(N_TRAYS))          # bottom to top
TRAY_SITES = tuple(f"tray_{i}_centre" for i in range(N_TRAYS))   # on each tray surface
TRAY_RIM_GEOMS = tuple(tuple(f"tray_{i}_rim_{side}" for side in ("front", "left", "right"))
                       for i in range(N_TRAYS))
WHEEL_GEOMS = ("wheel_left", "wheel_right")   # visual only; the planar joints carry the base
BASE_SITE = "base_centre"                      # on the floor under the yaw axis
FRONT_CAMERA = "front_cam"
FLOOR_GEOM = "floor"                           # only in standalone_scene()

# --- geometry [m] ----------------------------------------------------------------------
CHASSIS_RADIUS = 0.25
CHASSIS_BOTTOM = 0.015     # ground clearance: the chassis never rubs the floor
CHASSIS_TOP = 0.28
COLUMN_X = -0.185          # column centre behind the yaw axis
COLUMN_HALF = (0.045, 0.14, 0.46)
HEAD_HEIGHT = 1.20
HEIGHT = 1.28              # top of the head
TRAY_HEIGHTS = (0.46, 0.72, 0.98)   # tray top surfaces
TRAY_CENTRE_X = 0.03
TRAY_HALF = (0.16, 0.19, 0.008)     # plate half sizes (depth, width, thickness)
RIM_HEIGHT = 0.015         # low rim: plates and cups ride by friction, the rim catches slips
RIM_HALF_THICKNESS = 0.004
TRAY_FRICTION = 0.9        # rubber tray mat
# Radius of the circle about the yaw axis that contains the whole robot in plan view.
FOOTPRINT_RADIUS = 0.28

# --- masses [kg] -----------------------------------------------------------------------
CHASSIS_MASS = 32.0        # batteries and drive units sit low
COLUMN_MASS = 8.0
HEAD_MASS = 2.5
TRAY_MASS = 0.8

# --- drive limits ----------------------------------------------------------------------
MAX_SPEED = 0.8            # [m/s]
MAX_YAW_RATE = 1.5         # [rad/s]
MAX_ACCEL = 0.8            # [m/s²], controller limit: cups on trays ride by friction
MAX_YAW_ACCEL = 2.0        # [rad/s²]
# Velocity loop gains and force limits of the planar actuators: a ~0.05 s velocity time
# constant, force capped near 2 m/s² so that even a raw step command stays gentle.
LINEAR_KV = 900.0          # [N·s/m]
LINEAR_FORCE_LIMIT = 95.0  # [N]
YAW_KV = 40.0              # [N·m·s/rad]
YAW_TORQUE_LIMIT = 8.0     # [N·m]
