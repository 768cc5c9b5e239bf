"""Builds the restaurant ``MjSpec`` from a :class:`~worlds.layout.Layout` and a seed.

Robots are supplied by the caller as robot specs (``worlds`` knows nothing of robot types):
each is attached under the prefix ``f"{robot_id}/"`` at the pose the caller gives.
Prop placement is drawn from ``numpy.random.default_rng(seed)`` by rejection sampling on each
surface, so the same seed gives the same restaurant and different seeds differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from worlds import constants as world_consts
from worlds import props as world_props
from worlds.geometry import yaw_quat
from worlds.guests import GUEST_RADIUS
from worlds.layout import CounterSpec, Layout, LayoutError, TableSpec

BOX = mujoco.mjtGeom.mjGEOM_BOX
CYL = mujoco.mjtGeom.mjGEOM_CYLINDER
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE

TIMESTEP = 0.002  # physics step [s]; implicitfast is stable at this step with our position gains
SITE_GROUP = 5  # sites live in a group renderers hide by default
GUEST_PARK_X_OFFSET = 2.5  # guests wait this far outside the west wall before they enter [m]


@dataclass(frozen=True)
class RobotMount:
    """A robot to attach: its standalone spec, root body name and world pose."""

    robot_id: str  # e.g. "g1_0"; becomes the name prefix "g1_0/"
    spec: mujoco.MjSpec  # standalone robot spec (see agents/<type>/model.py: build())
    root_body: str  # name of the robot's root body inside ``spec``
    pos: tuple[float, float, float]  # root body position [m]
    yaw: float = 0.0  # root body heading [rad]


@dataclass(frozen=True)
class SceneManifest:
    """What was placed where: prop body names per surface, and the guest count."""

    props: dict[str, tuple[str, ...]]  # surface name ("table_0", "tea_bar", ...) -> prop body names
    n_guests: int
    robots: tuple[str, ...]


# Which props each surface starts with. Tables are ``table_<i>``; counters use station names.
def _surface_contents(n_tables: int) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for i in range(n_tables):
        items = [world_consts.CUP, world_consts.PLATE]
        if i == 0:
            items += [world_consts.BOTTLE]
        if i == 1:
            items += [world_consts.FRUIT, world_consts.FRUIT]
        if i == 2:
            items += [world_consts.BIN]
        out[world_consts.table_body(i)] = items
    out[world_consts.PASS_COUNTER] = [world_consts.STEAMER, world_consts.STEAMER, world_consts.TRAY]
    # Kitchen 0 holds the kitchen's station arm: its plating (plate + fruit) and the cup rack (a bin)
    # stand here too, where the arm reaches.
    out[world_consts.KITCHEN_0] = [world_consts.STEAMER, world_consts.STEAMER, world_consts.PLATE, world_consts.FRUIT,
                                   world_consts.FRUIT, world_consts.BIN]
    out[world_consts.KITCHEN_1] = [world_consts.PLATE, world_consts.FRUIT, world_consts.FRUIT]
    out[world_consts.TEA_BAR] = [world_consts.TEAPOT, world_consts.CUP, world_consts.CUP, world_consts.TEA_CANISTER,
                                 world_consts.TEA_CANISTER, world_consts.BOTTLE]
    out[world_consts.DISH_RETURN] = [world_consts.BIN]
    return out


def _static(body, gtype, size, pos, rgba, name=None, **kw):
    g = body.add_geom(type=gtype, size=list(size) + [0.0] * (3 - len(size)), pos=list(pos), rgba=list(rgba),
                      contype=world_consts.STATIC_CONTYPE, conaffinity=world_consts.STATIC_CONAFFINITY, **kw)
    if name:
        g.name = name
    return g


def _add_assets(spec: mujoco.MjSpec) -> None:
    spec.add_texture(name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                     rgb1=[0.62, 0.5, 0.38], rgb2=[0.56, 0.44, 0.33])
    mat = spec.add_material(name="floor_mat", texrepeat=[12, 8], reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"


def _add_room(spec: mujoco.MjSpec, lay: Layout) -> None:
    wb = spec.worldbody
    wb.add_geom(name=world_consts.FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE,
                size=[lay.half_length + 4, lay.half_width + 2, 0.05], material="floor_mat",
                contype=world_consts.STATIC_CONTYPE, conaffinity=world_consts.STATIC_CONAFFINITY)
    wall = (0.93, 0.9, 0.84, 1)
    t, h = 0.06, lay.wall_height / 2
    L, W = lay.half_length, lay.half_width
    _static(wb, BOX, (L + t, t, h), (0, W + t, h), wall, f"{world_consts.WALL_PREFIX}_north")
    # The south wall is a low cut-away so the overview camera sees into the room.
    _static(wb, BOX, (L + t, t, 0.2), (0, -W - t, 0.2), wall, f"{world_consts.WALL_PREFIX}_south")
    _static(wb, BOX, (t, W, h), (L + t, 0, h), wall, f"{world_consts.WALL_PREFIX}_east")
    seg = (W - lay.entrance_half_width) / 2
    for sgn, tag in ((1, "nw"), (-1, "sw")):
        _static(wb, BOX, (t, seg, h), (-L - t, sgn * (lay.entrance_half_width + seg), h), wall,
                f"{world_consts.WALL_PREFIX}_{tag}")
    # Interior walls (the default plan's kitchen partition north of the pass counter, leaving the pass open).
    for i, (px, py, phx, phy) in enumerate(lay.partitions):
        _static(wb, BOX, (phx, phy, h), (px, py, h), wall, f"{world_consts.WALL_PREFIX}_kitchen" + (f"_{i}" if i else ""))
    ex, ey = lay.entrance_point
    wb.add_geom(type=BOX, size=[0.5, lay.entrance_half_width * 0.9, 0.002], pos=[ex - 0.3, ey, 0.002],
                rgba=[0.55, 0.1, 0.1, 1], contype=0, conaffinity=0)
    wb.add_site(name=world_consts.approach_site(world_consts.ENTRANCE), pos=[ex, ey, 0.0], size=[0.05, 0, 0],
                group=SITE_GROUP)


def _add_table(spec: mujoco.MjSpec, i: int, t: TableSpec) -> None:
    wood, leg = (0.55, 0.36, 0.22, 1), (0.25, 0.18, 0.12, 1)
    body = spec.worldbody.add_body(name=world_consts.table_body(i), pos=[t.x, t.y, 0])
    _static(body, BOX, (t.half_x, t.half_y, 0.02), (0, 0, t.height - 0.02), wood)
    _static(body, CYL, (0.05, (t.height - 0.04) / 2), (0, 0, (t.height - 0.04) / 2), leg)
    _static(body, CYL, (0.28, 0.015), (0, 0, 0.015), leg)
    body.add_site(name=world_consts.table_top_site(i), pos=[0, 0, t.height], size=[0.02, 0, 0], group=SITE_GROUP)
    chair, cushion = (0.3, 0.2, 0.13, 1), (0.7, 0.18, 0.15, 1)
    for j, (dx, dy, face) in enumerate(t.seat_offsets()):
        c = spec.worldbody.add_body(name=f"{world_consts.table_body(i)}/chair_{j}", pos=[t.x + dx, t.y + dy, 0],
                                    quat=yaw_quat(face))
        _static(c, BOX, (0.2, 0.2, 0.025), (0, 0, 0.45), cushion)
        # Two leg panels rather than four legs: half the drawn geoms, same footprint.
        for lx in (0.17, -0.17):
            _static(c, BOX, (0.015, 0.18, 0.21), (lx, 0, 0.21), chair)
        _static(c, BOX, (0.02, 0.2, 0.22), (-0.19, 0, 0.7), chair)
        c.add_site(name=world_consts.seat_site(i, j), pos=[0.02, 0, 0.475], size=[0.02, 0, 0], group=SITE_GROUP)
    for j, (px, py) in enumerate(t.place_offsets()):
        body.add_site(name=world_consts.place_site(i, j), pos=[px, py, t.height], size=[0.02, 0, 0], group=SITE_GROUP)
    sx, sy, syaw = t.service_pose()
    spec.worldbody.add_site(name=world_consts.approach_site(world_consts.table_body(i)), pos=[sx, sy, 0.0],
                            quat=yaw_quat(syaw), size=[0.05, 0, 0], group=SITE_GROUP)


def _add_counter(spec: mujoco.MjSpec, c: CounterSpec) -> None:
    steel, top = (0.6, 0.62, 0.65, 1), (0.82, 0.83, 0.85, 1)
    if c.name in (world_consts.TEA_BAR,):
        steel, top = (0.4, 0.25, 0.15, 1), (0.6, 0.42, 0.26, 1)
    body = spec.worldbody.add_body(name=c.name, pos=[c.x, c.y, 0])
    _static(body, BOX, (c.half_x, c.half_y, c.height / 2 - 0.015), (0, 0, c.height / 2 - 0.015), steel)
    _static(body, BOX, (c.half_x + 0.01, c.half_y + 0.01, 0.015), (0, 0, c.height - 0.015), top)
    body.add_site(name=world_consts.station_site(c.name), pos=[0, 0, c.height], size=[0.02, 0, 0], group=SITE_GROUP)
    ax, ay, ayaw = c.approach_point()
    spec.worldbody.add_site(name=world_consts.approach_site(c.name), pos=[ax, ay, 0.0], quat=yaw_quat(ayaw),
                            size=[0.05, 0, 0], group=SITE_GROUP)


def _add_docks(spec: mujoco.MjSpec, lay: Layout) -> None:
    for i, (x, y, yaw) in enumerate(lay.docks):
        spec.worldbody.add_geom(type=BOX, size=[0.3, 0.3, 0.003], pos=[x, y, 0.003], quat=yaw_quat(yaw),
                                rgba=[0.15, 0.45, 0.8, 1], contype=0, conaffinity=0)
        spec.worldbody.add_site(name=world_consts.dock_site(i), pos=[x, y, 0.0], quat=yaw_quat(yaw), size=[0.05, 0, 0],
                                group=SITE_GROUP)


def _surface(lay: Layout, name: str) -> tuple[float, float, float, float, float]:
    """(cx, cy, half_x, half_y, top_z) of a surface, with a margin kept from its edges."""
    for i, t in enumerate(lay.tables):
        if name == world_consts.table_body(i):
            return t.x, t.y, t.half_x - 0.08, t.half_y - 0.08, t.height
    c = lay.counter(name)
    return c.x, c.y, c.half_x - 0.07, c.half_y - 0.07, c.height


def _working_side_yaw(lay: Layout, surface: str) -> float:
    """Yaw [rad] of a teapot on ``surface`` (a counter) with its spout (body +x) pointing away from
    the robot that works there and its handle (body -y) to that robot's right: the counter's
    approach yaw turned half round (the default tea bar, worked from the south, gives pi/2)."""
    return lay.counter(surface).approach_yaw + math.pi


@dataclass(frozen=True)
class Placement:
    """Where one prop starts: surface, position of its body origin [m] and yaw [rad]."""

    name: str
    kind: str
    surface: str
    pos: tuple[float, float, float]
    yaw: float


def sample_placements(layout: Layout, rng: np.random.Generator,
                      keepout: dict[str, list[tuple[float, float, float]]] | None = None) -> list[Placement]:
    """Draws every prop's start pose on its surface by rejection sampling (no overlaps).

    The set of props and their surfaces is fixed by the layout; only poses depend on ``rng``,
    so one compiled model serves every seed (the env re-samples poses at each reset).
    """
    keepout = keepout or {}
    counts: dict[str, int] = {}
    out: list[Placement] = []
    for surface, kinds in _surface_contents(len(layout.tables)).items():
        cx, cy, hx, hy, z = _surface(layout, surface)
        taken: list[tuple[float, float, float]] = list(keepout.get(surface, []))
        # Largest first: rejection sampling then rarely fails.
        for kind in sorted(kinds, key=lambda k: -world_props.SPECS[k].radius):
            r = world_props.SPECS[kind].radius + (0.04 if kind == world_consts.TEAPOT else 0.0)
            for _ in range(500):
                x = cx + rng.uniform(-hx + r, hx - r) if hx > r else cx
                y = cy + rng.uniform(-hy + r, hy - r) if hy > r else cy
                if all(math.hypot(x - ox, y - oy) > r + orad + 0.015 for ox, oy, orad in taken):
                    break
            else:
                raise LayoutError(f"cannot place {kind} on {surface}: surface too crowded")
            taken.append((x, y, r))
            i = counts.get(kind, 0)
            counts[kind] = i + 1
            yaw = float(rng.uniform(-math.pi, math.pi))
            if kind == world_consts.TEAPOT:  # handle toward the working side, within +-0.4 rad
                yaw = float(rng.uniform(-0.4, 0.4)) + _working_side_yaw(layout, surface)
            elif kind in (world_consts.TRAY, world_consts.BIN):
                yaw = float(rng.uniform(-0.2, 0.2))
            out.append(Placement(world_consts.prop_body(kind, i), kind, surface, (x, y, z + 0.0005), yaw))
    return out


def rest_qpos(name: str, pos, yaw: float) -> list[tuple[str, list[float]]]:
    """Free-joint qpos (x, y, z, quaternion) of prop ``name`` resting with its bottom centre at
    ``pos`` [m] and heading ``yaw`` [rad]; a steamer's lid comes with it, seated on the basket."""
    quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    out = [(name, [float(pos[0]), float(pos[1]), float(pos[2]), *quat])]
    if name.startswith(world_consts.STEAMER + "_") and "/" not in name:
        out.append((f"{name}/{world_consts.STEAMER_LID_SUFFIX}",
                    [float(pos[0]), float(pos[1]), float(pos[2]) + world_props.STEAMER_SPEC.height + 0.001, *quat]))
    return out


def _add_props(spec: mujoco.MjSpec, placements: list[Placement]) -> dict[str, tuple[str, ...]]:
    wb = spec.worldbody
    placed: dict[str, list[str]] = {}
    for pl in placements:
        name, pos, yaw, kind = pl.name, pl.pos, pl.yaw, pl.kind
        i = int(name.rsplit("_", 1)[1])
        if kind == world_consts.CUP:
            world_props.add_cup(wb, name, pos, yaw)
        elif kind == world_consts.STEAMER:
            world_props.add_steamer(wb, name, pos, yaw)
        elif kind == world_consts.TEAPOT:
            world_props.add_teapot(wb, name, pos, yaw)
        elif kind == world_consts.BOTTLE:
            world_props.add_bottle(wb, name, pos, yaw)
        elif kind == world_consts.FRUIT:
            world_props.add_fruit(wb, name, pos, world_props.FRUIT_COLOURS[i % len(world_props.FRUIT_COLOURS)])
        elif kind == world_consts.PLATE:
            world_props.add_plate(wb, name, pos)
        elif kind == world_consts.TRAY:
            world_props.add_tray(wb, name, pos, yaw)
        elif kind == world_consts.TEA_CANISTER:
            world_props.add_canister(wb, name, pos, list(world_props.TEA_COLOURS.values())[i % 2])
        elif kind == world_consts.BIN:
            world_props.add_bin(wb, name, pos, yaw)
        placed.setdefault(pl.surface, []).append(name)
    return {k: tuple(v) for k, v in placed.items()}


def _add_guests(spec: mujoco.MjSpec, lay: Layout, n: int) -> None:
    """Guests are mocap bodies: kinematic, moved by :mod:`worlds.guests`, felt by robots only."""
    shirts = ((0.2, 0.3, 0.6, 1), (0.6, 0.5, 0.2, 1), (0.3, 0.5, 0.3, 1), (0.5, 0.2, 0.4, 1), (0.7, 0.7, 0.7, 1))
    for i in range(n):
        b = spec.worldbody.add_body(name=world_consts.guest_body(i), mocap=True,
                                    pos=[-lay.half_length - GUEST_PARK_X_OFFSET - 0.6 * (i // 6), -2.5 + 0.8 * (i % 6), 0])
        kw = dict(contype=world_consts.GUEST_CONTYPE, conaffinity=world_consts.GUEST_CONAFFINITY)
        b.add_geom(type=CAPSULE, size=[GUEST_RADIUS, 0.3, 0], pos=[0, 0, 0.75], rgba=list(shirts[i % len(shirts)]), **kw)
        b.add_geom(type=SPHERE, size=[0.1, 0, 0], pos=[0, 0, 1.5], rgba=[0.87, 0.72, 0.6, 1], **kw)
        b.add_geom(type=CAPSULE, size=[0.07, 0.25, 0], pos=[0, 0.09, 0.3], rgba=[0.15, 0.15, 0.2, 1], **kw)
        b.add_geom(type=CAPSULE, size=[0.07, 0.25, 0], pos=[0, -0.09, 0.3], rgba=[0.15, 0.15, 0.2, 1], **kw)


def _add_cameras_and_lights(spec: mujoco.MjSpec, lay: Layout) -> None:
    wb = spec.worldbody
    wb.add_light(name="sun", pos=[0, 0, 6], dir=[0.2, 0.3, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=1,
                 diffuse=[0.55, 0.55, 0.52], specular=[0.1, 0.1, 0.1], ambient=[0.25, 0.25, 0.25])
    wb.add_light(name="fill", pos=[3, -2, 4], dir=[-0.3, 0.3, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=0,
                 diffuse=[0.3, 0.3, 0.3])
    # Overview: from above the south-west corner, looking north-east across the room.
    wb.add_camera(name=world_consts.OVERVIEW_CAMERA, pos=[-2.0, -8.8, 7.8], xyaxes=[1, 0, 0, 0, 0.62, 0.78], fovy=50)
    wb.add_camera(name=world_consts.TOPDOWN_CAMERA, pos=[0, 0, 13], xyaxes=[1, 0, 0, 0, 1, 0], fovy=50)


def configure_physics(spec: mujoco.MjSpec) -> None:
    """The physics options of every scene, the restaurant and a robot's test bench alike."""
    spec.compiler.degree = False
    opt = spec.option
    opt.timestep = TIMESTEP
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Elliptic cones with impratio 10 held objects through fast carries at low friction (FACTS).
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10
    # Sleeping islands: resting props otherwise cost most of the physics (5x measured here).
    opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP


def add_test_floor(spec: mujoco.MjSpec, half_size: float, name: str = world_consts.FLOOR_GEOM) -> None:
    """A grey floor plane and an overhead light, no shadows: a robot's test bench."""
    spec.visual.quality.shadowsize = 0
    spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half_size, half_size, 0.1],
                            rgba=[0.5, 0.5, 0.5, 1])
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], castshadow=False)


def _configure(spec: mujoco.MjSpec) -> None:
    spec.modelname = "restaurant"
    configure_physics(spec)
    spec.visual.quality.shadowsize = 2048  # overview only; policy renderers turn shadows off
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.stat.extent = 8.0
    spec.stat.center = [0, 0, 0.8]


def build_restaurant(layout: Layout, seed: int, robots: tuple[RobotMount, ...] = (), n_guests: int = 8,
                     keepout: dict[str, list[tuple[float, float, float]]] | None = None) -> tuple[mujoco.MjSpec, SceneManifest]:
    """The restaurant with props placed from ``seed`` and ``robots`` attached.

    Args:
        layout: the floor plan.
        seed: prop placement seed.
        robots: robot specs to attach with their world poses.
        n_guests: guest bodies to create (parked outside the entrance until they walk in).
        keepout: per surface, discs (x, y, r) [m] where no prop may be placed (e.g. an arm base).

    Returns: the spec (not compiled) and the manifest of what was placed where.
    """
    if n_guests < 0:
        raise LayoutError(f"n_guests must be >= 0, got {n_guests}")
    spec = mujoco.MjSpec()
    _configure(spec)
    _add_assets(spec)
    _add_room(spec, layout)
    for i, t in enumerate(layout.tables):
        _add_table(spec, i, t)
    for c in layout.counters:
        _add_counter(spec, c)
    _add_docks(spec, layout)
    props = _add_props(spec, sample_placements(layout, np.random.default_rng(seed), keepout))
    _add_guests(spec, layout, n_guests)
    _add_cameras_and_lights(spec, layout)
    ids = []
    for mount in robots:
        if mount.robot_id in ids:
            raise LayoutError(f"duplicate robot id {mount.robot_id!r}")
        ids.append(mount.robot_id)
        root = mount.spec.body(mount.root_body)
        if root is None:
            raise LayoutError(f"robot {mount.robot_id}: spec has no body {mount.root_body!r}")
        frame = spec.worldbody.add_frame(pos=list(mount.pos), quat=yaw_quat(mount.yaw))
        attached = frame.attach_body(root, f"{mount.robot_id}/", "")
        # Robots also collide with guests; furniture and props do not.
        for g in attached.find_all(mujoco.mjtObj.mjOBJ_GEOM):
            g.conaffinity |= world_consts.GUEST_BIT
    return spec, SceneManifest(props=props, n_guests=n_guests, robots=tuple(ids))
