"""The service scheduler: a SimPy model of a restaurant service driven by robot messages.

Parties arrive (seeded Poisson process), take a table, and their order becomes a task
graph (from the config's menu). Robot tasks are dispatched by a pluggable policy; the
scheduler then acts only on what robots publish over the bus:

- *pre-dispatch*: when a task's published progress passes ``tau_pre`` its successors
  are given to robots (``go = False``: drive to the meeting station and wait); a meeting
  (``NodeSpec.meet``: the robots hand over in person) is given out as soon as its
  dependencies have started, and each side's Command names the other (``partner``);
- *bound robots*: a task whose node names an earlier node (``NodeSpec.same_robot_as``) goes to the
  robot that did that one (it holds what that task left with it), which takes no other task until then;
  so does a meeting once the hand-off it met is done (its retries go to the robot that took the load);
- *completion*: a claim with progress >= ``tau_done`` from the robot holding the
  task's current attempt ends the task; a lower claim is rejected (the robot repeats);
- *reported failure*: a robot that knows its attempt failed says so with the reason (also of a
  job given ahead of time, before its go: its drive there failed); the task is taken back and
  re-assigned (another robot first) like any fault, and the robot stays in the fleet for its
  next job;
- *faults*: a started task that outlives ``timeout_factor * budget + travel`` times out;
  a robot whose liveliness token drops, that falls silent for ``heartbeat_timeout_s`` or
  works without progress for ``stall_s`` is marked lost and its tasks are taken back;
  a task is re-assigned at most ``max_retries`` times, then fails with a reason.

Every task ends exactly once (``done`` or ``failed``): all terminal transitions go
through :meth:`ServiceScheduler._finish`, which refuses a second one. When a claim and a
fault meet at the same sim instant, bus messages win: they are ingested at the start of
:meth:`advance_to`, before SimPy fires that instant's timers.

Time: SimPy's clock is sim time [s]; nothing here reads the wall clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import simpy

from scheduler.config import TABLE_PLACEHOLDER, NodeSpec, OrderTemplate, RobotSpec, ServiceConfig
from scheduler.dispatch import Dispatcher, RobotView, TaskRequest, load_dispatcher
from scheduler.errors import SchedulerError
from scheduler.events import Event, EventKind, Outcome, TaskOutcome
from scheduler.protocol import Claim, Command, Failure, Gone, Inbound, Progress, State


class SchedulerBus(Protocol):
    """What the scheduler needs from a bus (``ZenohSchedulerBus``, ``LocalBus``)."""

    def send(self, robot: str, cmd: Command) -> None: ...
    def drain(self) -> list[Inbound]: ...


# Task states. "pending": wants a robot (ready, or pre-dispatchable past tau_pre).
BLOCKED, PENDING, ASSIGNED, ACTIVE, DONE, FAILED = "blocked", "pending", "assigned", "active", "done", "failed"
TERMINAL = (DONE, FAILED)


@dataclass(eq=False)
class Attempt:
    """One robot's try at a task. Its id ``<task>#<n>`` is what robots echo back."""

    id: str
    task: Task
    robot: str
    ready: bool  # deps were done at dispatch (False: pre-dispatch)
    live: bool = True  # False once ended (done, revoked, timed out)
    go: bool = False  # told to start
    t_go: float = 0.0  # sim time of go [s]
    progress: float = 0.0  # last published progress [0, 1]
    progress_ref: float = 0.0  # progress when the stall clock last restarted [0, 1]
    progress_t: float = 0.0  # sim time the stall clock last restarted [s]
    working_since: float | None = None  # first State in mode "work" [s]
    tau_pre_seen: bool = False
    rejected_seen: bool = False


@dataclass(eq=False)
class Task:
    """A node of one party's graph, bound to the party's table."""

    id: str  # "p<party>.<node id>"
    party: Party
    node: NodeSpec
    station: str  # resolved station ("" for an activity)
    dest: str  # resolved destination (= station if none)
    deps: list[Task] = field(default_factory=list)
    users: list[Task] = field(default_factory=list)
    state: str = BLOCKED
    attempt: Attempt | None = None
    n_attempts: int = 0
    faults: int = 0
    avoid: set[str] = field(default_factory=set)  # robots that failed it
    holder: str = ""  # the robot that holds this task's load: the one that did ``node.same_robot_as``, for a meeting the one
    #   that met its hand-off, or the one that reported a failed attempt of it with the load in hand (``Failure.holds``):
    #   it does this one, and nothing else first

    @property
    def is_activity(self) -> bool:
        return self.node.task is None

    @property
    def ready(self) -> bool:
        return all(d.state == DONE for d in self.deps)


@dataclass(frozen=True)
class TaskInfo:
    """A task of the service as :meth:`ServiceScheduler.task_graph` reports it."""

    id: str  # "p<party>.<node id>"
    task: str | None  # task-library name; None for a party activity (order, eat)
    party: int
    order: str  # the party's order (menu entry)
    station: str
    dest: str
    depends_on: tuple[str, ...]  # ids of the tasks it waits for
    state: str  # blocked | pending | assigned | active | done | failed
    attempts: int


@dataclass(frozen=True)
class PartyInfo:
    """A party of the service as :meth:`ServiceScheduler.parties` reports it: what the guests do, in sim time."""

    id: int
    size: int  # guests
    order: str  # menu entry
    table: str  # "" until seated
    arrived_s: float
    seated_s: float | None  # when a table was reserved for it (the guests go to it)
    meal_over_s: float | None  # when its last activity (ordering, eating) was over: the guests get up
    left_s: float | None  # when every task of its graph was terminal
    failed: bool


@dataclass(eq=False)
class Party:
    id: int
    size: int
    order: OrderTemplate
    table: str = ""
    tasks: list[Task] = field(default_factory=list)
    left: simpy.Event | None = None
    open_tasks: int = 0
    failed: bool = False
    arrived_s: float = 0.0
    seated_s: float | None = None
    meal_over_s: float | None = None
    left_s: float | None = None


@dataclass(eq=False)
class RobotRec:
    """The scheduler's view of a robot: only what it published, plus what it was told."""

    spec: RobotSpec
    xy: tuple[float, float]
    alive: bool = True
    current: Attempt | None = None
    queue: deque[Attempt] = field(default_factory=deque)
    last_heard: float = 0.0  # sim time of the last message [s]
    mode: str = "idle"  # last published mode
    reported: str | None = None  # last published attempt id
    cmd_seq: int = 0
    desired: Command | None = None  # last command sent (the robot's whole job)
    last_sent: float = -math.inf  # sim time of the last send [s]
    busy_s: float = 0.0  # time spent on started tasks [s]
    seen: set[int] = field(default_factory=set)  # seqs seen (duplicate filter)
    max_seq: int = 0
    ignored: set[str] = field(default_factory=set)  # attempts whose stale claim was logged


class ServiceScheduler:
    """SimPy service process + dispatch + hand-off + fault handling.

    Args:
        config: the service (stations, fleet, menu, thresholds).
        bus: where Commands go and robot messages come from (drained in ``advance_to``).
        dispatcher: a :class:`Dispatcher` or a registry name (``DISPATCHERS``).
        seed: seed or ``numpy.random.Generator`` for arrivals, orders and activities.
    """

    def __init__(self, config: ServiceConfig, bus: SchedulerBus, dispatcher: Dispatcher | str = "nearest_idle",
                 seed: int | np.random.Generator = 0) -> None:
        self.config = config
        self.bus = bus
        self.dispatcher = load_dispatcher(dispatcher) if isinstance(dispatcher, str) else dispatcher
        root = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        # Independent streams: changing the menu does not shift the arrival times.
        self._rng_arrivals, self._rng_orders, self._rng_activities = (
            np.random.default_rng(s) for s in root.bit_generator.seed_seq.spawn(3)  # type: ignore[attr-defined]
        )
        self.env = simpy.Environment()
        self.events: list[Event] = []
        self._outcomes: list[TaskOutcome] = []
        self._robots = {r.id: RobotRec(r, config.point(r.home)) for r in config.robots}
        self._order = sorted(self._robots)  # deterministic iteration
        self._tasks: dict[str, Task] = {}
        self._attempts: dict[str, Attempt] = {}
        self._pending: dict[str, Task] = {}  # insertion-ordered: first come, first served
        self._parties: list[Party] = []
        self._bound: list[Task] = []  # tasks bound to a robot that holds their load (``_hold_for``), until terminal
        self._tables = simpy.Store(self.env)
        self._tables.items.extend(config.tables)
        self._parties_left = 0
        self._dispatching = False
        self._dispatch_again = False
        self.stats = {"duplicates": 0, "stale": 0, "resends": 0, "unknown_robot": 0}
        self.env.process(self._arrivals())
        self.env.process(self._watchdog())

    # ------------------------------------------------------------------ public API
    @property
    def now(self) -> float:
        """Current sim time [s]."""
        return float(self.env.now)

    def advance_to(self, t: float) -> None:
        """Apply the messages released by the bus, then run SimPy up to sim time ``t`` [s]."""
        if t < self.env.now:
            raise SchedulerError(f"advance_to({t}) is before now ({self.env.now})")
        self._ingest(self.bus.drain())
        self._dispatch()
        if t > self.env.now:
            self.env.run(until=t)

    @property
    def finished(self) -> bool:
        """All parties of the service have arrived and left."""
        return self._parties_left == self.config.arrivals.parties

    def outcomes(self) -> list[TaskOutcome]:
        """One record per terminal robot task, in the order they ended."""
        return list(self._outcomes)

    def open_tasks(self) -> list[str]:
        """Ids of robot tasks not yet terminal."""
        return [t.id for t in self._tasks.values() if not t.is_activity and t.state not in TERMINAL]

    def robot_alive(self, robot: str) -> bool:
        return self._robots[robot].alive

    def task_graph(self) -> list[TaskInfo]:
        """Every task created so far (robot tasks and party activities), in creation order, with the
        ids of the tasks it depends on: the service's order and dependencies as the scheduler holds them."""
        return [TaskInfo(t.id, t.node.task, t.party.id, t.party.order.name, t.station, t.dest,
                         tuple(d.id for d in t.deps), t.state, t.n_attempts)
                for t in self._tasks.values()]

    def parties(self) -> list[PartyInfo]:
        """Every party that has arrived, in arrival order: when it was seated, when its meal was over, when it
        left (the service model a world trial's guests follow)."""
        return [PartyInfo(p.id, p.size, p.order.name, p.table, p.arrived_s, p.seated_s, p.meal_over_s, p.left_s,
                          p.failed) for p in self._parties]

    def end_service(self, reason: str = "service ended") -> None:
        """Fail every open task (end of a trial): nothing stays pending."""
        for t in list(self._tasks.values()):
            if t.state not in TERMINAL:
                self._fail(t, f"{reason} at t={self.now:.2f} s")

    def summary(self) -> dict[str, object]:
        done = sum(o.outcome is Outcome.DONE for o in self._outcomes)
        return {"parties_arrived": len(self._parties), "parties_left": self._parties_left,
                "parties_served": sum(1 for p in self._parties if p.left is not None and p.left.triggered and not p.failed),
                "tasks_done": done, "tasks_failed": len(self._outcomes) - done, "events": len(self.events),
                **self.stats}

    # ------------------------------------------------------------------ service process
    def _log(self, kind: EventKind, robot: str = "", task: Task | None = None, reason: str = "",
             party: int | None = None) -> None:
        self.events.append(Event(self.now, kind, robot, task.id if task else "",
                                 task.party.id if task else (-1 if party is None else party), reason))

    def _arrivals(self):  # SimPy process
        a = self.config.arrivals
        weights = np.array([o.weight for o in self.config.menu], dtype=float)
        weights /= weights.sum()
        if a.first_arrival_s > 0:
            yield self.env.timeout(a.first_arrival_s)
        for i in range(a.parties):
            if i > 0:
                yield self.env.timeout(float(self._rng_arrivals.exponential(a.mean_interarrival_s)))
            size = int(self._rng_orders.integers(a.party_size[0], a.party_size[1] + 1))
            if a.order_mix == "cycle":
                order = self.config.menu[i % len(self.config.menu)]
            else:
                order = self.config.menu[int(self._rng_orders.choice(len(weights), p=weights))]
            party = Party(i, size, order, arrived_s=self.now)
            self._parties.append(party)
            self._log(EventKind.PARTY_ARRIVED, reason=f"size {size}, order {order.name}", party=i)
            self.env.process(self._party(party))

    def _party(self, party: Party):  # SimPy process
        party.table = yield self._tables.get()  # FIFO: parties are seated in arrival order
        party.seated_s = self.now
        self._log(EventKind.PARTY_SEATED, reason=party.table, party=party.id)
        party.left = self.env.event()
        by_id: dict[str, Task] = {}
        for n in party.order.nodes:
            station = party.table if n.station == TABLE_PLACEHOLDER else (n.station or "")
            dest = party.table if n.dest == TABLE_PLACEHOLDER else (n.dest or station)
            t = Task(f"p{party.id}.{n.id}", party, n, station, dest)
            by_id[n.id] = t
            party.tasks.append(t)
            self._tasks[t.id] = t
        for t in party.tasks:
            t.deps = [by_id[d] for d in t.node.depends_on]
            for d in t.deps:
                d.users.append(t)
        party.open_tasks = len(party.tasks)
        for t in party.tasks:
            if not t.is_activity:
                self._log(EventKind.TASK_CREATED, task=t, reason=f"{t.node.task} at {t.station}")
        for t in party.tasks:
            if not t.deps:
                self._became_ready(t)
        self._dispatch()
        yield party.left
        party.left_s = self.now
        if party.meal_over_s is None:
            party.meal_over_s = self.now
        self._parties_left += 1
        self._log(EventKind.PARTY_LEFT, reason="failed" if party.failed else "served", party=party.id)
        yield self._tables.put(party.table)

    def _activity(self, task: Task):  # SimPy process: the guests order / eat
        lo, hi = task.node.wait_s  # type: ignore[misc]
        d = float(self._rng_activities.uniform(lo, hi))
        self._log(EventKind.ACTIVITY_STARTED, task=task, reason=f"{d:.1f} s")
        yield self.env.timeout(d)
        if task.state == ACTIVE:
            self._log(EventKind.ACTIVITY_ENDED, task=task)
            self._finish(task, DONE, "", "")

    def _watchdog(self):  # SimPy process
        f = self.config.faults
        while True:
            yield self.env.timeout(f.watchdog_s)
            now = self.now
            for rid in self._order:
                r = self._robots[rid]
                if not r.alive:
                    continue
                silent = now - r.last_heard
                a = r.current
                if silent > f.heartbeat_timeout_s:
                    self._lose(r, f"silent for {silent:.2f} s (heartbeat_timeout_s={f.heartbeat_timeout_s})")
                elif a is not None and a.go and a.working_since is not None and now - a.progress_t > f.stall_s:
                    self._lose(r, f"no progress for {now - a.progress_t:.2f} s at p={a.progress:.2f} (stall_s={f.stall_s})")
            self._dispatch()

    # ------------------------------------------------------------------ graph bookkeeping
    def _became_ready(self, t: Task) -> None:
        """All deps of ``t`` are done."""
        if t.is_activity:
            t.state = ACTIVE
            self.env.process(self._activity(t))
        elif t.attempt is not None:  # pre-dispatched: tell its robot to go
            r = self._robots[t.attempt.robot]
            if r.current is t.attempt:
                self._go(r, t.attempt)
        elif t.state == BLOCKED:
            self._make_pending(t)

    def _make_pending(self, t: Task) -> None:
        t.state = PENDING
        self._pending[t.id] = t

    def _predispatchable(self, t: Task) -> bool:
        """Every dep is done or started with published progress >= tau_pre (a meeting: started at all)."""
        if t.is_activity or not t.node.predispatch or t.state != BLOCKED:
            return False
        tau = 0.0 if t.node.meet else self.config.handoff.tau_pre
        return any(d.state != DONE for d in t.deps) and all(
            d.state == DONE or (d.attempt is not None and d.attempt.go and d.attempt.progress >= tau and not d.is_activity)
            for d in t.deps)

    def _partner(self, a: Attempt) -> str:
        """The robot ``a``'s task meets (``NodeSpec.meet``): a meeting's dependency's robot, or the robot of
        the meeting that depends on it; "" when there is none (yet)."""
        t = a.task
        if t.node.meet:
            return next((d.attempt.robot for d in t.deps if d.attempt is not None and d.attempt.live), "")
        return next((u.attempt.robot for u in t.users
                     if u.node.meet and u.attempt is not None and u.attempt.live), "")

    def _tell_met(self, t: Task) -> None:
        """A meeting's robot changed: its dependencies' robots get their Command again, naming it."""
        for d in t.deps:
            a = d.attempt
            if a is not None and a.live and self._robots[a.robot].current is a:
                self._send(self._robots[a.robot])

    def _finish(self, t: Task, state: str, robot: str, reason: str) -> None:
        """The only way a task becomes terminal."""
        if t.state in TERMINAL:
            raise SchedulerError(f"task {t.id} already {t.state}; refusing a second outcome ({state})")
        t.state = state
        self._pending.pop(t.id, None)
        if not t.is_activity:
            self._outcomes.append(TaskOutcome(t.id, t.node.task or "", t.party.id, Outcome(state), robot,
                                              self.now, t.n_attempts, reason))
        p = t.party
        p.open_tasks -= 1
        if state == FAILED:
            p.failed = True
        if t.is_activity and p.meal_over_s is None and all(u.state in TERMINAL for u in p.tasks if u.is_activity):
            p.meal_over_s = self.now
        for u in t.users:
            if u.state in TERMINAL:
                continue
            if state == FAILED:
                self._fail(u, f"dependency {t.id} failed")
            elif u.ready:
                self._became_ready(u)
        if p.open_tasks == 0 and p.left is not None and not p.left.triggered:
            p.left.succeed()

    def _fail(self, t: Task, reason: str) -> None:
        if t.state in TERMINAL:
            return
        a = t.attempt
        if a is not None and a.live:
            self._end_attempt(a)
        self._log(EventKind.FAILED, task=t, reason=reason)
        self._finish(t, FAILED, "", reason)

    # ------------------------------------------------------------------ attempts and robots
    def _end_attempt(self, a: Attempt) -> None:
        """Take an attempt off its robot (done, revoked or timed out)."""
        a.live = False
        r = self._robots[a.robot]
        if a.go:
            r.busy_s += self.now - a.t_go
        if a in r.queue:
            r.queue.remove(a)
        if r.current is a:
            r.current = None
            self._next_job(r)
        if a.task.node.meet and a.task.state not in TERMINAL:
            self._tell_met(a.task)  # its dependencies' robots no longer meet this one

    def _next_job(self, r: RobotRec) -> None:
        """Give a free robot its queued attempt, or tell it to idle."""
        if r.alive and r.queue:
            a = r.queue.popleft()
            r.current = a
            if a.task.ready:
                self._go(r, a)
            else:
                self._send(r)
        else:
            self._send(r)

    def _go(self, r: RobotRec, a: Attempt) -> None:
        a.go = True
        a.t_go = self.now
        a.progress_t = self.now
        self._log(EventKind.STARTED, r.spec.id, a.task, "dependencies done")
        self._send(r)
        meetings = [u for u in a.task.users if u.node.meet and self._predispatchable(u)]
        for u in meetings:  # its meeting's robot drives there now (dispatched by the caller's loop or here)
            self._make_pending(u)
        if meetings:
            self._dispatch()
        # Timeout: budget stretched by timeout_factor, plus the travel still ahead.
        f = self.config.faults
        limit = a.task.node.budget_s * f.timeout_factor + self._travel_s(r, a.task) * f.timeout_factor
        self.env.process(self._timer(a, limit))

    def _timer(self, a: Attempt, limit: float):  # SimPy process
        yield self.env.timeout(limit)
        if a.live and a.task.attempt is a and a.task.state not in TERMINAL:
            self._log(EventKind.TIMED_OUT, a.robot, a.task, f"no accepted claim within {limit:.1f} s")
            self._fault(a, "timed out", counts=True)
            self._dispatch()

    def _travel_s(self, r: RobotRec, t: Task) -> float:
        """Estimated travel to the station and, for a carry task, on to the destination [s]."""
        v = r.spec.speed_mps
        if v <= 0:
            return 0.0
        st, de = self.config.point(t.station), self.config.point(t.dest)
        return (math.dist(r.xy, st) + math.dist(st, de)) / v

    def _send(self, r: RobotRec) -> None:
        r.cmd_seq += 1
        a = r.current
        if a is None:
            cmd = Command(r.cmd_seq, None)
        else:
            t = a.task
            cmd = Command(r.cmd_seq, a.id, t.node.task or "", self.config.point(t.station),
                          self.config.point(t.dest), t.node.budget_s, a.go, self._partner(a))
        r.desired = cmd
        r.last_sent = self.now
        self.bus.send(r.spec.id, cmd)

    def _fault(self, a: Attempt, reason: str, *, counts: bool) -> None:
        """Take a task back from a robot; re-queue it or, past max_retries, fail it."""
        t = a.task
        self._end_attempt(a)
        t.attempt = None
        t.avoid.add(a.robot)
        if counts:
            t.faults += 1
        f = self.config.faults
        if t.faults > f.max_retries:
            self._fail(t, f"gave up after {t.n_attempts} attempts (max_retries={f.max_retries}): {reason}")
            return
        self._log(EventKind.REQUEUED, a.robot, t, reason)
        t.state = BLOCKED
        if t.ready or self._predispatchable(t):
            self._make_pending(t)

    def _lose(self, r: RobotRec, reason: str) -> None:
        r.alive = False
        self._log(EventKind.ROBOT_LOST, r.spec.id, reason=reason)
        # Queued attempts never started: losing them is not the task's fault.
        for a in list(r.queue):
            self._fault(a, f"robot {r.spec.id} lost: {reason}", counts=False)
        if r.current is not None:
            self._fault(r.current, f"robot {r.spec.id} lost: {reason}", counts=r.current.go)
        self._dispatch()

    def _view(self, r: RobotRec) -> RobotView:
        now = self.now
        free = now
        a = r.current
        if a is not None:
            if a.go and a.working_since is not None and a.progress > 0.05:
                # Progress-based estimate of what is left: elapsed * (1 - p) / p.
                free += (now - a.working_since) * (1 - a.progress) / a.progress
            else:
                free += self._travel_s(r, a.task) + a.task.node.budget_s
        for q in r.queue:
            free += q.task.node.budget_s
        return RobotView(r.spec.id, r.spec.type, r.xy, r.spec.speed_mps, a is None, free, len(r.queue), r.busy_s)

    def _dispatch(self) -> None:
        """Offer every pending task to the policy, first come first served."""
        if self._dispatching:  # re-entered via a failure cascade: loop once more instead
            self._dispatch_again = True
            return
        self._dispatching = True
        try:
            self._dispatch_again = True
            while self._dispatch_again:
                self._dispatch_again = False
                for t in list(self._pending.values()):
                    if t.state == PENDING:
                        self._dispatch_one(t)
        finally:
            self._dispatching = False

    def _hold_for(self, t: Task, r: RobotRec) -> None:
        """``t`` is done by ``r``: the tasks bound to its robot (``same_robot_as``) are ``r``'s, and what ``r`` had
        queued behind it goes back to be given out again (never started: not the task's fault). A meeting that
        depends on ``t`` (``NodeSpec.meet``: a hand-off in person) is, from now on, the robot's that met ``r``:
        the hand-off put the load on it, so a retry of the meeting goes to it, and it takes no other task until
        then (one_world_guided trial 54: a delivery whose courier reported a failed drive went to the other
        courier, whose tray was empty)."""
        for u in t.users:
            a = u.attempt
            if u.node.meet and u.state not in TERMINAL and a is not None and a.live and not u.holder:
                u.holder = a.robot
                self._bound.append(u)
        bound = [u for u in t.party.tasks if u.node.same_robot_as == t.node.id and u.state not in TERMINAL]
        for u in bound:
            u.holder = r.spec.id
        self._bound.extend(bound)
        if bound:
            for q in list(r.queue):
                self._fault(q, f"{r.spec.id} keeps what {t.id} left with it for {bound[0].id}", counts=False)

    def _held(self) -> set[str]:
        """Robots kept for a task bound to them (``NodeSpec.same_robot_as``) that is not given out yet."""
        self._bound = [u for u in self._bound if u.state not in TERMINAL]
        return {u.holder for u in self._bound if u.state in (BLOCKED, PENDING) and (u.attempt is None or not u.attempt.live)}

    def _dispatch_one(self, t: Task) -> None:
        cfg = self.config
        node = t.node
        able = [self._robots[i] for i in self._order
                if self._robots[i].alive and cfg.can_do(self._robots[i].spec, node.task or "", t.station, node.robot_types)]
        if node.same_robot_as is not None or t.holder:
            if not t.holder:
                return  # that node is not done yet (this one was pre-dispatched at tau_pre): it waits for its robot
            able = [r for r in able if r.spec.id == t.holder]
            if not able:
                why = "is lost" if not self._robots[t.holder].alive else f"cannot do {node.task} at {t.station}"
                what = node.same_robot_as or ("the hand-off it met" if node.meet else "its failed attempt")
                self._fail(t, f"{t.holder}, which holds what {what} left with it, {why}")
                return
        if not able:
            self._fail(t, f"no live robot can do {node.task} at {t.station}")
            return
        if not t.holder:  # a robot that holds the load of a task still to come takes nothing else
            held = self._held()
            able = [r for r in able if r.spec.id not in held]
            if not able:
                return  # it waits for one to be free of its load
        # Prefer robots that have not already failed this task.
        fresh = [r for r in able if r.spec.id not in t.avoid] or able
        room = [r for r in fresh if r.current is None or len(r.queue) < cfg.faults.max_queue]
        if not room:
            return
        ready = t.ready
        req = TaskRequest(t.id, node.task or "", cfg.point(t.station), node.budget_s, ready)
        choice = self.dispatcher.choose(req, [self._view(r) for r in room], self.now)
        if choice is None:
            return
        r = self._robots.get(choice.robot)
        if r is None or r not in room:
            raise SchedulerError(f"dispatcher {self.dispatcher.name!r} chose {choice.robot!r}, not a candidate")
        t.n_attempts += 1
        a = Attempt(f"{t.id}#{t.n_attempts}", t, r.spec.id, ready)
        self._attempts[a.id] = a
        t.attempt = a
        t.state = ASSIGNED
        del self._pending[t.id]
        self._log(EventKind.DISPATCHED if ready else EventKind.PRE_DISPATCHED, r.spec.id, t, choice.reason)
        if r.current is None:
            r.current = a
            if ready:
                self._go(r, a)
            else:
                self._send(r)  # drive to the meeting station and wait there
        else:
            r.queue.append(a)
            self._log(EventKind.QUEUED, r.spec.id, t, f"behind {r.current.task.id}")
        if node.meet:
            self._tell_met(t)
        for u in t.users:  # a meeting waiting for this task's robot learns who comes
            if u.node.meet and u.attempt is not None and u.attempt.live and self._robots[u.attempt.robot].current is u.attempt:
                self._send(self._robots[u.attempt.robot])

    # ------------------------------------------------------------------ bus messages
    def _ingest(self, msgs: Iterable[Inbound]) -> None:
        for m in msgs:
            r = self._robots.get(m.robot)
            if r is None:
                self.stats["unknown_robot"] += 1
                continue
            if isinstance(m, Gone):
                if r.alive:
                    self._lose(r, "liveliness token dropped")
                continue
            if not r.alive:
                continue  # a lost robot stays lost for the service
            if m.seq in r.seen or m.seq <= r.max_seq - 4096:
                self.stats["duplicates"] += 1
                continue
            r.seen.add(m.seq)
            if m.seq > r.max_seq:
                r.max_seq = m.seq
                if len(r.seen) > 8192:  # keep the duplicate filter bounded
                    r.seen = {s for s in r.seen if s > r.max_seq - 4096}
            r.last_heard = self.now
            if isinstance(m, Progress):
                self._on_progress(r, m)
            elif isinstance(m, Claim):
                self._on_claim(r, m)
            elif isinstance(m, Failure):
                self._on_failure(r, m)
            elif isinstance(m, State):
                self._on_state(r, m)

    def _current(self, r: RobotRec, attempt: str) -> Attempt | None:
        a = self._attempts.get(attempt)
        if a is None or not a.live or a.robot != r.spec.id or a.task.attempt is not a:
            return None
        return a

    def _on_progress(self, r: RobotRec, m: Progress) -> None:
        a = self._current(r, m.attempt)
        if a is None or not a.go:
            self.stats["stale"] += 1
            return
        # Stall clock: restarts when progress rises by epsilon over its reference. Against a
        # reference, not the previous sample, so estimate noise alone does not look alive.
        if m.p >= a.progress_ref + self.config.faults.progress_epsilon:
            a.progress_ref = m.p
            a.progress_t = self.now
        a.progress = m.p
        if not a.tau_pre_seen and m.p >= self.config.handoff.tau_pre:
            a.tau_pre_seen = True
            self._log(EventKind.TAU_PRE_PASSED, r.spec.id, a.task, f"p={m.p:.2f}")
            for u in a.task.users:
                if self._predispatchable(u):
                    self._make_pending(u)
            self._dispatch()

    def _on_claim(self, r: RobotRec, m: Claim) -> None:
        a = self._current(r, m.attempt)
        tau = self.config.handoff.tau_done
        if a is None or not a.go:
            if m.attempt not in r.ignored:
                r.ignored.add(m.attempt)
                old = self._attempts.get(m.attempt)
                why = ("unknown attempt" if old is None else
                       f"task already {old.task.state}" if old.task.state in TERMINAL else
                       "attempt not started" if old.live else "attempt revoked")
                self._log(EventKind.CLAIM_IGNORED, r.spec.id, old.task if old else None, f"{m.attempt}: {why}")
            self._resend(r)
            return
        if m.p < tau:
            if not a.rejected_seen:
                a.rejected_seen = True
                self._log(EventKind.CLAIM_REJECTED, r.spec.id, a.task, f"p={m.p:.2f} < tau_done={tau}")
            return
        t = a.task
        a.progress = m.p
        self._log(EventKind.DONE, r.spec.id, t, f"claim p={m.p:.2f} >= tau_done={tau}")
        t.attempt = None
        self._hold_for(t, r)
        self._end_attempt(a)  # frees the robot: the next Command acknowledges the claim
        self._finish(t, DONE, r.spec.id, "")
        self._dispatch()

    def _on_failure(self, r: RobotRec, m: Failure) -> None:
        a = self._current(r, m.attempt)
        # Already handled (the robot repeats until acknowledged), or stale. A job the robot holds but was not
        # told to go on yet fails too: its drive there (a meeting's courier on its way, one_world trial 2).
        if a is None or not (a.go or r.current is a):
            self._resend(r)
            return
        t = a.task
        self._log(EventKind.ATTEMPT_FAILED, r.spec.id, t, f"{m.attempt}: {m.reason}" + (" (holds its load)" if m.holds else ""))
        if m.holds and not t.holder:  # the load is in its hand: a retry is its own (and it takes nothing else first)
            t.holder = r.spec.id
            self._bound.append(t)
        if m.holds:  # ... nor a job queued behind this one (it would let go of the load for it: one_world_service
            for q in list(r.queue):  # with the canisters, trial 5): those go back to be given out again
                self._fault(q, f"{r.spec.id} holds the load of {t.id}", counts=False)
        self._fault(a, f"{r.spec.id} reported: {m.reason}", counts=True)  # frees the robot: the next Command acks
        self._dispatch()

    def _on_state(self, r: RobotRec, m: State) -> None:
        r.xy = m.xy
        r.mode = m.mode
        r.reported = m.attempt
        a = r.current
        if a is not None and m.attempt == a.id and m.mode == "work" and a.go and a.working_since is None:
            a.working_since = self.now
            a.progress_t = self.now  # the stall clock starts when work does, not at go
            a.progress_ref = a.progress
        d = r.desired
        want = None if d is None else d.attempt
        if m.attempt != want or (d is not None and d.go and m.mode == "wait"):
            self._resend(r)

    def _resend(self, r: RobotRec) -> None:
        """Repeat the robot's whole job (a lost Command is repaired, rate-limited)."""
        if r.desired is not None and self.now - r.last_sent >= self.config.faults.resend_s:
            r.last_sent = self.now
            self.stats["resends"] += 1
            self.bus.send(r.spec.id, r.desired)
