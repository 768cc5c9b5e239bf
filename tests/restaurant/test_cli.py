"""The ``restaurant`` command line: every subcommand runs; errors are one line and exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from restaurant.cli import build_parser, main
from restaurant.scenario import scenario_path


def test_subcommands_listed() -> None:
    help_text = build_parser().format_help()
    for cmd in ("demo", "validate", "inspect", "report"):
        assert cmd in help_text


def test_demo_still_works(tmp_path, capsys) -> None:
    out = tmp_path / "overview.png"
    assert main(["demo", "--seconds", "0.1", "--width", "64", "--height", "48", "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["overview.png"]


def test_demo_bad_seconds(capsys) -> None:
    assert main(["demo", "--seconds", "0"]) == 2
    assert capsys.readouterr().err == "restaurant: error: --seconds must be > 0, got 0.0\n"


def test_validate_as_a_process() -> None:
    """The installed entry point path: ``python -m restaurant.cli`` exits with the code."""
    ok = subprocess.run([sys.executable, "-m", "restaurant.cli", "validate", str(scenario_path("smoke"))],
                        capture_output=True, text=True, timeout=60)
    assert (ok.returncode, ok.stdout, ok.stderr) == (0, "ok: smoke (6 robots, 1 menu items, 7 task types)\n", "")
    bad = subprocess.run([sys.executable, "-m", "restaurant.cli", "validate", "/nonexistent/s.yaml"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.startswith("restaurant: error: (file): cannot read '/nonexistent/s.yaml'")


def test_unknown_subcommand_exits_2(capsys) -> None:
    with pytest.raises(SystemExit) as ei:
        main(["fly"])
    assert ei.value.code == 2


def test_report_command(tmp_path, capsys) -> None:
    from restaurant.report import Report, TrialResult

    p = Report("smoke", 7, (TrialResult(index=0, seed=1, success=True, makespan_s=5.0),
                            TrialResult(index=1, seed=2, success=False, failure_stage="tea_pouring"))).write_json(tmp_path / "r.json")
    assert main(["report", str(p), "--plots", str(tmp_path / "plots")]) == 0
    out = capsys.readouterr().out
    assert "93/101 = 92.08%" in out and "1/2 = 50.00%" in out
    assert sorted(x.name for x in (tmp_path / "plots").iterdir()) == ["gantt.png", "task_success.png"]
    (tmp_path / "bad.json").write_text("[]")
    assert main(["report", str(tmp_path / "bad.json")]) == 2
    assert capsys.readouterr().err == f"restaurant: error: report '{tmp_path / 'bad.json'}' is not a version-1 trial report\n"


# -- every argument and output path is checked before the first trial (issue 14) --------------
def _bad_run_args(tmp_path, make: bool = True):
    if make:
        (tmp_path / "afile").write_text("x")
        (tmp_path / "stray.json").write_text("{}")
    out = str(tmp_path / "out")
    f = str(tmp_path / "afile")
    return [
        ("negative seed", ["--seed", "-5", "--out", out], "--seed must be a whole number in [0, 9223372036854775807], got -5"),
        ("no trials", ["--trials", "0", "--out", out], "--trials must be a whole number in [1, 10000], got 0"),
        ("too many trials", ["--trials", "10001", "--out", out], "--trials must be a whole number in [1, 10000], got 10001"),
        ("no workers", ["--workers", "0", "--out", out], "--workers must be a whole number in [1, 64], got 0"),
        ("worker timeout below the heartbeat", ["--worker-timeout", "1", "--out", out],
         "--worker-timeout must be a finite number of seconds above 2, got 1.0"),
        ("NaN trial timeout", ["--trial-timeout", "nan", "--out", out],
         "--trial-timeout must be a finite number of seconds above 0, got nan"),
        ("no attempts", ["--attempts", "0", "--out", out], "--attempts must be a whole number in [1, 10], got 0"),
        ("resume and force", ["--resume", "--force", "--out", out],
         "--resume and --force: pass one (continue the report, or start over)"),
        ("ray and workers", ["--ray", "--workers", "2", "--out", out],
         "--ray and --workers: Ray places the trials itself; pass one"),
        ("--out names a file", ["--out", f], f"--out {f!r}: exists and is not a folder"),
        ("--out under a file", ["--out", f + "/sub"], f"--out {f + '/sub'!r}: {f!r} is a file, not a folder"),
        ("--rrd names a folder", ["--rrd", str(tmp_path), "--out", out], f"--rrd {str(tmp_path)!r}: is a folder, expected a file name"),
        ("--rrd under a file", ["--rrd", f + "/x.rrd", "--out", out], f"--rrd {f + '/x.rrd'!r}: {f!r} is a file, not a folder"),
        ("policy names a stray file", ["--policy", "g1=stray.json", "--out", out],
         "--policy g1: 'stray.json' is not a checkpoint: name a checkpoint folder or its config.json or model.safetensors"),
    ]


BAD_RUN_LABELS = [c[0] for c in _bad_run_args(__import__("pathlib").Path("/nonexistent"), make=False)]


@pytest.mark.parametrize("label", BAD_RUN_LABELS)
def test_bad_run_arguments_run_nothing_write_nothing(label, tmp_path, capsys, monkeypatch) -> None:
    import os

    monkeypatch.chdir(tmp_path)
    _, args, message = next(c for c in _bad_run_args(tmp_path) if c[0] == label)
    before = sorted(os.listdir(tmp_path))
    policy = [] if any(a.startswith("g1=") for a in args) else ["--policy", "g1=expert"]
    assert main(["run", "smoke", *policy, "--no-progress", *args]) == 2
    cap = capsys.readouterr()
    assert (cap.out, cap.err) == ("", f"restaurant: error: {message}\n")
    assert sorted(os.listdir(tmp_path)) == before


def _two_trials(tmp_path):
    from restaurant.report import Report, TrialResult

    return Report("smoke", 7, (TrialResult(index=0, seed=1, success=True, makespan_s=5.0),
                               TrialResult(index=1, seed=2, success=False, failure_stage="tea_pouring"))
                  ).write_json(tmp_path / "r.json")


def test_report_checks_plots_and_trial_before_writing(tmp_path, capsys) -> None:
    p = _two_trials(tmp_path)
    plots = tmp_path / "plots"
    # a missing trial: nothing written (was: task_success.png, then a traceback)
    assert main(["report", str(p), "--plots", str(plots), "--trial", "5"]) == 2
    assert capsys.readouterr().err == "restaurant: error: no trial 5 in the report (have [0, 1])\n"
    assert not plots.exists()
    assert main(["report", str(p), "--trial", "1"]) == 2
    assert capsys.readouterr().err == "restaurant: error: --trial: needs --plots (it picks the trial of the Gantt chart)\n"
    # --plots naming a file (was: a traceback)
    assert main(["report", str(p), "--plots", str(p)]) == 2
    cap = capsys.readouterr()
    assert (cap.out, cap.err) == ("", f"restaurant: error: --plots {str(p)!r}: exists and is not a folder\n")
    assert main(["report", str(p), "--plots", str(plots), "--trial", "1"]) == 0
    assert sorted(x.name for x in plots.iterdir()) == ["gantt.png", "task_success.png"]


def test_report_with_a_nan_is_one_line(tmp_path, capsys) -> None:
    p = _two_trials(tmp_path)
    p.write_text(p.read_text().replace('"makespan_s": 5.0', '"makespan_s": NaN'))
    assert main(["report", str(p)]) == 2
    cap = capsys.readouterr()
    assert (cap.out, cap.err) == ("", f"restaurant: error: report {str(p)!r} is malformed (NaN is not a number JSON allows)\n")


def test_run_resume_with_workers_on_a_complete_report(tmp_path, capsys) -> None:
    """Nothing to run: no worker is started (was: Pool(0) traceback), the report is unchanged."""
    from restaurant.report import Report, TrialResult
    from restaurant.run import with_policies
    from restaurant.scenario import load_scenario

    sc = with_policies(load_scenario(scenario_path("smoke")), {"g1": "expert"})
    out = tmp_path / "out"
    rep = Report(sc.name, sc.seed, tuple(TrialResult(index=i, seed=sc.trial_seed(i), success=True, makespan_s=1.0)
                                         for i in range(2)), {r.id: r.policy for r in sc.robots})
    before = rep.write_json(out / "report.json").read_bytes()
    assert main(["run", "smoke", "--policy", "g1=expert", "--trials", "2", "--workers", "2", "--resume", "--out",
                 str(out), "--no-progress"]) == 0
    assert (out / "report.json").read_bytes() == before


def test_a_bus_that_cannot_open_fails_the_run_before_any_trial(tmp_path, capsys) -> None:
    """A Zenoh config that validates but cannot open (its port is taken): exit 2, nothing written."""
    import socket

    import yaml

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        (tmp_path / "zenoh.json5").write_text(
            '{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:%d"]}, scouting: {multicast: {enabled: false}}}' % port)
        d = yaml.safe_load(scenario_path("smoke").read_text())
        d["bus"] = {"zenoh_config": "zenoh.json5"}
        (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
        out = tmp_path / "out"
        assert main(["validate", str(tmp_path / "s.yaml")]) == 0
        assert main(["run", str(tmp_path / "s.yaml"), "--policy", "g1=expert", "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr().err == (
        "restaurant: error: bus: cannot open a Zenoh session (peer, listen=(), connect=()): Can not create a new TCP "
        f"listener bound to tcp/127.0.0.1:{port}: [127.0.0.1:{port}: Address already in use (os error 98).].\n")
    assert not out.exists()


@pytest.mark.parametrize("argv, says", [
    (["run", "default", "--trials", "1e30"], "argument --trials: invalid int value: '1e30' (see restaurant run --help)"),
    (["run", "--workers"], "argument --workers: expected one argument"),
    (["report"], "the following arguments are required"),
])
def test_usage_errors_are_one_line(argv, says, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("restaurant: error: ") and says in err and err.count("\n") == 1


def test_taoda_usage_errors_are_one_line(capsys) -> None:
    from restaurant.taoda_cli import main as taoda_main

    with pytest.raises(SystemExit) as exc:
        taoda_main(["eval", "--closed-loop", "--seeds", "x"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err == "taoda: error: argument --seeds: invalid int value: 'x' (see taoda eval --help)\n"


def test_taoda_closed_loop_flow_steps_are_checked_before_any_episode(tmp_path, capsys) -> None:
    """--flow-steps 0 is one line, exit 2, nothing written."""
    from restaurant.taoda_cli import main as taoda_main
    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT

    out = tmp_path / "cl"
    code = taoda_main(["eval", "--closed-loop", "--checkpoint", str(SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"),
                       "--tasks", "bottle_grasping", "--seeds", "1", "--flow-steps", "0", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--flow-steps must be >= 1, got 0" in err
    assert not out.exists()


def test_taoda_closed_loop_gripper_snap_is_checked_before_any_episode(tmp_path, capsys) -> None:
    """--gripper-close-below 1 (every command would close) is one line, exit 2, nothing written."""
    from restaurant.taoda_cli import main as taoda_main
    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT

    out = tmp_path / "cl"
    code = taoda_main(["eval", "--closed-loop", "--checkpoint", str(SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"),
                       "--tasks", "bottle_grasping", "--seeds", "1", "--gripper-close-below", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--gripper-close-below must be in [0, 1) (0: off), got 1.0" in err
    assert not out.exists()
    code = taoda_main(["eval", "--closed-loop", "--checkpoint", str(SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"),
                       "--tasks", "bottle_grasping", "--seeds", "1", "--close-hold", "-0.5", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--close-hold must be >= 0 [s] (0: off), got -0.5" in err
    assert not out.exists()


def test_taoda_closed_loop_blend_steps_are_checked_before_any_episode(tmp_path, capsys) -> None:
    """--blend-steps past the rows two chunks share (16 - 8 for the shipped checkpoint) is one line,
    exit 2, nothing written."""
    from restaurant.taoda_cli import main as taoda_main
    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT

    out = tmp_path / "cl"
    code = taoda_main(["eval", "--closed-loop", "--checkpoint", str(SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"),
                       "--tasks", "bottle_grasping", "--seeds", "1", "--blend-steps", "9", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--blend-steps must be in [0, 8] (the rows a chunk shares with the next" in err and "got 9" in err
    assert not out.exists()


def test_taoda_closed_loop_resume_keeps_a_cell_only_at_its_own_flow_steps(tmp_path) -> None:
    """--resume keeps a measured cell only where every setting matches, the flow steps included: a row written
    before rows recorded them ran 10 (``PRE_FIELD_FLOW_STEPS``), so it stands for --flow-steps 10 and not for the
    shipped checkpoint's own 4, which measures the cell anew."""
    import json

    from restaurant.taoda_cli import main as taoda_main
    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT

    ckpt = str(SHIPPED_CHECKPOINT.parent / "dual_tower_tcp")
    out = tmp_path / "cl"
    out.mkdir()
    old = {"checkpoint": ckpt, "config": "dual_tower_tcp", "task": "bottle_grasping", "condition": "nominal",
           "tau_done": 0.9, "latency_s": 0.0, "noise_scale": 1.0, "noise": "fresh", "progress_cap": True,
           "blend_steps": 0, "exec_steps": 8, "successes": 1, "episodes": 1, "rate": 1.0, "route_accuracy": 1.0,
           "reasons": {"success": 1}, "episodes_detail": [{"seed": 1000, "success": True, "reason": "success"}]}
    (out / "closed_loop.json").write_text(json.dumps([old]))
    args = ["eval", "--closed-loop", "--checkpoint", ckpt, "--tasks", "bottle_grasping", "--seeds", "1",
            "--resume", "--out", str(out)]
    assert taoda_main(args + ["--flow-steps", "10"]) == 0
    assert json.loads((out / "closed_loop.json").read_text()) == [old]  # kept, not rerun
    assert taoda_main(args) == 0
    [row] = json.loads((out / "closed_loop.json").read_text())
    assert row["flow_steps"] == 4 and row["episodes"] == 1 and row != old  # measured anew


@pytest.mark.parametrize("extra, says", [
    (["--relabel", "A", "--takeover", "B"], "--relabel and --takeover are two ways of recording"),
    (["--takeover", "A", "--dart-std", "0.03"], "they take no --dart-std or --init-noise"),
    (["--relabel", "nowhere"], "checkpoint nowhere has no config.json"),
])
def test_taoda_demos_of_a_policys_rollouts_refuse_bad_requests_writing_nothing(extra, says, tmp_path, capsys) -> None:
    from restaurant.taoda_cli import main as taoda_main

    out = tmp_path / "d"
    code = taoda_main(["demos", "--task", "bottle_grasping", "--episodes", "1", "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2 and says in err and err.count("\n") == 1 and not out.exists()
