"""Scenario files: one YAML file says everything a full-service trial needs.

The file is checked at its boundary by pydantic models (unknown keys refused, types strict),
then turned into frozen dataclasses; the ``service`` section is handed to the scheduler's own
:meth:`scheduler.config.ServiceConfig.from_dict`, whose checks are not repeated here. What only
the scenario can check is checked here: the robots of the scenario and of the service agree,
every station exists in the floor plan, every task on the menu has a capable robot type in
the fleet, every G1 policy names something that can be loaded.

Every problem raises :class:`restaurant.errors.ScenarioError` with ONE line that starts with
the dotted path of the field, e.g.
``robots[2].type: unknown robot type 'g2' (expected one of arm, courier, g1)``; a value it
quotes is cut to ``scheduler.config.QUOTE_LIMIT`` characters.

The file itself is read with limits: at most ``MAX_FILE_BYTES`` of text, no duplicate keys
(the last would silently win), at most ``MAX_VALUES`` values once YAML aliases are expanded
(an alias bomb is refused, not expanded) and ``MAX_DEPTH`` levels of nesting. Every count and
size has an upper bound (``MAX_*`` here and in ``scheduler.config``; listed in the README).
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any

import pydantic
import yaml
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr

from restaurant.errors import ScenarioError
from scheduler.config import MAX_ROBOTS, MAX_TIME_S, TABLE_PLACEHOLDER, ServiceConfig, check_service_data, quote
from scheduler.errors import SchedulerConfigError
from worlds import constants as world_consts
from worlds.layout import LAYOUTS, CounterSpec, Layout, LayoutError, TableSpec, default_layout, layout_by_name

ROBOT_TYPES = ("arm", "courier", "g1")  # sorted: messages list them in this order
EXPERT = "expert"  # the scripted oracle policy, available to every robot type
PHYSICS_DT = 0.002  # the one physics step of the restaurant (env.EnvConfig) [s]
CHECKPOINT_SUFFIXES = (".safetensors", ".json")
# The files of a checkpoint folder (taoda_policy.checkpoint CONFIG_FILE / WEIGHTS_FILE; named
# here so that validating a scenario does not import torch).
CHECKPOINT_FILES = ("config.json", "model.safetensors")
OUTSIDE_PREFIX = "py:"  # an outside policy: "py:MODULE:CLASS" or "py:FILE.py:CLASS" (a BasePolicy; G1 only)
ZENOH_PREFIX = "zenoh:"  # a policy served over Zenoh (`taoda serve`): "zenoh:ENDPOINT" or "zenoh:NAME@ENDPOINT"
ZENOH_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/[^\s@]+$")

# Upper bounds (a bigger value is refused; see also scheduler.config's MAX_*).
MAX_TRIALS = 10_000  # trials of a run (the paper ran 101)
MAX_SEED = 2**63 - 1  # a scenario seed: a signed 64-bit integer
MAX_GUESTS = 32  # guest bodies in the MuJoCo scene
MAX_BARRIER_S = 600.0  # bus.barrier_timeout_s [s wall clock]
MAX_DELAY_TICKS = 100  # bus.faults.max_delay_ticks [ticks]
MAX_NAME = 100  # characters of the scenario name
MAX_FILE_BYTES = 1 << 20  # a scenario file (the default one is ~10 kB)
MAX_VALUES = 100_000  # values in the parsed file, YAML aliases expanded
MAX_DEPTH = 32  # nesting levels of the parsed file
MAX_LAYOUT_PARTS = 64  # tables, counters, docks, arm mounts or interior walls of a floor plan written in the file


# -- file boundary: pydantic models ------------------------------------------------------
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


Number = StrictFloat | StrictInt  # YAML writes 1 for 1.0; a string is never a number
_Str = Annotated[StrictStr, Field(max_length=200)]  # a name: policy, robot id, type, dispatcher
_PathStr = Annotated[StrictStr, Field(max_length=4096)]  # a file path


class _RobotIn(_Strict):
    id: _Str
    type: _Str
    policy: _Str | None = None


class _BusFaultsIn(_Strict):
    drop: Number = 0.0
    delay: Number = 0.0
    max_delay_ticks: StrictInt = 3
    duplicate: Number = 0.0
    reorder: Number = 0.0


class _BusIn(_Strict):
    zenoh_config: _PathStr | None = None
    barrier_timeout_s: Number = 5.0
    faults: _BusFaultsIn | None = None


class _TableIn(_Strict):
    """A table: its centre; the other fields default to :class:`worlds.layout.TableSpec`'s."""

    x: Number
    y: Number
    half_x: Number | None = None
    half_y: Number | None = None
    height: Number | None = None
    seats: StrictInt | None = None
    service_distance: Number | None = None


class _CounterIn(_Strict):
    """A counter station: name, centre and half extents; the rest default to :class:`worlds.layout.CounterSpec`'s."""

    name: _Str
    x: Number
    y: Number
    half_x: Number
    half_y: Number
    height: Number | None = None
    approach_yaw: Number | None = None
    approach_distance: Number | None = None


_Vec3 = Annotated[list[Number], Field(min_length=3, max_length=3)]
_Vec4 = Annotated[list[Number], Field(min_length=4, max_length=4)]


class _ArmMountIn(_Strict):
    station: _Str  # the counter the arm is bolted to
    dx: Number  # base offset from the counter's centre [m]
    dy: Number
    yaw: Number  # base heading [rad]


class _LayoutIn(_Strict):
    """A floor plan written in the file: a shipped plan (``base``) with any of its parts replaced."""

    base: _Str = "default"
    half_length: Number | None = None
    half_width: Number | None = None
    wall_height: Number | None = None
    entrance_half_width: Number | None = None
    tables: Annotated[list[_TableIn], Field(max_length=MAX_LAYOUT_PARTS)] | None = None
    counters: Annotated[list[_CounterIn], Field(max_length=MAX_LAYOUT_PARTS)] | None = None
    docks: Annotated[list[_Vec3], Field(max_length=MAX_LAYOUT_PARTS)] | None = None
    parks: Annotated[list[_Vec3], Field(max_length=MAX_LAYOUT_PARTS)] | None = None
    arm_mounts: Annotated[list[_ArmMountIn], Field(max_length=MAX_LAYOUT_PARTS)] | None = None
    partitions: Annotated[list[_Vec4], Field(max_length=MAX_LAYOUT_PARTS)] | None = None
    dining_area: _Vec4 | None = None


class _ScenarioIn(_Strict):
    name: _Str
    seed: StrictInt
    trials: StrictInt = 101
    robots: list[_RobotIn]
    policies: dict[_Str, _Str] = {}
    policy_latency_s: dict[_Str, Number] = {}
    control_dt: Number = 0.05
    tick_s: Number = 0.5
    dispatcher: _Str = "earliest_finish"
    trial_time_budget_s: Number
    n_guests: StrictInt = 8
    record: StrictBool = False
    world: StrictBool = False
    service: dict[_Str, Any]
    bus: _BusIn = _BusIn()
    layout: Any = "default"  # a shipped plan's name or a _LayoutIn mapping: checked by build_layout


def _loc(loc: tuple[Any, ...]) -> str:
    """pydantic's ``('robots', 2, 'type')`` as ``robots[2].type``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _pydantic_line(err: pydantic.ValidationError, model: type[BaseModel]) -> str:
    """The first validation error as one line naming the field."""
    errors = err.errors()
    # An unknown key first: a misspelt key also shows up as a missing one, and the
    # misspelling is the cause.
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    # A union (float | int) reports one error per member; the location's last part is the
    # member's name, which a user never wrote.
    loc = tuple(p for p in e["loc"] if p not in ("float", "int", "str", "bool"))
    path = _loc(loc)
    if e["type"] == "extra_forbidden":
        owner: Any = model
        for p in loc[:-1]:
            if isinstance(p, int):
                continue
            ann = owner.model_fields[p].annotation
            owner = next((a for a in (ann, *getattr(ann, "__args__", ())) if isinstance(a, type) and issubclass(a, BaseModel)), None)
            if owner is None:
                return f"{path}: unknown key"
        return f"{path}: unknown key (valid keys: {', '.join(sorted(owner.model_fields))})"
    if e["type"] == "missing":
        return f"{path}: required"
    msg = e["msg"]
    msg = msg[0].lower() + msg[1:]
    return f"{path}: {msg}, got {quote(e['input'])}"


# -- the validated scenario --------------------------------------------------------------
@dataclass(frozen=True)
class RobotEntry:
    """One robot of the scenario and the policy that drives it."""

    id: str  # robot id, the same as in the service's fleet (e.g. "g1_0")
    type: str  # robot type: "g1" | "courier" | "arm"
    policy: str  # "expert", a taoda_policy REGISTRY name, a checkpoint path, or py:FILE.py:CLASS / py:MODULE:CLASS (g1 only)


@dataclass(frozen=True)
class BusSpec:
    """How the robots and the scheduler talk (scheduler.bus.BusConfig takes these)."""

    zenoh_config: str | None  # path of a Zenoh JSON5 config file; None = in-process loopback peer
    barrier_timeout_s: float  # bound of the deterministic tick barrier [s wall clock]
    faults: Any = None  # scheduler.bus.FaultSpec: seeded drop / delay / duplicate / reorder, or None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: everything a full-service trial runner needs."""

    name: str  # scenario name; with the seed it names the recording and the report
    seed: int  # root seed; every trial's seed derives from it
    trials: int  # default number of full-service trials of a run
    robots: tuple[RobotEntry, ...]  # the fleet with the resolved policy of each robot
    policy_latency_s: Mapping[str, float]  # policy -> modelled inference latency [s sim]
    control_dt: float  # control period [s]; a multiple of the 0.002 s physics step
    tick_s: float  # scheduler / bus tick [s sim]; a multiple of control_dt (robots step control_dt inside)
    dispatcher: str  # scheduler.dispatch registry name
    trial_time_budget_s: float  # sim time after which an unfinished trial fails [s]
    n_guests: int  # guest bodies in the scene
    record: bool  # write a Rerun recording of each trial
    service: ServiceConfig  # the scheduler's service (stations, menu, arrivals, rules)
    bus: BusSpec  # the Zenoh bus settings
    source: str | None = None  # file it was read from; None for a built one
    layout: Layout = field(default_factory=default_layout)  # the floor plan the restaurant is built from
    world: bool = False  # a trial runs in one shared world (restaurant.world_trial), not staged episodes

    def latency(self, robot_id: str) -> float:
        """Inference latency of ``robot_id``'s policy [s sim]; 0 when not configured."""
        policy = next(r.policy for r in self.robots if r.id == robot_id)
        return float(self.policy_latency_s.get(policy, 0.0))

    def trial_seed(self, index: int) -> int:
        """Seed of trial ``index``: independent streams per trial, fixed by the scenario seed."""
        import numpy as np

        if index < 0:
            raise ScenarioError(f"trial index must be >= 0, got {index}")
        return int(np.random.SeedSequence([self.seed, index]).generate_state(1, dtype=np.uint32)[0])

    def task_types(self) -> tuple[str, ...]:
        """Every task-library name on the menu, sorted."""
        return tuple(sorted({n.task for o in self.service.menu for n in o.nodes if n.task}))

    def env_config(self):  # -> restaurant.env.EnvConfig (imported here: mujoco is heavy)
        """The env this scenario runs in."""
        from restaurant.env import EnvConfig

        return EnvConfig(robots=tuple((r.id, r.type) for r in self.robots), control_dt=self.control_dt,
                         episode_seconds=self.trial_time_budget_s, n_guests=self.n_guests, cameras=True,
                         layout=self.layout)


# -- floor plan --------------------------------------------------------------------------
def floor_plan_stations(layout: Layout | None = None) -> dict[str, tuple[float, float]]:
    """Every station of the floor plan and the floor point a robot works from [m].

    Tables: the service pose at the table's service end; counters: the approach point;
    docks: the dock pose; entrance: just inside the door. The default scenario's
    ``service.stations`` may omit the points (all of these stations), list station names
    (these points), or pin points explicitly (a mapping name -> [x, y]).
    """
    layout = layout or default_layout()
    out: dict[str, tuple[float, float]] = {world_consts.ENTRANCE: layout.entrance_point}
    for i, t in enumerate(layout.tables):
        x, y, _ = t.service_pose()
        out[world_consts.table_body(i)] = (x, y)
    for c in layout.counters:
        x, y, _ = c.approach_point()
        out[c.name] = (x, y)
    for i, (x, y, _) in enumerate(layout.docks):
        out[world_consts.dock_site(i)] = (x, y)
    return {k: (round(float(x), 4), round(float(y), 4)) for k, (x, y) in out.items()}


# -- policies ----------------------------------------------------------------------------
def _policy_names() -> list[str]:
    from taoda_policy.config import REGISTRY  # light: no torch

    return sorted(REGISTRY)


def check_policy(path: str, policy: str, rtype: str, base: Path | None) -> None:
    """Raises :class:`ScenarioError` (naming ``path``) unless ``policy`` can drive a ``rtype`` robot."""
    if policy == EXPERT:
        return
    if rtype != "g1":
        raise ScenarioError(f"{path}: a {rtype} robot runs the 'expert' policy only, got {quote(policy)}")
    names = _policy_names()
    if policy in names:
        return
    if policy.startswith(OUTSIDE_PREFIX):
        split_outside_policy(path, policy, base)
        return
    if policy.startswith(ZENOH_PREFIX):
        split_zenoh_policy(path, policy)
        return
    looks_like_path = "/" in policy or policy.endswith(CHECKPOINT_SUFFIXES)
    if looks_like_path:
        p = Path(policy)
        if not p.is_absolute() and base is not None:
            p = base / p
        if not p.exists():
            raise ScenarioError(f"{path}: checkpoint {quote(policy)} does not exist")
        if not p.is_dir() and p.name not in CHECKPOINT_FILES:
            # A checkpoint is a folder; naming one of its files stands for the folder. Any other
            # file would send the loader to the folder it lies in, and its message would name that.
            raise ScenarioError(f"{path}: {quote(policy)} is not a checkpoint: name a checkpoint folder or its "
                                f"{' or '.join(CHECKPOINT_FILES)}")
        return
    close = difflib.get_close_matches(policy, names + [EXPERT], n=1, cutoff=0.6)
    hint = f"; did you mean {quote(close[0])}?" if close else ""
    raise ScenarioError(f"{path}: unknown policy {quote(policy)} (expected 'expert', one of {', '.join(names)}, "
                        f"a checkpoint path, {OUTSIDE_PREFIX}MODULE:CLASS / {OUTSIDE_PREFIX}FILE.py:CLASS, or "
                        f"{ZENOH_PREFIX}ENDPOINT){hint}")


def split_zenoh_policy(path: str, policy: str) -> tuple[str, str]:
    """``zenoh:ENDPOINT`` or ``zenoh:NAME@ENDPOINT`` → (server name, endpoint); the server is not contacted here."""
    rest = policy[len(ZENOH_PREFIX):]
    name, sep, endpoint = rest.rpartition("@")
    if not sep:
        name, endpoint = "g1", rest
    if not ZENOH_ENDPOINT_RE.match(endpoint) or not name or any(c in name for c in "/*$?#@ "):
        raise ScenarioError(f"{path}: served policy {quote(policy)}: expected {ZENOH_PREFIX}ENDPOINT or "
                            f"{ZENOH_PREFIX}NAME@ENDPOINT, e.g. {ZENOH_PREFIX}tcp/127.0.0.1:7450")
    return name, endpoint


def split_outside_policy(path: str, policy: str, base: Path | None) -> tuple[str, Path | None, str]:
    """``py:MODULE:CLASS`` or ``py:FILE.py:CLASS`` → (module name, file or None, class name); a file is
    resolved against ``base`` (the scenario's folder) and must exist, a module must be importable.
    Raises :class:`ScenarioError` naming ``path`` (nothing is imported here)."""
    import importlib.util

    target, sep, cls = policy[len(OUTSIDE_PREFIX):].rpartition(":")
    if not sep or not target or not cls.isidentifier():
        raise ScenarioError(f"{path}: outside policy {quote(policy)}: expected {OUTSIDE_PREFIX}MODULE:CLASS or "
                            f"{OUTSIDE_PREFIX}FILE.py:CLASS")
    if target.endswith(".py"):
        f = Path(target)
        if not f.is_absolute() and base is not None:
            f = base / f
        if not f.is_file():
            raise ScenarioError(f"{path}: outside policy {quote(policy)}: no file {quote(str(f))}")
        return f.stem, f, cls
    try:
        found = importlib.util.find_spec(target)
    except (ImportError, ValueError):
        found = None
    if found is None:
        raise ScenarioError(f"{path}: outside policy {quote(policy)}: no module {quote(target)} on the Python path")
    return target, None, cls


# -- cross-field checks on the raw service section ---------------------------------------
def _check_service_raw(service: Mapping[str, Any], robots: tuple[RobotEntry, ...], stations: set[str]) -> None:
    """What only the scenario knows; the scheduler checks the rest (shape, graph, homes).

    Runs before ``ServiceConfig.from_dict`` so a task with no capable robot gets its own
    message rather than the scheduler's generic one; anything malformed is left for it.
    """
    raw_stations = service.get("stations")
    if isinstance(raw_stations, Mapping):
        for name in raw_stations:
            if name not in stations:
                raise ScenarioError(f"service.stations.{name}: a station that does not exist in the floor plan "
                                    f"(expected one of {', '.join(sorted(stations))})")
    raw_robots = service.get("robots")
    if isinstance(raw_robots, list) and all(isinstance(r, Mapping) for r in raw_robots):
        ours = {(r.id, r.type) for r in robots}
        theirs = {(str(r.get("id")), str(r.get("type"))) for r in raw_robots}
        if ours != theirs:
            fmt = lambda s: ", ".join(f"{i}:{t}" for i, t in sorted(s)) or "none"  # noqa: E731
            raise ScenarioError(f"service.robots: must be the scenario's robots; only in service: "
                                f"{fmt(theirs - ours)}; only in scenario: {fmt(ours - theirs)}")
    caps = service.get("capabilities")
    menu = service.get("menu")
    if not (isinstance(caps, Mapping) and isinstance(menu, list)):
        return
    caps = {str(t): set(v) for t, v in caps.items() if isinstance(v, list)}
    known_tasks = set().union(*caps.values()) if caps else set()
    present = {r.type for r in robots}
    for i, order in enumerate(menu):
        if not isinstance(order, Mapping) or not isinstance(order.get("nodes"), list):
            continue
        for j, node in enumerate(order["nodes"]):
            if not isinstance(node, Mapping) or node.get("task") is None:
                continue
            p = f"service.menu[{i}].nodes[{j}]"
            task = node["task"]
            if task not in known_tasks:
                close = difflib.get_close_matches(str(task), sorted(known_tasks), n=1, cutoff=0.6)
                hint = f"; did you mean {quote(close[0])}?" if close else ""
                raise ScenarioError(f"{p}.task: unknown task {quote(task)} (not in service.capabilities){hint}")
            allowed = set(node.get("robot_types") or caps)
            capable = {t for t in caps if task in caps[t] and t in allowed}
            if not capable & present:
                raise ScenarioError(f"{p}.task: a task with no capable robot: {quote(task)} needs a robot of type "
                                    f"{' or '.join(sorted(capable)) or '(none)'}, the scenario has "
                                    f"{', '.join(sorted(present))}")
            for key in ("station", "dest"):
                st = node.get(key)
                if st is not None and st != TABLE_PLACEHOLDER and st not in stations:
                    raise ScenarioError(f"{p}.{key}: a station that does not exist in the floor plan: {quote(st)}")


# -- the floor plan ----------------------------------------------------------------------
def build_layout(data: Any) -> Layout:
    """The scenario's floor plan: a shipped plan by name, or a ``base`` plan with the parts the file
    writes replaced (each part checked by :class:`worlds.layout.Layout`)."""
    from dataclasses import replace

    def shipped(name: str, where: str) -> Layout:
        if name not in LAYOUTS:
            close = difflib.get_close_matches(name, sorted(LAYOUTS), n=1, cutoff=0.6)
            hint = f"; did you mean {quote(close[0])}?" if close else ""
            raise ScenarioError(f"{where}: unknown layout {quote(name)} (shipped: {', '.join(sorted(LAYOUTS))}){hint}")
        return layout_by_name(name)

    if isinstance(data, str):
        return shipped(data, "layout")
    if not isinstance(data, Mapping):
        raise ScenarioError(f"layout: expected a shipped layout's name ({', '.join(sorted(LAYOUTS))}) or a mapping "
                            f"of floor-plan parts, got {quote(data)}")
    try:
        raw = _LayoutIn.model_validate(dict(data))
    except pydantic.ValidationError as err:
        raise ScenarioError(f"layout.{_pydantic_line(err, _LayoutIn)}") from None
    base = shipped(raw.base, "layout.base")
    parts: dict[str, Any] = {}
    for key in ("half_length", "half_width", "wall_height", "entrance_half_width"):
        if getattr(raw, key) is not None:
            parts[key] = float(getattr(raw, key))
    def part(where: str, build):
        try:
            return build()
        except LayoutError as err:
            raise ScenarioError(f"{where}: {' '.join(str(err).split())}") from None

    # A table's or counter's fields the file leaves out take the dataclass's own defaults.
    if raw.tables is not None:
        parts["tables"] = tuple(part(f"layout.tables[{i}]", lambda t=t: TableSpec(**t.model_dump(exclude_none=True)))
                                for i, t in enumerate(raw.tables))
    if raw.counters is not None:
        parts["counters"] = tuple(part(f"layout.counters[{i}]",
                                       lambda c=c: CounterSpec(**c.model_dump(exclude_none=True)))
                                  for i, c in enumerate(raw.counters))
    if raw.docks is not None:
        parts["docks"] = tuple(tuple(float(v) for v in d) for d in raw.docks)
    if raw.parks is not None:
        parts["parks"] = tuple(tuple(float(v) for v in d) for d in raw.parks)
    if raw.arm_mounts is not None:
        parts["arm_mounts"] = tuple((m.station, float(m.dx), float(m.dy), float(m.yaw)) for m in raw.arm_mounts)
    if raw.partitions is not None:
        parts["partitions"] = tuple(tuple(float(v) for v in w) for w in raw.partitions)
    if raw.dining_area is not None:
        parts["dining_area"] = tuple(float(v) for v in raw.dining_area)
    return part("layout", lambda: replace(base, **parts))


# -- building ----------------------------------------------------------------------------
def scenario_from_dict(data: Any, *, source: str | None = None, layout: Layout | None = None) -> Scenario:
    """Validate plain data (a parsed YAML file) into a :class:`Scenario`.

    Args:
        data: the parsed file; must be a mapping.
        source: file name, for relative checkpoint paths and for messages.
        layout: a floor plan that replaces the file's ``layout`` (default: the file's, else the default plan).
    """
    if data is None:
        raise ScenarioError("(top level): the scenario is empty")
    if not isinstance(data, Mapping):
        raise ScenarioError(f"(top level): expected a mapping of scenario keys, got {type(data).__name__}")
    try:
        raw = _ScenarioIn.model_validate(dict(data))
    except pydantic.ValidationError as err:
        raise ScenarioError(_pydantic_line(err, _ScenarioIn)) from None

    if not raw.name or not raw.name.replace("_", "").replace("-", "").isascii() or \
            not raw.name.replace("_", "").replace("-", "").isalnum() or len(raw.name) > MAX_NAME:
        raise ScenarioError(f"name: must be 1 to {MAX_NAME} letters, digits, '_' or '-', got {quote(raw.name)}")
    if raw.seed < 0:
        raise ScenarioError(f"seed: must be >= 0, got {raw.seed}")
    if raw.seed > MAX_SEED:
        raise ScenarioError(f"seed: must be <= {MAX_SEED} (a signed 64-bit integer), got {raw.seed}")
    if raw.trials < 1:
        raise ScenarioError(f"trials: must be >= 1, got {raw.trials}")
    if raw.trials > MAX_TRIALS:
        raise ScenarioError(f"trials: must be <= {MAX_TRIALS}, got {raw.trials}")
    if not (math.isfinite(raw.trial_time_budget_s) and raw.trial_time_budget_s > 0):
        raise ScenarioError(f"trial_time_budget_s: must be > 0, got {raw.trial_time_budget_s}")
    if raw.trial_time_budget_s > MAX_TIME_S:
        raise ScenarioError(f"trial_time_budget_s: must be <= {MAX_TIME_S:g} (a day of sim time), "
                            f"got {raw.trial_time_budget_s}")
    dt = float(raw.control_dt)
    if not (PHYSICS_DT <= dt <= 1.0 and abs(round(dt / PHYSICS_DT) * PHYSICS_DT - dt) < 1e-9):
        raise ScenarioError(f"control_dt: must be a multiple of the {PHYSICS_DT} s physics step in "
                            f"[{PHYSICS_DT}, 1.0] s, got {raw.control_dt}")
    tick = float(raw.tick_s)
    if not (dt <= tick <= 10.0 and abs(round(tick / dt) * dt - tick) < 1e-9):
        raise ScenarioError(f"tick_s: must be a multiple of control_dt ({dt} s) in [{dt}, 10] s, got {raw.tick_s}")
    from scheduler.dispatch import DISPATCHERS

    if raw.dispatcher not in DISPATCHERS:
        close = difflib.get_close_matches(raw.dispatcher, sorted(DISPATCHERS), n=1, cutoff=0.6)
        hint = f"; did you mean {quote(close[0])}?" if close else ""
        raise ScenarioError(f"dispatcher: unknown dispatcher {quote(raw.dispatcher)} (expected one of "
                            f"{', '.join(sorted(DISPATCHERS))}){hint}")
    if raw.n_guests < 0:
        raise ScenarioError(f"n_guests: must be >= 0, got {raw.n_guests}")
    if raw.n_guests > MAX_GUESTS:
        raise ScenarioError(f"n_guests: must be <= {MAX_GUESTS}, got {raw.n_guests}")
    if not (raw.bus.barrier_timeout_s > 0 and math.isfinite(raw.bus.barrier_timeout_s)):
        raise ScenarioError(f"bus.barrier_timeout_s: must be > 0, got {raw.bus.barrier_timeout_s}")
    if raw.bus.barrier_timeout_s > MAX_BARRIER_S:
        raise ScenarioError(f"bus.barrier_timeout_s: must be <= {MAX_BARRIER_S:g}, got {raw.bus.barrier_timeout_s}")
    if raw.bus.faults is not None and raw.bus.faults.max_delay_ticks > MAX_DELAY_TICKS:
        raise ScenarioError(f"bus.faults.max_delay_ticks: must be <= {MAX_DELAY_TICKS}, "
                            f"got {raw.bus.faults.max_delay_ticks}")
    faults = None
    if raw.bus.faults is not None:
        from scheduler.bus import FaultSpec

        f = raw.bus.faults
        try:
            faults = FaultSpec(float(f.drop), float(f.delay), int(f.max_delay_ticks), float(f.duplicate), float(f.reorder))
        except SchedulerConfigError as err:
            raise ScenarioError(f"bus.{err}") from None
    base = Path(source).parent if source else None
    zenoh_config = None
    if raw.bus.zenoh_config is not None:
        zp = Path(raw.bus.zenoh_config)
        zp = zp if zp.is_absolute() or base is None else base / zp
        if not zp.is_file():
            raise ScenarioError(f"bus.zenoh_config: file {quote(raw.bus.zenoh_config)} does not exist")
        _check_zenoh_config(zp, raw.bus.zenoh_config)
        zenoh_config = str(zp.resolve())  # every trial, in any worker, reads this very file

    # Robots: types, ids, policies (per type in `policies`, per robot in `robots[i].policy`).
    if not raw.robots:
        raise ScenarioError("robots: need at least one robot")
    if len(raw.robots) > MAX_ROBOTS:
        raise ScenarioError(f"robots: at most {MAX_ROBOTS} robots, got {len(raw.robots)}")
    for t in raw.policies:
        if t not in ROBOT_TYPES:
            raise ScenarioError(f"policies.{t}: unknown robot type {quote(t)} (expected one of {', '.join(ROBOT_TYPES)})")
    robots: list[RobotEntry] = []
    seen: set[str] = set()
    for i, r in enumerate(raw.robots):
        if r.type not in ROBOT_TYPES:
            raise ScenarioError(f"robots[{i}].type: unknown robot type {quote(r.type)} (expected one of {', '.join(ROBOT_TYPES)})")
        if not r.id or "/" in r.id or "*" in r.id:
            raise ScenarioError(f"robots[{i}].id: must be non-empty without '/' or '*', got {quote(r.id)}")
        if r.id in seen:
            raise ScenarioError(f"robots[{i}].id: duplicate robot id {quote(r.id)}")
        seen.add(r.id)
        policy = r.policy if r.policy is not None else raw.policies.get(r.type, EXPERT)
        where = f"robots[{i}].policy" if r.policy is not None else f"policies.{r.type}"
        check_policy(where, policy, r.type, base)
        robots.append(RobotEntry(r.id, r.type, policy))
    robots_t = tuple(robots)

    used = {r.policy for r in robots_t}
    for policy, lat in raw.policy_latency_s.items():
        if policy not in used:
            raise ScenarioError(f"policy_latency_s.{policy}: no robot runs policy {quote(policy)} "
                                f"(policies in use: {', '.join(sorted(used))})")
        if not (math.isfinite(lat) and lat >= 0):
            raise ScenarioError(f"policy_latency_s.{policy}: must be >= 0, got {lat}")
        if lat >= raw.trial_time_budget_s:
            raise ScenarioError(f"policy_latency_s.{policy}: {lat} s is not below trial_time_budget_s")

    if layout is None:  # a caller's plan overrides the file's
        layout = build_layout(raw.layout)
    plan = floor_plan_stations(layout)
    svc = dict(raw.service)
    # Station points come from the floor plan unless the file pins them: a plan that moves
    # a counter must not leave the scheduler's travel estimates pointing at the old spot.
    st = svc.get("stations")
    if st is None:
        svc["stations"] = {k: list(v) for k, v in plan.items()}
    elif isinstance(st, list):
        for k, name in enumerate(st):
            if name not in plan:
                raise ScenarioError(f"service.stations[{k}]: a station that does not exist in the floor plan: {quote(name)}")
        svc["stations"] = {name: list(plan[name]) for name in st}
    try:
        check_service_data(svc)  # shape and types first: the checks below read well-formed data
    except SchedulerConfigError as err:
        msg = " ".join(str(err).split())
        raise ScenarioError(msg if msg.startswith("service:") else f"service.{msg}") from None
    _check_service_raw(svc, robots_t, set(plan))
    try:
        service = ServiceConfig.from_dict(svc)
    except SchedulerConfigError as err:
        msg = " ".join(str(err).split())
        # The scheduler names its fields from the service's root; its root itself is "service".
        raise ScenarioError(msg if msg.startswith("service:") else f"service.{msg}") from None
    except (TypeError, ValueError, KeyError, AttributeError) as err:
        # from_dict builds dataclasses from the raw values; a wrong shape lands here.
        raise ScenarioError(f"service: malformed section ({type(err).__name__}: {' '.join(str(err).split())})") from None
    types = {r.id: r.type for r in robots_t}
    for k, spec in enumerate(service.robots):
        # A courier and a G1 drive between stations; a station arm is bolted to its home.
        if types[spec.id] == "arm" and spec.speed_mps != 0:
            raise ScenarioError(f"service.robots[{k}].speed_mps: an arm is fixed at its home station: must be 0, "
                                f"got {spec.speed_mps:g}")
        if types[spec.id] != "arm" and not spec.speed_mps > 0:
            raise ScenarioError(f"service.robots[{k}].speed_mps: a {types[spec.id]} drives between stations: "
                                f"must be > 0, got {spec.speed_mps:g}")
    hi = service.arrivals.party_size[1]
    if hi > raw.n_guests:
        raise ScenarioError(f"n_guests: {raw.n_guests} guest bodies cannot seat a party of {hi} "
                            f"(service.arrivals.party_size)")
    if raw.world:
        from restaurant.world_trial import check_world_scenario

        why = check_world_scenario([n.task for o in service.menu for n in o.nodes if n.task], robots_t)
        if why:
            raise ScenarioError(why)
    return Scenario(
        name=raw.name, seed=raw.seed, trials=raw.trials, robots=robots_t,
        policy_latency_s=MappingProxyType({k: float(v) for k, v in sorted(raw.policy_latency_s.items())}),
        control_dt=dt, tick_s=tick, dispatcher=raw.dispatcher, trial_time_budget_s=float(raw.trial_time_budget_s), n_guests=raw.n_guests,
        record=raw.record, service=service,
        bus=BusSpec(zenoh_config, float(raw.bus.barrier_timeout_s), faults), source=source,
        layout=layout, world=raw.world,
    )


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses a key written twice in one mapping (the last would win)."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> dict:
    first: dict[Any, int] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *base`: its keys may be overridden
            continue
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        try:
            seen = first.get(key)
        except TypeError:  # a list or a mapping as a key
            raise ScenarioError(f"(file): a key at line {line} is not a name, got {quote(key)}") from None
        if seen is not None:
            raise ScenarioError(f"(file): duplicate key {quote(key)} at line {line} (first at line {seen})")
        first[key] = line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _check_expanded_size(data: Any) -> None:
    """Refuses a document whose values, YAML aliases expanded, exceed ``MAX_VALUES`` or ``MAX_DEPTH``.

    PyYAML shares an aliased value rather than copying it, so a "billion laughs" file loads
    small; everything that walks it (validation, an error message quoting it) would not.
    Sizes are memoised per shared object, so this walk is as cheap as the file is long.
    """
    sizes: dict[int, int] = {}
    open_: set[int] = set()

    def size(x: Any, depth: int) -> int:
        if isinstance(x, str):
            return 1 + len(x) // 100  # a long string counts as many values (it is quoted, copied, compared)
        if not isinstance(x, (dict, list, tuple, set)):
            return 1
        k = id(x)
        if k in sizes:
            return sizes[k]
        if k in open_:
            raise ScenarioError("(file): a YAML alias refers to a value that contains it (a recursive document)")
        if depth > MAX_DEPTH:
            raise ScenarioError(f"(file): nested deeper than {MAX_DEPTH} levels")
        open_.add(k)
        items = [v for kv in x.items() for v in kv] if isinstance(x, dict) else list(x)
        total = 1
        for v in items:
            total += size(v, depth + 1)
            if total > MAX_VALUES:
                raise ScenarioError(f"(file): the document expands to more than {MAX_VALUES} values (YAML aliases?); "
                                    f"a scenario is far smaller")
        open_.discard(k)
        sizes[k] = total
        return total

    size(data, 0)


def parse_yaml(text: str, source: str = "<string>") -> Any:
    """YAML text to plain data; a syntax error becomes one line with its position.

    Refuses text over ``MAX_FILE_BYTES``, a key written twice in a mapping, and a document
    that expands past ``MAX_VALUES`` values or ``MAX_DEPTH`` levels.
    """
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(f"(file): {len(text)} characters; a scenario file is at most {MAX_FILE_BYTES}")
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"(file): malformed YAML{where}: {problem}") from None
    except RecursionError:
        raise ScenarioError(f"(file): nested deeper than {MAX_DEPTH} levels") from None
    _check_expanded_size(data)
    return data


def _check_zenoh_config(path: Path, written: str) -> None:
    """Raises :class:`ScenarioError` unless Zenoh itself accepts ``path`` as a config file."""
    import zenoh

    try:
        zenoh.Config.from_file(str(path))
    except Exception as err:  # noqa: BLE001 - zenoh raises its own ZError
        detail = " ".join(str(err).split())
        detail = re.split(r" at /\S+", detail)[0]  # zenoh appends the Rust source location
        detail = detail if len(detail) <= 120 else detail[:117] + "..."
        raise ScenarioError(f"bus.zenoh_config: {quote(written)} is not a Zenoh config file ({detail})") from None


def load_scenario(path: str | Path, *, layout: Layout | None = None) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` (one line)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"(file): cannot read {str(p)!r}: {err.strerror if isinstance(err, OSError) else err}") from None
    return scenario_from_dict(parse_yaml(text, str(p)), source=str(p), layout=layout)


SCENARIOS = ("default", "north_kitchen", "one_world", "one_world_guided", "one_world_service", "smoke")  # files shipped in restaurant/scenarios/


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file by name (:data:`SCENARIOS`)."""
    if name not in SCENARIOS:
        raise ScenarioError(f"unknown shipped scenario {quote(name)} (expected one of {', '.join(SCENARIOS)})")
    return Path(str(resources.files("restaurant.scenarios").joinpath(f"{name}.yaml")))


def default_scenario() -> Scenario:
    """The shipped default scenario: six robots, four tables, the full menu."""
    return load_scenario(scenario_path("default"))
