"""Service props built with ``MjSpec``: realistic sizes [m] and masses [kg].

Every prop is a free body whose geoms carry explicit masses, so the total mass is the real
object's and not a density guess. Hollow props (cups, steamer baskets, bins) are rings of wall
boxes on a base so that things can sit inside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from worlds import constants as world_consts

BOX = mujoco.mjtGeom.mjGEOM_BOX
CYL = mujoco.mjtGeom.mjGEOM_CYLINDER
SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
ELLIPSOID = mujoco.mjtGeom.mjGEOM_ELLIPSOID


@dataclass(frozen=True)
class PropSpec:
    """Dimensions of a prop kind."""

    kind: str  # one of ``worlds.constants.PROP_KINDS``
    radius: float  # footprint radius (or half diagonal) [m]
    height: float  # total height [m]
    mass: float  # total mass [kg]


CUP_SPEC = PropSpec(world_consts.CUP, 0.038, 0.09, 0.25)
# The cup's collision wall [m]: thicker than a porcelain cup's, because a closed jaw's pad sinks 3-6 mm into it
# (soft contact): into a 4 mm wall it went more than half through, the contact then pushed it from the inside, and
# the opening jaw dragged the cup off the counter (one_world_service trials 21, 44, 81, 89: restock_cups).
CUP_WALL = 0.008
STEAMER_SPEC = PropSpec(world_consts.STEAMER, 0.045, 0.05, 0.20)  # small dim-sum basket with dumplings
STEAMER_LID_SPEC = PropSpec(world_consts.STEAMER, 0.047, 0.02, 0.05)
# Locating skirt under the lid, inside the basket's wall (inner radius 0.040): radius, height
# [m], mass [kg]; it ends 1.3 cm above the dumplings.
STEAMER_LID_SKIRT = (0.038, 0.007, 0.005)
TEAPOT_SPEC = PropSpec(world_consts.TEAPOT, 0.06, 0.11, 0.60)  # with tea
TEAPOT_HANDLE_HALF_LENGTH = 0.04  # the stick handle's half length along -y [m]
TEAPOT_HANDLE_Z = 0.06  # handle axis height above the pot's bottom [m]
TEAPOT_FILL_HEIGHT = 0.075  # tea fill line above the bottom: 2 cm below the spout tip, pours past ~20 degrees [m]
BOTTLE_SPEC = PropSpec(world_consts.BOTTLE, 0.033, 0.20, 0.50)
FRUIT_SPEC = PropSpec(world_consts.FRUIT, 0.038, 0.076, 0.18)
PLATE_SPEC = PropSpec(world_consts.PLATE, 0.11, 0.016, 0.40)
TRAY_SPEC = PropSpec(world_consts.TRAY, 0.22, 0.03, 0.60)
CANISTER_SPEC = PropSpec(world_consts.TEA_CANISTER, 0.035, 0.10, 0.20)
BIN_SPEC = PropSpec(world_consts.BIN, 0.16, 0.12, 0.80)
SPECS = {s.kind: s for s in (CUP_SPEC, STEAMER_SPEC, TEAPOT_SPEC, BOTTLE_SPEC, FRUIT_SPEC,
                             PLATE_SPEC, TRAY_SPEC, CANISTER_SPEC, BIN_SPEC)}

PROP_FRICTION = (1.0, 0.01, 0.001)


def _free_body(parent: mujoco.MjsBody, name: str, pos, yaw: float = 0.0) -> mujoco.MjsBody:
    quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    body = parent.add_body(name=name, pos=list(pos), quat=quat)
    body.add_freejoint(name=f"{name}/free")
    return body


def _geom(body, gtype, size, pos=(0, 0, 0), mass=0.05, rgba=(0.8, 0.8, 0.8, 1.0), quat=None, name=None):
    kw = dict(type=gtype, size=list(size) + [0.0] * (3 - len(size)), pos=list(pos), mass=mass,
              rgba=list(rgba), friction=list(PROP_FRICTION),
              contype=world_consts.STATIC_CONTYPE, conaffinity=world_consts.STATIC_CONAFFINITY)
    if quat is not None:
        kw["quat"] = list(quat)
    if name is not None:
        kw["name"] = name
    return body.add_geom(**kw)


COLLISION_ONLY_GROUP = 3  # renderers hide group 3 by default


def _ring(body, radius, z0, height, thickness, mass, rgba, n=10):
    """``n`` wall boxes on a circle: the side wall of a hollow round prop.

    The boxes collide but are not drawn; one visual cylinder stands in for them, because
    software rendering cost grows with the number of drawn geoms.
    """
    half_w = radius * math.tan(math.pi / n) + 1e-3
    for k in range(n):
        a = 2 * math.pi * k / n
        r = radius - thickness / 2
        g = _geom(body, BOX, (thickness / 2, half_w, height / 2),
                  pos=(r * math.cos(a), r * math.sin(a), z0 + height / 2), mass=mass / n, rgba=rgba,
                  quat=(math.cos(a / 2), 0, 0, math.sin(a / 2)))
        g.group = COLLISION_ONLY_GROUP
    body.add_geom(type=CYL, size=[radius, height / 2, 0], pos=[0, 0, z0 + height / 2], rgba=list(rgba),
                  contype=0, conaffinity=0, mass=0.0)


def add_cup(parent, name, pos, yaw=0.0, rgba=(0.95, 0.95, 0.92, 1)) -> mujoco.MjsBody:
    """Tea cup: 7.6 cm outer diameter, 9 cm tall, 0.25 kg; hollow (tea can land inside)."""
    s = CUP_SPEC
    b = _free_body(parent, name, pos, yaw)
    _geom(b, CYL, (s.radius, 0.004), pos=(0, 0, 0.004), mass=0.08, rgba=rgba)
    _ring(b, s.radius, 0.008, s.height - 0.008, CUP_WALL, s.mass - 0.08, rgba)
    return b


def add_steamer(parent, name, pos, yaw=0.0) -> tuple[mujoco.MjsBody, mujoco.MjsBody]:
    """Bamboo steamer basket (9 cm, dumplings inside) and its lid, a separate free body."""
    s, sl = STEAMER_SPEC, STEAMER_LID_SPEC
    bamboo = (0.82, 0.67, 0.42, 1)
    b = _free_body(parent, name, pos, yaw)
    _geom(b, CYL, (s.radius, 0.004), pos=(0, 0, 0.004), mass=0.05, rgba=bamboo)
    _ring(b, s.radius, 0.008, s.height - 0.008, 0.005, 0.09, bamboo)
    for k in range(3):  # dumplings
        a = 2 * math.pi * k / 3
        _geom(b, ELLIPSOID, (0.015, 0.015, 0.011), pos=(0.018 * math.cos(a), 0.018 * math.sin(a), 0.019),
              mass=0.02, rgba=(0.97, 0.95, 0.88, 1))
    lid_pos = (pos[0], pos[1], pos[2] + s.height + 0.001)
    lid = _free_body(parent, f"{name}/{world_consts.STEAMER_LID_SUFFIX}", lid_pos, yaw)
    _geom(lid, CYL, (sl.radius, sl.height / 2), pos=(0, 0, sl.height / 2), mass=sl.mass - STEAMER_LID_SKIRT[2],
          rgba=(0.76, 0.6, 0.36, 1))
    # A steamer lid nests in its basket: a flat lid on the 5 mm rim alone crept off it on
    # friction during arm carries (soft contacts slip a little under any sideways load).
    r, h, m = STEAMER_LID_SKIRT
    skirt = _geom(lid, CYL, (r, h / 2), pos=(0, 0, -h / 2), mass=m, rgba=(0.76, 0.6, 0.36, 1))
    skirt.group = COLLISION_ONLY_GROUP
    return b, lid


def add_teapot(parent, name, pos, yaw=0.0) -> mujoco.MjsBody:
    """Side-handle teapot (kyusu) with tea, 0.6 kg: spout along +x, a stick handle along -y.

    The handle points at 90 degrees to the spout, as on a Japanese kyusu: a hand that holds the
    handle pours by rolling its wrist about the handle's axis, so the pot turns in the grip's
    plane instead of twisting about the fingers' contact normal.
    """
    s = TEAPOT_SPEC
    clay = (0.45, 0.22, 0.15, 1)
    b = _free_body(parent, name, pos, yaw)
    _geom(b, CYL, (s.radius, 0.04), pos=(0, 0, 0.04), mass=0.47, rgba=clay)
    _geom(b, ELLIPSOID, (s.radius, s.radius, 0.03), pos=(0, 0, 0.08), mass=0.08, rgba=clay)
    _geom(b, CAPSULE, (0.008, 0.035), pos=(s.radius + 0.025, 0, 0.07), mass=0.02, rgba=clay,
          quat=(math.cos(-0.5), 0, math.sin(-0.5), 0))
    # A box handle: box-box contacts give the pads several contact points, so the grip holds torque.
    _geom(b, BOX, (0.009, TEAPOT_HANDLE_HALF_LENGTH, 0.012),
          pos=(0, -s.radius - TEAPOT_HANDLE_HALF_LENGTH + 0.005, TEAPOT_HANDLE_Z), mass=0.03, rgba=clay)
    b.add_site(name=f"{name}/{world_consts.TEAPOT_SPOUT_SUFFIX}", pos=[s.radius + 0.055, 0, 0.095], size=[0.005, 0, 0],
               group=5)
    return b


def add_bottle(parent, name, pos, yaw=0.0, rgba=(0.2, 0.55, 0.35, 0.9)) -> mujoco.MjsBody:
    s = BOTTLE_SPEC
    b = _free_body(parent, name, pos, yaw)
    _geom(b, CYL, (s.radius, 0.07), pos=(0, 0, 0.07), mass=0.42, rgba=rgba)
    _geom(b, CYL, (0.013, 0.03), pos=(0, 0, 0.17), mass=0.06, rgba=rgba)
    _geom(b, CYL, (0.014, 0.006), pos=(0, 0, 0.2), mass=0.02, rgba=(0.9, 0.9, 0.9, 1))
    return b


def add_fruit(parent, name, pos, rgba=(0.85, 0.15, 0.1, 1)) -> mujoco.MjsBody:
    s = FRUIT_SPEC
    b = _free_body(parent, name, pos)
    _geom(b, SPHERE, (s.radius,), pos=(0, 0, s.radius), mass=s.mass, rgba=rgba)
    return b


def add_plate(parent, name, pos) -> mujoco.MjsBody:
    s = PLATE_SPEC
    b = _free_body(parent, name, pos)
    _geom(b, CYL, (s.radius * 0.7, 0.004), pos=(0, 0, 0.004), mass=0.25, rgba=(0.97, 0.97, 0.97, 1))
    _ring(b, s.radius, 0.004, 0.012, 0.03, 0.15, (0.97, 0.97, 0.97, 1), n=12)
    return b


def _open_box(parent, name, pos, yaw, half_x, half_y, wall_height, base_mass, wall_mass, rgba) -> mujoco.MjsBody:
    """A rectangular base with four 1 cm walls: trays and bins."""
    b = _free_body(parent, name, pos, yaw)
    _geom(b, BOX, (half_x, half_y, 0.005), pos=(0, 0, 0.005), mass=base_mass, rgba=rgba)
    t = 0.005
    for sx, sy, hx, hy in ((half_x - t, 0, t, half_y), (-half_x + t, 0, t, half_y),
                           (0, half_y - t, half_x, t), (0, -half_y + t, half_x, t)):
        _geom(b, BOX, (hx, hy, wall_height / 2), pos=(sx, sy, 0.01 + wall_height / 2), mass=wall_mass, rgba=rgba)
    return b


def add_tray(parent, name, pos, yaw=0.0) -> mujoco.MjsBody:
    """Serving tray 40 x 30 cm with a 2 cm rim."""
    return _open_box(parent, name, pos, yaw, 0.2, 0.15, 0.02, 0.4, 0.05, (0.35, 0.2, 0.1, 1))


def add_canister(parent, name, pos, rgba=(0.15, 0.45, 0.2, 1)) -> mujoco.MjsBody:
    s = CANISTER_SPEC
    b = _free_body(parent, name, pos)
    _geom(b, CYL, (s.radius, s.height / 2), pos=(0, 0, s.height / 2), mass=s.mass, rgba=rgba)
    return b


def add_bin(parent, name, pos, yaw=0.0) -> mujoco.MjsBody:
    """Open bussing bin 32 x 24 x 12 cm for clearing a table."""
    return _open_box(parent, name, pos, yaw, 0.16, 0.12, 0.11, 0.4, 0.1, (0.3, 0.32, 0.36, 1))


FRUIT_COLOURS = ((0.85, 0.15, 0.1, 1), (0.95, 0.55, 0.1, 1), (0.55, 0.8, 0.2, 1))
TEA_COLOURS = {"green": (0.15, 0.45, 0.2, 1), "black": (0.12, 0.08, 0.06, 1)}


def jitter(rng: np.random.Generator, half: float) -> tuple[float, float]:
    """A uniform planar offset in [-half, half]^2 [m]."""
    return tuple(rng.uniform(-half, half, size=2))
