"""Wire protocol: key expressions and compact payloads.

Key expressions (``<run>`` is the trial's run id, ``<id>`` a robot id)::

    restaurant/<run>/clock                 scheduler -> all    Clock     {"k":12,"t":0.6}
    restaurant/<run>/robot/<id>/task       scheduler -> robot  Command   {"s":3,"a":"p0.cook#1","n":"cook_dumplings","xy":[9.5,1.0],"d":[9.5,1.0],"b":40.0,"go":true}
    restaurant/<run>/robot/<id>/progress   robot -> scheduler  Progress  {"k":12,"s":40,"a":"p0.cook#1","p":0.42}
    restaurant/<run>/robot/<id>/state      robot -> scheduler  State     {"k":12,"s":41,"m":"work","a":"p0.cook#1","xy":[9.5,1.0]}
    restaurant/<run>/robot/<id>/claim      robot -> scheduler  Claim     {"k":12,"s":42,"a":"p0.cook#1","p":1.0}
    restaurant/<run>/robot/<id>/failure    robot -> scheduler  Failure   {"k":12,"s":43,"a":"p0.cook#1","r":"expert: no grasp"}
                                                                         {"k":12,"s":43,"a":"p0.cup#1","r":"expert: drive: ...","h":1}
    restaurant/<run>/alive/<id>            liveliness token of a robot

Payloads are UTF-8 JSON with one- or two-letter keys and no spaces (small, readable in
``z_sub``, no schema compiler). Field meanings:

- ``k``: control tick the message belongs to (robot -> scheduler: the tick it was
  produced in; the deterministic barrier releases it at that tick's boundary).
- ``s``: per-sender sequence number, strictly increasing; receivers drop duplicates and
  apply only the newest command.
- ``a``: attempt id ``<task id>#<n>``; ``null`` in a Command means "no job: stop, idle".
- ``p``: task progress in [0, 1] as the robot estimates it (for a G1, TAO-DA's head).
- ``m``: robot mode, one of ``idle`` ``travel`` (to the station) ``wait`` (at the station,
  not told to go) ``work`` ``done`` (claimed, waiting for acknowledgement) ``failed``
  (reported its attempt failed, waiting for acknowledgement).
- ``r``: why the robot knows its attempt failed (its expert gave up, its episode ran out
  of time short of done, the task could not be staged): the robot's own knowledge, never
  the scorer's ground truth.
- ``h`` (only in a Failure, only when 1): the robot still holds what the task carries (the cup it
  took before its drive failed): a retry must be its own, from its hand. Absent means 0.
- ``xy``: a point on the floor [m]; in a Command the station, in a State the robot.
- ``d``: destination after the task (carry tasks) [m]; ``n``: task-library name;
  ``b``: time budget [s]; ``go``: dependencies done, start work on arrival; ``w`` (only in a
  meeting's Commands, ``NodeSpec.meet``): the robot met there, the one handed to or taken from.

A State is sent once per tick by every robot after its other messages: it is the
heartbeat and the barrier's end-of-tick marker. A Command is the robot's *whole*
desired job, so a lost or duplicated one is repaired by the next (idempotent); the next
Command is also the acknowledgement of a Claim or a Failure, which the robot repeats until
then.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from scheduler.errors import SchedulerError

ROOT = "restaurant"
MODES = ("idle", "travel", "wait", "work", "done", "failed")


class ProtocolError(SchedulerError):
    """A payload or key expression that does not follow the protocol."""


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run."""

    run: str  # run id, one key segment

    def __post_init__(self) -> None:
        if not self.run or any(c in self.run for c in "/*$?#"):
            raise ProtocolError(f"run: must be one key segment without '/*$?#', got {self.run!r}")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    def task(self, robot: str) -> str:
        return f"{self.prefix}/robot/{robot}/task"

    def progress(self, robot: str) -> str:
        return f"{self.prefix}/robot/{robot}/progress"

    def state(self, robot: str) -> str:
        return f"{self.prefix}/robot/{robot}/state"

    def claim(self, robot: str) -> str:
        return f"{self.prefix}/robot/{robot}/claim"

    def failure(self, robot: str) -> str:
        return f"{self.prefix}/robot/{robot}/failure"

    def alive(self, robot: str) -> str:
        return f"{self.prefix}/alive/{robot}"

    @property
    def robot_uplink(self) -> str:
        """Everything robots publish (progress, state, claim) of every robot."""
        return f"{self.prefix}/robot/*/*"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

    def parse_uplink(self, key: str) -> tuple[str, str]:
        """``restaurant/<run>/robot/<id>/<kind>`` -> (robot id, kind)."""
        parts = key.split("/")
        if len(parts) != 5 or parts[2] != "robot":
            raise ProtocolError(f"not a robot key expression: {key!r}")
        return parts[3], parts[4]

    def parse_alive(self, key: str) -> str:
        return key.rsplit("/", 1)[-1]


# Module-level codec objects: json.dumps/loads rebuild them on every call, which was a
# third of a scheduler-only simulation's time.
_ENC = json.JSONEncoder(separators=(",", ":"))
_DEC = json.JSONDecoder()


def _dumps(obj: dict) -> bytes:
    return _ENC.encode(obj).encode()


def _loads(data: bytes, what: str) -> dict:
    try:
        obj = _DEC.decode(data.decode())
    except (ValueError, UnicodeDecodeError) as e:
        raise ProtocolError(f"{what}: not JSON ({e})") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"{what}: expected an object")
    return obj


def _xy(v: object) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))  # type: ignore[index]


@dataclass(frozen=True)
class Clock:
    """Start of control tick ``k`` at sim time ``t`` [s]; sent after the tick's Commands."""

    k: int
    t: float

    def encode(self) -> bytes:
        return _dumps({"k": self.k, "t": self.t})

    @staticmethod
    def decode(data: bytes) -> Clock:
        o = _loads(data, "clock")
        return Clock(int(o["k"]), float(o["t"]))


@dataclass(frozen=True)
class Command:
    """The robot's whole desired job (see module docstring)."""

    seq: int  # per-robot command sequence number
    attempt: str | None  # attempt id, None = idle
    task: str = ""  # task-library name
    xy: tuple[float, float] = (0.0, 0.0)  # station point [m]
    dest: tuple[float, float] = (0.0, 0.0)  # destination point [m]
    budget_s: float = 0.0  # time budget [s]
    go: bool = False  # start work on arrival
    partner: str = ""  # a meeting's other robot (the one this task hands to or takes from); "" = none

    def encode(self) -> bytes:
        if self.attempt is None:
            return _dumps({"s": self.seq, "a": None})
        o = {"s": self.seq, "a": self.attempt, "n": self.task, "xy": list(self.xy),
             "d": list(self.dest), "b": self.budget_s, "go": self.go}
        if self.partner:
            o["w"] = self.partner
        return _dumps(o)

    @staticmethod
    def decode(data: bytes) -> Command:
        o = _loads(data, "command")
        try:
            if o["a"] is None:
                return Command(int(o["s"]), None)
            return Command(int(o["s"]), str(o["a"]), str(o["n"]), _xy(o["xy"]), _xy(o["d"]),
                           float(o["b"]), bool(o["go"]), str(o.get("w", "")))
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise ProtocolError(f"command: bad field ({e!r})") from None


@dataclass(frozen=True)
class Progress:
    robot: str  # from the key expression, not the payload
    k: int
    seq: int
    attempt: str
    p: float  # progress in [0, 1]

    kind = "progress"

    def encode(self) -> bytes:
        return _dumps({"k": self.k, "s": self.seq, "a": self.attempt, "p": round(self.p, 4)})


@dataclass(frozen=True)
class Claim:
    robot: str
    k: int
    seq: int
    attempt: str
    p: float  # progress at the claim, in [0, 1]

    kind = "claim"

    def encode(self) -> bytes:
        return _dumps({"k": self.k, "s": self.seq, "a": self.attempt, "p": round(self.p, 4)})


MAX_REASON = 200
"""Characters of a Failure's reason kept on the wire (a reason is a line for a report, not a log)."""


@dataclass(frozen=True)
class Failure:
    """The robot knows its attempt failed, and says why (repeated until the next Command)."""

    robot: str
    k: int
    seq: int
    attempt: str
    reason: str
    holds: bool = False  # it still holds the task's load (``h``): the retry is its own

    kind = "failure"

    def encode(self) -> bytes:
        o = {"k": self.k, "s": self.seq, "a": self.attempt, "r": self.reason[:MAX_REASON]}
        if self.holds:
            o["h"] = 1
        return _dumps(o)


@dataclass(frozen=True)
class State:
    robot: str
    k: int
    seq: int
    mode: str  # one of MODES
    attempt: str | None
    xy: tuple[float, float]  # robot position [m]

    kind = "state"

    def encode(self) -> bytes:
        return _dumps({"k": self.k, "s": self.seq, "m": self.mode, "a": self.attempt,
                       "xy": [round(self.xy[0], 3), round(self.xy[1], 3)]})


@dataclass(frozen=True)
class Gone:
    """The robot's liveliness token disappeared (not a wire payload: a Zenoh DELETE)."""

    robot: str
    k: int  # the tick at whose boundary it was observed
    seq: int = 1 << 62  # sorts after the robot's data of the same tick

    kind = "gone"


Uplink = Progress | Claim | Failure | State
Inbound = Progress | Claim | Failure | State | Gone


def decode_uplink(robot: str, kind: str, data: bytes) -> Uplink:
    """Decode what a robot published on ``.../robot/<robot>/<kind>``."""
    o = _loads(data, kind)
    try:
        if kind == "progress":
            return Progress(robot, int(o["k"]), int(o["s"]), str(o["a"]), float(o["p"]))
        if kind == "claim":
            return Claim(robot, int(o["k"]), int(o["s"]), str(o["a"]), float(o["p"]))
        if kind == "failure":
            h = o.get("h", 0)
            if h not in (0, 1):
                raise ProtocolError(f"failure: h must be 0 or 1, got {h!r}")
            return Failure(robot, int(o["k"]), int(o["s"]), str(o["a"]), str(o["r"])[:MAX_REASON], bool(h))
        if kind == "state":
            mode = str(o["m"])
            if mode not in MODES:
                raise ProtocolError(f"state: mode {mode!r} not in {MODES}")
            a = o["a"]
            return State(robot, int(o["k"]), int(o["s"]), mode, None if a is None else str(a), _xy(o["xy"]))
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise ProtocolError(f"{kind}: bad field ({e!r})") from None
    raise ProtocolError(f"unknown uplink kind {kind!r}")


def canonical_order(m: Inbound) -> tuple[int, str, int]:
    """Sort key that makes delivery order independent of network timing."""
    return (m.k, m.robot, m.seq)
