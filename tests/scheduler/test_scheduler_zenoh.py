"""The scheduler over real Zenoh sessions (loopback TCP, one session per robot)."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from scheduler import (
    BusConfig,
    BusError,
    FaultSpec,
    LocalBus,
    Outcome,
    RobotClient,
    ServiceScheduler,
    StandInFault,
    ZenohSchedulerBus,
    build_standins,
    run_lockstep,
)
from scheduler.protocol import Command

from scheduler_testkit import DT, DURATIONS, kinds, small_service

pytestmark = pytest.mark.timeout(60)


def _record_progress(client, log):
    """Wrap a RobotClient's publish_progress to record what went on the wire."""
    orig = client.publish_progress

    def pub(k, attempt, p):
        log.append((k, attempt, p))
        orig(k, attempt, p)

    client.publish_progress = pub


def test_service_completes_and_every_task_has_one_outcome(zenoh_trial):
    tr = zenoh_trial(small_service(), seed=3)
    tr.run()
    s = tr.scheduler
    assert s.finished
    outs = s.outcomes()
    assert len(outs) == 2 * 4
    assert Counter(o.task for o in outs) == Counter({t: 1 for t in {o.task for o in outs}})
    assert all(o.outcome is Outcome.DONE and o.attempts == 1 for o in outs)
    assert tr.bus.stats["barrier_timeouts"] == 0 and tr.bus.stats["late"] == 0


def test_predispatch_fires_at_tau_pre(zenoh_trial):
    tr = zenoh_trial(small_service(arrivals={"parties": 1, "mean_interarrival_s": 5.0}), seed=1)
    published = []
    _record_progress(tr.clients["arm_0"], published)
    tr.run()
    ev = tr.scheduler.events
    tau = tr.cfg.handoff.tau_pre
    # The first tick whose published progress of the cook passed tau_pre ...
    k_pre = next(k for k, a, p in published if a.startswith("p0.cook") and p >= tau)
    assert all(p < tau for k, a, p in published if k < k_pre)
    pre = [e for e in kinds(ev, "pre_dispatched") if e.task == "p0.hand"]
    assert len(pre) == 1 and pre[0].robot == "g1_0"
    # ... is acted on at that tick's boundary, before the cook is done.
    assert pre[0].time == pytest.approx(k_pre * DT)
    done_cook = next(e for e in kinds(ev, "done") if e.task == "p0.cook")
    assert pre[0].time < done_cook.time
    # The hand-off robot starts the moment the cook is accepted as done.
    start_hand = next(e for e in kinds(ev, "started") if e.task == "p0.hand")
    assert start_hand.time == done_cook.time
    # The whole chain hands off through pre-dispatch.
    assert {e.task for e in kinds(ev, "pre_dispatched")} == {"p0.hand", "p0.deliver", "p0.take"}


def test_twenty_percent_drop_no_double_assignment_no_lost_task(zenoh_trial):
    svc = small_service(arrivals={"parties": 3, "mean_interarrival_s": 3.0})
    svc["faults"] = dict(svc["faults"], timeout_factor=6.0, heartbeat_timeout_s=2.0, stall_s=3.0)
    tr = zenoh_trial(svc, seed=7, faults=FaultSpec(drop=0.2))
    tr.run()
    s = tr.scheduler
    assert s.finished and not s.open_tasks()
    outs = s.outcomes()
    assert len(outs) == 3 * 4 and len({o.task for o in outs}) == len(outs)
    assert all(o.outcome is Outcome.DONE for o in outs), [o for o in outs if o.outcome is not Outcome.DONE]
    # No double assignment: one dispatch per task (no faults happened) ...
    ev = s.events
    assert not kinds(ev, "robot_lost") and not kinds(ev, "timed_out")
    disp = Counter(e.task for e in ev if e.kind.value in ("dispatched", "pre_dispatched"))
    assert set(disp.values()) == {1}
    # ... and no task was carried out by two robots.
    doers: dict[str, set[str]] = {}
    for r in tr.robots:
        for a in r.completed:
            doers.setdefault(a.split("#")[0], set()).add(r.robot_id)
    assert all(len(v) == 1 for v in doers.values())
    assert tr.bus.injector.stats["dropped"] > 20  # the faults really happened
    assert s.stats["resends"] > 0


def test_stalled_robot_is_detected_and_its_task_reassigned(zenoh_trial):
    svc = small_service(arrivals={"parties": 1, "mean_interarrival_s": 5.0})
    tr = zenoh_trial(svc, seed=2, robot_faults={"courier_0": StandInFault("stall", at_progress=0.4)})
    tr.run()
    ev = tr.scheduler.events
    lost = kinds(ev, "robot_lost")
    assert [e.robot for e in lost] == ["courier_0"]
    assert lost[0].reason.startswith("no progress for ") and lost[0].reason.endswith("(stall_s=1.0)")
    req = kinds(ev, "requeued")
    assert [(e.task, e.robot) for e in req] == [("p0.deliver", "courier_0")]
    out = {o.task: o for o in tr.scheduler.outcomes()}
    assert out["p0.deliver"].outcome is Outcome.DONE and out["p0.deliver"].robot == "courier_1"
    assert out["p0.deliver"].attempts == 2
    assert tr.scheduler.finished


def test_a_robot_that_reports_a_failed_attempt_is_retried_and_works_again(zenoh_trial):
    svc = small_service(arrivals={"parties": 3, "mean_interarrival_s": 5.0})
    tr = zenoh_trial(svc, seed=2, robot_faults={"courier_0": StandInFault("fail", at_progress=0.4)})
    tr.run()
    s = tr.scheduler
    assert not kinds(s.events, "robot_lost")  # it said so: nobody waited for a stall
    (failed,) = kinds(s.events, "attempt_failed")
    task = failed.task
    assert failed.robot == "courier_0" and failed.reason == f"{task}#1: stand-in fault at progress 0.4"
    (req,) = kinds(s.events, "requeued")
    assert (req.task, req.robot, req.reason) == (task, "courier_0", "courier_0 reported: stand-in fault at progress 0.4")
    out = {o.task: o for o in s.outcomes()}
    assert out[task].outcome is Outcome.DONE and out[task].attempts == 2 and out[task].robot != "courier_0"
    # The robot rejoined the fleet: a later task was done by it.
    assert any(o.robot == "courier_0" and o.time > failed.time for o in s.outcomes())
    assert s.finished and all(o.outcome is Outcome.DONE for o in s.outcomes())


def test_silent_robot_is_marked_lost(zenoh_trial):
    svc = small_service(arrivals={"parties": 1, "mean_interarrival_s": 5.0})
    tr = zenoh_trial(svc, seed=2, robot_faults={"courier_0": StandInFault("silent", at_progress=0.3)},
                     barrier_timeout_s=0.2)
    tr.run()
    lost = kinds(tr.scheduler.events, "robot_lost")
    assert [e.robot for e in lost] == ["courier_0"]
    assert lost[0].reason.startswith("silent for ") and "heartbeat_timeout_s=1.0" in lost[0].reason
    assert tr.scheduler.finished and all(o.outcome is Outcome.DONE for o in tr.scheduler.outcomes())
    # The silent robot cost one barrier timeout, then the barrier stopped waiting for it.
    assert tr.bus.stats["barrier_timeouts"] == 1


def test_closed_robot_session_drops_liveliness(zenoh_trial):
    svc = small_service(arrivals={"parties": 1, "mean_interarrival_s": 5.0})
    tr = zenoh_trial(svc, seed=2, robot_faults={"courier_0": StandInFault("die", at_progress=0.3)})
    tr.run()
    lost = kinds(tr.scheduler.events, "robot_lost")
    assert [(e.robot, e.reason) for e in lost] == [("courier_0", "liveliness token dropped")]
    assert tr.scheduler.finished and all(o.outcome is Outcome.DONE for o in tr.scheduler.outcomes())


@pytest.mark.parametrize("dispatcher", ["nearest_idle", "earliest_finish"])
def test_same_seed_same_event_log_with_faults_injected(zenoh_trial, dispatcher):
    svc = small_service(arrivals={"parties": 3, "mean_interarrival_s": 2.0})
    svc["faults"] = dict(svc["faults"], timeout_factor=6.0, heartbeat_timeout_s=2.0, stall_s=3.0, max_queue=1)
    spec = FaultSpec(drop=0.1, delay=0.1, duplicate=0.1, reorder=0.3)
    logs = []
    for seed in (5, 5, 6):
        tr = zenoh_trial(svc, seed=seed, dispatcher=dispatcher, faults=spec, run=f"det{len(logs)}")
        tr.run()
        assert tr.scheduler.finished
        assert tr.bus.stats["barrier_timeouts"] == 0  # determinism needs every barrier met
        logs.append(tr.scheduler.events)
        tr.close()
    assert logs[0] == logs[1]
    assert logs[0] != logs[2]


def test_default_bus_config_is_loopback_peer_without_multicast():
    c = BusConfig().zenoh_config()
    assert json.loads(c.get_json("mode")) == "peer"
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(c.get_json("connect/endpoints")) == []


def test_user_config_file_points_the_robot_at_the_scheduler(tmp_path, zenoh_port):
    ep = f"tcp/127.0.0.1:{zenoh_port}"
    f = tmp_path / "robot.json5"
    f.write_text('{ mode: "peer", scouting: { multicast: { enabled: false } },\n'
                 f'  listen: {{ endpoints: [] }}, connect: {{ endpoints: ["{ep}"] }} }}\n')
    with ZenohSchedulerBus(BusConfig(run="file", listen=(ep,))) as bus, \
            RobotClient(BusConfig(run="file", config_file=str(f)), "g1_0") as robot:
        robot.wait_matched(timeout_s=10)
        bus.wait_for_robots(["g1_0"], timeout_s=10)
        bus.send("g1_0", Command(1, "p0.x#1", "wipe_table", (1.0, 2.0), (1.0, 2.0), 5.0, True))
        bus.begin_tick(0, 0.0)
        assert robot.poll(0) == [Command(1, "p0.x#1", "wipe_table", (1.0, 2.0), (1.0, 2.0), 5.0, True)]
        robot.publish_state(0, "work", "p0.x#1", (1.0, 2.0))
        bus.sync(0)
        (m,) = bus.drain()
        assert (m.robot, m.mode, m.attempt) == ("g1_0", "work", "p0.x#1")


def test_bad_config_file_is_a_bus_error(tmp_path):
    f = tmp_path / "bad.json5"
    f.write_text("{ mode: ")
    with pytest.raises(BusError, match=r"^bus.config_file: cannot load"):
        RobotClient(BusConfig(config_file=str(f)), "g1_0")


def test_zenoh_and_in_memory_bus_give_the_same_event_log(zenoh_trial):
    svc = small_service(arrivals={"parties": 2, "mean_interarrival_s": 3.0})
    tr = zenoh_trial(svc, seed=9)
    tr.run()
    bus = LocalBus("t")
    links = {r.id: bus.link(r.id) for r in tr.cfg.robots}
    s = ServiceScheduler(tr.cfg, bus, "nearest_idle", seed=9)
    run_lockstep(s, bus, build_standins(tr.cfg, links, 9, durations=DURATIONS), dt=DT, max_ticks=3000)
    assert tr.scheduler.finished and s.finished
    assert tr.scheduler.events == s.events


def test_a_meeting_is_dispatched_when_its_dependency_starts_and_each_side_is_told_the_other(zenoh_trial):
    """A hand-off in one world: the courier must stand beside the G1 before the G1 can start, so the
    delivery (``meet: true``) goes out when the hand-off starts, not at tau_pre, and the two robots'
    Commands name each other; once the hand-off is done the courier's go names no one."""
    svc = small_service(arrivals={"parties": 1, "mean_interarrival_s": 5.0})
    svc["menu"][0]["nodes"][2]["meet"] = True
    tr = zenoh_trial(svc, seed=1)
    seen: dict[str, list[Command]] = {"g1_0": [], "courier_0": [], "courier_1": []}
    for rid, log in seen.items():
        orig = tr.clients[rid].poll

        def poll(k, _orig=orig, _log=log):
            cmds = _orig(k)
            _log.extend(cmds)
            return cmds

        tr.clients[rid].poll = poll
    tr.run()
    ev = tr.scheduler.events
    start_hand = next(e for e in kinds(ev, "started") if e.task == "p0.hand")
    pre = next(e for e in kinds(ev, "pre_dispatched") if e.task == "p0.deliver")
    assert pre.time == start_hand.time  # not at the hand-off's tau_pre
    courier = pre.robot
    hand_cmds = [c for c in seen["g1_0"] if (c.attempt or "").startswith("p0.hand")]
    assert hand_cmds[0].partner in ("", courier) and hand_cmds[-1].partner == courier
    waits = [c for c in seen[courier] if (c.attempt or "").startswith("p0.deliver") and not c.go]
    goes = [c for c in seen[courier] if (c.attempt or "").startswith("p0.deliver") and c.go]
    assert waits and all(c.partner == "g1_0" for c in waits)
    assert goes and goes[-1].partner == ""
    assert all(o.outcome is Outcome.DONE for o in tr.scheduler.outcomes())


def test_a_meeting_needs_robot_dependencies_at_its_own_station():
    from scheduler import ServiceConfig
    from scheduler.errors import SchedulerConfigError

    svc = small_service()
    svc["menu"][0]["nodes"][2]["meet"] = True
    svc["menu"][0]["nodes"][2]["station"] = "kitchen_0"
    with pytest.raises(SchedulerConfigError, match="both need the same station, got 'kitchen_0' and 'pass_counter'"):
        ServiceConfig.from_dict(svc)
    svc = small_service()
    svc["menu"][0]["nodes"][0]["meet"] = True
    with pytest.raises(SchedulerConfigError, match="only a robot task with dependencies can meet"):
        ServiceConfig.from_dict(svc)
