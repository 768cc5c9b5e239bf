"""Service-task definitions: :class:`TaskSpec`, :class:`TaskState` and reusable predicates.

A task is data: who does it, which arm (G1), its parameters, a time budget, the instruction
pool, and ground-truth predicates over MuJoCo state. Predicates have the signature
``(model, data, view, params, state) -> bool`` and read the simulator only (positions,
orientations, contacts) plus the per-episode counters of :class:`TaskState` for what the
scene does not model as bodies yet (liquid, wiping coverage). The scorer calls them; the
scheduler never does (DESIGN: the scheduler never reads simulator state).

Props' body origins sit at their bottom centre (``worlds.props``), so a prop at rest on a
surface has body ``z`` ≈ the surface height.
"""

from __future__ import annotations

import dataclasses
import math
import re
import string
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol

import mujoco
import numpy as np

from agents.courier import constants as courier_consts
from worlds import constants as world_consts
from worlds.view import SceneView

ROBOT_TYPES = ("g1", "courier", "arm")
ARM_MODES = ("left", "right", "dual", "scene")
SIDES = ("left", "right")
# Explicit arm expressions (DAIR stage 1 matches these); spatial words such as "on your left"
# are deliberately not matched: they locate an object, they do not choose an arm.
EXPLICIT_ARM_PATTERN = re.compile(r"\b(left hand|left arm|right hand|right arm|both arms|both hands)\b", re.I)

UPRIGHT_TOL = math.radians(20.0)  # success needs the prop within this tilt of vertical [rad]
TIPPED_TOL = math.radians(60.0)  # past this tilt a prop has fallen over: a failure [rad]
SURFACE_Z_TOL = 0.025  # body z within this of a surface top counts as resting on it [m]
DROP_MARGIN = 0.05  # below (lowest resting surface - this) a prop has been dropped [m]

Predicate = Callable[[mujoco.MjModel, mujoco.MjData, SceneView, Mapping[str, Any], "TaskState"], bool]


BODIES = "bodies"  # the parameter key of the bodies a one-world trial binds to a task's roles


@dataclass
class TaskState:
    """Per-episode counters for what the scene does not model as bodies yet.

    Tea and drinks are not particles in the scene yet (FACTS: particles cost ~5x per 20): each
    task's ``counter`` (``worlds.liquid``'s pour and leaf models, the wipe coverage, the cooking
    timer) counts what lands in and out of the cup here. Mutable on purpose: the episode updates
    it every tick, whoever acts (expert, TAO-DA or an outside policy).
    """

    spill_count: int = 0  # liquid particles (or analytic drops) that landed outside the cup
    liquid_in_cup: int = 0  # liquid particles that landed inside the target cup
    leaves_in_pot: int = 0  # tea-leaf portions that landed inside the teapot
    wiped_fraction: float = 0.0  # fraction of the table top swept by a gripper, in [0, 1]
    cook_seconds: float = 0.0  # time the steamer has stood on the cooking spot so far [s]
    carried_seconds: float = 0.0  # time a courier's load has ridden its tray so far [s]
    on_table: tuple[str, ...] | None = None  # wipe_table: the props on the table as the wipe began, to stay there


class Counter(Protocol):
    """What a task counts that the scene has no bodies for, from the simulator state (ground truth)."""

    def update(self, data: Any, state: TaskState, dt: float) -> None:
        """Advance by ``dt`` [s] from ``data`` (an ``mujoco.MjData`` after a step) into ``state``."""


LAYOUT_INDEXES = ("tables", "seats", "docks", "guests")  # what a per-layout parameter indexes


def layout_choices(what: str, layout, n_guests: int | None = None) -> tuple[int, ...] | None:
    """The indexes a ``per_layout`` parameter takes on ``layout`` (a :class:`worlds.layout.Layout`):
    every table, the seats every table has, every dock; "guests": every guest body of a world of
    ``n_guests`` (None: not known, the library's own choices stand)."""
    if what == "tables":
        return tuple(range(len(layout.tables)))
    if what == "seats":
        return tuple(range(min(t.seats for t in layout.tables)))
    if what == "guests":
        return tuple(range(n_guests)) if n_guests else None
    return tuple(range(len(layout.docks)))


@dataclass(frozen=True)
class ParamSpec:
    """One episode parameter of a task: its allowed values and default."""

    name: str  # parameter name, a Python identifier ("table", "side", ...)
    choices: tuple  # every allowed value (of the default floor plan, for a ``per_layout`` one)
    default: Any  # value used when an episode does not set it; one of ``choices``
    doc: str = ""  # what it selects, with units where it has any
    per_layout: str | None = None  # "tables" / "seats" / "docks": an index whose choices the floor plan sets
    words: tuple[str, ...] | None = None  # how an instruction names each choice (aligned with ``choices``);
    #   None: by its value ("table {table}" -> "table 2")

    def __post_init__(self) -> None:
        if self.per_layout not in (None, *LAYOUT_INDEXES):
            raise ValueError(f"ParamSpec.per_layout of {self.name!r} must be one of {LAYOUT_INDEXES} or None, "
                             f"got {self.per_layout!r}")
        if not self.name.isidentifier():
            raise ValueError(f"ParamSpec.name must be an identifier, got {self.name!r}")
        if not isinstance(self.choices, tuple) or not self.choices:
            raise ValueError(f"ParamSpec.choices of {self.name!r} must be a non-empty tuple")
        if self.default not in self.choices:
            raise ValueError(f"ParamSpec.default of {self.name!r}: {self.default!r} is not one of {self.choices}")
        if self.words is not None and (not isinstance(self.words, tuple) or len(self.words) != len(self.choices)
                                       or not all(isinstance(w, str) and w.strip() for w in self.words)):
            raise ValueError(f"ParamSpec.words of {self.name!r} must name each of its {len(self.choices)} choices "
                             f"with a non-empty str, got {self.words!r}")

    def word(self, value: Any) -> Any:
        """How an instruction names ``value``: its word, or the value itself."""
        return value if self.words is None else self.words[self.choices.index(value)]


@dataclass(frozen=True)
class TaskSpec:
    """One service task of the library (see ``restaurant.tasks.registry.TASKS``)."""

    name: str  # registry name, snake_case; the scheduler refers to tasks by it
    robot_types: tuple[str, ...]  # robot types that perform it, from ROBOT_TYPES
    arm_mode: str | None  # G1 tasks: "left" / "right" / "dual" / "scene"; None for non-G1 tasks
    params: tuple[ParamSpec, ...]  # parameter schema; "scene" tasks must have a "side" parameter
    time_budget: float  # time the task may take before it counts as failed [s]
    instructions: tuple[str, ...]  # equivalent phrasings; ``{param}`` placeholders are filled per episode
    success: Predicate  # True once the task is done (ground truth)
    failures: tuple[tuple[str, Predicate], ...]  # (reason, predicate): any True ends the task as failed
    target: Callable[[SceneView, Mapping[str, Any]], str | None] = field(default=lambda view, p: None)
    # ^ body name of the prop the task moves (for experts and tests), or None
    objects: Callable[[SceneView, Mapping[str, Any]], list[str]] | None = None
    # ^ the props the task handles, the moved one first (e.g. teapot and cup); None = [target] or [].
    #   Their poses are the demonstrations' ground-truth targets (encoder pretraining, the ceiling study)
    doc: str = ""  # one line: what "done" means, and what the scene lacks if anything
    counter: Callable[[Any, Mapping[str, Any], str], Counter] | None = None
    # ^ (env, params, robot id) -> what the task counts into TaskState after every physics step (the tea
    #   stream, the leaves, the swept area, the time on the hot spot): the scorer's, whoever acts

    def for_layout(self, layout, n_guests: int | None = None) -> "TaskSpec":
        """This task on floor plan ``layout`` in a world of ``n_guests`` guest bodies: each ``per_layout``
        parameter takes the plan's (or the world's) indexes (the default plan's and the staged scene's are the
        ones written in the library, so there nothing changes); a default the plan lacks becomes its last index."""
        params = []
        for p in self.params:
            choices = None if p.per_layout is None else layout_choices(p.per_layout, layout, n_guests)
            if choices is not None:
                p = dataclasses.replace(p, choices=choices, default=p.default if p.default in choices else choices[-1])
            params.append(p)
        params_t = tuple(params)
        return self if params_t == self.params else dataclasses.replace(self, params=params_t)

    def handled_objects(self, view: SceneView, p: Mapping[str, Any]) -> list[str]:
        """Body names of the props the task handles, the moved one first (see ``objects``)."""
        if self.objects is not None:
            return list(self.objects(view, p))
        t = self.target(view, p)
        return [t] if t else []

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[a-z][a-z0-9_]*", self.name or ""):
            raise ValueError(f"TaskSpec.name must be snake_case, got {self.name!r}")
        if not isinstance(self.robot_types, tuple) or not self.robot_types \
                or any(t not in ROBOT_TYPES for t in self.robot_types):
            raise ValueError(f"TaskSpec.robot_types of {self.name}: expected a non-empty tuple from "
                             f"{ROBOT_TYPES}, got {self.robot_types!r}")
        is_g1 = "g1" in self.robot_types
        if is_g1 and self.arm_mode not in ARM_MODES:
            raise ValueError(f"TaskSpec.arm_mode of {self.name}: a G1 task needs one of {ARM_MODES}, "
                             f"got {self.arm_mode!r}")
        if not is_g1 and self.arm_mode is not None:
            raise ValueError(f"TaskSpec.arm_mode of {self.name}: only G1 tasks have an arm mode, got {self.arm_mode!r}")
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise ValueError(f"TaskSpec.params of {self.name}: duplicate names in {names}")
        if self.arm_mode == "scene":
            side = next((p for p in self.params if p.name == "side"), None)
            if side is None or set(side.choices) != set(SIDES):
                raise ValueError(f"TaskSpec.params of {self.name}: a 'scene' task needs a 'side' "
                                 f"parameter with choices {SIDES}")
        if not (isinstance(self.time_budget, (int, float)) and 0 < self.time_budget <= 600):
            raise ValueError(f"TaskSpec.time_budget of {self.name} must be in (0, 600] s, got {self.time_budget!r}")
        if not isinstance(self.instructions, tuple) or not self.instructions \
                or any(not isinstance(s, str) or not s.strip() for s in self.instructions):
            raise ValueError(f"TaskSpec.instructions of {self.name} must be a non-empty tuple of non-empty str")
        for s in self.instructions:
            fields = {f for _, f, _, _ in string.Formatter().parse(s) if f}
            if not fields <= set(names):
                raise ValueError(f"TaskSpec.instructions of {self.name}: {s!r} uses {sorted(fields - set(names))}, "
                                 f"not parameters {names}")
        if is_g1:
            # Checked on the filled-in pool: "{side} hand" is explicit once the side is known.
            explicit = [s for s in self.instruction_pool() if EXPLICIT_ARM_PATTERN.search(s)]
            if not explicit or len(explicit) == len(self.instructions):
                raise ValueError(f"TaskSpec.instructions of {self.name}: a G1 task needs at least one explicit-arm "
                                 f"and one implicit phrasing ({len(explicit)} of {len(self.instructions)} explicit)")
        if not callable(self.success):
            raise ValueError(f"TaskSpec.success of {self.name} must be callable")
        if not isinstance(self.failures, tuple) or any(
                not (isinstance(f, tuple) and len(f) == 2 and isinstance(f[0], str) and callable(f[1]))
                for f in self.failures):
            raise ValueError(f"TaskSpec.failures of {self.name} must be a tuple of (reason, predicate) pairs")
        if len({r for r, _ in self.failures}) != len(self.failures):
            raise ValueError(f"TaskSpec.failures of {self.name}: duplicate reasons")
        if not callable(self.target):
            raise ValueError(f"TaskSpec.target of {self.name} must be callable")
        if self.objects is not None and not callable(self.objects):
            raise ValueError(f"TaskSpec.objects of {self.name} must be callable or None")

    # --- parameters -----------------------------------------------------------------------
    def default_params(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.params}

    def resolve(self, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Defaults overlaid with ``params``; an unknown name or a value outside its choices raises.
        ``bodies`` (role -> body name, bound by a one-world trial: ``library.bound``) passes through."""
        out = self.default_params()
        for k, v in (params or {}).items():
            if k == BODIES:
                out[k] = dict(v)
                continue
            spec = next((p for p in self.params if p.name == k), None)
            if spec is None:
                raise ValueError(f"task {self.name}: unknown parameter {k!r}; parameters are {sorted(out)}")
            if v not in spec.choices:
                raise ValueError(f"task {self.name}: parameter {k}={v!r} is not one of {spec.choices}")
            out[k] = v
        return out

    # --- routing and language -------------------------------------------------------------
    def route_label(self, params: Mapping[str, Any] | None = None) -> tuple[int, int]:
        """DAIR route label ``r = [r_L, r_R]`` of an episode: which arms act.

        For ``scene`` tasks the arm is the one on the side of the workspace where the object
        lies, given by the episode's ``side`` parameter (see :func:`workspace_side`).
        """
        if self.arm_mode is None:
            raise ValueError(f"task {self.name} is not a G1 task: it has no route label")
        p = self.resolve(params)
        mode = p["side"] if self.arm_mode == "scene" else self.arm_mode
        return {"left": (1, 0), "right": (0, 1), "dual": (1, 1)}[mode]

    def instruction_pool(self, params: Mapping[str, Any] | None = None) -> tuple[str, ...]:
        """The instruction phrasings with this episode's parameters filled in."""
        p = self.resolve(params)
        named = {**p, **{q.name: q.word(p[q.name]) for q in self.params}}
        return tuple(s.format(**named) for s in self.instructions)

    def sample_instruction(self, rng: np.random.Generator, params: Mapping[str, Any] | None = None) -> str:
        pool = self.instruction_pool(params)
        return pool[int(rng.integers(len(pool)))]

    # --- predicates -----------------------------------------------------------------------
    def is_success(self, model, data, view: SceneView, params=None, state: TaskState | None = None) -> bool:
        return bool(self.success(model, data, view, self.resolve(params), state or TaskState()))

    def failure(self, model, data, view: SceneView, params=None, state: TaskState | None = None) -> str | None:
        """The reason of the first failure predicate that holds, or None."""
        p, s = self.resolve(params), state or TaskState()
        for reason, pred in self.failures:
            if pred(model, data, view, p, s):
                return reason
        return None


# --- geometry helpers -----------------------------------------------------------------------
def tilt(quat: np.ndarray) -> float:
    """Angle between a body's z axis and world +z [rad], from its (w, x, y, z) quaternion."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (x * x + y * y))))


def upright(quat: np.ndarray, tol: float = UPRIGHT_TOL) -> bool:
    """True when the body's z axis is within ``tol`` [rad] of world +z."""
    return tilt(quat) <= tol


def object_in_region(pos: np.ndarray, centre: np.ndarray, half_extents: np.ndarray,
                     frame: np.ndarray | None = None) -> bool:
    """True when ``pos`` (3,) [m] lies in the box ``centre`` ± ``half_extents`` (3,) [m].

    ``frame`` (3, 3) is the box's rotation (columns = its axes in the world); world-aligned if None.
    """
    d = np.asarray(pos, float) - np.asarray(centre, float)
    if frame is not None:
        d = np.asarray(frame).reshape(3, 3).T @ d
    return bool(np.all(np.abs(d) <= np.asarray(half_extents, float)))


def workspace_side(base_pose: np.ndarray, point: np.ndarray) -> str:
    """Which arm's workspace ``point`` (x, y [m]) is in for a base at (x [m], y [m], yaw [rad]).

    The arm on the object's side acts in "scene" tasks; left is the base's +y.
    """
    dx, dy = point[0] - base_pose[0], point[1] - base_pose[1]
    lateral = -math.sin(base_pose[2]) * dx + math.cos(base_pose[2]) * dy
    return "left" if lateral >= 0 else "right"


def surface_box(view: SceneView, surface: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), half extents (2,)) of a table top or counter top [m]; centre z = top height."""
    lay = view.layout
    for i, t in enumerate(lay.tables):
        if surface == world_consts.table_body(i):
            return np.array([t.x, t.y, t.height]), np.array([t.half_x, t.half_y])
    c = lay.counter(surface)
    return np.array([c.x, c.y, c.height]), np.array([c.half_x, c.half_y])


def prop_pose(data: mujoco.MjData, view: SceneView, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) [m], quaternion (4,)) of a prop's free joint (valid without mj_forward)."""
    a = view.props[name].qpos
    return data.qpos[a:a + 3].copy(), data.qpos[a + 3:a + 7].copy()


def on_surface(data: mujoco.MjData, view: SceneView, name: str, surface: str, z_tol: float = SURFACE_Z_TOL) -> bool:
    """True when prop ``name`` rests on ``surface`` (a table ``table_<i>`` or a station name)."""
    pos, _ = prop_pose(data, view, name)
    centre, half = surface_box(view, surface)
    return object_in_region(pos, centre, [half[0], half[1], z_tol])


def near_site(data: mujoco.MjData, view: SceneView, name: str, site_pos: np.ndarray,
              radius: float, z_tol: float = SURFACE_Z_TOL) -> bool:
    """True when prop ``name`` is within ``radius`` [m] of ``site_pos`` in plan and ``z_tol`` [m] in height."""
    pos, _ = prop_pose(data, view, name)
    return math.hypot(*(pos[:2] - site_pos[:2])) <= radius and abs(pos[2] - site_pos[2]) <= z_tol


def resting_heights(view: SceneView) -> list[float]:
    """Heights of every surface a prop may legitimately rest on [m]: tables, counters, courier trays."""
    return ([t.height for t in view.layout.tables] + [c.height for c in view.layout.counters]
            + list(courier_consts.TRAY_HEIGHTS))


def dropped(data: mujoco.MjData, view: SceneView, names: list[str] | None = None,
            margin: float = DROP_MARGIN) -> list[str]:
    """Props (of ``names``, default all) whose bottom lies below the lowest resting surface minus ``margin``.

    No prop belongs lower than the courier's bottom tray (0.46 m) or a table (0.75 m): one below
    that has fallen, whether it lies on the floor or is still falling. A prop that falls onto a
    chair seat (0.475 m) is above the bound and not caught: the bound must stay under the tray.
    """
    floor = min(resting_heights(view)) - margin
    names = list(view.props) if names is None else names
    return [n for n in names if data.qpos[view.props[n].qpos + 2] < floor]


def robot_touches_guest(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """True when any contact pairs a guest geom with a robot geom.

    Guest geoms carry ``GUEST_BIT`` in contype; the scene adds it to every robot geom's
    conaffinity, and nothing else has it, so such a contact is a robot touching a guest.
    """
    if data.ncon == 0:
        return False
    g = data.contact.geom[:data.ncon]
    ct, ca = model.geom_contype, model.geom_conaffinity
    bit = world_consts.GUEST_BIT
    a = ((ct[g[:, 0]] & bit) != 0) & ((ca[g[:, 1]] & bit) != 0)
    b = ((ct[g[:, 1]] & bit) != 0) & ((ca[g[:, 0]] & bit) != 0)
    return bool(np.any(a | b))


def in_container(data: mujoco.MjData, view: SceneView, name: str, container: str,
                 inner_half: tuple[float, float], height: float) -> bool:
    """True when prop ``name``'s bottom lies inside ``container``'s footprint and below its rim.

    ``inner_half``: the container's inner half extents in its own frame [m]; ``height``: rim height [m].
    """
    pos, _ = prop_pose(data, view, name)
    cpos, cquat = prop_pose(data, view, container)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, cquat)
    centre = cpos + mat.reshape(3, 3)[:, 2] * (height / 2)
    return object_in_region(pos, centre, [inner_half[0], inner_half[1], height / 2 + 0.005], mat.reshape(3, 3))


def started_on(view: SceneView, kind: str, surface: str) -> list[str]:
    """Body names of the props of ``kind`` that start on ``surface`` (fixed by the scene, not the seed)."""
    return [p.name for p in view.props_of(kind) if p.surface == surface]
