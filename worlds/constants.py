"""Every MJCF name of the restaurant scene (robots keep theirs in ``agents/<type>/constants.py``).

Upper layers never spell a scene name as a string literal: they import it from here or ask
:class:`worlds.view.SceneView`.
"""

from __future__ import annotations

# Cameras.
OVERVIEW_CAMERA = "overview"
TOPDOWN_CAMERA = "topdown"

# Static furniture: per-instance names are built with these helpers so the format lives here.
FLOOR_GEOM = "floor"
WALL_PREFIX = "wall"


def table_body(i: int) -> str:
    return f"table_{i}"


def table_top_site(i: int) -> str:
    """Site at the centre of table ``i``'s top surface (z = top height)."""
    return f"table_{i}/top"


def seat_site(table: int, seat: int) -> str:
    """Site where a seated guest's pelvis rests, at chair ``seat`` of table ``table``."""
    return f"table_{table}/seat_{seat}"


def place_site(table: int, seat: int) -> str:
    """Site on the table top in front of seat ``seat``: where that guest's dish goes."""
    return f"table_{table}/place_{seat}"


def station_site(station: str) -> str:
    """Working-surface site of a named station (counter top centre)."""
    return f"{station}/top"


def approach_site(station: str) -> str:
    """Floor site where a mobile robot stands to work at ``station``."""
    return f"{station}/approach"


def prop_body(kind: str, i: int) -> str:
    return f"{kind}_{i}"


def guest_body(i: int) -> str:
    return f"guest_{i}"


# Named stations of the floor plan (besides the dining tables).
ENTRANCE = "entrance"
TEA_BAR = "tea_bar"
KITCHEN_0 = "kitchen_0"
KITCHEN_1 = "kitchen_1"
PASS_COUNTER = "pass_counter"
DISH_RETURN = "dish_return"
COUNTER_STATIONS = (TEA_BAR, KITCHEN_0, KITCHEN_1, PASS_COUNTER, DISH_RETURN)


def dock_site(i: int) -> str:
    return f"dock_{i}"


# Prop kinds (body names are ``f"{kind}_{i}"``; lids are ``f"{kind}_{i}/lid"`` bodies).
STEAMER = "steamer"
STEAMER_LID_SUFFIX = "lid"
TEAPOT_SPOUT_SUFFIX = "spout"  # site ``f"{teapot}/{TEAPOT_SPOUT_SUFFIX}"`` at the spout tip
TEAPOT = "teapot"
CUP = "cup"
BOTTLE = "bottle"
FRUIT = "fruit"
PLATE = "plate"
TRAY = "tray"
TEA_CANISTER = "tea_canister"
BIN = "bin"
PROP_KINDS = (STEAMER, TEAPOT, CUP, BOTTLE, FRUIT, PLATE, TRAY, TEA_CANISTER, BIN)

# Contact bit masks. Furniture and props use MuJoCo's default (1, 1); robot links use
# contype 2 / conaffinity 1 (agents/gripper.py) so an arm does not collide with itself.
# Guests collide with robots only: they walk between chairs, and a robot touching a guest is
# a failure the scorer must see. The scene adds GUEST_BIT to every robot geom's conaffinity.
STATIC_CONTYPE, STATIC_CONAFFINITY = 1, 1
GUEST_BIT = 4
GUEST_CONTYPE, GUEST_CONAFFINITY = GUEST_BIT, 0
