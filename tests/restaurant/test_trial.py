"""Full-service trials end to end: the CLI with real Zenoh, MuJoCo, the shipped TAO-DA checkpoint and Rerun.

The expensive runs are module-scoped fixtures: the smoke scenario's two trials through the CLI
(two worker processes, recordings on) and the same two trials in this process without
recordings; the tests read the report, the plots and the recordings back.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from PIL import Image

from restaurant.cli import main
from restaurant.inspect_rrd import summarize
from restaurant.report import PAPER_SUCCESSES, Report, wilson_interval
from restaurant.run import rrd_path, run_trials
from restaurant.scenario import scenario_path
from restaurant.trial import episode_seed

pytestmark = pytest.mark.slow  # end to end: whole trials in worker processes (./run-tests --all)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli_run")
    code = main(["run", "smoke", "--trials", "2", "--workers", "2", "--out", str(out / "run"),
                 "--rrd", str(out / "run" / "smoke.rrd"), "--no-progress"])
    return code, out / "run"


@pytest.fixture(scope="module")
def inproc_report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("inproc")
    run_trials(scenario_path("smoke"), trials=2, report_path=out / "report.json", workers=1)
    return out / "report.json"


def test_cli_run_writes_report_plots_and_recordings(cli_run) -> None:
    code, out = cli_run
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["gantt.png", "report.json", "smoke-0.rrd", "smoke-1.rrd",
                                                    "task_success.png"]
    d = json.loads((out / "report.json").read_text())
    s = d["summary"]
    assert (d["scenario"], d["seed"], s["trials"]) == ("smoke", 7, 2)
    assert s["paper"]["successes"] == PAPER_SUCCESSES
    wins = sum(t["success"] for t in d["trials"])
    assert s["success_rate"] == wins / 2
    assert tuple(s["success_wilson95"]) == pytest.approx(wilson_interval(wins, 2))
    for t in d["trials"]:
        names = {r["name"] for r in t["tasks"]}
        # every task of both parties' graph ends exactly once, scored by ground truth
        assert names == {"guide_party", "cook_dumplings", "hand_to_courier", "deliver_dishes", "take_from_courier",
                         "steamer_delivery_left", "wipe_table"}
        assert len(t["tasks"]) == 14
        assert t["success"] == all(r["success"] for r in t["tasks"])
        if not t["success"]:
            assert t["failure_reason"]
        assert t["intervals"] and set(t["busy_s"]) <= {"g1_0", "g1_1", "courier_0", "courier_1", "arm_0", "arm_1"}
        # the guide and the cook are done by the expert-driven courier and arm, in physics
        guide = [r for r in t["tasks"] if r["name"] == "guide_party"]
        assert all(r["robot"].startswith("courier_") for r in guide)
    # the fraction is the trials' progress-triggered hand-offs over all their hand-offs, and some happen
    handoffs = sum(t["handoffs"] for t in d["trials"])
    assert handoffs > 0
    assert s["progress_handoff_fraction"] == pytest.approx(sum(t["handoffs_progress"] for t in d["trials"]) / handoffs)
    for png in ("gantt.png", "task_success.png"):
        im = Image.open(out / png)
        assert im.size[0] > 300 and im.size[1] > 150


def test_recording_holds_the_trial(cli_run) -> None:
    _, out = cli_run
    rep = Report.load(out / "report.json")
    for i in (0, 1):
        s = summarize(out / f"smoke-{i}.rrd")
        paths = {e.path for e in s.entities}
        assert s.timelines == ("sim_time",)
        assert {"/world/static/boxes", "/trial/outcome", "/scheduler/events", "/service/robots"} <= paths
        # G1 views at policy rate, DAIR decisions with their source, published progress
        g1s = {p.split("/")[2] for p in paths if p.startswith("/robots/g1_") and p.endswith("/camera/ego")}
        assert g1s, "no G1 camera views recorded"
        for g in g1s:
            assert {f"/robots/{g}/route", f"/robots/{g}/progress", f"/robots/{g}/camera/left_wrist"} <= paths
        # it opens on the trial's layout: the restaurant, every G1's views, progress, the scheduler's log
        assert {("3D", "restaurant"), ("TimeSeries", "progress"), ("TextLog", "scheduler log")} <= set(s.views)
        assert {("2D", f"{g} ego") for g in g1s} <= set(s.views)
        # each working robot's restaurant is logged under its own prefix
        assert any(p.startswith("/world/courier_") and "/dynamic/" in p for p in paths)
        lo, hi = s.time_range_s
        trial = next(t for t in rep.trials if t.index == i)
        assert lo == 0.0 and hi >= trial.makespan_s - 1.0
        assert s.events["scheduler"] and any(k.startswith("courier_") for k in s.events)


def test_same_seed_same_bytes_with_one_and_two_workers(cli_run, inproc_report) -> None:
    _, out = cli_run
    assert (out / "report.json").read_bytes() == inproc_report.read_bytes()


def test_existing_report_needs_resume_or_force(cli_run, capsys) -> None:
    _, out = cli_run
    before = (out / "report.json").read_bytes()
    assert main(["run", "smoke", "--trials", "2", "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr().err == (f"restaurant: error: {out / 'report.json'} exists: pass --resume to continue "
                                       "it or --force to start over\n")
    # --resume with every trial present runs nothing and leaves the same bytes
    assert main(["run", "smoke", "--trials", "2", "--out", str(out), "--resume", "--no-progress"]) == 0
    assert (out / "report.json").read_bytes() == before


def _tiny(tmp_path: Path, **changes) -> Path:
    """One party, guide + cook only (courier and arm experts): a cheap trial."""
    d = yaml.safe_load(scenario_path("smoke").read_text())
    d["name"] = "tiny"
    d["trial_time_budget_s"] = 120.0
    d["service"]["arrivals"]["parties"] = 1
    d["service"]["menu"][0]["nodes"] = d["service"]["menu"][0]["nodes"][:3]
    d.update(changes)
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_resume_runs_only_missing_trials(tmp_path) -> None:
    src = _tiny(tmp_path)
    report = tmp_path / "r.json"
    one = run_trials(src, trials=1, report_path=report)
    assert one.n == 1 and one.trials[0].tasks and one.trials[0].success
    seen = []
    two = run_trials(src, trials=2, report_path=report, resume=True, on_trial=lambda t, r: seen.append(t.index))
    assert seen == [1] and two.n == 2
    assert two.trials[0] == one.trials[0]
    fresh = tmp_path / "fresh.json"
    run_trials(src, trials=2, report_path=fresh)
    assert fresh.read_bytes() == report.read_bytes()


def test_corrupt_checkpoint_fails_before_any_trial(tmp_path, capsys) -> None:
    ck = tmp_path / "ck"
    ck.mkdir()
    (ck / "config.json").write_text("{}")
    (ck / "model.safetensors").write_bytes(b"not a safetensors file")
    src = _tiny(tmp_path, policies={"g1": str(ck / "model.safetensors"), "courier": "expert", "arm": "expert"},
                policy_latency_s={})
    out = tmp_path / "out"
    assert main(["run", str(src), "--trials", "1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("restaurant: error: policy ") and "cannot load checkpoint" in err and err.count("\n") == 1
    assert not out.exists() or not any(out.iterdir())


def test_bad_scenario_runs_nothing(tmp_path, capsys) -> None:
    src = _tiny(tmp_path, tick_s=0.07)
    out = tmp_path / "out"
    assert main(["run", str(src), "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr().err == ("restaurant: error: tick_s: must be a multiple of control_dt (0.05 s) in "
                                       "[0.05, 10] s, got 0.07\n")
    assert not out.exists()


def test_a_lost_robot_is_recorded_and_the_trial_ends(tmp_path) -> None:
    """A robot that stalls past stall_s is lost; the trial ends with the reason recorded, the run goes on."""
    d = yaml.safe_load(_tiny(tmp_path).read_text())
    d["service"]["faults"]["stall_s"] = 0.5  # the courier's guide progresses slower than this: lost
    d["service"]["faults"]["max_retries"] = 0
    p = tmp_path / "stall.yaml"
    p.write_text(yaml.safe_dump(d))
    rep = run_trials(p, trials=2, report_path=tmp_path / "r.json")
    assert rep.n == 2
    for t in rep.trials:
        assert not t.success and t.failure_stage == "guide_party"
        assert "lost" in t.failure_reason and "stall_s=0.5" in t.failure_reason


def test_rrd_path_and_episode_seed() -> None:
    assert rrd_path("a/run.rrd", 0, 1) == "a/run.rrd"
    assert rrd_path("a/run.rrd", 3, 5) == "a/run-3.rrd"
    assert rrd_path(None, 0, 1) is None
    assert episode_seed(1, "p0.cook#1") == episode_seed(1, "p0.cook#1") != episode_seed(1, "p0.cook#2")


def test_trials_on_a_local_ray_match_local_workers(tmp_path) -> None:
    pytest.importorskip("ray")
    src = _tiny(tmp_path)
    local = run_trials(src, trials=2, report_path=tmp_path / "local.json", workers=1)
    on_ray = run_trials(src, trials=2, report_path=tmp_path / "ray.json", use_ray=True)
    assert on_ray == local
    assert (tmp_path / "ray.json").read_bytes() == (tmp_path / "local.json").read_bytes()


@pytest.mark.parametrize("arg, message", [
    ("g1", "--policy: expected TYPE=NAME (e.g. g1=expert), got 'g1'"),
    ("g2=expert", "--policy g2=expert: unknown robot type 'g2' (expected one of arm, courier, g1)"),
    ("courier=dual_tower_default", "--policy courier: a courier robot runs the 'expert' policy only, got 'dual_tower_default'"),
    ("g1=dual_towr_default", "--policy g1: unknown policy 'dual_towr_default' (expected 'expert', "),
])
def test_bad_policy_override(tmp_path, capsys, arg, message) -> None:
    out = tmp_path / "out"
    assert main(["run", "smoke", "--policy", arg, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"restaurant: error: {message}") and err.count("\n") == 1
    assert not out.exists()


def test_policy_override_switches_every_robot_of_the_type() -> None:
    from restaurant.run import with_policies
    from restaurant.scenario import load_scenario

    sc = with_policies(load_scenario(scenario_path("smoke")), {"g1": "expert"})
    assert {(r.type, r.policy) for r in sc.robots} == {("g1", "expert"), ("courier", "expert"), ("arm", "expert")}


def test_lost_messages_are_survived_deterministically(tmp_path) -> None:
    """Seeded message loss on the bus: the scheduler resends, the trials end, the report repeats byte for byte."""
    src = _tiny(tmp_path, bus={"faults": {"drop": 0.3, "duplicate": 0.1, "delay": 0.1}})
    a = run_trials(src, trials=2, report_path=tmp_path / "a.json")
    run_trials(src, trials=2, report_path=tmp_path / "b.json")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert a.n == 2 and all(t.tasks for t in a.trials)
    clean = run_trials(_tiny(tmp_path), trials=2, report_path=tmp_path / "c.json")
    assert a != clean  # the faults did reach the scheduler


def test_report_names_the_policies_and_resume_refuses_another_fleet(tmp_path) -> None:
    from restaurant.report import ReportError

    src = _tiny(tmp_path)
    rep = run_trials(src, trials=1, report_path=tmp_path / "r.json")
    assert rep.policies["g1_0"] == "dual_tower_tcp" and rep.policies["arm_0"] == "expert"
    assert Report.load(tmp_path / "r.json").policies == rep.policies
    with pytest.raises(ReportError, match=r"its robots ran other policies \(g1_0: dual_tower_tcp vs expert"):
        run_trials(src, trials=2, report_path=tmp_path / "r.json", resume=True, policies={"g1": "expert"})


def test_policy_override_path_is_relative_to_the_working_directory(tmp_path, monkeypatch) -> None:
    from restaurant.run import with_policies
    from restaurant.scenario import load_scenario

    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "model.safetensors").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    sc = with_policies(load_scenario(scenario_path("smoke")), {"g1": "ck/model.safetensors"})
    assert {r.policy for r in sc.robots if r.type == "g1"} == {str(tmp_path / "ck" / "model.safetensors")}


def test_a_service_runs_on_the_second_floor_plan(tmp_path) -> None:
    """The smoke service on the north_kitchen plan (kitchen on the north wall, three tables elsewhere)
    with the expert fleet: every task is done at that plan's stations, and the trial is scored a success."""
    d = yaml.safe_load(scenario_path("smoke").read_text())
    d["layout"] = "north_kitchen"
    d["policies"] = {"g1": "expert", "courier": "expert", "arm": "expert"}
    d["policy_latency_s"] = {}
    p = tmp_path / "nk.yaml"
    p.write_text(yaml.safe_dump(d))
    rep = run_trials(p, trials=1, report_path=tmp_path / "r.json")
    trial = rep.trials[0]
    assert trial.success, trial.failure_reason
    assert {t.name for t in trial.tasks} >= {"guide_party", "cook_dumplings", "hand_to_courier", "deliver_dishes",
                                              "take_from_courier", "steamer_delivery_left"}
