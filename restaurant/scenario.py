"""Scenario files: one YAML file says everything a full-service trial needs.

The file is checked at its boundary by pydantic models (unknown keys refused, types strict),
then turned into frozen dataclasses; the ``service`` section is handed to the scheduler's own
:meth:`scheduler.config.ServiceConfig.from_dict`, whose checks are not repeated here. What only
the scenario can check is checked here: the robots of the scenario and of the service agree,
every station exists in the floor plan, every task on the menu has a capable robot type in
the fleet, every G1 policy names something that can be loaded.

Every problem raises :class:`restaurant.errors.ScenarioError` with ONE line that starts with
the dotted path of the field, e.g.
``robots[2].type: unknown robot type 'g2' (expected one of arm, courier, g1)``.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import pydantic
import yaml
from pydantic import BaseModel, ConfigDict, StrictBool, StrictFloat, StrictInt, StrictStr

from restaurant.errors import ScenarioError
from scheduler.config import TABLE_PLACEHOLDER, ServiceConfig
from scheduler.errors import SchedulerConfigError
from worlds import constants as WC
from worlds.layout import Layout, default_layout

ROBOT_TYPES = ("arm", "courier", "g1")  # sorted: messages list them in this order
EXPERT = "expert"  # the scripted oracle policy, available to every robot type
PHYSICS_DT = 0.002  # the one physics step of the restaurant (env.EnvConfig) [s]
CHECKPOINT_SUFFIXES = (".safetensors", ".json")


# -- file boundary: pydantic models ------------------------------------------------------
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Number = StrictFloat | StrictInt  # YAML writes 1 for 1.0; a string is never a number


class _RobotIn(_Strict):
    id: StrictStr
    type: StrictStr
    policy: StrictStr | None = None


class _BusFaultsIn(_Strict):
    drop: Number = 0.0
    delay: Number = 0.0
    max_delay_ticks: StrictInt = 3
    duplicate: Number = 0.0
    reorder: Number = 0.0


class _BusIn(_Strict):
    zenoh_config: StrictStr | None = None
    barrier_timeout_s: Number = 5.0
    faults: _BusFaultsIn | None = None


class _ScenarioIn(_Strict):
    name: StrictStr
    seed: StrictInt
    trials: StrictInt = 101
    robots: list[_RobotIn]
    policies: dict[StrictStr, StrictStr] = {}
    policy_latency_s: dict[StrictStr, Number] = {}
    control_dt: Number = 0.05
    tick_s: Number = 0.5
    dispatcher: StrictStr = "earliest_finish"
    trial_time_budget_s: Number
    n_guests: StrictInt = 8
    record: StrictBool = False
    service: dict[StrictStr, Any]
    bus: _BusIn = _BusIn()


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
    return f"{path}: {msg}, got {e['input']!r}"


# -- the validated scenario --------------------------------------------------------------
@dataclass(frozen=True)
class RobotEntry:
    """One robot of the scenario and the policy that drives it."""

    id: str  # robot id, the same as in the service's fleet (e.g. "g1_0")
    type: str  # robot type: "g1" | "courier" | "arm"
    policy: str  # "expert", a taoda_policy REGISTRY name, or a checkpoint path (g1 only)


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
                         episode_seconds=self.trial_time_budget_s, n_guests=self.n_guests, cameras=True)


# -- floor plan --------------------------------------------------------------------------
def floor_plan_stations(layout: Layout | None = None) -> dict[str, tuple[float, float]]:
    """Every station of the floor plan and the floor point a robot works from [m].

    Tables: the service pose at the table's service end; counters: the approach point;
    docks: the dock pose; entrance: just inside the door. The default scenario's
    ``service.stations`` may omit the points (all of these stations), list station names
    (these points), or pin points explicitly (a mapping name -> [x, y]).
    """
    layout = layout or default_layout()
    out: dict[str, tuple[float, float]] = {WC.ENTRANCE: layout.entrance_point}
    for i, t in enumerate(layout.tables):
        x, y, _ = t.service_pose()
        out[WC.table_body(i)] = (x, y)
    for c in layout.counters:
        x, y, _ = c.approach_point()
        out[c.name] = (x, y)
    for i, (x, y, _) in enumerate(layout.docks):
        out[WC.dock_site(i)] = (x, y)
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
        raise ScenarioError(f"{path}: a {rtype} robot runs the 'expert' policy only, got {policy!r}")
    names = _policy_names()
    if policy in names:
        return
    looks_like_path = "/" in policy or policy.endswith(CHECKPOINT_SUFFIXES)
    if looks_like_path:
        p = Path(policy)
        if not p.is_absolute() and base is not None:
            p = base / p
        if not p.exists():
            raise ScenarioError(f"{path}: checkpoint {policy!r} does not exist")
        return
    close = difflib.get_close_matches(policy, names + [EXPERT], n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ScenarioError(f"{path}: unknown policy {policy!r} (expected 'expert', one of {', '.join(names)}, "
                        f"or a checkpoint path){hint}")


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
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ScenarioError(f"{p}.task: unknown task {task!r} (not in service.capabilities){hint}")
            allowed = set(node.get("robot_types") or caps)
            capable = {t for t in caps if task in caps[t] and t in allowed}
            if not capable & present:
                raise ScenarioError(f"{p}.task: a task with no capable robot: {task!r} needs a robot of type "
                                    f"{' or '.join(sorted(capable)) or '(none)'}, the scenario has "
                                    f"{', '.join(sorted(present))}")
            for key in ("station", "dest"):
                st = node.get(key)
                if st is not None and st != TABLE_PLACEHOLDER and st not in stations:
                    raise ScenarioError(f"{p}.{key}: a station that does not exist in the floor plan: {st!r}")


# -- building ----------------------------------------------------------------------------
def scenario_from_dict(data: Any, *, source: str | None = None, layout: Layout | None = None) -> Scenario:
    """Validate plain data (a parsed YAML file) into a :class:`Scenario`.

    Args:
        data: the parsed file; must be a mapping.
        source: file name, for relative checkpoint paths and for messages.
        layout: the floor plan stations are checked against (default: the default layout).
    """
    if data is None:
        raise ScenarioError("(top level): the scenario is empty")
    if not isinstance(data, Mapping):
        raise ScenarioError(f"(top level): expected a mapping of scenario keys, got {type(data).__name__}")
    try:
        raw = _ScenarioIn.model_validate(dict(data))
    except pydantic.ValidationError as err:
        raise ScenarioError(_pydantic_line(err, _ScenarioIn)) from None

    if not raw.name or not raw.name.replace("_", "").replace("-", "").isalnum():
        raise ScenarioError(f"name: must be non-empty letters, digits, '_' or '-', got {raw.name!r}")
    if raw.seed < 0:
        raise ScenarioError(f"seed: must be >= 0, got {raw.seed}")
    if raw.trials < 1:
        raise ScenarioError(f"trials: must be >= 1, got {raw.trials}")
    if not (math.isfinite(raw.trial_time_budget_s) and raw.trial_time_budget_s > 0):
        raise ScenarioError(f"trial_time_budget_s: must be > 0, got {raw.trial_time_budget_s}")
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
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ScenarioError(f"dispatcher: unknown dispatcher {raw.dispatcher!r} (expected one of "
                            f"{', '.join(sorted(DISPATCHERS))}){hint}")
    if raw.n_guests < 0:
        raise ScenarioError(f"n_guests: must be >= 0, got {raw.n_guests}")
    if not (raw.bus.barrier_timeout_s > 0 and math.isfinite(raw.bus.barrier_timeout_s)):
        raise ScenarioError(f"bus.barrier_timeout_s: must be > 0, got {raw.bus.barrier_timeout_s}")
    faults = None
    if raw.bus.faults is not None:
        from scheduler.bus import FaultSpec

        f = raw.bus.faults
        try:
            faults = FaultSpec(float(f.drop), float(f.delay), int(f.max_delay_ticks), float(f.duplicate), float(f.reorder))
        except SchedulerConfigError as err:
            raise ScenarioError(f"bus.{err}") from None
    base = Path(source).parent if source else None
    if raw.bus.zenoh_config is not None:
        zp = Path(raw.bus.zenoh_config)
        zp = zp if zp.is_absolute() or base is None else base / zp
        if not zp.is_file():
            raise ScenarioError(f"bus.zenoh_config: file {raw.bus.zenoh_config!r} does not exist")

    # Robots: types, ids, policies (per type in `policies`, per robot in `robots[i].policy`).
    if not raw.robots:
        raise ScenarioError("robots: need at least one robot")
    for t in raw.policies:
        if t not in ROBOT_TYPES:
            raise ScenarioError(f"policies.{t}: unknown robot type {t!r} (expected one of {', '.join(ROBOT_TYPES)})")
    robots: list[RobotEntry] = []
    seen: set[str] = set()
    for i, r in enumerate(raw.robots):
        if r.type not in ROBOT_TYPES:
            raise ScenarioError(f"robots[{i}].type: unknown robot type {r.type!r} (expected one of {', '.join(ROBOT_TYPES)})")
        if not r.id or "/" in r.id or "*" in r.id:
            raise ScenarioError(f"robots[{i}].id: must be non-empty without '/' or '*', got {r.id!r}")
        if r.id in seen:
            raise ScenarioError(f"robots[{i}].id: duplicate robot id {r.id!r}")
        seen.add(r.id)
        policy = r.policy if r.policy is not None else raw.policies.get(r.type, EXPERT)
        where = f"robots[{i}].policy" if r.policy is not None else f"policies.{r.type}"
        check_policy(where, policy, r.type, base)
        robots.append(RobotEntry(r.id, r.type, policy))
    robots_t = tuple(robots)

    used = {r.policy for r in robots_t}
    for policy, lat in raw.policy_latency_s.items():
        if policy not in used:
            raise ScenarioError(f"policy_latency_s.{policy}: no robot runs policy {policy!r} "
                                f"(policies in use: {', '.join(sorted(used))})")
        if not (math.isfinite(lat) and lat >= 0):
            raise ScenarioError(f"policy_latency_s.{policy}: must be >= 0, got {lat}")
        if lat >= raw.trial_time_budget_s:
            raise ScenarioError(f"policy_latency_s.{policy}: {lat} s is not below trial_time_budget_s")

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
                raise ScenarioError(f"service.stations[{k}]: a station that does not exist in the floor plan: {name!r}")
        svc["stations"] = {name: list(plan[name]) for name in st}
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
    hi = service.arrivals.party_size[1]
    if hi > raw.n_guests:
        raise ScenarioError(f"n_guests: {raw.n_guests} guest bodies cannot seat a party of {hi} "
                            f"(service.arrivals.party_size)")
    return Scenario(
        name=raw.name, seed=raw.seed, trials=raw.trials, robots=robots_t,
        policy_latency_s=MappingProxyType({k: float(v) for k, v in sorted(raw.policy_latency_s.items())}),
        control_dt=dt, tick_s=tick, dispatcher=raw.dispatcher, trial_time_budget_s=float(raw.trial_time_budget_s), n_guests=raw.n_guests,
        record=raw.record, service=service,
        bus=BusSpec(raw.bus.zenoh_config, float(raw.bus.barrier_timeout_s), faults), source=source,
    )


def parse_yaml(text: str, source: str = "<string>") -> Any:
    """YAML text to plain data; a syntax error becomes one line with its position."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"(file): malformed YAML{where}: {problem}") from None


def load_scenario(path: str | Path, *, layout: Layout | None = None) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` (one line)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"(file): cannot read {str(p)!r}: {err.strerror if isinstance(err, OSError) else err}") from None
    return scenario_from_dict(parse_yaml(text, str(p)), source=str(p), layout=layout)


SCENARIOS = ("default", "smoke")  # files shipped in restaurant/scenarios/


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file by name ("default", "smoke")."""
    if name not in SCENARIOS:
        raise ScenarioError(f"unknown shipped scenario {name!r} (expected one of {', '.join(SCENARIOS)})")
    return Path(str(resources.files("restaurant.scenarios").joinpath(f"{name}.yaml")))


def default_scenario() -> Scenario:
    """The shipped default scenario: six robots, four tables, the full menu."""
    return load_scenario(scenario_path("default"))
