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
