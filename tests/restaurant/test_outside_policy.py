"""Bring your own policy: a plain class named ``py:FILE.py:CLASS`` (or ``py:MODULE:CLASS``) drives the G1s.

The README's example (`examples/outside_policy.py`) runs in a trial and the task's ground truth
scores it; a bad spec fails before any trial with one line; a policy that raises inside a trial
ends that trial with the reason, and the run goes on.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from restaurant.cli import main
from restaurant.run import run_trials
from restaurant.scenario import scenario_path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "outside_policy.py"
G1_TASKS = {"hand_to_courier", "steamer_delivery_left", "take_from_courier", "wipe_table"}


@pytest.mark.slow  # a whole trial
def test_the_readme_example_runs_in_a_trial_and_ground_truth_scores_it(tmp_path) -> None:
    spec = f"py:{EXAMPLE}:HoldAndClaim"
    rep = run_trials(scenario_path("smoke"), trials=1, report_path=tmp_path / "report.json", policies={"g1": spec})
    d = json.loads((tmp_path / "report.json").read_text())
    assert d["policies"]["g1_0"] == d["policies"]["g1_1"] == spec
    t = d["trials"][0]
    assert not t["success"] and rep.trials[0].failure_reason == "claimed done, but not done"
    g1 = [r for r in t["tasks"] if r["robot"].startswith("g1_")]
    assert {r["name"] for r in g1} == G1_TASKS
    # it held still and claimed: every G1 task is failed by the task's own predicates, not by the policy's word
    assert all(not r["success"] and r["reason"] == "claimed done, but not done" for r in g1)
    assert all(r["success"] for r in t["tasks"] if r["name"] in ("cook_dumplings", "guide_party"))


@pytest.mark.parametrize("spec, says", [
    ("py:nowhere/missing.py:Policy", "no file"),
    ("py:no_such_module_xyz:Policy", "no module 'no_such_module_xyz' on the Python path"),
    ("py:examples/outside_policy.py", "expected py:MODULE:CLASS or py:FILE.py:CLASS"),
    ("py:examples/outside_policy.py:9bad", "expected py:MODULE:CLASS or py:FILE.py:CLASS"),
    ("py:examples/outside_policy.py:np", "is not a policy class"),
    ("py:json:JSONDecoder", "is not a policy class"),
])
def test_a_bad_outside_policy_fails_before_any_trial(spec, says, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(EXAMPLE.parents[1])
    out = tmp_path / "run"
    code = main(["run", "smoke", "--trials", "1", "--policy", f"g1={spec}", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("restaurant: error: ") and says in err and err.count("\n") == 1
    assert not out.exists()


BOOM = '''
from taoda_policy.client import BasePolicy


class Boom(BasePolicy):
    def reset(self):
        pass

    def act(self, observation, instruction):
        raise RuntimeError("the policy server went away")
'''


@pytest.mark.slow  # two whole trials
def test_a_policy_that_raises_ends_its_trial_with_the_reason_and_the_run_goes_on(tmp_path) -> None:
    (tmp_path / "boom.py").write_text(BOOM)
    rep = run_trials(scenario_path("smoke"), trials=2, report_path=tmp_path / "report.json",
                     policies={"g1": f"py:{tmp_path / 'boom.py'}:Boom"})
    assert [t.index for t in rep.trials] == [0, 1]
    for t in rep.trials:
        assert not t.success and not t.lost
        assert t.failure_reason.startswith("error: RuntimeError: the policy server went away (g1_")


NEVER_DONE = '''
import numpy as np
from taoda_policy.client import ActionChunk, BasePolicy


class NeverDone(BasePolicy):
    """Holds still; its progress estimate rises (so no stall watchdog fires) but never reaches tau_done."""

    def reset(self):
        self.calls = 0

    def act(self, observation, instruction):
        self.calls += 1
        hold = {s: np.repeat(np.asarray(observation[f"{s}_state"], np.float32)[None], 16, 0) for s in ("left", "right")}
        return ActionChunk(left=hold["left"], right=hold["right"], route=(1, 1), route_source="rule",
                           progress=min(0.6, 0.02 * self.calls))
'''


@pytest.mark.slow  # a whole trial of episodes that run to their time limit
def test_a_robot_that_knows_its_attempt_failed_says_so_and_stays_in_the_fleet(tmp_path) -> None:
    (tmp_path / "never.py").write_text(NEVER_DONE)
    run_trials(scenario_path("smoke"), trials=1, report_path=tmp_path / "report.json",
               policies={"g1": f"py:{tmp_path / 'never.py'}:NeverDone"})
    t = json.loads((tmp_path / "report.json").read_text())["trials"][0]
    assert not t["success"] and t["failure_stage"] == "hand_to_courier"
    hands = [r for r in t["tasks"] if r["name"] == "hand_to_courier"]
    assert len(hands) == 2  # both parties': the G1s stayed in the fleet after reporting the first party's
    for r in hands:
        # Retried on the other G1, then given up with the robots' own reason; nobody was written off as lost.
        assert r["reason"] == ("gave up after 2 attempts (max_retries=1): g1_1 reported: episode time ran out at "
                               "progress 0.60 [g1_0: timeout; g1_1: timeout]")  # [the scorer's view of each attempt]


NAN_ARM = '''
import numpy as np
from taoda_policy.client import ActionChunk, BasePolicy


class NaNArm(BasePolicy):
    """A diverged network: its left-arm joint targets are NaN."""

    def reset(self):
        pass

    def act(self, observation, instruction):
        hold = {s: np.repeat(np.asarray(observation[f"{s}_state"], np.float32)[None], 16, 0) for s in ("left", "right")}
        hold["left"][:, :7] = np.nan
        return ActionChunk(left=hold["left"], right=hold["right"], route=(1, 1), route_source="rule", progress=0.1)
'''


@pytest.mark.slow  # two trials
def test_a_physics_failure_ends_its_trial_with_the_reason_and_the_run_goes_on(tmp_path) -> None:
    (tmp_path / "nan.py").write_text(NAN_ARM)
    rep = run_trials(scenario_path("smoke"), trials=2, report_path=tmp_path / "report.json",
                     policies={"g1": f"py:{tmp_path / 'nan.py'}:NaNArm"})
    assert [t.index for t in rep.trials] == [0, 1]
    for t in rep.trials:  # MuJoCo flags the control; the trial ends at once, with the robot and its task
        assert not t.success and not t.lost and t.failure_stage == "hand_to_courier"
        assert t.failure_reason.startswith("physics: mjWARN_BADCTRL by t=") and t.failure_reason.endswith(
            ", hand_to_courier)")
