"""Scheduler decisions with robots driven message by message, on both buses.

Every message-by-message test runs twice: on the in-memory bus (``LocalBus``, the Zenoh
bus's payloads and barrier without the network) and on real Zenoh sessions over loopback
TCP (the product's bus). The whole-service scenarios run on the in-memory bus, and one
test shows that each of them gives the same event log on Zenoh. The network's own
failure modes are in test_scheduler_zenoh.py.
"""

from __future__ import annotations

from collections import Counter

import pytest
from scheduler_testkit import DT, DURATIONS, kinds, small_service

from scheduler import (
    DISPATCHERS,
    BusConfig,
    Choice,
    Dispatcher,
    FaultInjector,
    FaultSpec,
    LocalBus,
    Outcome,
    RobotClient,
    SchedulerConfigError,
    SchedulerError,
    ServiceConfig,
    ServiceScheduler,
    StandInFault,
    UnknownNameError,
    ZenohSchedulerBus,
    build_standins,
    default_service_config,
    free_tcp_port,
    load_dispatcher,
    run_lockstep,
)

pytestmark = pytest.mark.timeout(30)


def one_task_service(**faults):
    d = small_service()
    d["robots"] = [{"id": "arm_0", "type": "arm", "home": "kitchen_0", "speed_mps": 0.0}]
    d["menu"] = [{"name": "cook", "nodes": [
        {"id": "cook", "task": "cook_dumplings", "station": "kitchen_0", "budget_s": 1.0}]}]
    d["arrivals"] = {"parties": 1, "mean_interarrival_s": 1.0}
    d["faults"] = {"timeout_factor": 1.0, "max_retries": 2, "heartbeat_timeout_s": 100.0, "stall_s": 100.0,
                   "resend_s": 0.3, "watchdog_s": 0.1, **faults}
    return ServiceConfig.from_dict(d)


class Buses:
    """Opens one kind of bus, ``"local"`` or ``"zenoh"``, with a link per robot; closes all it opened."""

    def __init__(self) -> None:
        self.opened: list = []

    def open(self, kind: str, robot_ids, run: str = "c", injector: FaultInjector | None = None):
        if kind == "local":
            bus = LocalBus(run, injector=injector)
            links = {r: bus.link(r) for r in robot_ids}
        else:
            ep = f"tcp/127.0.0.1:{free_tcp_port()}"
            bus = ZenohSchedulerBus(BusConfig(run=run, listen=(ep,), barrier_timeout_s=1.0), injector=injector)
            links = {r: RobotClient(BusConfig(run=run, listen=(), connect=(ep,)), r) for r in robot_ids}
            for c in links.values():
                c.wait_matched(timeout_s=10)
            bus.wait_for_robots(list(links), timeout_s=10)
        self.opened.append((bus, links))
        return bus, links

    def close(self) -> None:
        for bus, links in self.opened:
            for ln in links.values():
                ln.close()
            bus.close()


@pytest.fixture
def buses():
    b = Buses()
    yield b
    b.close()


@pytest.fixture(params=("local", "zenoh"))
def bus_kind(request) -> str:
    return request.param


class Driver:
    """Ticks a scheduler on a bus; robots are links the test speaks through."""

    def __init__(self, cfg, buses: Buses, kind: str, dispatcher="nearest_idle"):
        self.bus, self.links = buses.open(kind, [r.id for r in cfg.robots], run="drv")
        self.s = ServiceScheduler(cfg, self.bus, dispatcher, seed=0)
        self.job = {r: None for r in self.links}
        self.k = 0

    def tick(self, act=None):
        """One tick; ``act(k, robot, job, link)`` may publish before the heartbeat."""
        k, t = self.k, self.k * DT
        self.s.advance_to(t)
        self.bus.begin_tick(k, t)
        for rid, ln in self.links.items():
            if ln.closed:
                continue
            for c in ln.poll(k):
                self.job[rid] = c
            job = self.job[rid]
            if act is not None:
                act(k, rid, job, ln)
            if not ln.closed:
                mode = "idle" if job is None or job.attempt is None else ("work" if job.go else "wait")
                ln.publish_state(k, mode, None if job is None else job.attempt, (9.5, 1.0))
        self.bus.sync(k)
        self.k += 1


def test_claim_at_the_timeout_instant_wins_and_there_is_one_outcome(buses, bus_kind):
    d = Driver(one_task_service(), buses, bus_kind)
    # The task starts at t=0 with a 1.0 s limit; the claim is published in the tick at t=1.0.
    for _ in range(12):
        d.tick(lambda k, r, job, ln: ln.publish_claim(k, job.attempt, 1.0) if k == 10 and job and job.go else None)
    ev = d.s.events
    assert [e.time for e in kinds(ev, "done")] == [1.0]
    assert not kinds(ev, "timed_out")
    assert [(o.task, o.outcome) for o in d.s.outcomes()] == [("p0.cook", Outcome.DONE)]


def test_claim_after_the_timeout_is_ignored_and_the_retry_counts(buses, bus_kind):
    d = Driver(one_task_service(), buses, bus_kind)
    first = {}

    def act(k, r, job, ln):
        if job and job.go:
            first.setdefault("a", job.attempt)
            if k == 11:
                ln.publish_claim(k, first["a"], 1.0)  # the stale attempt
            if k == 14:
                ln.publish_claim(k, job.attempt, 1.0)

    for _ in range(16):
        d.tick(act)
    ev = d.s.events
    assert [(e.time, e.reason) for e in kinds(ev, "timed_out")] == [(1.0, "no accepted claim within 1.0 s")]
    assert [e.reason for e in kinds(ev, "claim_ignored")] == ["p0.cook#1: attempt revoked"]
    (o,) = d.s.outcomes()
    assert o.outcome is Outcome.DONE and o.attempts == 2 and o.time == pytest.approx(1.4)


def test_low_claims_are_rejected_then_retries_run_out(buses, bus_kind):
    d = Driver(one_task_service(max_retries=1), buses, bus_kind)
    for _ in range(40):
        d.tick(lambda k, r, job, ln: ln.publish_claim(k, job.attempt, 0.8) if job and job.go else None)
    ev = d.s.events
    assert kinds(ev, "claim_rejected")[0].reason == "p=0.80 < tau_done=0.95"
    (o,) = d.s.outcomes()
    assert o.outcome is Outcome.FAILED
    assert o.reason == "gave up after 2 attempts (max_retries=1): timed out"
    assert d.s.finished and kinds(ev, "party_left")[0].reason == "failed"


def test_a_reported_failure_requeues_the_task_and_counts_as_a_retry(buses, bus_kind):
    d = Driver(one_task_service(max_retries=1), buses, bus_kind)

    def act(k, r, job, ln):
        if job and job.go:
            ln.publish_failure(k, job.attempt, "expert: no grasp")  # repeated until the next Command
    for _ in range(30):
        d.tick(act)
    ev = d.s.events
    assert [e.reason for e in kinds(ev, "attempt_failed")] == ["p0.cook#1: expert: no grasp", "p0.cook#2: expert: no grasp"]
    (o,) = d.s.outcomes()
    assert o.outcome is Outcome.FAILED and o.attempts == 2
    assert o.reason == "gave up after 2 attempts (max_retries=1): arm_0 reported: expert: no grasp"
    assert not kinds(ev, "robot_lost") and d.s.robot_alive("arm_0")


def test_a_failure_reported_before_go_takes_the_job_back_too(buses, bus_kind):
    """A robot given a job ahead of time (pre-dispatched at tau_pre, go not yet) whose drive there fails says so,
    and the scheduler takes the job back and gives it to the other courier, instead of resending it to a robot
    that stands where its drive failed (one_world trial 2: the hand-off then waited in vain for that courier)."""
    d = small_service()
    d["robots"] = [{"id": "arm_0", "type": "arm", "home": "kitchen_0", "speed_mps": 0.0},
                   {"id": "courier_0", "type": "courier", "home": "pass_counter", "speed_mps": 3.0},
                   {"id": "courier_1", "type": "courier", "home": "dock_1", "speed_mps": 3.0}]
    d["menu"] = [{"name": "cook", "nodes": [
        {"id": "cook", "task": "cook_dumplings", "station": "kitchen_0", "budget_s": 30.0},
        {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}",
         "depends_on": ["cook"], "budget_s": 3.0}]}]
    d["arrivals"] = {"parties": 1, "mean_interarrival_s": 1.0}
    d["faults"].update(stall_s=100.0, heartbeat_timeout_s=100.0)
    drv = Driver(ServiceConfig.from_dict(d), buses, bus_kind)
    first: list[str] = []

    def act(k, r, job, ln):
        if r == "arm_0" and job and job.go:
            ln.publish_progress(k, job.attempt, min(0.7, 0.05 * (k + 1)))  # past tau_pre, not done
        elif r.startswith("courier_") and job and job.attempt and not job.go and not first:
            first.append(r)
            ln.publish_failure(k, job.attempt, "drive: blocked by g1_0 for 20 s")
    for _ in range(40):
        drv.tick(act)
    ev = drv.s.events
    assert first and [e.reason for e in kinds(ev, "attempt_failed")] == [
        "p0.deliver#1: drive: blocked by g1_0 for 20 s"]
    other = next(c for c in ("courier_0", "courier_1") if c != first[0])
    assert drv.job[other] is not None and drv.job[other].attempt == "p0.deliver#2" and not drv.job[other].go
    assert drv.s.robot_alive(first[0])


def test_a_failure_with_the_load_in_hand_is_retried_by_the_same_robot(buses, bus_kind):
    """A robot whose attempt failed with the task's load still in its hand (``Failure.holds``: a G1 whose drive with
    the restock cup was blocked, one_world_service trials 1 and 68) gets the retry itself, though another robot
    could do the task and has not failed it; without the flag the retry goes to the other robot."""
    for holds in (True, False):
        d = small_service()
        d["robots"] = [{"id": "courier_0", "type": "courier", "home": "pass_counter", "speed_mps": 3.0},
                       {"id": "courier_1", "type": "courier", "home": "pass_counter", "speed_mps": 3.0}]
        d["menu"] = [{"name": "carry", "nodes": [
            {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}", "budget_s": 30.0}]}]
        d["arrivals"] = {"parties": 1, "mean_interarrival_s": 1.0}
        d["faults"].update(stall_s=100.0, heartbeat_timeout_s=100.0, max_retries=2)
        drv = Driver(ServiceConfig.from_dict(d), buses, bus_kind)
        first: list[str] = []

        def act(k, r, job, ln):
            if job and job.go and job.attempt == "p0.deliver#1":
                first.append(r)
                ln.publish_failure(k, job.attempt, "expert: drive: blocked by g1_0 for 20 s", holds=holds)
        for _ in range(30):
            drv.tick(act)
        ev = drv.s.events
        assert [e.reason for e in kinds(ev, "attempt_failed")] == [
            "p0.deliver#1: expert: drive: blocked by g1_0 for 20 s" + (" (holds its load)" if holds else "")]
        other = next(c for c in ("courier_0", "courier_1") if c != first[0])
        retry = first[0] if holds else other
        assert drv.job[retry] is not None and drv.job[retry].attempt == "p0.deliver#2"


def test_a_failure_with_the_load_in_hand_puts_the_robots_queued_job_back(buses, bus_kind):
    """A robot whose attempt failed with the load in its hand had a job of another task queued behind it
    (one_world_service with the canisters, trial 5: a G1 whose restock drive was blocked, a hand-off queued): that
    job goes back to be given out again, and the retry comes first; without the flag the queued job comes next."""
    for holds in (True, False):
        d = small_service()
        d["robots"] = [{"id": "courier_0", "type": "courier", "home": "pass_counter", "speed_mps": 3.0}]
        d["menu"] = [{"name": "carry", "nodes": [
            {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}", "budget_s": 30.0}]}]
        d["arrivals"] = {"parties": 2, "mean_interarrival_s": 0.5, "order_mix": "cycle"}
        d["faults"].update(stall_s=100.0, heartbeat_timeout_s=100.0, max_retries=2, max_queue=1)
        drv = Driver(ServiceConfig.from_dict(d), buses, bus_kind, dispatcher="earliest_finish")  # it queues
        failed: list[int] = []

        def act(k, r, job, ln):
            queued = any(e.kind.value == "queued" and e.task == "p1.deliver" for e in drv.s.events)
            if job and job.go and job.attempt == "p0.deliver#1" and queued and not failed:
                failed.append(k)
                ln.publish_failure(k, job.attempt, "expert: drive: blocked by g1_0 for 20 s", holds=holds)
        for _ in range(40):
            drv.tick(act)
            if failed and drv.job["courier_0"] is not None and drv.job["courier_0"].attempt != "p0.deliver#1":
                break
        assert failed, [(e.kind.value, e.task) for e in drv.s.events]
        nxt = drv.job["courier_0"].attempt
        requeued = [e.reason for e in kinds(drv.s.events, "requeued") if e.task == "p1.deliver"]
        if holds:
            assert nxt == "p0.deliver#2" and requeued == ["courier_0 holds the load of p0.deliver"], (nxt, requeued)
        else:
            assert nxt == "p1.deliver#1" and not requeued, (nxt, requeued)


def test_claim_and_lost_liveliness_in_the_same_tick(buses, bus_kind):
    d = Driver(one_task_service(), buses, bus_kind)

    def act(k, r, job, ln):
        if k == 5 and job and job.go:
            ln.publish_claim(k, job.attempt, 1.0)
            ln.close()  # token gone in the same tick as the claim

    for _ in range(8):
        d.tick(act)
    ev = d.s.events
    assert [e.kind.value for e in ev if e.kind.value in ("done", "robot_lost", "requeued", "failed")] == [
        "done", "robot_lost"]
    (o,) = d.s.outcomes()
    assert o.outcome is Outcome.DONE


def test_task_nobody_can_take_fails_with_reason_and_so_do_its_dependents(buses, bus_kind):
    cfg = ServiceConfig.from_dict(small_service(arrivals={"parties": 1, "mean_interarrival_s": 1.0}))
    d = Driver(cfg, buses, bus_kind)
    for ln in ("courier_0", "courier_1"):
        d.links[ln].close()

    def act(k, r, job, ln):
        if job and job.go and job.attempt:
            ln.publish_claim(k, job.attempt, 1.0)

    for _ in range(30):
        d.tick(act)
    out = {o.task: o for o in d.s.outcomes()}
    assert out["p0.cook"].outcome is Outcome.DONE and out["p0.hand"].outcome is Outcome.DONE
    assert out["p0.deliver"].reason == "no live robot can do deliver_dishes at pass_counter"
    assert out["p0.take"].reason == "dependency p0.deliver failed"
    assert len(out) == 4 and d.s.finished and not d.s.open_tasks()


def test_end_service_fails_open_tasks(buses, bus_kind):
    cfg = ServiceConfig.from_dict(small_service())
    d = Driver(cfg, buses, bus_kind)
    for _ in range(3):
        d.tick()
    d.s.end_service("trial ended")
    assert not d.s.open_tasks()
    reasons = Counter(o.reason for o in d.s.outcomes())
    assert reasons["trial ended at t=0.20 s"] >= 1


def _run(cfg, seed, dispatcher, faults=None, spec=None, dt=0.5, *, kind="local", buses=None):
    """A whole service with stand-in robots on one kind of bus (``buses`` needed for "zenoh")."""
    inj = FaultInjector(spec, seed) if spec else None
    if kind == "local":
        bus = LocalBus("c", injector=inj)
        links = {r.id: bus.link(r.id) for r in cfg.robots}
    else:
        bus, links = buses.open(kind, [r.id for r in cfg.robots], injector=inj)
    s = ServiceScheduler(cfg, bus, dispatcher, seed=seed)
    robots = build_standins(cfg, links, seed, faults=faults)
    run_lockstep(s, bus, robots, dt=dt, max_ticks=200_000)
    return s


SERVICES = {  # the whole-service scenarios of this file: (parties, interarrival, seed, dispatcher, robot faults, bus faults)
    **{f"default_{name}": (6, 60.0, 3, name, None, None) for name in sorted(DISPATCHERS)},
    "busy_earliest_finish": (8, 20.0, 1, "earliest_finish", None, None),
    "duplicates_reordered": (3, 60.0, 2, "nearest_idle", None, FaultSpec(duplicate=0.5, reorder=1.0)),
    "g1_1_dies": (4, 60.0, 0, "nearest_idle", {"g1_1": StandInFault("die", at_progress=0.5)}, None),
    "courier_0_fails_once": (2, 60.0, 0, "nearest_idle", {"courier_0": StandInFault("fail", at_progress=0.3)}, None),
}


@pytest.mark.parametrize("scenario", [  # one in the fast suite, the rest with the slow tests (~30 s)
    name if name == "courier_0_fails_once" else pytest.param(name, marks=pytest.mark.slow) for name in sorted(SERVICES)])
def test_zenoh_and_the_in_memory_bus_give_the_same_event_log(scenario, buses):
    parties, gap, seed, dispatcher, faults, spec = SERVICES[scenario]
    cfg = default_service_config(arrivals={"parties": parties, "mean_interarrival_s": gap})
    local = _run(cfg, seed, dispatcher, faults, spec)
    zen = _run(cfg, seed, dispatcher, faults, spec, kind="zenoh", buses=buses)
    assert local.finished and zen.finished
    assert zen.events == local.events and zen.outcomes() == local.outcomes()


@pytest.mark.parametrize("name", sorted(DISPATCHERS))
def test_every_dispatcher_serves_the_default_service_deterministically(name):
    cfg = default_service_config(arrivals={"parties": 6, "mean_interarrival_s": 60.0})
    a, b = _run(cfg, 3, name), _run(cfg, 3, name)
    assert a.finished and a.events == b.events
    outs = a.outcomes()
    assert len({o.task for o in outs}) == len(outs) and all(o.outcome is Outcome.DONE for o in outs)
    assert kinds(a.events, "pre_dispatched")  # hand-offs go through tau_pre


def test_earliest_finish_queues_behind_busy_robots():
    cfg = default_service_config(arrivals={"parties": 8, "mean_interarrival_s": 20.0})
    s = _run(cfg, 1, "earliest_finish")
    assert s.finished and kinds(s.events, "queued")


def test_duplicates_and_reordering_change_nothing_but_the_counters():
    cfg = default_service_config(arrivals={"parties": 3, "mean_interarrival_s": 60.0})
    s = _run(cfg, 2, "nearest_idle", spec=FaultSpec(duplicate=0.5, reorder=1.0))
    assert s.finished and all(o.outcome is Outcome.DONE for o in s.outcomes())
    assert s.stats["duplicates"] > 100


def test_default_service_lost_g1_keeps_serving_with_the_other():
    cfg = default_service_config(arrivals={"parties": 4, "mean_interarrival_s": 60.0})
    s = _run(cfg, 0, "nearest_idle", faults={"g1_1": StandInFault("die", at_progress=0.5)})
    assert [e.robot for e in kinds(s.events, "robot_lost")] == ["g1_1"]
    assert s.finished and all(o.outcome is Outcome.DONE for o in s.outcomes())


def test_registry_error_names_valid_dispatchers_with_a_close_match():
    with pytest.raises(UnknownNameError) as e:
        load_dispatcher("nearest_idel")
    assert str(e.value) == ("unknown dispatcher 'nearest_idel'; valid names are "
                            "['earliest_finish', 'least_busy', 'nearest_idle']; did you mean 'nearest_idle'?")


def test_dispatcher_contract_checked_at_definition():
    with pytest.raises(TypeError, match="must set a class attribute 'name'"):
        class Nameless(Dispatcher):  # noqa: F841
            def choose(self, request, candidates, now):
                return None


def test_dispatcher_choosing_a_non_candidate_is_an_error(buses, bus_kind):
    class Rogue(Dispatcher):
        name = "rogue"

        def choose(self, request, candidates, now):
            return Choice("nobody", "rogue")

    cfg = ServiceConfig.from_dict(small_service())
    with pytest.raises(SchedulerError, match="dispatcher 'rogue' chose 'nobody', not a candidate"):
        d = Driver(cfg, buses, bus_kind, Rogue())
        for _ in range(3):
            d.tick()


def test_standin_durations_cover_every_task():
    cfg = ServiceConfig.from_dict(small_service())
    assert set(DURATIONS) >= {n.task for o in cfg.menu for n in o.nodes}


def test_the_task_graph_holds_every_party_task_with_its_dependencies():
    cfg = default_service_config(arrivals={"parties": 3, "mean_interarrival_s": 60.0})
    s = _run(cfg, 0, "nearest_idle")
    graph = s.task_graph()
    menu = {o.name: o for o in cfg.menu}
    assert {g.party for g in graph} == {0, 1, 2}
    for g in graph:
        node = next(n for n in menu[g.order].nodes if f"p{g.party}.{n.id}" == g.id)
        assert g.task == node.task and g.depends_on == tuple(f"p{g.party}.{d}" for d in node.depends_on)
    # Robot tasks are those with outcomes, each in its final state; activities have no task-library name.
    outcome = {o.task: o for o in s.outcomes()}
    assert {g.id for g in graph if g.task is not None} == set(outcome)
    assert all(g.state == outcome[g.id].outcome.value and g.attempts == outcome[g.id].attempts
               for g in graph if g.task is not None)


def test_the_parties_say_when_their_guests_sit_get_up_and_leave():
    """The service model a world trial's guests follow: seated when a table is reserved, up when the party's
    last activity (ordering, eating) is over, gone when every task of its graph is terminal."""
    from scheduler.events import EventKind

    cfg = default_service_config(arrivals={"parties": 3, "mean_interarrival_s": 60.0})
    s = _run(cfg, 0, "nearest_idle")
    parties = s.parties()
    assert [p.id for p in parties] == [0, 1, 2]
    ev = {(e.kind, e.party): e.time for e in s.events if e.party >= 0 and not e.task}
    act_end = {}
    for e in s.events:
        if e.kind is EventKind.ACTIVITY_ENDED:
            act_end[e.party] = max(act_end.get(e.party, 0.0), e.time)
    for p in parties:
        assert p.table.startswith("table_") and 1 <= p.size <= 4 and not p.failed
        assert p.arrived_s == ev[(EventKind.PARTY_ARRIVED, p.id)] <= p.seated_s == ev[(EventKind.PARTY_SEATED, p.id)]
        assert p.meal_over_s == act_end[p.id] <= p.left_s == ev[(EventKind.PARTY_LEFT, p.id)]


def _carry_service(same_robot: bool, max_queue: int, courier_1_mps: float, gap_s: float):
    """Two parties, each served by a courier that delivers, waits out the meal and carries the dishes back;
    courier_0 waits at the pass, courier_1 at dock 1."""
    d = small_service()
    d["robots"] = [{"id": "courier_0", "type": "courier", "home": "pass_counter", "speed_mps": 3.0},
                   {"id": "courier_1", "type": "courier", "home": "dock_1", "speed_mps": courier_1_mps}]
    ret = {"id": "return", "task": "return_dishes", "station": "{table}", "dest": "dish_return",
           "depends_on": ["eat"], "budget_s": 2.0}
    if same_robot:
        ret["same_robot_as"] = "deliver"
    d["menu"] = [{"name": "carry", "nodes": [
        {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}", "budget_s": 3.0},
        {"id": "eat", "wait_s": [20, 20], "depends_on": ["deliver"]}, ret]}]
    d["arrivals"] = {"parties": 2, "mean_interarrival_s": gap_s}
    d["faults"]["max_queue"] = max_queue
    return ServiceConfig.from_dict(d)


@pytest.mark.parametrize("dispatcher,max_queue,courier_1_mps,gap_s", [
    ("nearest_idle", 0, 3.0, 3.0),
    ("earliest_finish", 1, 0.5, 0.3),  # p1's delivery is queued behind courier_0's before it holds p0's load
])
def test_a_task_bound_to_an_earlier_nodes_robot_goes_to_it_and_keeps_it_from_other_work(dispatcher, max_queue,
                                                                                        courier_1_mps, gap_s):
    """``same_robot_as``: the courier that delivered carries the dishes back (it holds them) and takes no other
    party's delivery meanwhile, not even one queued behind its own before it held the load (one_world trial 2:
    the loaded courier was sent to a second hand-off). Without the binding the assignment differs."""
    def who(s):
        return {o.task: o.robot for o in s.outcomes()}
    free = who(_run(_carry_service(False, max_queue, courier_1_mps, gap_s), 0, dispatcher))
    bound_s = _run(_carry_service(True, max_queue, courier_1_mps, gap_s), 0, dispatcher)
    bound = who(bound_s)
    assert all(o.outcome is Outcome.DONE for o in bound_s.outcomes())
    assert bound["p0.return"] == bound["p0.deliver"] and bound["p1.return"] == bound["p1.deliver"]
    assert bound["p0.deliver"] != bound["p1.deliver"]  # the holder of p0's load did not take p1's delivery
    assert free != bound  # the binding is what decides
    requeued = [e.reason for e in kinds(bound_s.events, "requeued")]
    assert requeued == (["courier_0 keeps what p0.deliver left with it for p0.return"] if max_queue else [])


def test_a_task_waits_for_the_only_robot_that_can_do_it_to_be_free_of_its_load():
    """One courier: the second party's delivery waits until the first party's dishes are back (the courier held
    them), and is not failed for want of a robot (one_world trial 20)."""
    import dataclasses

    cfg = _carry_service(True, 0, 3.0, 3.0)
    cfg = dataclasses.replace(cfg, robots=tuple(r for r in cfg.robots if r.id == "courier_0"))
    s = _run(cfg, 0, "nearest_idle")
    done = {o.task: o for o in s.outcomes()}
    assert all(o.outcome is Outcome.DONE for o in done.values()) and len(done) == 4
    assert done["p1.deliver"].time > done["p0.return"].time


def test_a_bound_task_pre_dispatched_before_its_robot_is_known_waits_for_it():
    """A return that depends on the delivery itself is pre-dispatched at tau_pre, while the delivery runs and no
    robot holds its load yet: it waits and goes to the courier that delivered (it used to fail at once, "no robot
    did deliver")."""
    d = small_service()
    d["robots"] = [{"id": "courier_0", "type": "courier", "home": "pass_counter", "speed_mps": 3.0},
                   {"id": "courier_1", "type": "courier", "home": "dock_1", "speed_mps": 3.0}]
    d["menu"] = [{"name": "carry", "nodes": [
        {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}", "budget_s": 3.0},
        {"id": "return", "task": "return_dishes", "station": "{table}", "dest": "dish_return",
         "depends_on": ["deliver"], "budget_s": 2.0, "same_robot_as": "deliver"}]}]
    d["arrivals"] = {"parties": 1, "mean_interarrival_s": 3.0}
    done = {o.task: o for o in _run(ServiceConfig.from_dict(d), 0, "nearest_idle").outcomes()}
    assert all(o.outcome is Outcome.DONE for o in done.values()), done
    assert done["p0.return"].robot == done["p0.deliver"].robot


@pytest.mark.parametrize("node,why", [
    ({"id": "return", "task": "return_dishes", "station": "{table}", "depends_on": ["eat"], "same_robot_as": "ghost"},
     "unknown node 'ghost'"),
    ({"id": "return", "task": "return_dishes", "station": "{table}", "depends_on": ["eat"], "same_robot_as": "eat"},
     "'eat' is a party activity"),
    ({"id": "return", "task": "return_dishes", "station": "{table}", "same_robot_as": "deliver"},
     "'deliver' must come before it"),
])
def test_same_robot_as_names_an_earlier_robot_task(node, why):
    d = small_service()
    d["menu"] = [{"name": "carry", "nodes": [
        {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}", "budget_s": 3.0},
        {"id": "eat", "wait_s": [2, 2], "depends_on": ["deliver"]}, node]}]
    with pytest.raises(SchedulerConfigError, match=why):
        ServiceConfig.from_dict(d)


def test_a_meeting_whose_hand_off_is_done_is_retried_by_the_robot_that_took_the_load():
    """A delivery that meets its hand-off (``meet: true``): once the G1 has put the steamer on the courier's tray,
    the courier holds it, so when that courier reports a failed attempt the retry goes to it again, not to the
    other courier (one_world_guided trial 54: the retries went to courier_0, whose tray was empty, and the party
    failed)."""
    d = small_service(arrivals={"parties": 1, "mean_interarrival_s": 4.0})
    d["menu"][0]["nodes"][2]["meet"] = True
    cfg = ServiceConfig.from_dict(d)
    clean = _run(cfg, 0, "nearest_idle")
    courier = next(o.robot for o in clean.outcomes() if o.task == "p0.deliver")
    failing = _run(cfg, 0, "nearest_idle", {courier: StandInFault("fail", at_progress=0.3)})
    out = {o.task: o for o in failing.outcomes()}
    assert all(o.outcome is Outcome.DONE for o in out.values()), out
    assert out["p0.deliver"].robot == courier and out["p0.deliver"].attempts == 2
    assert [e.robot for e in kinds(failing.events, "dispatched") + kinds(failing.events, "pre_dispatched")
            if e.task == "p0.deliver"] == [courier, courier]
