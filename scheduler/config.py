"""Service configuration: frozen dataclasses, validated at construction.

The scheduler knows task *names* and robot *capabilities* only; both come from here.
:meth:`ServiceConfig.from_dict` builds one from plain data (the restaurant's YAML scenario,
or any dict): the data's shape is checked first by pydantic models (unknown keys refused,
strict types: no string for a number, no float for a count, no boolean for either; finite
numbers only), then the dataclasses check ranges and cross-field rules. A bad value raises
:class:`SchedulerConfigError` (a ``ValueError``) with one line that starts with the dotted
path of the field and quotes at most ``QUOTE_LIMIT`` characters of the offending value.

Upper bounds (a bigger value is refused, not left to hang a run): ``MAX_*`` below.
"""

from __future__ import annotations

import math
import reprlib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Annotated, Any

import pydantic
import yaml
from pydantic import BaseModel, ConfigDict, Field

from scheduler.errors import SchedulerConfigError

#: Placeholder in a node's station that is replaced by the party's table.
TABLE_PLACEHOLDER = "{table}"

# Upper bounds of every count and size of a service (documented in the README).
MAX_STATIONS = 256  # stations of the floor plan
MAX_TABLES = 64  # tables that seat a party
MAX_ROBOTS = 64  # robots of the fleet
MAX_MENU = 100  # order templates on the menu
MAX_NODES = 200  # nodes of one order's task graph
MAX_PARTIES = 1000  # guest parties of one service
MAX_PARTY_SIZE = 16  # guests of one party
MAX_RETRIES = 10  # faults.max_retries
MAX_QUEUE = 16  # faults.max_queue
MAX_TIME_S = 86_400.0  # any duration or time of the service: one day [s sim]
MAX_SPEED_MPS = 10.0  # a robot's travel speed [m/s]
MAX_COORD_M = 1000.0  # |x|, |y| of a station point [m]
MAX_TIMEOUT_FACTOR = 100.0  # faults.timeout_factor [-]
MAX_NAME = 200  # characters of a name (station, task, robot, node)
QUOTE_LIMIT = 80  # characters of a value quoted in an error message

_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxtuple = QUOTE_LIMIT, QUOTE_LIMIT, 8, 8
_REPR.maxdict, _REPR.maxset, _REPR.maxlevel = 6, 8, 3


def quote(value: Any) -> str:
    """``repr(value)`` for an error message, at most ``QUOTE_LIMIT`` characters (never the whole of a huge value)."""
    r = _REPR.repr(value)
    return r if len(r) <= QUOTE_LIMIT else r[: QUOTE_LIMIT - 3] + "..."


def _fail(path: str, msg: str) -> None:
    raise SchedulerConfigError(f"{path}: {msg}")


def _range(path: str, value: Any, *, lo: float = 0.0, hi: float = MAX_TIME_S,
           whole: bool = False) -> tuple[float, float]:
    """A ``[lo, hi]`` pair of finite numbers (whole numbers if ``whole``) in [``lo``, ``hi``] with lo <= hi.

    A single number stands for ``[value, value]``.
    """
    kinds = (int,) if whole else (int, float)
    word = "whole numbers" if whole else "numbers"
    if isinstance(value, kinds) and not isinstance(value, bool):
        value = (value, value)
    if (isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2
            or any(isinstance(v, bool) or not isinstance(v, kinds) for v in value)):
        _fail(path, f"expected [lo, hi], two {word}, got {quote(value)}")
    a, b = value[0], value[1]
    if not (math.isfinite(a) and math.isfinite(b)) or a < lo or b < a or b > hi:
        _fail(path, f"expected finite {lo:g} <= lo <= hi <= {hi:g}, got {quote(value)}")
    return (a, b) if whole else (float(a), float(b))


def _finite_in(path: str, v: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    """Fails unless ``v`` is a finite number in [lo, hi] ((lo, hi] if ``lo_open``)."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v <= hi and (
        v > lo if lo_open else v >= lo)
    if not ok:
        _fail(path, f"must be {'>' if lo_open else '>='} {lo:g} and <= {hi:g}, got {quote(v)}")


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
        if self.speed_mps > MAX_SPEED_MPS:
            _fail(f"robots[{self.id}].speed_mps", f"must be <= {MAX_SPEED_MPS:g}, got {self.speed_mps}")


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
    # A meeting (a hand-off in one world): the robot of this task meets the robots of its
    # dependencies at the station, so it is dispatched (to drive there and wait) as soon as every
    # dependency has started, not at tau_pre; each side's Command names the other (``partner``).
    meet: bool = False
    # The robot that did this earlier node of the order (a transitive dependency) does this one too: it
    # holds what that task left with it (a courier's load, served at the table and carried back). From
    # that node's end until this one is given out, the robot takes no other task.
    same_robot_as: str | None = None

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
        if self.budget_s > MAX_TIME_S:
            _fail(f"{p}.budget_s", f"must be <= {MAX_TIME_S:g}, got {self.budget_s}")
        if self.dest is not None and self.task is None:
            _fail(f"{p}.dest", "only a robot task can have a destination")
        if self.id in self.depends_on:
            _fail(f"{p}.depends_on", "a node cannot depend on itself")
        if self.meet and (self.task is None or not self.depends_on):
            _fail(f"{p}.meet", "only a robot task with dependencies can meet their robots")
        if self.meet and not self.predispatch:
            _fail(f"{p}.meet", "a meeting is dispatched early by definition: predispatch must stay true")
        if self.same_robot_as is not None and self.task is None:
            _fail(f"{p}.same_robot_as", "only a robot task can be bound to another node's robot")
        if self.same_robot_as == self.id:
            _fail(f"{p}.same_robot_as", "a node cannot name itself")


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
        if not (self.weight > 0 and math.isfinite(self.weight)):
            _fail(f"{p}.weight", f"must be > 0, got {self.weight}")
        if len(self.nodes) > MAX_NODES:
            _fail(f"{p}.nodes", f"at most {MAX_NODES} nodes, got {len(self.nodes)}")
        ids = [n.id for n in self.nodes]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            _fail(f"{p}.nodes", f"duplicate node id(s) {dup}")
        known = set(ids)
        for n in self.nodes:
            for d in n.depends_on:
                if d not in known:
                    _fail(f"{p}.node[{n.id}].depends_on", f"unknown node {d!r}")
        by_id = {n.id: n for n in self.nodes}
        for n in self.nodes:
            if n.meet:
                for d in n.depends_on:
                    if by_id[d].task is None:
                        _fail(f"{p}.node[{n.id}].meet", f"{d!r} is a party activity: no robot to meet")
                    if by_id[d].station != n.station:
                        _fail(f"{p}.node[{n.id}].meet", f"it meets {d!r} at its station: both need the same "
                                                        f"station, got {n.station!r} and {by_id[d].station!r}")
        for n in self.nodes:
            if n.same_robot_as is None:
                continue
            src = by_id.get(n.same_robot_as)
            if src is None:
                _fail(f"{p}.node[{n.id}].same_robot_as", f"unknown node {n.same_robot_as!r}")
            if src.task is None:
                _fail(f"{p}.node[{n.id}].same_robot_as", f"{src.id!r} is a party activity: no robot to keep")
            before, todo = set(), list(n.depends_on)
            while todo:
                d = todo.pop()
                if d not in before and d in by_id:
                    before.add(d)
                    todo.extend(by_id[d].depends_on)
            if src.id not in before:
                _fail(f"{p}.node[{n.id}].same_robot_as", f"{src.id!r} must come before it (a transitive dependency)")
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
        if isinstance(self.parties, bool) or not isinstance(self.parties, int):
            _fail("arrivals.parties", f"must be a whole number, got {quote(self.parties)}")
        if self.parties < 0:
            _fail("arrivals.parties", f"must be >= 0, got {self.parties}")
        if self.parties > MAX_PARTIES:
            _fail("arrivals.parties", f"must be <= {MAX_PARTIES}, got {self.parties}")
        if not (self.mean_interarrival_s > 0 and math.isfinite(self.mean_interarrival_s)):
            _fail("arrivals.mean_interarrival_s", f"must be > 0, got {self.mean_interarrival_s}")
        if self.mean_interarrival_s > MAX_TIME_S:
            _fail("arrivals.mean_interarrival_s", f"must be <= {MAX_TIME_S:g}, got {self.mean_interarrival_s}")
        _finite_in("arrivals.first_arrival_s", self.first_arrival_s, 0.0, MAX_TIME_S)
        lo, hi = self.party_size
        if any(isinstance(v, bool) or not isinstance(v, int) for v in (lo, hi)) or not (1 <= lo <= hi):
            _fail("arrivals.party_size", f"expected whole numbers 1 <= lo <= hi, got {quote(self.party_size)}")
        if hi > MAX_PARTY_SIZE:
            _fail("arrivals.party_size", f"at most {MAX_PARTY_SIZE} guests a party, got {quote(self.party_size)}")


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
        # Pre-dispatch must come before completion, or the next robot is never sent early.
        if not self.tau_pre < self.tau_done:
            _fail("handoff.tau_pre", f"must be below tau_done ({self.tau_done:g}), got {self.tau_pre:g}")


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
        _finite_in("faults.timeout_factor", self.timeout_factor, 1.0, MAX_TIMEOUT_FACTOR)
        if self.max_retries < 0:
            _fail("faults.max_retries", f"must be >= 0, got {self.max_retries}")
        if self.max_retries > MAX_RETRIES:
            _fail("faults.max_retries", f"must be <= {MAX_RETRIES}, got {self.max_retries}")
        for name in ("heartbeat_timeout_s", "stall_s", "resend_s", "watchdog_s"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                _fail(f"faults.{name}", f"must be > 0, got {v}")
            if v > MAX_TIME_S:
                _fail(f"faults.{name}", f"must be <= {MAX_TIME_S:g}, got {v}")
        if self.progress_epsilon < 0:
            _fail("faults.progress_epsilon", f"must be >= 0, got {self.progress_epsilon}")
        # A rise of a whole progress range can never be seen: every working robot would stall.
        _finite_in("faults.progress_epsilon", self.progress_epsilon, 0.0, 0.5)
        if self.max_queue < 0:
            _fail("faults.max_queue", f"must be >= 0, got {self.max_queue}")
        if self.max_queue > MAX_QUEUE:
            _fail("faults.max_queue", f"must be <= {MAX_QUEUE}, got {self.max_queue}")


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
        if len(self.stations) > MAX_STATIONS:
            _fail("stations", f"at most {MAX_STATIONS} stations, got {len(self.stations)}")
        for name, xy in self.stations.items():
            if len(xy) != 2 or not all(math.isfinite(float(v)) and abs(float(v)) <= MAX_COORD_M for v in xy):
                _fail(f"stations.{name}", f"expected a finite (x, y) point within {MAX_COORD_M:g} m of the origin, "
                                          f"got {quote(xy)}")
        if not self.tables:
            _fail("tables", "need at least one table")
        if len(self.tables) > MAX_TABLES:
            _fail("tables", f"at most {MAX_TABLES} tables, got {len(self.tables)}")
        if len(set(self.tables)) != len(self.tables):
            _fail("tables", f"a table listed twice: {quote(sorted({t for t in self.tables if self.tables.count(t) > 1}))}")
        for t in self.tables:
            if t not in self.stations:
                _fail("tables", f"unknown station {t!r}")
        ids = [r.id for r in self.robots]
        if not ids:
            _fail("robots", "need at least one robot")
        if len(ids) > MAX_ROBOTS:
            _fail("robots", f"at most {MAX_ROBOTS} robots, got {len(ids)}")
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
        if len(self.menu) > MAX_MENU:
            _fail("menu", f"at most {MAX_MENU} order templates, got {len(self.menu)}")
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
            by_id = {m.id: m for m in o.nodes}
            for n in o.nodes:
                src = by_id.get(n.same_robot_as or "")
                if src is None or n.task is None or src.task is None:
                    continue
                if not any(self.can_do(r, src.task, src_st, src.robot_types) and self.can_do(r, n.task, st, n.robot_types)
                           for r in self.robots
                           for src_st in (self.tables if src.station == TABLE_PLACEHOLDER else (src.station,))
                           for st in (self.tables if n.station == TABLE_PLACEHOLDER else (n.station,))):
                    _fail(f"menu[{o.name}].node[{n.id}].same_robot_as",
                          f"no robot in the fleet can do both {src.task!r} ({src.id}) and {n.task!r}")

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
        """Build from plain data (a parsed YAML scenario section); see :func:`check_service_data`."""
        m = check_service_data(data)
        menu = []
        for i, o in enumerate(m.menu):
            nodes = []
            for j, n in enumerate(o.nodes):
                wait = None if n.wait_s is None else _range(f"menu[{i}].nodes[{j}].wait_s", n.wait_s)
                try:
                    nodes.append(NodeSpec(id=n.id, task=n.task, station=n.station, robot_types=tuple(n.robot_types),
                                          depends_on=tuple(n.depends_on), budget_s=n.budget_s, wait_s=wait,
                                          dest=n.dest, predispatch=n.predispatch, meet=n.meet,
                                          same_robot_as=n.same_robot_as))
                except SchedulerConfigError as err:  # name the node where the file has it
                    msg, own = str(err), f"node[{n.id}]"
                    raise SchedulerConfigError(f"menu[{i}].nodes[{j}]{msg[len(own):]}" if msg.startswith(own)
                                               else msg) from None
            menu.append(OrderTemplate(name=o.name if o.name is not None else f"order_{i}", nodes=tuple(nodes),
                                      weight=o.weight))
        arrivals = ArrivalSpec()
        if m.arrivals is not None:
            a = m.arrivals.model_dump(exclude_unset=True)
            if "party_size" in a:
                a["party_size"] = _range("arrivals.party_size", a["party_size"], lo=1, hi=MAX_PARTY_SIZE, whole=True)
            arrivals = ArrivalSpec(**a)
        return cls(
            stations={k: (float(v[0]), float(v[1])) if len(v) == 2 else tuple(v) for k, v in m.stations.items()},
            tables=tuple(m.tables),
            capabilities={k: tuple(v) for k, v in m.capabilities.items()},
            robots=tuple(RobotSpec(id=r.id, type=r.type, home=r.home, speed_mps=r.speed_mps) for r in m.robots),
            menu=tuple(menu),
            arrivals=arrivals,
            handoff=HandoffRules(**m.handoff.model_dump(exclude_unset=True)) if m.handoff else HandoffRules(),
            faults=FaultRules(**m.faults.model_dump(exclude_unset=True)) if m.faults else FaultRules(),
        )

    @classmethod
    def from_yaml(cls, path: str) -> ServiceConfig:
        with open(path, encoding="utf-8") as f:
            return cls.from_dict(yaml.safe_load(f))


# -- the file boundary: pydantic models of the service section -----------------------------
class _In(BaseModel):
    # strict: "3" is not a number, 2.5 is not a count, true is neither; no NaN or infinity.
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


_Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME)]
_T = typing.TypeVar("_T")
# A list (YAML) or a tuple (Python) of items; never a string split into letters.
_Seq = Annotated[list[_T], Field(strict=False)]


class _RobotIn(_In):
    id: _Name
    type: _Name
    home: _Name
    speed_mps: float = 0.5


class _NodeIn(_In):
    id: _Name
    task: _Name | None = None
    station: _Name | None = None
    robot_types: _Seq[_Name] = []
    depends_on: _Seq[_Name] = []
    budget_s: float = 60.0
    wait_s: Any = None  # a number or [lo, hi]: checked by _range, whose message says so
    dest: _Name | None = None
    predispatch: bool = True
    meet: bool = False
    same_robot_as: _Name | None = None


class _OrderIn(_In):
    name: _Name | None = None
    nodes: _Seq[_NodeIn] = []
    weight: float = 1.0


class _ArrivalsIn(_In):
    parties: int = 20
    mean_interarrival_s: float = 120.0
    first_arrival_s: float = 0.0
    party_size: Any = (1, 4)  # [lo, hi] whole numbers: checked by _range
    order_mix: _Name = "random"


class _HandoffIn(_In):
    tau_pre: float = 0.7
    tau_done: float = 0.95


class _FaultsIn(_In):
    timeout_factor: float = 2.0
    max_retries: int = 2
    heartbeat_timeout_s: float = 2.0
    stall_s: float = 10.0
    progress_epsilon: float = 0.02
    resend_s: float = 0.5
    watchdog_s: float = 0.25
    max_queue: int = 1


class _ServiceIn(_In):
    stations: Annotated[dict[_Name, _Seq[float]], Field(strict=False)]
    tables: _Seq[_Name] = []
    capabilities: Annotated[dict[_Name, _Seq[_Name]], Field(strict=False)]
    robots: _Seq[_RobotIn] = []
    menu: _Seq[_OrderIn] = []
    arrivals: _ArrivalsIn | None = None
    handoff: _HandoffIn | None = None
    faults: _FaultsIn | None = None


def _model_in(ann: Any) -> type[BaseModel] | None:
    """The pydantic model inside an annotation (``list[_NodeIn]``, ``_FaultsIn | None``, ...)."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in typing.get_args(ann):
        m = _model_in(a)
        if m is not None:
            return m
    return None


def _path(loc: Sequence[Any]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _owner(loc: Sequence[Any]) -> type[BaseModel] | None:
    """The model whose field ``loc`` (a path of field names and indices) leads into."""
    owner: type[BaseModel] | None = _ServiceIn
    for part in loc:
        if isinstance(part, int):
            continue
        if owner is None or part not in owner.model_fields:
            return None
        owner = _model_in(owner.model_fields[part].annotation)
    return owner


def _shape_message(err: pydantic.ValidationError) -> str:
    """The first problem pydantic found, as one line naming the field (paths from the service's root)."""
    errors = err.errors()
    # An unknown key first: a misspelt key also shows up as a missing one, and the misspelling is the cause.
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    loc = tuple(p for p in e["loc"] if p != "[key]")
    if e["type"] == "extra_forbidden":
        parent = loc[:-1]
        extra = sorted(str(x["loc"][-1]) for x in errors if x["type"] == "extra_forbidden" and tuple(x["loc"][:-1]) == parent)
        owner = _owner(parent)
        valid = sorted(owner.model_fields) if owner is not None else []
        return f"{_path(parent) or 'service'}: unknown key(s) {extra}; valid keys are {valid}"
    path = _path(loc) or "service"
    if e["type"] == "missing":
        return f"{path}: required"
    if e["type"] in ("model_type", "dict_type", "model_attributes_type"):
        return f"{path}: expected a mapping, got {type(e['input']).__name__}"
    msg = e["msg"][0].lower() + e["msg"][1:]
    return f"{path}: {msg}, got {quote(e['input'])}"


def check_service_data(data: Any) -> _ServiceIn:
    """Check the shape and types of a service section (plain data); raises :class:`SchedulerConfigError`.

    What this checks: every key known, every value of its type (strict: no coercion), numbers
    finite. Ranges, names that must exist and the task graphs are the dataclasses' checks.
    """
    if not isinstance(data, Mapping):
        _fail("service", f"expected a mapping, got {type(data).__name__}")
    try:
        return _ServiceIn.model_validate(dict(data))
    except pydantic.ValidationError as err:
        raise SchedulerConfigError(_shape_message(err)) from None


def default_service_dict() -> dict[str, Any]:
    """The example service shipped with the package, as plain data (a fresh copy)."""
    text = resources.files("scheduler").joinpath("default_service.yaml").read_text(encoding="utf-8")
    return yaml.safe_load(text)


def default_service_config(**overrides: Any) -> ServiceConfig:
    """The example service (six robots, four tables); top-level keys may be overridden."""
    data = default_service_dict()
    data.update(overrides)
    return ServiceConfig.from_dict(data)
