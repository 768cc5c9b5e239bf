"""What an expert publishes as progress is its own measure of its work, not the clock.

Every expert family (courier skills, station-arm moves, staged G1 scripts and drives, the
generator-driven G1 service experts) measures its progress from what it has done: skills or
stages finished plus the running one's share. Checked on real episodes: the estimate never
falls, is 1 once the expert is done, stays below the default ``tau_done`` until
the last part of the work, and rises by the scheduler's ``progress_epsilon`` within every
``stall_s`` window (so the stall watchdog never mistakes a working robot for a stuck one).
"""

from __future__ import annotations

import numpy as np
import pytest

from restaurant.episode import run_episode
from restaurant.experts.registry import load
from restaurant.tasks.registry import TASKS
from restaurant.trial import ExpertDriver
from scheduler.config import FaultRules

TAU_DONE = 0.9  # the default scenario's handoff.tau_done


FAMILIES = ("deliver_dishes", "cook_dumplings", "steamer_delivery_left", "restock_cups")
# one task per expert family in the fast suite (courier drive, station-arm pick-place + cooking wait,
# staged G1, generator G1); every other task with the slow tests
@pytest.mark.parametrize("task", [t if t in FAMILIES else pytest.param(t, marks=pytest.mark.slow) for t in sorted(TASKS)])
def test_expert_progress_is_measured_monotone_and_stall_safe(env, task):
    trace: list[tuple[float, float, bool]] = []

    def on_step(e, robot_id, action, expert, k):
        trace.append((float(e.data.time), float(expert.progress), bool(expert.done)))

    res = run_episode(env, task, 1, load(task), on_step=on_step)
    assert res.success, (task, res.reason)
    t, p, done = (np.array(c) for c in zip(*trace))
    assert p[0] < 0.1 and np.all(np.diff(p) >= -1e-9), "progress falls"
    assert done[-1] and np.all(p[done] == 1.0)  # (it may reach 1 a little earlier: a final wait, a dwell)
    # The claim-level estimate comes only with the end of the work, not after a share of the time.
    first_done = t[np.argmax(p >= TAU_DONE)]
    assert first_done >= 0.6 * t[-1], (first_done, t[-1])
    faults = FaultRules()
    step = max(1, int(round(faults.stall_s / (t[1] - t[0]))))
    rises = p[step:] - p[:-step]
    worked = ~done[step:]
    assert np.all(rises[worked] >= faults.progress_epsilon), float(rises[worked].min())


def test_the_robot_publishes_the_experts_measure_not_its_time_against_the_budget():
    class Half:
        done = False
        progress = 0.25

    class Ep:
        expert = Half()
        sim_time = 1e3  # far past any budget: the old time floor would have said 0.9

    assert ExpertDriver().progress(Ep()) == 0.25
