"""A robot in another process, talking to the scheduler only over Zenoh on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from scheduler_testkit import DURATIONS, kinds, small_service

from scheduler import Outcome

pytestmark = pytest.mark.timeout(60)

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _spawn_robot(port: int, run: str, robot: str, xy: str, speed: float) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "scheduler.robot_process", "--run", run, "--robot", robot,
           "--connect", f"tcp/127.0.0.1:{port}", "--xy", xy, "--speed", str(speed),
           "--durations", json.dumps(DURATIONS), "--seed", "11", "--idle-exit", "10"]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_killed_robot_process_has_its_task_reassigned(zenoh_trial, zenoh_port):
    svc = small_service(arrivals={"parties": 1, "mean_interarrival_s": 5.0})
    # Long delivery so that the kill lands mid-task.
    proc = _spawn_robot(zenoh_port, "sub", "courier_0", "8.0,5.0", 3.0)
    try:
        tr = zenoh_trial(svc, seed=4, remote=("courier_0",), run="sub", barrier_timeout_s=2.0)
        tr.bus.wait_for_robots(["courier_0"], timeout_s=20)
        assert proc.stdout.readline().strip() == "ready"

        def working(k, t):  # stop once the remote courier has made visible progress
            a = tr.scheduler._robots["courier_0"].current
            return a is not None and a.progress >= 0.3

        tr.run(on_tick=working)
        assert tr.scheduler._robots["courier_0"].current.task.id == "p0.deliver"
        os.kill(proc.pid, signal.SIGKILL)  # no clean undeclare
        proc.wait(timeout=10)
        t0 = time.monotonic()
        tr.run()
        assert time.monotonic() - t0 < 20
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
    s = tr.scheduler
    ev = s.events
    lost = kinds(ev, "robot_lost")
    assert [(e.robot, e.reason) for e in lost] == [("courier_0", "liveliness token dropped")]
    req = kinds(ev, "requeued")
    assert [(e.robot, e.task) for e in req] == [("courier_0", "p0.deliver")]
    assert req[0].reason == "robot courier_0 lost: liveliness token dropped"
    redo = [e for e in kinds(ev, "dispatched") if e.task == "p0.deliver"]
    assert [e.robot for e in redo] == ["courier_1"] and redo[0].time >= lost[0].time
    out = {o.task: o for o in s.outcomes()}
    assert out["p0.deliver"].outcome is Outcome.DONE and out["p0.deliver"].robot == "courier_1"
    assert out["p0.deliver"].attempts == 2
    assert s.finished and all(o.outcome is Outcome.DONE for o in s.outcomes())
    # Before the kill the remote robot kept lockstep: no barrier waited in vain.
    assert tr.bus.stats["barrier_timeouts"] <= 1
