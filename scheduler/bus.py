"""The bus between scheduler and robots: Zenoh, plus an in-memory twin.

Both implementations speak the same payloads (``scheduler.protocol``) and the same
deterministic tick protocol:

1. ``scheduler.advance_to(t_k)`` sends Commands (``SchedulerBus.send``);
2. ``bus.begin_tick(k, t_k)`` publishes the Clock, which tells robots that every
   Command of tick k is out;
3. each robot ``poll(k)``-s its Commands, acts, publishes Progress / Claim / Failure and last its
   State for tick k;
4. ``bus.sync(k)`` is the barrier: it waits (wall clock, bounded by
   ``barrier_timeout_s``) until every live robot's State of tick k is in, then releases
   the tick's messages in canonical order (tick, robot, seq) to the scheduler's inbox.
   A message that turns up after its tick's barrier closed is *late* and dropped, as if
   lost; the protocol repairs losses (commands are idempotent, claims repeat).

The wall clock bounds waiting only; no decision reads it, so the same seed gives the
same event sequence whenever no barrier times out.
"""

from __future__ import annotations

import heapq
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from scheduler.errors import BusError, SchedulerConfigError
from scheduler.protocol import (
    Claim,
    Clock,
    Command,
    Failure,
    Gone,
    Inbound,
    Keys,
    Progress,
    ProtocolError,
    State,
    canonical_order,
    decode_uplink,
)

# --------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class BusConfig:
    """How to reach the other side. Defaults: peer mode on loopback, no multicast."""

    run: str = "default"  # run id: the <run> segment of every key expression
    mode: str = "peer"  # Zenoh mode: "peer" or "client"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)  # endpoints to listen on; 127.0.0.1 = loopback only
    connect: tuple[str, ...] = ()  # endpoints to connect to (a router, another host)
    multicast_scouting: bool = False  # off: nothing leaves the host unless connect says so
    lease_ms: int = 1000  # transport lease: a frozen peer's token drops after ~this [ms]
    barrier_timeout_s: float = 0.5  # wall-clock bound of sync(k) [s]
    clock_timeout_s: float = 2.0  # wall-clock bound of a robot waiting for a tick's Clock [s]
    config_file: str | None = None  # a Zenoh JSON5 config file; when set it is used as is

    def __post_init__(self) -> None:
        Keys(self.run)  # validates the segment
        if self.mode not in ("peer", "client"):
            raise SchedulerConfigError(f"bus.mode: expected 'peer' or 'client', got {self.mode!r}")
        if self.lease_ms < 100:
            raise SchedulerConfigError(f"bus.lease_ms: must be >= 100, got {self.lease_ms}")
        if not (self.barrier_timeout_s > 0):
            raise SchedulerConfigError(f"bus.barrier_timeout_s: must be > 0, got {self.barrier_timeout_s}")
        if not (self.clock_timeout_s > 0):
            raise SchedulerConfigError(f"bus.clock_timeout_s: must be > 0, got {self.clock_timeout_s}")

    def zenoh_config(self) -> zenoh.Config:
        if self.config_file is not None:
            try:
                return zenoh.Config.from_file(self.config_file)
            except Exception as e:  # zenoh raises its own ZError
                raise BusError(f"bus.config_file: cannot load {self.config_file!r}: {e}") from None
        c = zenoh.Config()
        c.insert_json5("mode", f'"{self.mode}"')
        c.insert_json5("scouting/multicast/enabled", "true" if self.multicast_scouting else "false")
        # An empty listen list matters: a peer otherwise listens on every interface.
        c.insert_json5("listen/endpoints", _json_list(self.listen))
        c.insert_json5("connect/endpoints", _json_list(self.connect))
        c.insert_json5("transport/link/tx/lease", str(int(self.lease_ms)))
        return c


def _json_list(items: tuple[str, ...]) -> str:
    return "[" + ",".join(f'"{e}"' for e in items) + "]"


def open_session(config: BusConfig) -> zenoh.Session:
    zc = config.zenoh_config()  # raises its own BusError for a bad file
    try:
        return zenoh.open(zc)
    except Exception as e:
        raise BusError(f"cannot open a Zenoh session ({config.mode}, listen={config.listen}, connect={config.connect}): {e}") from None


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for a listening peer)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --------------------------------------------------------------------------------------
# fault injection


@dataclass(frozen=True)
class FaultSpec:
    """Seeded message faults, applied per tick to what a receiver is about to consume."""

    drop: float = 0.0  # probability a message is lost [0, 1]
    delay: float = 0.0  # probability a message is held back 1..max_delay_ticks ticks [0, 1]
    max_delay_ticks: int = 3  # longest hold-back [ticks]
    duplicate: float = 0.0  # probability a message is delivered twice [0, 1]
    reorder: float = 0.0  # probability a tick's messages are shuffled [0, 1]

    def __post_init__(self) -> None:
        for name in ("drop", "delay", "duplicate", "reorder"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise SchedulerConfigError(f"faults.{name}: must be in [0, 1], got {v}")
        if self.max_delay_ticks < 1:
            raise SchedulerConfigError(f"faults.max_delay_ticks: must be >= 1, got {self.max_delay_ticks}")


class FaultInjector:
    """Drops, delays, duplicates and reorders messages with a seeded generator.

    Deterministic: it sees each tick's messages in canonical order and draws a fixed
    number of variates per message, so the same seed and input give the same output.
    Liveliness changes (:class:`Gone`) pass untouched: they are not data messages.
    """

    def __init__(self, spec: FaultSpec, rng: np.random.Generator | int) -> None:
        self.spec = spec
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._held: list[tuple[int, int, Any]] = []  # (release tick, order, message)
        self._n = 0
        self.stats = {"dropped": 0, "delayed": 0, "duplicated": 0, "reordered_ticks": 0}

    def apply(self, k: int, msgs: list[Any]) -> list[Any]:
        s = self.spec
        out: list[Any] = []
        while self._held and self._held[0][0] <= k:
            out.append(heapq.heappop(self._held)[2])
        for m in msgs:
            if isinstance(m, Gone):
                out.append(m)
                continue
            u = self._rng.random(3)
            if u[0] < s.drop:
                self.stats["dropped"] += 1
                continue
            if u[1] < s.delay:
                d = int(self._rng.integers(1, s.max_delay_ticks + 1))
                heapq.heappush(self._held, (k + d, self._n, m))
                self._n += 1
                self.stats["delayed"] += 1
                continue
            out.append(m)
            if u[2] < s.duplicate:
                out.append(m)
                self.stats["duplicated"] += 1
        if s.reorder > 0 and len(out) > 1 and self._rng.random() < s.reorder:
            out = [out[i] for i in self._rng.permutation(len(out))]
            self.stats["reordered_ticks"] += 1
        return out


# --------------------------------------------------------------------------------------
# scheduler side


class _SchedulerSide:
    """Barrier and inbox logic shared by the Zenoh and in-memory scheduler buses."""

    def __init__(self, keys: Keys, barrier_timeout_s: float, injector: FaultInjector | None) -> None:
        self.keys = keys
        self.barrier_timeout_s = barrier_timeout_s
        self.injector = injector
        self._cv = threading.Condition()
        self._raw: list[Inbound] = []  # arrived, not yet sorted into a tick (guarded by _cv)
        self._alive: set[str] = set()  # robots whose liveliness is present (guarded by _cv)
        self._held: list[Inbound] = []  # arrived early: for a later tick
        self._lagging: set[str] = set()  # missed the last barrier: not waited for
        self._inbox: list[Inbound] = []
        self._synced = -1
        self.stats = {"released": 0, "late": 0, "barrier_timeouts": 0, "bad_payloads": 0, "commands": 0}

    # called from transport threads
    def _arrive(self, m: Inbound) -> None:
        with self._cv:
            self._raw.append(m)
            self._cv.notify_all()

    def _set_alive(self, robot: str, alive: bool) -> None:
        with self._cv:
            if alive:
                self._alive.add(robot)
            elif robot in self._alive:
                self._alive.discard(robot)
                self._raw.append(Gone(robot, -1))  # tick filled in at the barrier
            self._cv.notify_all()

    @property
    def alive(self) -> frozenset[str]:
        with self._cv:
            return frozenset(self._alive)

    def wait_for_robots(self, robots: list[str] | tuple[str, ...], timeout_s: float = 10.0) -> None:
        """Block until every robot's liveliness token is seen (wall clock bound)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while not set(robots) <= self._alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(robots) - self._alive)
                    raise BusError(f"robots {missing} did not show up within {timeout_s} s")
                self._cv.wait(left)

    @staticmethod
    def _wait_matched(pubs: list[zenoh.Publisher], what: str, timeout_s: float) -> None:
        """Poll until each publisher sees a matching subscriber (declarations propagate
        asynchronously; a put before that is silently dropped)."""
        deadline = time.monotonic() + timeout_s
        while not all(p.matching_status.matching for p in pubs):
            if time.monotonic() > deadline:
                raise BusError(f"{what}: no matching subscriber within {timeout_s} s")
            time.sleep(0.002)

    def sync(self, k: int) -> None:
        """Barrier of tick ``k``: collect its messages, release them to the inbox."""
        if k <= self._synced:
            raise BusError(f"sync({k}) after sync({self._synced}): ticks must increase")
        deadline = time.monotonic() + self.barrier_timeout_s
        with self._cv:
            while True:
                expected = self._alive - self._lagging
                have = {m.robot for m in self._raw if isinstance(m, State) and m.k >= k}
                have |= {m.robot for m in self._held if isinstance(m, State) and m.k >= k}
                missing = expected - have
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    break
                self._cv.wait(left)
            raw, self._raw = self._raw, []
            if missing:
                self.stats["barrier_timeouts"] += 1
            # A lagging robot is waited for again once it is on time.
            self._lagging = set(missing) | {r for r in self._lagging if r not in have}
        self._synced = k
        now: list[Inbound] = []
        keep: list[Inbound] = []
        for m in self._held + raw:
            if isinstance(m, Gone):
                now.append(Gone(m.robot, k))
            elif m.k == k:
                now.append(m)
            elif m.k > k:
                keep.append(m)
            else:
                self.stats["late"] += 1  # its barrier is closed: treat as lost
        self._held = keep
        now.sort(key=canonical_order)
        if self.injector is not None:
            now = self.injector.apply(k, now)
        self.stats["released"] += len(now)
        self._inbox.extend(now)

    def drain(self) -> list[Inbound]:
        """Messages released by the barriers since the last drain, in delivery order."""
        out, self._inbox = self._inbox, []
        return out


class ZenohSchedulerBus(_SchedulerSide):
    """Scheduler end of the bus on a real Zenoh session."""

    def __init__(self, config: BusConfig, *, session: zenoh.Session | None = None,
                 injector: FaultInjector | None = None) -> None:
        super().__init__(Keys(config.run), config.barrier_timeout_s, injector)
        self.config = config
        self._own = session is None
        self.session = open_session(config) if session is None else session
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._clock_pub = self.session.declare_publisher(
            self.keys.clock, congestion_control=zenoh.CongestionControl.BLOCK)
        self._sub = self.session.declare_subscriber(
            self.keys.robot_uplink, zenoh.handlers.Callback(self._on_uplink, indirect=False))
        self._live = self.session.liveliness().declare_subscriber(
            self.keys.alive_all, zenoh.handlers.Callback(self._on_alive, indirect=False), history=True)
        self._closed = False

    def _on_uplink(self, sample: zenoh.Sample) -> None:
        try:
            robot, kind = self.keys.parse_uplink(str(sample.key_expr))
            self._arrive(decode_uplink(robot, kind, sample.payload.to_bytes()))
        except ProtocolError:
            # A malformed payload is a lost message; raising here would kill the
            # transport thread, not tell the sender.
            self.stats["bad_payloads"] += 1

    def _on_alive(self, sample: zenoh.Sample) -> None:
        robot = self.keys.parse_alive(str(sample.key_expr))
        self._set_alive(robot, sample.kind == zenoh.SampleKind.PUT)

    def _pub(self, robot: str) -> zenoh.Publisher:
        pub = self._pubs.get(robot)
        if pub is None:
            # Commands must not be dropped by congestion: BLOCK, reliable.
            pub = self._pubs[robot] = self.session.declare_publisher(
                self.keys.task(robot), congestion_control=zenoh.CongestionControl.BLOCK)
        return pub

    def wait_for_robots(self, robots: list[str] | tuple[str, ...], timeout_s: float = 10.0) -> None:
        """Block until every robot's token is seen and it subscribes to its Commands."""
        t0 = time.monotonic()
        super().wait_for_robots(robots, timeout_s)
        left = max(0.1, timeout_s - (time.monotonic() - t0))
        self._wait_matched([self._pub(r) for r in robots] + [self._clock_pub], f"robots {list(robots)}", left)

    def send(self, robot: str, cmd: Command) -> None:
        self.stats["commands"] += 1
        self._pub(robot).put(cmd.encode())

    def begin_tick(self, k: int, t: float) -> None:
        self._clock_pub.put(Clock(k, t).encode())

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for p in self._pubs.values():
            p.undeclare()
        self._clock_pub.undeclare()
        self._sub.undeclare()
        self._live.undeclare()
        if self._own:
            self.session.close()

    def __enter__(self) -> ZenohSchedulerBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# robot side


class _RobotSide:
    """Robot end: Commands in (tick-gated by Clocks), Progress / Claim / Failure / State out."""

    def __init__(self, keys: Keys, robot_id: str, clock_timeout_s: float,
                 injector: FaultInjector | None) -> None:
        self.keys = keys
        self.robot_id = robot_id
        self.clock_timeout_s = clock_timeout_s
        self.injector = injector
        self._cv = threading.Condition()
        self._q: deque[Command | Clock] = deque()  # guarded by _cv
        self._seq = 0
        self.last_clock: Clock | None = None
        self.stats = {"bad_payloads": 0, "clock_timeouts": 0}

    def _arrive(self, item: Command | Clock) -> None:
        with self._cv:
            self._q.append(item)
            self._cv.notify_all()

    def next_tick(self, timeout_s: float | None = None) -> tuple[Clock, list[Command]] | None:
        """Wait for the next Clock; return it with the Commands that came before it.

        For a robot in its own process, driven by the scheduler's clock. ``None`` when no
        Clock came within ``timeout_s`` (default ``clock_timeout_s``) [s wall].
        """
        deadline = time.monotonic() + (self.clock_timeout_s if timeout_s is None else timeout_s)
        with self._cv:
            while not any(isinstance(x, Clock) for x in self._q):
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)
            cmds: list[Command] = []
            while True:
                x = self._q.popleft()
                if isinstance(x, Clock):
                    clock = x
                    break
                cmds.append(x)
        self.last_clock = clock
        return clock, self._inject(clock.k, cmds)

    def poll(self, k: int) -> list[Command]:
        """Commands of tick ``k`` (everything before the Clock of tick >= k).

        Waits up to ``clock_timeout_s`` for that Clock; on timeout returns what is there
        (the missing ones are lost messages, which the protocol repairs).
        """
        deadline = time.monotonic() + self.clock_timeout_s
        with self._cv:
            while not any(isinstance(x, Clock) and x.k >= k for x in self._q):
                left = deadline - time.monotonic()
                if left <= 0:
                    self.stats["clock_timeouts"] += 1
                    break
                self._cv.wait(left)
            cmds: list[Command] = []
            while self._q:
                x = self._q[0]
                if isinstance(x, Clock):
                    if x.k > k:
                        break
                    self._q.popleft()
                    self.last_clock = x
                    if x.k == k:
                        break
                    continue
                cmds.append(self._q.popleft())
        return self._inject(k, cmds)

    def _inject(self, k: int, cmds: list[Command]) -> list[Command]:
        return cmds if self.injector is None else self.injector.apply(k, cmds)

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def publish_progress(self, k: int, attempt: str, p: float) -> None:
        """Progress estimate ``p`` in [0, 1] of ``attempt`` during tick ``k``."""
        self._put("progress", Progress(self.robot_id, k, self._next_seq(), attempt, float(p)).encode())

    def publish_claim(self, k: int, attempt: str, p: float) -> None:
        """Claim that ``attempt`` is complete, with the progress estimate at the claim."""
        self._put("claim", Claim(self.robot_id, k, self._next_seq(), attempt, float(p)).encode())

    def publish_failure(self, k: int, attempt: str, reason: str, holds: bool = False) -> None:
        """Report that ``attempt`` failed, as far as the robot knows, and why; ``holds``: it still holds the
        task's load, so the retry must be its own."""
        self._put("failure", Failure(self.robot_id, k, self._next_seq(), attempt, reason, holds).encode())

    def publish_state(self, k: int, mode: str, attempt: str | None, xy: tuple[float, float]) -> None:
        """Heartbeat and end-of-tick marker: publish last in every tick."""
        self._put("state", State(self.robot_id, k, self._next_seq(), mode, attempt, xy).encode())

    def _put(self, kind: str, data: bytes) -> None:
        raise NotImplementedError


class RobotClient(_RobotSide):
    """Robot end of the bus on a real Zenoh session; usable from any process.

    Declares the robot's liveliness token on construction; :meth:`close` undeclares it
    (a killed process loses it too, which is how the scheduler notices).
    """

    def __init__(self, config: BusConfig, robot_id: str, *, session: zenoh.Session | None = None,
                 injector: FaultInjector | None = None) -> None:
        super().__init__(Keys(config.run), robot_id, config.clock_timeout_s, injector)
        self._own = session is None
        self.session = open_session(config) if session is None else session
        k = self.keys
        self._pubs = {kind: self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                      for kind, key in (("progress", k.progress(robot_id)), ("claim", k.claim(robot_id)),
                                        ("failure", k.failure(robot_id)),
                                        ("state", k.state(robot_id)))}
        cb = zenoh.handlers.Callback
        self._subs = [self.session.declare_subscriber(k.task(robot_id), cb(self._on_task, indirect=False)),
                      self.session.declare_subscriber(k.clock, cb(self._on_clock, indirect=False))]
        self._token = self.session.liveliness().declare_token(k.alive(robot_id))
        self._closed = False

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran (as :attr:`LocalRobotLink.closed`)."""
        return self._closed

    def wait_matched(self, timeout_s: float = 10.0) -> None:
        """Block until the scheduler subscribes to what this robot publishes."""
        _SchedulerSide._wait_matched(list(self._pubs.values()), f"robot {self.robot_id}", timeout_s)

    def _on_task(self, sample: zenoh.Sample) -> None:
        try:
            self._arrive(Command.decode(sample.payload.to_bytes()))
        except ProtocolError:
            self.stats["bad_payloads"] += 1

    def _on_clock(self, sample: zenoh.Sample) -> None:
        try:
            self._arrive(Clock.decode(sample.payload.to_bytes()))
        except ProtocolError:
            self.stats["bad_payloads"] += 1

    def _put(self, kind: str, data: bytes) -> None:
        self._pubs[kind].put(data)

    def close(self) -> None:
        """Clean shutdown: undeclare the token (the scheduler sees the robot leave)."""
        if self._closed:
            return
        self._closed = True
        self._token.undeclare()
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        if self._own:
            self.session.close()

    def __enter__(self) -> RobotClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# in-memory twin (fast scheduler-only simulation; same payload bytes, same barrier)


class LocalBus(_SchedulerSide):
    """In-process bus with the Zenoh bus's semantics and payloads, without the network.

    For long scheduler-only simulations; every test of the protocol runs on Zenoh too.
    """

    def __init__(self, run: str = "local", *, injector: FaultInjector | None = None) -> None:
        super().__init__(Keys(run), barrier_timeout_s=1.0, injector=injector)
        self._links: dict[str, LocalRobotLink] = {}

    def link(self, robot_id: str, *, injector: FaultInjector | None = None) -> LocalRobotLink:
        """Connect a robot (declares its liveliness)."""
        ln = LocalRobotLink(self, robot_id, injector)
        self._links[robot_id] = ln
        self._set_alive(robot_id, True)
        return ln

    def send(self, robot: str, cmd: Command) -> None:
        self.stats["commands"] += 1
        ln = self._links.get(robot)
        if ln is not None and not ln.closed:
            ln._arrive(Command.decode(cmd.encode()))

    def begin_tick(self, k: int, t: float) -> None:
        clock = Clock.decode(Clock(k, t).encode())  # frozen: one decoded copy for all
        for ln in self._links.values():
            if not ln.closed:
                ln._arrive(clock)

    def close(self) -> None:
        for ln in self._links.values():
            ln.close()


class LocalRobotLink(_RobotSide):
    """Robot end of a :class:`LocalBus`; same methods as :class:`RobotClient`."""

    def __init__(self, bus: LocalBus, robot_id: str, injector: FaultInjector | None = None) -> None:
        super().__init__(bus.keys, robot_id, 1.0, injector)
        self.bus = bus
        self.closed = False

    def _put(self, kind: str, data: bytes) -> None:
        if not self.closed:
            self.bus._arrive(decode_uplink(self.robot_id, kind, data))

    def close(self) -> None:
        """Like a lost liveliness token: the scheduler sees the robot gone."""
        if not self.closed:
            self.closed = True
            self.bus._set_alive(self.robot_id, False)
