"""Service configuration: frozen dataclasses, validated at construction.

The scheduler knows task *names* and robot *capabilities* only; both come from here.
Every class has ``from_dict`` so that the restaurant's YAML scenario (or any plain
dict) can build it; a bad value raises :class:`SchedulerConfigError` (a ``ValueError``)
whose message starts with the dotted path of the field.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from importlib import resources
from typing import Any

import yaml

from scheduler.errors import SchedulerConfigError

#: Placeholder in a node's station that is replaced by the party's table.
TABLE_PLACEHOLDER = "{table}"


def _fail(path: str, msg: str) -> None:
    raise SchedulerConfigError(f"{path}: {msg}")


def _check_keys(path: str, data: Mapping[str, Any], cls: type) -> None:
    """Refuse unknown keys: a typo in a scenario must not be read as a default."""
    if not isinstance(data, Mapping):
        _fail(path, f"expected a mapping, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    extra = sorted(set(data) - known)
    if extra:
        _fail(path, f"unknown key(s) {extra}; valid keys are {sorted(known)}")


def _range(path: str, value: Any, *, lo: float = 0.0) -> tuple[float, float]:
    """A ``[lo, hi]`` pair of non-negative numbers with lo <= hi."""
    if isinstance(value, (int, float)):
        value = (value, value)
    if not isinstance(value, Sequence) or len(value) != 2:
        _fail(path, f"expected [lo, hi], got {value!r}")
    a, b = float(value[0]), float(value[1])
    if not (math.isfinite(a) and math.isfinite(b)) or a < lo or b < a:
        _fail(path, f"expected finite {lo} <= lo <= hi, got {value!r}")
    return (a, b)


@dataclass(frozen=True)
class RobotSpec:
    """One robot the scheduler may dispatch to."""

    id: str  # unique robot id, also the Zenoh key segment (e.g. "g1_0")
    type: str  # robot type (e.g. "g1", "courier", "arm")
    home: str  # station where the robot starts [station name]
    speed_mps: float = 0.5  # nominal travel speed for estimates [m/s]; 0 = fixed robot

    def __post_init__(self) -> None:
        if not self.id or "/" in self.id or "*" in self.id:
            _fail("robots.id", f"must be a non-empty key segment without '/' or '*', got {self.id!r}")
        if not self.type:
            _fail(f"robots[{self.id}].type", "must be non-empty")
        if not (self.speed_mps >= 0.0 and math.isfinite(self.speed_mps)):
            _fail(f"robots[{self.id}].speed_mps", f"must be >= 0, got {self.speed_mps}")


@dataclass(frozen=True)
class NodeSpec:
    """One node of an order's task graph.

    A node is either a robot task (``task`` set: done by a robot of a capable type) or a
    party activity (``wait_s`` set: the guests order or eat; no robot involved).
    """

    id: str  # node id, unique within its order template
    task: str | None = None  # task-library name a robot performs
    station: str | None = None  # where it happens; "{table}" = the party's table; for a
    #                             hand-off this is the meeting station
    robot_types: tuple[str, ...] = ()  # restrict to these types; () = any capable robot
    depends_on: tuple[str, ...] = ()  # node ids that must be done first
    budget_s: float = 60.0  # time budget of the task once started [s sim]
    wait_s: tuple[float, float] | None = None  # party activity duration, uniform [lo, hi] [s]
    dest: str | None = None  # where the robot ends up (carry tasks); None = station
    predispatch: bool = True  # may be dispatched early once deps pass tau_pre

    def __post_init__(self) -> None:
        p = f"node[{self.id}]"
        if not self.id:
            _fail("node.id", "must be non-empty")
        if (self.task is None) == (self.wait_s is None):
            _fail(p, "set exactly one of 'task' (robot task) or 'wait_s' (party activity)")
        if self.task is not None and not self.station:
            _fail(f"{p}.station", "a robot task needs a station")
        if not (self.budget_s > 0 and math.isfinite(self.budget_s)):
            _fail(f"{p}.budget_s", f"must be > 0, got {self.budget_s}")
        if self.dest is not None and self.task is None:
            _fail(f"{p}.dest", "only a robot task can have a destination")
        if self.id in self.depends_on:
            _fail(f"{p}.depends_on", "a node cannot depend on itself")


@dataclass(frozen=True)
class OrderTemplate:
    """A menu entry: what a party orders, as a task graph."""

    name: str  # menu entry name (e.g. "dumplings_and_tea")
    nodes: tuple[NodeSpec, ...]  # the graph, any order; edges via depends_on
    weight: float = 1.0  # relative probability a party orders this

    def __post_init__(self) -> None:
        p = f"menu[{self.name}]"
        if not self.nodes:
            _fail(f"{p}.nodes", "must not be empty")
        if not (self.weight > 0):
            _fail(f"{p}.weight", f"must be > 0, got {self.weight}")
        ids = [n.id for n in self.nodes]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            _fail(f"{p}.nodes", f"duplicate node id(s) {dup}")
        known = set(ids)
        for n in self.nodes:
            for d in n.depends_on:
                if d not in known:
                    _fail(f"{p}.node[{n.id}].depends_on", f"unknown node {d!r}")
        # Kahn's algorithm: a cycle would leave a party pending forever.
        indeg = {n.id: len(n.depends_on) for n in self.nodes}
        users: dict[str, list[str]] = {i: [] for i in ids}
        for n in self.nodes:
            for d in n.depends_on:
                users[d].append(n.id)
        ready = [i for i, c in indeg.items() if c == 0]
        seen = 0
        while ready:
            i = ready.pop()
            seen += 1
            for u in users[i]:
                indeg[u] -= 1
                if indeg[u] == 0:
                    ready.append(u)
        if seen != len(ids):
            _fail(f"{p}.nodes", "depends_on has a cycle")


@dataclass(frozen=True)
class ArrivalSpec:
    """Seeded arrival process of guest parties (Poisson arrivals)."""

    parties: int = 20  # number of parties in the service
    mean_interarrival_s: float = 120.0  # mean time between arrivals [s sim]
    first_arrival_s: float = 0.0  # time of the first arrival [s sim]
    party_size: tuple[int, int] = (1, 4)  # guests per party, uniform integers [lo, hi]
    # How each party's order is chosen: "random" draws from the menu by weight; "cycle" gives
    # party i the menu's order i mod len(menu) (every order appears once per len(menu) parties).
    order_mix: str = "random"

    def __post_init__(self) -> None:
        if self.order_mix not in ("random", "cycle"):
            _fail("arrivals.order_mix", f"expected 'random' or 'cycle', got {self.order_mix!r}")
        if self.parties < 0:
            _fail("arrivals.parties", f"must be >= 0, got {self.parties}")
        if not (self.mean_interarrival_s > 0 and math.isfinite(self.mean_interarrival_s)):
            _fail("arrivals.mean_interarrival_s", f"must be > 0, got {self.mean_interarrival_s}")
        if self.first_arrival_s < 0:
            _fail("arrivals.first_arrival_s", f"must be >= 0, got {self.first_arrival_s}")
        lo, hi = self.party_size
        if not (1 <= lo <= hi):
            _fail("arrivals.party_size", f"expected 1 <= lo <= hi, got {self.party_size}")


@dataclass(frozen=True)
class HandoffRules:
    """Progress thresholds of the hand-off rule (the paper's task-progress signal)."""

    tau_pre: float = 0.7  # pre-dispatch the next robot when progress passes this [0, 1]
    tau_done: float = 0.95  # accept a completion claim only at or above this [0, 1]

    def __post_init__(self) -> None:
        if not (0.0 <= self.tau_pre <= 1.0):
            _fail("handoff.tau_pre", f"must be in [0, 1], got {self.tau_pre}")
        if not (0.0 < self.tau_done <= 1.0):
            _fail("handoff.tau_done", f"must be in (0, 1], got {self.tau_done}")


@dataclass(frozen=True)
class FaultRules:
    """Timeouts, retries and the bounds that mark a robot lost. All times are sim time."""

    timeout_factor: float = 2.0  # a started task times out after factor * budget + travel [-]
    max_retries: int = 2  # re-assignments after a fault before the task fails [-]
    heartbeat_timeout_s: float = 2.0  # silent this long => robot lost [s]
    stall_s: float = 10.0  # working while progress rises < progress_epsilon this long => lost [s]
    progress_epsilon: float = 0.02  # rise that counts as progress; above the estimate's noise [-]
    resend_s: float = 0.5  # re-send a command the robot has not acknowledged after [s]
    watchdog_s: float = 0.25  # period of the heartbeat / stall check [s]
    max_queue: int = 1  # tasks a dispatcher may queue behind a busy robot's current one

    def __post_init__(self) -> None:
        if not (self.timeout_factor >= 1.0):
            _fail("faults.timeout_factor", f"must be >= 1, got {self.timeout_factor}")
        if self.max_retries < 0:
            _fail("faults.max_retries", f"must be >= 0, got {self.max_retries}")
        for name in ("heartbeat_timeout_s", "stall_s", "resend_s", "watchdog_s"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                _fail(f"faults.{name}", f"must be > 0, got {v}")
        if self.progress_epsilon < 0:
            _fail("faults.progress_epsilon", f"must be >= 0, got {self.progress_epsilon}")
        if self.max_queue < 0:
            _fail("faults.max_queue", f"must be >= 0, got {self.max_queue}")


@dataclass(frozen=True)
class ServiceConfig:
    """Everything the scheduler needs to run one service."""

    stations: Mapping[str, tuple[float, float]]  # station name -> floor point (x, y) [m]
    tables: tuple[str, ...]  # stations that seat a party (one party per table)
    capabilities: Mapping[str, tuple[str, ...]]  # robot type -> task names it can do
    robots: tuple[RobotSpec, ...]  # the fleet
    menu: tuple[OrderTemplate, ...]  # what parties order
    arrivals: ArrivalSpec = field(default_factory=ArrivalSpec)
    handoff: HandoffRules = field(default_factory=HandoffRules)
    faults: FaultRules = field(default_factory=FaultRules)

    def __post_init__(self) -> None:
        for name, xy in self.stations.items():
            if len(xy) != 2 or not all(math.isfinite(float(v)) for v in xy):
                _fail(f"stations.{name}", f"expected a finite (x, y) point, got {xy!r}")
        if not self.tables:
            _fail("tables", "need at least one table")
        for t in self.tables:
            if t not in self.stations:
                _fail("tables", f"unknown station {t!r}")
        ids = [r.id for r in self.robots]
        if not ids:
            _fail("robots", "need at least one robot")
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            _fail("robots", f"duplicate robot id(s) {dup}")
        for r in self.robots:
            if r.type not in self.capabilities:
                _fail(f"robots[{r.id}].type", f"no capabilities for type {r.type!r}; known types {sorted(self.capabilities)}")
            if r.home not in self.stations:
                _fail(f"robots[{r.id}].home", f"unknown station {r.home!r}")
        if not self.menu:
            _fail("menu", "need at least one order template")
        for o in self.menu:
            for n in o.nodes:
                p = f"menu[{o.name}].node[{n.id}]"
                for key in ("station", "dest"):
                    st = getattr(n, key)
                    if st is not None and st != TABLE_PLACEHOLDER and st not in self.stations:
                        _fail(f"{p}.{key}", f"unknown station {st!r}")
                if n.task is None:
                    continue
                for t in n.robot_types:
                    if t not in self.capabilities:
                        _fail(f"{p}.robot_types", f"unknown robot type {t!r}")
                # A table node may land on any table, so check it against every table.
                places = self.tables if n.station == TABLE_PLACEHOLDER else (n.station,)
                for st in places:
                    if not any(self.can_do(r, n.task, st, n.robot_types) for r in self.robots):
                        _fail(f"{p}.task", f"no robot in the fleet can do {n.task!r} at {st!r}")

    # -- derived look-ups (methods, never stored fields) ------------------------------
    def point(self, station: str) -> tuple[float, float]:
        """Floor point of a station [m]."""
        x, y = self.stations[station]
        return (float(x), float(y))

    def robot(self, robot_id: str) -> RobotSpec:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise SchedulerConfigError(f"robots: unknown robot {robot_id!r}")

    def can_do(self, robot: RobotSpec, task: str, station: str, robot_types: tuple[str, ...] = ()) -> bool:
        """Whether ``robot`` may do ``task`` at ``station``: its type has the task, the
        node allows its type, and a fixed robot (speed 0) works at its home only."""
        if task not in self.capabilities[robot.type]:
            return False
        if robot_types and robot.type not in robot_types:
            return False
        return robot.speed_mps > 0 or station == robot.home

    # -- construction from plain data -------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ServiceConfig:
        """Build from plain data (a parsed YAML scenario section)."""
        _check_keys("service", data, cls)
        try:
            stations = {str(k): (float(v[0]), float(v[1])) for k, v in dict(data["stations"]).items()}
            caps = {str(k): tuple(str(t) for t in v) for k, v in dict(data["capabilities"]).items()}
        except KeyError as e:
            raise SchedulerConfigError(f"{e.args[0]}: required") from None
        except (TypeError, ValueError, IndexError) as e:
            raise SchedulerConfigError(f"stations: expected name -> [x, y] ({e})") from None
        robots = []
        for i, r in enumerate(data.get("robots", ())):
            _check_keys(f"robots[{i}]", r, RobotSpec)
            robots.append(RobotSpec(**r))
        menu = []
        for i, o in enumerate(data.get("menu", ())):
            _check_keys(f"menu[{i}]", o, OrderTemplate)
            nodes = []
            for j, n in enumerate(o.get("nodes", ())):
                _check_keys(f"menu[{i}].nodes[{j}]", n, NodeSpec)
                n = dict(n)
                n["robot_types"] = tuple(n.get("robot_types", ()))
                n["depends_on"] = tuple(n.get("depends_on", ()))
                if n.get("wait_s") is not None:
                    n["wait_s"] = _range(f"menu[{i}].nodes[{j}].wait_s", n["wait_s"])
                nodes.append(NodeSpec(**n))
            menu.append(OrderTemplate(name=o.get("name", f"order_{i}"), nodes=tuple(nodes), weight=float(o.get("weight", 1.0))))

        def sub(name: str, kind: type) -> Any:
            raw = data.get(name, {})
            _check_keys(name, raw, kind)
            raw = dict(raw)
            if kind is ArrivalSpec and "party_size" in raw:
                lo, hi = _range("arrivals.party_size", raw["party_size"], lo=1)
                raw["party_size"] = (int(lo), int(hi))
            return kind(**raw)

        return cls(
            stations=stations,
            tables=tuple(data.get("tables", ())),
            capabilities=caps,
            robots=tuple(robots),
            menu=tuple(menu),
            arrivals=sub("arrivals", ArrivalSpec),
            handoff=sub("handoff", HandoffRules),
            faults=sub("faults", FaultRules),
        )

    @classmethod
    def from_yaml(cls, path: str) -> ServiceConfig:
        with open(path, encoding="utf-8") as f:
            return cls.from_dict(yaml.safe_load(f))


def default_service_dict() -> dict[str, Any]:
    """The example service shipped with the package, as plain data (a fresh copy)."""
    text = resources.files("scheduler").joinpath("default_service.yaml").read_text(encoding="utf-8")
    return yaml.safe_load(text)


def default_service_config(**overrides: Any) -> ServiceConfig:
    """The example service (six robots, four tables); top-level keys may be overridden."""
    data = default_service_dict()
    data.update(overrides)
    return ServiceConfig.from_dict(data)
