"""Rerun recorder of a full-service trial: the scene, the robots' views and signals, the
scheduler's decisions, on one ``sim_time`` timeline.

Written headless to a ``.rrd`` file. Everything is stamped with sim time only (the SDK's
wall-clock ``log_time`` and ``log_tick`` timelines are switched off), and the recording id is
derived from scenario name, seed and trial, so a recording says nothing about the host.

Cost matters (FACTS: one log call per body per tick costs more than the physics): the scene
is ONE batched call per primitive type per logged tick, static furniture is logged once as
static data, shapes and colours of moving geoms once as static components (only centres and
rotations change), and the per-tick signals are buffered and sent as columns.

A trial's file holds a blueprint (``trial_blueprint``: the restaurant in 3D, each G1's views,
progress plots, the scheduler's log), so the viewer opens on that layout (``restaurant view``);
the blueprint store is the SDK's and carries its creation time.

A file is written to ``<path>.tmp`` and renamed to ``<path>`` by :meth:`Recorder.close`; a
recording that was not closed (a crash, :meth:`Recorder.abort`) never appears under the
final name.

Entities:

- ``world/static/{boxes,cylinders,capsules,ellipsoids}``: furniture, walls, floor (static);
- ``world/dynamic/{...}``: everything that moves (robots, props, guests);
- ``robots/<id>/camera/<view>``: G1 policy views (``rr.Image``), at policy rate;
- ``robots/<id>/progress``: published task progress [0, 1] (``rr.Scalars``);
- ``robots/<id>/route``: DAIR routing decisions with their source (rule / model / held);
- ``robots/<id>/events``: scheduler events about the robot (``rr.TextLog``);
- ``scheduler/events``: events about no robot (arrivals, party activities);
- ``world/<robot>/dynamic/{...}``: in a trial, the moving geoms of the restaurant a robot works in;
- ``service/robots``: every robot's floor position and mode, each tick (labelled points);
- ``tasks/<task id>``: task state changes; ``trial/outcome``: the trial's result.
"""

from __future__ import annotations

import os
import uuid
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from restaurant.errors import RestaurantError

APPLICATION_ID = "taoda_restaurant"
TIMELINE = "sim_time"
VISIBLE_GROUPS = (0, 1, 2)  # MuJoCo's default visible geom groups; 3+ hold collision-only geoms
PLANE_HALF_EXTENT = 50.0  # an infinite plane (size 0) is drawn this big [m]
PLANE_HALF_THICKNESS = 0.001  # [m]
_NS = uuid.UUID("6f1d1c0e-5b4a-4f63-9d0b-7a3c2e1f0a11")  # namespace of recording ids (fixed)
ROUTE_SOURCES = ("rule", "model", "held")  # DAIR: stage-1 rule, stage-2 model, progress hold


def trial_blueprint(g1s: Iterable[str], views: Iterable[str] = ("ego", "left_wrist", "right_wrist")):
    """The layout a trial recording opens on: the restaurant in 3D above the published progress of
    every robot; beside them each G1's three policy views, one row per G1, above the scheduler's log."""
    import rerun.blueprint as rrb

    g1s, views = list(g1s), list(views)
    cameras = [rrb.Horizontal(*[rrb.Spatial2DView(origin=f"robots/{g}/camera/{v}", name=f"{g} {v}") for v in views],
                              name=f"{g} views") for g in g1s]
    log = rrb.TextLogView(origin="/", contents=["scheduler/**", "robots/*/events", "tasks/**", "trial/**"],
                          name="scheduler log")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="restaurant"),
                         rrb.TimeSeriesView(origin="robots", contents=["robots/*/progress"], name="progress"),
                         row_shares=[3, 1]),
            rrb.Vertical(*cameras, log, row_shares=[1] * len(cameras) + [max(1, len(cameras))]),
            column_shares=[3, 2]),
        collapse_panels=True)


class RecorderError(RestaurantError):
    """A recording that cannot be written; the message says why in one line."""


def recording_id(scenario: str, seed: int, trial: int | None = None) -> str:
    """Deterministic recording id (a UUID string) from scenario name, seed and trial."""
    key = f"{scenario}:{seed}" + ("" if trial is None else f":{trial}")
    return str(uuid.uuid5(_NS, key))


def visible_geoms(model: mujoco.MjModel, groups: tuple[int, ...] = VISIBLE_GROUPS) -> np.ndarray:
    """Ids of the geoms a viewer shows by default (visible groups, not fully transparent)."""
    keep = np.isin(model.geom_group, groups) & (model.geom_rgba[:, 3] > 0)
    return np.flatnonzero(keep).astype(np.int64)


def mat_to_quat_xyzw(mat: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 9) row-major (MuJoCo ``xmat``) to unit quaternions (N, 4) x, y, z, w.

    Vectorised Shepperd's method: picks per row the largest of w, x, y, z to divide by, so
    no branch is ill-conditioned.
    """
    m = np.asarray(mat, dtype=np.float64).reshape(-1, 3, 3)
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    # k == 0: w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-12)) * 2
    q0 = np.stack([(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s], axis=1)
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-12)) * 2
    q1 = np.stack([0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 1e-12)) * 2
    q2 = np.stack([(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 1e-12)) * 2
    q3 = np.stack([(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s], axis=1)
    for i, qi in enumerate((q0, q1, q2, q3)):
        q[k == i] = qi[k == i]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.astype(np.float32)


@dataclass(frozen=True)
class GeomSnapshot:
    """Shapes and world poses of a set of geoms at one instant (arrays, one row per geom)."""

    ids: np.ndarray  # (N,) geom ids
    types: np.ndarray  # (N,) mjtGeom values
    sizes: np.ndarray  # (N, 3) MuJoCo geom size parameters [m]
    xpos: np.ndarray  # (N, 3) world positions [m]
    xmat: np.ndarray  # (N, 9) world rotation matrices, row-major
    rgba: np.ndarray  # (N, 4) colours in [0, 1]

    @classmethod
    def from_mujoco(cls, model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray | None = None) -> GeomSnapshot:
        """Copy the geoms ``geom_ids`` (default: :func:`visible_geoms`) out of a compiled model
        and its data (poses as of the last ``mj_forward``/``mj_step``)."""
        ids = visible_geoms(model) if geom_ids is None else np.asarray(geom_ids, dtype=np.int64)
        return cls(ids=ids.copy(), types=model.geom_type[ids].copy(), sizes=model.geom_size[ids].copy(),
                   xpos=data.geom_xpos[ids].copy(), xmat=data.geom_xmat[ids].copy(), rgba=model.geom_rgba[ids].copy())

    def select(self, mask: np.ndarray) -> GeomSnapshot:
        return GeomSnapshot(self.ids[mask], self.types[mask], self.sizes[mask], self.xpos[mask], self.xmat[mask], self.rgba[mask])


_BOX, _PLANE = int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_PLANE)
_CYL, _CAP = int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_SPH, _ELL = int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
PRIMITIVES = ("boxes", "cylinders", "capsules", "ellipsoids")  # meshes, heightfields, SDFs: not drawn


def _group(types: np.ndarray) -> dict[str, np.ndarray]:
    return {"boxes": np.isin(types, (_BOX, _PLANE)), "cylinders": types == _CYL, "capsules": types == _CAP,
            "ellipsoids": np.isin(types, (_SPH, _ELL))}


def _shape(kind: str, s: GeomSnapshot) -> dict[str, np.ndarray]:
    """Shape components (constant over a trial) of one primitive group."""
    colors = np.clip(np.round(s.rgba * 255), 0, 255).astype(np.uint8)
    if kind == "boxes":
        half = s.sizes.copy()
        plane = s.types == _PLANE
        half[plane, :2] = np.where(half[plane, :2] > 0, half[plane, :2], PLANE_HALF_EXTENT)
        half[plane, 2] = PLANE_HALF_THICKNESS
        return {"half_sizes": half.astype(np.float32), "colors": colors}
    if kind in ("cylinders", "capsules"):
        return {"radii": s.sizes[:, 0].astype(np.float32), "lengths": (2 * s.sizes[:, 1]).astype(np.float32), "colors": colors}
    half = np.where(s.types[:, None] == _SPH, s.sizes[:, :1], s.sizes)
    return {"half_sizes": half.astype(np.float32), "colors": colors}


def _pose(kind: str, s: GeomSnapshot) -> dict[str, np.ndarray]:
    """Pose components (per tick) of one primitive group."""
    quats = mat_to_quat_xyzw(s.xmat)
    if kind == "capsules":
        # Rerun's capsule runs from its origin along +z; MuJoCo's is centred on the geom frame.
        axis = s.xmat.reshape(-1, 3, 3)[:, :, 2]
        return {"translations": (s.xpos - axis * s.sizes[:, 1:2]).astype(np.float32), "quaternions": quats}
    return {"centers": s.xpos.astype(np.float32), "quaternions": quats}


def _archetype(kind: str):
    import rerun as rr

    return {"boxes": rr.Boxes3D, "cylinders": rr.Cylinders3D, "capsules": rr.Capsules3D, "ellipsoids": rr.Ellipsoids3D}[kind]


@dataclass
class _Scene:
    """One logged copy of the restaurant: its moving geoms, split by primitive, and last log time."""

    ids: np.ndarray
    split: dict[str, np.ndarray]
    last: float = -np.inf


class Recorder:
    """Writes one trial's recording; use as a context manager or call :meth:`close`.

    Args:
        path: final ``.rrd`` path; written as ``path + ".tmp"`` until closed.
        recording_id: see :func:`recording_id`.
        scene_period_s: log the scene at most this often [s sim]; 0 = every call.
        flush_rows: send buffered columns once this many rows are pending.
        blueprint: the viewer layout stored in the file (``trial_blueprint``); None = the viewer's guess.
    """

    def __init__(self, path: str | Path, recording_id: str, *, application_id: str = APPLICATION_ID,
                 scene_period_s: float = 0.1, flush_rows: int = 20_000, blueprint: Any = None) -> None:
        import rerun as rr

        if scene_period_s < 0:
            raise RecorderError(f"scene_period_s must be >= 0, got {scene_period_s}")
        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.name + ".tmp")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.scene_period_s = float(scene_period_s)
        self.flush_rows = int(flush_rows)
        # send_properties=False: the default properties carry the wall-clock start time.
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.rec.save(str(self.tmp), default_blueprint=blueprint)
        self._rr = rr
        self._scenes: dict[str, _Scene] = {}  # prefix -> its moving geoms and last log time
        self._tea_shown: set[str] = set()  # prefixes whose last tea log drew a cup (an emptying clears them)
        self._static_logged = False
        self._scalars: dict[str, tuple[list[float], list[float]]] = defaultdict(lambda: ([], []))
        self._texts: dict[str, tuple[list[float], list[str], list[str]]] = defaultdict(lambda: ([], [], []))
        self._pending = 0
        self._closed = False

    # -- scene ----------------------------------------------------------------------
    def log_scene(self, t: float, model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray | None = None,
                  prefix: str = "world", tea: Mapping[int, int] | None = None) -> bool:
        """Log geom poses at sim time ``t`` [s] (throttled to ``scene_period_s`` per prefix).

        The first call logs the geoms welded to the world once, as static data (under
        ``world/static``, whatever the prefix: the furniture is the same in every copy of the
        restaurant), and the shapes of the moving ones under ``<prefix>/dynamic``. A trial logs
        each working robot's restaurant under its own prefix (``world/<robot>``). Returns
        whether this call logged. ``tea`` (``RestaurantEnv.tea``): the cups' poured tea, drawn as the
        renderers draw it (``<prefix>/tea``, one disc per filled cup).
        """
        sc = self._scenes.get(prefix)
        if sc is not None and t < sc.last + self.scene_period_s - 1e-9:
            return False
        if sc is None:
            snap = GeomSnapshot.from_mujoco(model, data, geom_ids)
            fixed = model.body_weldid[model.geom_bodyid[snap.ids]] == 0
            if not self._static_logged:
                self._log_groups("world/static", snap.select(fixed), static=True, with_pose=True)
                self._static_logged = True
            moving = snap.select(~fixed)
            sc = self._scenes[prefix] = _Scene(moving.ids, _group(moving.types))
            self._log_groups(f"{prefix}/dynamic", moving, static=True, with_pose=False)
        else:
            moving = GeomSnapshot.from_mujoco(model, data, sc.ids)
        self.log_snapshot(t, moving, prefix)
        if tea is not None:
            self._log_tea(prefix, data, tea)
        sc.last = t
        return True

    def _log_tea(self, prefix: str, data: mujoco.MjData, tea: Mapping[int, int]) -> None:
        import rerun as rr

        from worlds import liquid

        surfaces = liquid.tea_surfaces(data, tea)
        if not surfaces and prefix not in self._tea_shown:
            return  # nothing poured, nothing to clear (most episodes: no entity at all)
        self._tea_shown.discard(prefix)
        if surfaces:
            self._tea_shown.add(prefix)
        mats = np.array([m.reshape(9) for _, m, _ in surfaces]).reshape(-1, 9)
        self.rec.log(f"{prefix}/tea", rr.Cylinders3D(
            centers=np.array([p for p, _, _ in surfaces], np.float32).reshape(-1, 3),
            quaternions=mat_to_quat_xyzw(mats), radii=np.array([r for _, _, r in surfaces], np.float32),
            lengths=np.full(len(surfaces), liquid.TEA_THICKNESS, np.float32),
            colors=np.tile(np.round(liquid.TEA_RGBA * 255).astype(np.uint8), (len(surfaces), 1))))

    def log_snapshot(self, t: float, moving: GeomSnapshot, prefix: str = "world") -> None:
        """Log the poses of the moving geoms (the order of :meth:`log_scene`'s first call for ``prefix``)."""
        sc = self._scenes.get(prefix)
        assert sc is not None, "log_scene must run first: it logs the shapes"
        self._set_time(t)
        for kind, mask in sc.split.items():
            if mask.any():
                self.rec.log(f"{prefix}/dynamic/{kind}", _archetype(kind).from_fields(**_pose(kind, moving.select(mask))))

    def _log_groups(self, base: str, snap: GeomSnapshot, *, static: bool, with_pose: bool) -> None:
        for kind, mask in _group(snap.types).items():
            if not mask.any():
                continue
            part = snap.select(mask)
            fields = _shape(kind, part) | (_pose(kind, part) if with_pose else {})
            self.rec.log(f"{base}/{kind}", _archetype(kind).from_fields(**fields), static=static)

    # -- robots ---------------------------------------------------------------------
    def log_images(self, t: float, robot: str, images: Mapping[str, np.ndarray]) -> None:
        """G1 policy views at sim time ``t`` [s]: view name -> (H, W, 3) uint8 RGB."""
        self._set_time(t)
        for view, img in images.items():
            self.rec.log(f"robots/{robot}/camera/{view}", self._rr.Image(np.asarray(img)))

    def log_progress(self, t: float, robot: str, progress: float) -> None:
        """Published task progress of ``robot`` [0, 1] at sim time ``t`` [s] (buffered)."""
        ts, vs = self._scalars[f"robots/{robot}/progress"]
        ts.append(float(t))
        vs.append(float(progress))
        self._bump()

    def log_fleet(self, t: float, positions: Mapping[str, tuple[float, float]], modes: Mapping[str, str]) -> None:
        """Where every robot is on the floor plan and what it does (``service/robots``: labelled points)."""
        self._set_time(t)
        ids = sorted(positions)
        xyz = np.array([[positions[r][0], positions[r][1], 0.05] for r in ids], np.float32).reshape(-1, 3)
        self.rec.log("service/robots", self._rr.Points3D(xyz, radii=0.15, labels=[f"{r} ({modes.get(r, '?')})" for r in ids]))

    def log_scalar(self, t: float, entity: str, value: float) -> None:
        """Any other per-tick scalar (buffered), e.g. ``robots/g1_0/speed``."""
        ts, vs = self._scalars[entity]
        ts.append(float(t))
        vs.append(float(value))
        self._bump()

    def log_route(self, t: float, robot: str, route: str, source: str, progress: float | None = None) -> None:
        """A DAIR routing decision: ``route`` (left / right / dual), ``source`` rule / model / held."""
        if source not in ROUTE_SOURCES:
            raise RecorderError(f"route source must be one of {', '.join(ROUTE_SOURCES)}, got {source!r}")
        extra = "" if progress is None else f" (progress {progress:.2f})"
        self._text(f"robots/{robot}/route", t, f"route {route} from {source}{extra}", "INFO")

    # -- scheduler, tasks, outcome --------------------------------------------------
    def log_events(self, events: Iterable[Any]) -> int:
        """Scheduler decisions (``scheduler.events.Event``) as text logs per robot entity.

        Returns the number logged.
        """
        n = 0
        for e in events:
            kind = getattr(e.kind, "value", str(e.kind))
            entity = f"robots/{e.robot}/events" if e.robot else "scheduler/events"
            words = [kind]
            if e.task:
                words.append(e.task)
            if getattr(e, "party", -1) >= 0 and not e.task:
                words.append(f"party {e.party}")
            text = " ".join(words) + (f": {e.reason}" if e.reason else "")
            level = "WARN" if kind in ("failed", "timed_out", "robot_lost", "claim_rejected", "requeued") else "INFO"
            self._text(entity, e.time, text, level)
            n += 1
        return n

    def log_task_state(self, t: float, task: str, state: str, robot: str = "") -> None:
        """A task's state change (created / running / done / failed ...) at sim time ``t``."""
        self._text(f"tasks/{task}", t, state + (f" ({robot})" if robot else ""), "INFO")

    def log_outcome(self, t: float, trial: Any) -> None:
        """The trial's result (a ``restaurant.report.TrialResult``) at sim time ``t`` [s]."""
        if trial.success:
            text, level = f"trial {trial.index} succeeded; makespan {trial.makespan_s:.1f} s", "INFO"
        else:
            text, level = f"trial {trial.index} failed at {trial.failure_stage or '?'}: {trial.failure_reason}", "ERROR"
        self._text("trial/outcome", t, text, level)
        self.log_scalar(t, "trial/success", 1.0 if trial.success else 0.0)

    # -- plumbing -------------------------------------------------------------------
    def _set_time(self, t: float) -> None:
        self.rec.set_time(TIMELINE, duration=float(t))

    def _text(self, entity: str, t: float, text: str, level: str) -> None:
        ts, texts, levels = self._texts[entity]
        ts.append(float(t))
        texts.append(text)
        levels.append(level)
        self._bump()

    def _bump(self) -> None:
        self._pending += 1
        if self._pending >= self.flush_rows:
            self.flush_columns()

    def flush_columns(self) -> None:
        """Send every buffered scalar and text row as columns (one call per entity)."""
        rr = self._rr
        for entity, (ts, vs) in self._scalars.items():
            if ts:
                self.rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(ts))],
                                      columns=rr.Scalars.columns(scalars=np.asarray(vs)))
        for entity, (ts, texts, levels) in self._texts.items():
            if ts:
                self.rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(ts))],
                                      columns=rr.TextLog.columns(text=texts, level=levels))
        self._scalars.clear()
        self._texts.clear()
        self._pending = 0

    def close(self) -> Path:
        """Send what is buffered, finish the file and move it to its final name."""
        if self._closed:
            return self.path
        try:
            self.flush_columns()
            self.rec.flush()
        finally:
            self.rec.disconnect()  # writes the footer and closes the file
            self._closed = True
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Stop without publishing: the partial file is removed, the final name untouched."""
        if not self._closed:
            self.rec.disconnect()
            self._closed = True
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, *_: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
