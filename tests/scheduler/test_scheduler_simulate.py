"""The scheduler-only simulation entry point and the bus benchmark run end to end."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from scheduler.simulate import simulate

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.timeout(30)
def test_simulate_summary_counts_every_task():
    r = simulate(parties=15, seed=0, show_progress=False)
    assert r["parties_left"] == 15 and r["parties_served"] == 15
    assert sum(c["done"] + c["failed"] for c in r["per_task"].values()) == r["tasks_done"] + r["tasks_failed"]
    assert r["tasks_failed"] == 0 and r["parties_per_wall_s"] > 0 and r["makespan_s"] > 0


@pytest.mark.timeout(30)
def test_simulate_over_zenoh_with_drops_matches_nothing_lost():
    # dt well below heartbeat_timeout_s (3 s): a 20% drop must not look like a lost robot.
    r = simulate(parties=3, seed=1, bus_kind="zenoh", drop=0.2, dt=0.25, show_progress=False)
    assert r["parties_served"] == 3 and r["tasks_failed"] == 0


@pytest.mark.timeout(60)
def test_cli_and_benchmark_run():
    out = subprocess.run([sys.executable, "-m", "scheduler.simulate", "--parties", "5", "--seed", "0"],
                         cwd=REPO, capture_output=True, text=True, timeout=50)
    assert out.returncode == 0, out.stderr
    assert "5/5 parties" in out.stdout and "parties/s" in out.stdout
    out = subprocess.run([sys.executable, "benchmarks/bus.py", "--n", "500", "--latency-n", "50"],
                         cwd=REPO, capture_output=True, text=True, timeout=50)
    assert out.returncode == 0, out.stderr
    assert "progress" in out.stdout and "msgs/s" in out.stdout
