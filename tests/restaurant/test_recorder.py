"""Rerun recorder: a tiny recording of the real restaurant model, read back with the SDK."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from restaurant.cli import main
from restaurant.inspect_rrd import InspectError, format_summary, summarize
from restaurant.recorder import (GeomSnapshot, Recorder, RecorderError, mat_to_quat_xyzw, recording_id, trial_blueprint,
                                 visible_geoms)
from restaurant.report import TrialResult
from scheduler.events import Event, EventKind
from worlds.layout import default_layout
from worlds.scene import build_restaurant


@pytest.fixture(scope="module")
def scene():
    spec, _ = build_restaurant(default_layout(), seed=0, n_guests=1)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_recording_id_is_deterministic() -> None:
    assert recording_id("smoke", 7) == recording_id("smoke", 7)
    assert len({recording_id("smoke", 7), recording_id("smoke", 8), recording_id("default", 7),
                recording_id("smoke", 7, trial=0)}) == 4


def test_mat_to_quat_matches_mujoco() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(64, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    mats = np.empty((64, 9))
    for i in range(64):
        mujoco.mju_quat2Mat(mats[i], q[i])
    got = mat_to_quat_xyzw(mats).astype(np.float64)
    want = q[:, [1, 2, 3, 0]]
    # q and -q are the same rotation.
    assert np.allclose(np.abs(np.sum(got * want, axis=1)), 1.0, atol=1e-5)


def test_snapshot_from_mujoco(scene) -> None:
    model, data = scene
    snap = GeomSnapshot.from_mujoco(model, data)
    ids = visible_geoms(model)
    assert snap.ids.tolist() == ids.tolist() and snap.xpos.shape == (len(ids), 3) and snap.xmat.shape == (len(ids), 9)
    assert np.array_equal(snap.xpos, data.geom_xpos[ids])


def _record(path, model, data, ticks: int = 10, dt: float = 0.05) -> None:
    with Recorder(path, recording_id("smoke", 7, 0), scene_period_s=0.1) as rec:
        for k in range(ticks):
            t = k * dt
            mujoco.mj_step(model, data)
            rec.log_scene(t, model, data)
            rec.log_progress(t, "g1_0", k / ticks)
            if k % 4 == 0:
                rec.log_images(t, "g1_0", {"ego": np.zeros((8, 8, 3), np.uint8)})
                rec.log_route(t, "g1_0", "left", "rule")
        rec.log_events([Event(0.0, EventKind.PARTY_ARRIVED, party=0, reason="size 2"),
                        Event(0.1, EventKind.DISPATCHED, "courier_0", "p0.guide"),
                        Event(0.3, EventKind.DONE, "courier_0", "p0.guide", reason="progress 0.97")])
        rec.log_task_state(0.3, "p0.guide", "done", "courier_0")
        rec.log_outcome(0.45, TrialResult(index=0, seed=7, success=True, makespan_s=0.45))


def test_round_trip(scene, tmp_path, capsys) -> None:
    model, data = scene
    path = tmp_path / "trial.rrd"
    _record(path, model, data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.rrd"]  # no .tmp left
    s = summarize(path)
    assert s.recording_id == recording_id("smoke", 7, 0)
    assert s.timelines == ("sim_time",)  # no wall-clock timeline
    assert s.time_range_s == pytest.approx((0.0, 0.45))
    paths = {e.path: e for e in s.entities}
    for ent in ("/world/static/boxes", "/world/dynamic/boxes", "/robots/g1_0/progress", "/robots/g1_0/route",
                "/robots/g1_0/camera/ego", "/robots/courier_0/events", "/scheduler/events", "/tasks/p0.guide",
                "/trial/outcome"):
        assert ent in paths, ent
    assert paths["/world/static/boxes"].static and not paths["/world/dynamic/boxes"].static
    assert paths["/robots/g1_0/progress"].rows == 10
    # scene throttled to 0.1 s: ticks 0, 2, 4, 6, 8, one batched call each (+ the static shapes)
    assert sum(1 for e in s.entities if e.path.startswith("/world/dynamic/")) >= 3
    assert s.events == {"courier_0": ((0.1, "dispatched p0.guide"), (0.3, "done p0.guide: progress 0.97")),
                        "scheduler": ((0.0, "party_arrived party 0: size 2"),)}
    text = format_summary(s)
    assert "sim_time: 0.000 s .. 0.450 s" in text
    assert main(["inspect", str(path)]) == 0
    assert "courier_0: 2" in capsys.readouterr().out


def test_abort_leaves_nothing(scene, tmp_path) -> None:
    model, data = scene
    path = tmp_path / "trial.rrd"
    with pytest.raises(RuntimeError):
        with Recorder(path, recording_id("smoke", 7)) as rec:
            rec.log_scene(0.0, model, data)
            raise RuntimeError("trial crashed")
    assert list(tmp_path.iterdir()) == []
    rec = Recorder(tmp_path / "x.rrd", "id")
    with pytest.raises(RecorderError, match="route source must be one of rule, model, held, got 'guess'"):
        rec.log_route(0.0, "g1_0", "left", "guess")
    rec.abort()
    assert list(tmp_path.iterdir()) == []


def test_inspect_corrupt_and_missing(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording at all")
    with pytest.raises(InspectError, match="cannot read"):
        summarize(bad)
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"restaurant: error: cannot read '{bad}': ") and err.count("\n") == 1
    assert main(["inspect", str(tmp_path / "none.rrd")]) == 2
    assert capsys.readouterr().err == f"restaurant: error: no recording at '{tmp_path / 'none.rrd'}'\n"


def test_inspect_truncated(scene, tmp_path, capsys) -> None:
    model, data = scene
    path = tmp_path / "trial.rrd"
    _record(path, model, data, ticks=4)
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert main(["inspect", str(cut)]) == 2
    assert capsys.readouterr().err.startswith(f"restaurant: error: cannot read '{cut}'")


def test_a_recording_opens_on_the_trials_layout(scene, tmp_path, capsys) -> None:
    model, data = scene
    path = tmp_path / "trial.rrd"
    with Recorder(path, recording_id("smoke", 7), blueprint=trial_blueprint(["g1_0", "g1_1"])) as rec:
        rec.log_scene(0.0, model, data)
    s = summarize(path)
    cams = {("2D", f"{g} {v}") for g in ("g1_0", "g1_1") for v in ("ego", "left_wrist", "right_wrist")}
    assert set(s.views) == cams | {("3D", "restaurant"), ("TimeSeries", "progress"), ("TextLog", "scheduler log")}
    assert "blueprint: 9 views (" in format_summary(s)
    # `restaurant view` runs this environment's viewer on the file
    assert main(["view", str(path), "--print-command"]) == 0
    cmd = capsys.readouterr().out.split()
    assert cmd[0].endswith("rerun") and cmd[-1] == str(path)


def test_view_refuses_what_is_not_a_recording(tmp_path, capsys) -> None:
    assert main(["view", str(tmp_path / "none.rrd")]) == 2
    assert capsys.readouterr().err == f"restaurant: error: no recording at '{tmp_path / 'none.rrd'}'\n"
    (tmp_path / "report.json").write_text("{}")
    assert main(["view", str(tmp_path / "report.json")]) == 2
    assert capsys.readouterr().err == f"restaurant: error: '{tmp_path / 'report.json'}' is not a Rerun recording (.rrd)\n"


def test_the_poured_tea_is_in_the_recording(scene, tmp_path) -> None:
    """A scene logged with the cups' tea (``RestaurantEnv.tea``) holds ``<prefix>/tea``: one disc per
    filled cup, as the renderers draw it (radius grows with the drops); empty cups log nothing until
    a cup has been drawn, and then clear it."""
    from rerun.chunk import RrdReader

    from worlds import liquid

    model, data = scene
    cup = next(model.body(b).id for b in range(model.nbody) if model.body(b).name.startswith("cup_"))
    path = tmp_path / "tea.rrd"
    with Recorder(path, recording_id("smoke", 7, 0), scene_period_s=0.1) as rec:
        for k in range(8):  # logged at ticks 0, 2, 4, 6 (0.1 s throttle): 0, 10, 20 drops, then emptied
            rec.log_scene(k * 0.05, model, data, prefix="world/g1_0", tea={cup: 5 * k} if k < 6 else {})
        rec.log_scene(0.0, model, data, prefix="world/courier_0", tea={})  # never poured: no tea entity
    reader = RrdReader(path)
    radii = []
    paths = set()
    for chunk in reader.stream(store=reader.recordings()[0]):
        paths.add(chunk.entity_path)
        if chunk.entity_path == "/world/g1_0/tea":
            col = chunk.to_record_batch().column("Cylinders3D:radii").to_pylist()
            radii += [list(r or []) for r in col]
    want = [r for _, _, r in liquid.tea_surfaces(data, {cup: 10})] + [r for _, _, r in liquid.tea_surfaces(data, {cup: 20})]
    assert [x for row in radii[:2] for x in row] == pytest.approx(want) and radii[2] == []  # drawn, then cleared
    assert len(radii) == 3 and "/world/courier_0/tea" not in paths
    assert want[0] < want[1] <= liquid.TEA_RADIUS
