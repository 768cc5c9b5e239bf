"""Trial report: Wilson interval, deterministic JSON, resume, plots, aggregates."""

from __future__ import annotations

import json

import pytest

from restaurant.report import (
    Interval,
    Report,
    ReportError,
    TaskRecord,
    TrialResult,
    busy_from_intervals,
    intervals_from_events,
    resume,
    wilson_interval,
)
from scheduler.events import Event, EventKind


@pytest.mark.parametrize("k,n,lo,hi", [
    (0, 10, 0.0, 0.277533),
    (10, 10, 0.722467, 1.0),
    (5, 10, 0.236593, 0.763407),
    (93, 101, 0.851429, 0.959319),  # the paper's 92.08 %
    (1, 1, 0.206549, 1.0),  # lo = 1 / (1 + z^2)
    (0, 0, 0.0, 1.0),
])
def test_wilson_known_values(k, n, lo, hi) -> None:
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=1e-6) and b == pytest.approx(hi, abs=1e-6)


def test_wilson_rejects_bad_counts() -> None:
    with pytest.raises(ValueError, match=r"successes must be in \[0, n\], got 3 of 2"):
        wilson_interval(3, 2)


def _trial(i: int, ok: bool) -> TrialResult:
    ivs = (Interval("g1_0", 1.0, 5.0, "tea_pouring"), Interval("courier_0", 0.0, 3.0, "guide_party"),
           Interval("courier_0", 2.0, 4.0, "deliver_dishes"))
    return TrialResult(
        index=i, seed=100 + i, success=ok, failure_stage="" if ok else "tea_pouring",
        failure_reason="" if ok else "cup tipped over",
        tasks=(TaskRecord("p0.guide", "guide_party", "courier_0", True),
               TaskRecord("p0.pour", "tea_pouring", "g1_0", ok, "" if ok else "cup tipped over")),
        makespan_s=10.0 + i, busy_s=busy_from_intervals(ivs), handoffs=4, handoffs_progress=3, intervals=ivs)


def _report(n: int = 5) -> Report:
    return Report("smoke", 7, tuple(_trial(i, i != 2) for i in range(n)))


def test_aggregates() -> None:
    r = _report()
    assert (r.n, r.successes, r.success_rate()) == (5, 4, 0.8)
    assert r.per_task() == {"guide_party": {"n": 5, "attempted": 5, "successes": 5, "rate": 1.0, "rate_attempted": 1.0},
                            "tea_pouring": {"n": 5, "attempted": 5, "successes": 4, "rate": 0.8, "rate_attempted": 0.8}}
    blocked = Report("s", 0, (TrialResult(index=0, seed=1, success=False, failure_stage="tea_pouring", tasks=(
        TaskRecord("p0.pour", "tea_pouring", "g1_0", False, "spill"),
        TaskRecord("p0.eat", "wipe_table", "", False, "dependency p0.pour failed"))),))
    assert blocked.per_task()["wipe_table"] == {"n": 1, "attempted": 0, "successes": 0, "rate": 0.0,
                                                "rate_attempted": None}
    assert r.failure_stages() == {"tea_pouring": 1}
    assert r.makespan()["mean"] == pytest.approx((10 + 11 + 13 + 14) / 4)
    assert r.utilisation() == {"courier_0": pytest.approx(4 * 5 / 60), "g1_0": pytest.approx(4 * 5 / 60)}
    assert r.progress_handoff_fraction() == 0.75
    assert busy_from_intervals(r.trials[0].intervals) == {"courier_0": 4.0, "g1_0": 4.0}


def test_json_byte_identical_and_round_trip(tmp_path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    _report().write_json(a)
    # The same results built in another order give the same bytes.
    Report("smoke", 7, tuple(reversed(_report().trials))).write_json(b)
    assert a.read_bytes() == b.read_bytes()
    back = Report.load(a)
    assert back.to_json() == a.read_text()
    d = json.loads(a.read_text())
    assert d["summary"]["paper"]["success_rate"] == pytest.approx(0.9208, abs=1e-4)
    assert list(tmp_path.iterdir()) == [a, b] or sorted(tmp_path.iterdir()) == sorted([a, b])  # no temp left


def test_resume(tmp_path) -> None:
    p = tmp_path / "report.json"
    assert resume(p, "smoke", 7).done_indices() == frozenset()
    _report(3).write_json(p)
    rep = resume(p, "smoke", 7)
    assert rep.done_indices() == {0, 1, 2}
    assert rep.with_trial(_trial(3, True)).done_indices() == {0, 1, 2, 3}
    with pytest.raises(ReportError) as ei:
        resume(p, "default", 7)
    assert str(ei.value) == (f"cannot resume '{p}': it is a report of scenario 'smoke' seed 7, "
                             f"this run is scenario 'default' seed 7")
    with pytest.raises(ReportError, match="seed 7, this run is scenario 'smoke' seed 8"):
        resume(p, "smoke", 8)
    p.write_text("{not json")
    with pytest.raises(ReportError, match="is not JSON"):
        resume(p, "smoke", 7)


def test_trial_result_contract() -> None:
    with pytest.raises(ValueError, match=r"handoffs_progress must be in \[0, handoffs\], got 5 of 4"):
        TrialResult(index=0, seed=0, success=True, handoffs=4, handoffs_progress=5)
    with pytest.raises(ValueError, match="duplicate trial indices"):
        Report("s", 0, (_trial(0, True), _trial(0, True)))


def test_plots_written(tmp_path) -> None:
    r = _report()
    for p in (r.plot_task_success(tmp_path / "tasks.png"), r.plot_gantt(tmp_path / "gantt.png", 2)):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 2000
    assert sorted(x.name for x in tmp_path.iterdir()) == ["gantt.png", "tasks.png"]


def test_summary_table_shows_paper() -> None:
    from rich.console import Console

    c = Console(width=120, record=True)
    c.print(_report().summary_table())
    text = c.export_text()
    assert "93/101 = 92.08%" in text and "4/5 = 80.00%" in text


def test_world_trials_report_their_separation_and_contacts(tmp_path) -> None:
    """One-world trials carry the smallest robot gap and the steps with robots touching; a staged report
    has neither (its JSON keeps its old keys), and the summary says them only for world trials."""
    import dataclasses

    from rich.console import Console

    staged = _report(3)
    assert staged.world_separation() is None
    assert "min_gap_m" not in staged.trials[0].to_dict() and "robot_contacts" not in staged.trials[0].to_dict()
    world = Report("one_world", 0, tuple(dataclasses.replace(t, min_gap_m=g, robot_contacts=c, guest_contacts=gc)
                                         for t, g, c, gc in zip(_report(3).trials, (0.31, 0.16, 0.2), (0, 0, 12),
                                                                (3, 0, 0))))
    assert world.world_separation() == {"min_gap_m": 0.16, "trial": 1, "trials": 3, "contacts": 12, "trials_touching": 1,
                                        "guest_contacts": 3, "trials_touching_guests": 1}
    world.write_json(tmp_path / "r.json")
    back = json.loads((tmp_path / "r.json").read_text())["trials"]
    assert back[2]["min_gap_m"] == 0.2 and back[2]["robot_contacts"] == 12 and back[0]["guest_contacts"] == 3
    assert TrialResult.from_dict(back[2]).robot_contacts == 12 and TrialResult.from_dict(back[0]).guest_contacts == 3
    c = Console(width=140, record=True)
    c.print(world.summary_table())
    text = c.export_text()
    assert "0.160 m (trial 1)" in text and "12 in 1 of 3 trials" in text and "3 in 1 of 3 trials" in text


def test_intervals_from_events() -> None:
    ev = [Event(0.0, EventKind.STARTED, "courier_0", "p0.guide"), Event(3.0, EventKind.DONE, "courier_0", "p0.guide"),
          Event(4.0, EventKind.STARTED, "g1_0", "p0.pour"), Event(6.0, EventKind.TIMED_OUT, "g1_0", "p0.pour"),
          Event(7.0, EventKind.STARTED, "g1_1", "p0.pour")]
    ivs = intervals_from_events(ev, {"p0.guide": "guide_party", "p0.pour": "tea_pouring"}, end_time=9.0)
    assert ivs == (Interval("courier_0", 0.0, 3.0, "guide_party"), Interval("g1_0", 4.0, 6.0, "tea_pouring"),
                   Interval("g1_1", 7.0, 9.0, "tea_pouring"))


def test_report_file_has_normal_permissions_and_no_temp_left(tmp_path) -> None:
    """0666 less the umask, like any file the user writes (mkstemp's 0600 was not), also on overwrite."""
    import os
    import stat

    old = os.umask(0o022)
    try:
        p = _report().write_json(tmp_path / "r.json")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
        os.umask(0o002)
        _report(2).write_json(p)
        assert stat.S_IMODE(p.stat().st_mode) == 0o664
    finally:
        os.umask(old)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.json"]
    assert Report.load(p).n == 2


@pytest.mark.parametrize("text,message", [
    ("NaN", "NaN is not a number JSON allows"),
    ("Infinity", "Infinity is not a number JSON allows"),
    ("1e999", "1e999 is not a finite number"),
])
def test_a_report_with_a_non_finite_number_is_refused(tmp_path, text, message) -> None:
    p = _report(1).write_json(tmp_path / "r.json")
    p.write_text(p.read_text().replace('"makespan_s": 10.0', f'"makespan_s": {text}'))
    with pytest.raises(ReportError) as ei:
        Report.load(p)
    assert str(ei.value) == f"report '{p}' is malformed ({message})"


def test_lost_trials_round_trip_count_as_failures_and_are_resumed(tmp_path) -> None:
    lost = TrialResult.lost_trial(1, 101, "lost: its worker process was killed by SIGKILL, on each of its 2 attempts")
    rep = Report("smoke", 7, (_trial(0, True), lost, _trial(2, False)))
    p = rep.write_json(tmp_path / "r.json")
    back = Report.load(p)
    assert back == rep and back.trials[1].lost
    assert (back.n, back.successes, back.lost_indices(), back.done_indices()) == (3, 1, (1,), frozenset({0, 2}))
    assert back.failure_stages() == {"(lost)": 1, "tea_pouring": 1}
    assert json.loads(p.read_text())["summary"]["lost"] == [1]
    assert resume(p, "smoke", 7).done_indices() == {0, 2}  # --resume runs the lost one again
    with pytest.raises(ValueError, match="trial 3: a lost trial is a failure with a reason"):
        TrialResult(index=3, seed=0, success=False, lost=True)


def test_a_report_written_before_lost_trials_existed_still_loads(tmp_path) -> None:
    p = _report(2).write_json(tmp_path / "r.json")
    d = json.loads(p.read_text())
    for t in d["trials"]:
        del t["lost"]
    del d["summary"]["lost"]
    p.write_text(json.dumps(d))
    assert Report.load(p) == _report(2)


def test_gantt_of_a_missing_trial_names_the_trials_there_are() -> None:
    with pytest.raises(ReportError) as ei:
        _report(2).gantt_trial(5)
    assert str(ei.value) == "no trial 5 in the report (have [0, 1])"
