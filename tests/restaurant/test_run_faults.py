"""Runs that survive their workers and their interrupts: nothing hangs, nothing is lost.

Real processes throughout: ``python -m restaurant.cli run`` with two spawn-started worker
processes, each running real trials (MuJoCo, Zenoh, SimPy) of a one-party scenario (guide and
cook: courier and arm experts, a few seconds a trial). A worker is killed (SIGKILL) or stopped
(SIGSTOP) while it holds a trial; the run notices, reruns the trial in a fresh worker, and its
report is byte for byte the report of an undisturbed run. A trial lost on every attempt is
recorded as lost with the reason, and ``--resume`` finishes it. SIGINT ends the run with one
line, no traceback, its workers gone, and ``--resume`` finishes it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from restaurant.cli import main
from restaurant.report import Report
from restaurant.run import run_trials
from restaurant.scenario import scenario_path

TRIALS = 3
EXPERT = {"g1": "expert"}  # no checkpoint to load: the G1s are idle in this menu anyway

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]  # real worker processes (./run-tests --all)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """One party, guide + cook only (courier and arm experts): a cheap trial."""
    d = yaml.safe_load(scenario_path("smoke").read_text())
    d["name"] = "tiny"
    d["trial_time_budget_s"] = 120.0
    d["service"]["arrivals"]["parties"] = 1
    d["service"]["menu"][0]["nodes"] = d["service"]["menu"][0]["nodes"][:3]
    p = tmp_path_factory.mktemp("scenario") / "tiny.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


@pytest.fixture(scope="module")
def reference(tiny, tmp_path_factory) -> bytes:
    """The report of an undisturbed run, in this process."""
    p = tmp_path_factory.mktemp("reference") / "report.json"
    run_trials(tiny, trials=TRIALS, report_path=p, policies=EXPERT)
    return p.read_bytes()


def _start(tiny: Path, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "restaurant.cli", "run", str(tiny), "--trials", str(TRIALS), "--workers", "2",
           "--policy", "g1=expert", "--out", str(out), "--no-progress", *extra]
    # SIGINT as a terminal would deliver it: a test run started in the background (a shell without job
    # control) inherits SIGINT ignored, and Python then keeps ignoring it in the child.
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": "egl"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _workers(proc: subprocess.Popen, n: int = 2, timeout_s: float = 60.0) -> list[psutil.Process]:
    """The run's worker processes (spawn children; not multiprocessing's resource tracker)."""
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ws = []
        for c in parent.children():
            try:
                if "spawn_main" in " ".join(c.cmdline()):
                    ws.append(c)
            except psutil.NoSuchProcess:
                pass
        if len(ws) >= n:
            return ws
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"no {n} worker processes within {timeout_s} s")


def _gone(ws: list[psutil.Process]) -> bool:
    for w in ws:
        try:
            if w.status() != psutil.STATUS_ZOMBIE:
                return False
        except psutil.NoSuchProcess:
            pass
    return True


@pytest.mark.parametrize("how", ["SIGKILL", "SIGSTOP"])
def test_a_lost_worker_is_replaced_and_its_trial_rerun(how, tiny, reference, tmp_path) -> None:
    """kill -9 or kill -STOP of a worker holding a trial: rerun, same report as an undisturbed run."""
    out = tmp_path / "run"
    proc = _start(tiny, out, "--worker-timeout", "6")
    ws = _workers(proc)
    time.sleep(0.5)  # each worker holds a trial from its start
    victim = ws[0]
    os.kill(victim.pid, getattr(signal, how))
    try:
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    why = ("its worker process was killed by SIGKILL" if how == "SIGKILL"
           else "its worker process stopped answering (no heartbeat for 6 s)")
    notices = [line for line in err.splitlines() if line.startswith("restaurant: trial ")]
    assert len(notices) == 1, err
    assert notices[0].endswith(f": {why}; running it again (attempt 2 of 2)"), err
    assert proc.returncode == 0, err
    assert (out / "report.json").read_bytes() == reference
    assert _gone(ws)  # the stopped one too: killed, not left behind


def test_a_trial_lost_on_every_attempt_is_recorded_then_resumed(tiny, reference, tmp_path) -> None:
    out = tmp_path / "run"
    proc = _start(tiny, out, "--attempts", "1")
    ws = _workers(proc)
    time.sleep(0.5)
    os.kill(ws[0].pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 3, err
    rep = Report.load(out / "report.json")
    assert rep.n == TRIALS and len(rep.lost_indices()) == 1
    lost = next(t for t in rep.trials if t.lost)
    assert (lost.success, lost.failure_stage, lost.tasks) == (False, "", ())
    assert lost.failure_reason == "lost: its worker process was killed by SIGKILL, on its only attempt"
    assert rep.failure_stages() == {"(lost)": 1}
    assert err.splitlines()[-1] == f"restaurant: 1 trial(s) lost ({lost.index}); --resume runs them again"
    # --resume runs the lost trial (only it) and the report is the undisturbed run's.
    seen: list[int] = []
    run_trials(tiny, trials=TRIALS, report_path=out / "report.json", policies=EXPERT, resume=True,
               on_trial=lambda t, r: seen.append(t.index))
    assert seen == [lost.index]
    assert (out / "report.json").read_bytes() == reference


def test_a_trial_past_its_wall_clock_limit_is_lost_with_the_reason(tiny, tmp_path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "restaurant.cli", "run", str(tiny), "--trials", "1", "--workers", "2",
                           "--policy", "g1=expert", "--out", str(out), "--no-progress", "--trial-timeout", "0.5",
                           "--attempts", "1"], capture_output=True, text=True, timeout=180,
                          env={**os.environ, "MUJOCO_GL": "egl"})
    assert proc.returncode == 3, proc.stderr
    (t,) = Report.load(out / "report.json").trials
    assert t.lost and t.failure_reason == "lost: it ran past the wall-clock limit of 0.5 s per trial, on its only attempt"


def test_sigint_ends_the_run_in_one_line_and_resume_finishes_it(tiny, reference, tmp_path, capsys) -> None:
    out = tmp_path / "run"
    proc = _start(tiny, out)
    ws = _workers(proc)
    deadline = time.monotonic() + 120
    while not (out / "report.json").exists():  # the first trial is in
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # Not a speed test (a loaded 2-core machine took 11 s once): a hang would take the whole 60 s.
    assert time.monotonic() - t0 < 30
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.endswith("restaurant: interrupted; resume with --resume\n"), err
    assert _gone(ws)
    done = Report.load(out / "report.json")  # whole: written atomically
    assert 1 <= done.n < TRIALS
    assert main(["run", str(tiny), "--trials", str(TRIALS), "--policy", "g1=expert", "--out", str(out), "--resume",
                 "--no-progress"]) == 0
    assert (out / "report.json").read_bytes() == reference
    # --resume --workers 2 on the complete report: nothing to run, nothing changes (was: Pool(0))
    assert main(["run", str(tiny), "--trials", str(TRIALS), "--policy", "g1=expert", "--out", str(out), "--resume",
                 "--workers", "2", "--no-progress"]) == 0
    assert (out / "report.json").read_bytes() == reference
