"""Constants of the simulator ↔ policy interface (fixed; see the brief of issue 4).

One G1 observation at one control step (20 Hz, dt = 0.05 s):
  images `ego`, `left_wrist`, `right_wrist`: (64, 64, 3) uint8 RGB;
  `left_state`, `right_state`: (8,) float32 = 7 joint angles [rad] + gripper opening
  in [0, 1] (0 closed, 1 open).
Action chunk per arm: (H, 8) float32 = 7 absolute joint targets [rad] + gripper command
in [0, 1]; receding-horizon execution of the first 8 steps.
"""

from __future__ import annotations

CONTROL_HZ: float = 20.0
"""Control rate of the G1 [Hz]."""
CONTROL_DT: float = 1.0 / CONTROL_HZ
"""Control period [s] (0.05)."""

IMAGE_SIZE: int = 64
"""Side of every camera image [px]."""
VIEW_KEYS: tuple[str, str, str] = ("ego", "left_wrist", "right_wrist")
"""Observation keys of the three views, in the order of the paper's V = [V_ego, V_L, V_R]."""
STATE_KEYS: tuple[str, str] = ("left_state", "right_state")
"""Observation keys of the two arms' proprioception."""
STATE_DIM: int = 8
"""Per-arm state / action width: 7 joints [rad] + 1 gripper in [0, 1]."""
NUM_JOINTS: int = 7
"""Arm joints per arm."""
GRIPPER_INDEX: int = 7
"""Index of the gripper entry in a per-arm state or action vector."""

DEFAULT_HORIZON: int = 16
"""Default action-chunk length H [steps]."""
DEFAULT_EXEC_STEPS: int = 8
"""Steps of a chunk executed before re-planning (receding horizon)."""

ROUTE_CLASSES: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (1, 1))
"""φ(c) of the paper: class 0 = left only, 1 = right only, 2 = dual."""
ROUTE_NAMES: tuple[str, str, str] = ("left", "right", "dual")
"""Names of the three route classes, index = class."""
NO_MATCH: tuple[int, int] = (0, 0)
"""The rule parser's internal no-match code [0, 0] (never a valid intent)."""

TASK_NAMES: tuple[str, ...] = (
    "steamer_delivery_left",
    "steamer_delivery_right",
    "bottle_grasping",
    "fruit_grasping",
    "tea_pouring",
    "green_tea",
    "black_tea",
    "collaborative_tea",
    "desktop_organization",
    "take_from_courier",
    "hand_to_courier",
    "wipe_table",
    "restock_cups",
    "desktop_organization_left",
    "desktop_organization_right",
)
"""G1 task names; a task's index here is its task id (new tasks are appended: ids never move)."""

TRANSFER_TASKS: tuple[str, ...] = ("desktop_organization_left", "desktop_organization_right")
"""One-arm modes of a bimanual task, for the dual-to-single transfer study: evaluated, never in the
default recipe's demonstrations (``taoda demos --task all`` and ``taoda eval --tasks all`` leave them out)."""


def route_to_class(route: tuple[int, int] | list[int]) -> int:
    """Map a route vector [r_L, r_R] ∈ {[1,0],[0,1],[1,1]} to its class (0, 1, 2)."""
    key = (int(route[0]), int(route[1]))
    if key not in ROUTE_CLASSES:
        raise ValueError(f"route must be one of [1, 0], [0, 1], [1, 1]; got {list(key)}")
    return ROUTE_CLASSES.index(key)


def class_to_route(cls: int) -> tuple[int, int]:
    """φ(c): map a route class (0, 1, 2) to its vector [r_L, r_R]."""
    if cls not in (0, 1, 2):
        raise ValueError(f"route class must be 0, 1 or 2; got {cls}")
    return ROUTE_CLASSES[cls]
