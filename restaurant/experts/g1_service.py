"""Scripted experts of the G1 service tasks: clearing, courier hand-offs, wiping, restocking.

Every expert builds its initial state in ``setup`` (the G1 at its work pose with the arms near
home, the task objects at randomised poses, other props on the same surface moved out of the
work area) and from then on acts only through the G1's actuators: arm scripts of
:mod:`agents.g1.skills` (side grasps, IK per segment) and base motion: for ``restock_cups`` a
path planned on the courier's occupancy grid and followed by :class:`agents.g1.controller.BasePathFollower`;
the courier hand-offs and ``desktop_organization`` run as stages of
:class:`restaurant.experts.g1_common.StagedG1Expert` (arm scripts and planned drives in turn).

Variety, as teleoperation gives it: object poses, segment timing (``PickPlaceTiming.scaled``),
small waypoint offsets, the initial arm posture and the base's exact work pose are drawn from
the episode's generator.
"""

from __future__ import annotations

import itertools
import math
from typing import Iterator

import numpy as np

from agents.errors import PlanningError
from agents.courier import constants as courier_consts
from agents.courier.controller import GridConfig, build_occupancy_grid, plan_path
from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from agents.g1.controller import LEVEL, ArmIK, BasePathFollower, world_to_base
from agents.g1.skills import (ArmScript, PickPlaceTiming, Segment, open_command, pick_place_segments,
                              side_grasp_rotation)
from restaurant.experts.base import Expert, part_rolling_props
from restaurant.experts.g1_common import (ArmStage, DriveStage, StagedG1Expert, at_work_pose, clear_work_area,
                                          g1_grid, in_hand, jaw_holds, jitter_pose, lateral_sign, place_prop,
                                          prop_work_pose, reach_problem, start_g1, work_to_world)
from restaurant.tasks import library as task_library
from restaurant.tasks.base import prop_pose, upright
from worlds import constants as world_consts
from worlds import props
from worlds.geometry import wrap_angle, yaw_matrix, yaw_quat

_IKS: dict[str, ArmIK] = {}

# Grasp heights of the TCP above a prop's bottom [m] (side grasp, fingers horizontal).
GRASP_Z = {world_consts.CUP: 0.045, world_consts.FRUIT: props.FRUIT_SPEC.radius, world_consts.BOTTLE: 0.08,
           world_consts.STEAMER: 0.026}
ARM_NOISE = 0.04  # initial arm joints drawn within this of home [rad]
POSE_NOISE = (0.015, 0.03)  # work pose drawn within (xy [m], yaw [rad]) of the nominal one
COUNTER_STAND_OFF = 0.42  # base centre from a counter's edge when working at it [m] (chassis half 0.32)


def _iks() -> dict[str, ArmIK]:
    if not _IKS:
        _IKS.update({side: ArmIK(side) for side in g1_consts.SIDES})
    return _IKS


def _lateral(yaw: float, side: str) -> np.ndarray:
    """Unit vector to the robot's ``side`` (left = +90 deg from its heading)."""
    a = yaw + (math.pi / 2 if side == "left" else -math.pi / 2)
    return np.array([math.cos(a), math.sin(a)])


def _fwd(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw), math.sin(yaw)])


class _G1Expert(Expert):
    """Shared setup helpers and a generator-driven ``act`` for the G1 service experts.

    ``run`` goes through ``PARTS`` parts (an arm script, a base drive); each sets ``self._part`` to
    what it runs (anything with a ``progress`` in [0, 1]) and counts itself done, which is how the
    expert measures its own progress.
    """

    PARTS = 1

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.iks = _iks()
        self._gen: Iterator[np.ndarray] | None = None
        self._finished = False
        self._last: np.ndarray | None = None
        self._parts_done = 0
        self._part = None
        self.m, self.d, self.view = self.env.model, self.env.data, self.env.view

    @property
    def progress(self) -> float:
        """Parts finished plus the running part's own share, over ``PARTS``, in [0, 1]."""
        if self._finished:
            return 1.0
        running = 0.0 if self._part is None else min(max(float(self._part.progress), 0.0), 1.0)
        return min(1.0, (self._parts_done + running) / self.PARTS)

    def _part_done(self) -> None:
        self._parts_done += 1
        self._part = None

    # --- setup helpers ------------------------------------------------------------------
    def place_robot(self, pose) -> np.ndarray:
        """Puts this G1 at ``pose`` (x, y, yaw) plus noise, arms near home; returns the pose used."""
        nxy, nyaw = POSE_NOISE
        pose = np.asarray(pose, float) + np.r_[self.rng.uniform(-nxy, nxy, 2), self.rng.uniform(-nyaw, nyaw)]
        part_rolling_props(self.env)
        self.robot.home(self.m, self.d, tuple(pose))
        for side in g1_consts.SIDES:
            arm = self.robot.arms[side]
            q = np.array(g1_consts.ARM_HOME) + self.rng.uniform(-ARM_NOISE, ARM_NOISE, g1_consts.ARM_DOF)
            self.d.qpos[arm.qpos] = q
            self.d.ctrl[arm.ctrl] = q
        return pose

    def move_other_g1s(self, spot) -> None:
        """Parks every other G1 at ``spot`` (x, y, yaw) so that it stands clear of the work."""
        for rid, r in self.env.robots.items():
            if rid != self.robot_id and isinstance(r, g1_model.G1Robot):
                r.home(self.m, self.d, tuple(spot))

    def put(self, name: str, xy, z: float, yaw: float = 0.0) -> None:
        """Places prop ``name`` (and a steamer's lid on it) at rest, bottom at height ``z`` [m]."""
        h = self.view.props[name]
        self.d.qpos[h.qpos:h.qpos + 7] = [xy[0], xy[1], z + 0.0005, *yaw_quat(yaw)]
        self.d.qvel[h.dof:h.dof + 6] = 0.0
        lid = f"{name}/{world_consts.STEAMER_LID_SUFFIX}"
        if lid in self.view.props:
            self.put(lid, xy, z + props.STEAMER_SPEC.height + 0.0005, yaw)

    def scatter(self, names: list[str], lo, hi, z: float, taken: list[tuple[float, float, float]]) -> None:
        """Puts ``names`` at random non-overlapping spots in the box ``lo``..``hi`` (x, y) [m] at height ``z``."""
        for n in names:
            r = props.SPECS[self.view.props[n].kind].radius
            for _ in range(400):
                x, y = self.rng.uniform(lo[0] + r, hi[0] - r), self.rng.uniform(lo[1] + r, hi[1] - r)
                if all(math.hypot(x - a, y - b) > r + c + 0.02 for a, b, c in taken):
                    break
            taken.append((x, y, r))
            yaw = (self.rng.uniform(-0.2, 0.2) if self.view.props[n].kind in (world_consts.BIN, world_consts.TRAY)
                   else self.rng.uniform(-3, 3))
            self.put(n, (x, y), z, yaw)

    def timing(self) -> PickPlaceTiming:
        return PickPlaceTiming().scaled(self.rng, 0.2)

    def grasp_point(self, name: str, surface_z: float, dz: float = 0.0) -> np.ndarray:
        h = self.view.props[name]
        p = self.d.qpos[h.qpos:h.qpos + 3]
        return np.array([p[0], p[1], surface_z + GRASP_Z[h.kind] + dz])

    def jitter(self, scale: float = 0.004) -> np.ndarray:
        return np.r_[self.rng.uniform(-scale, scale, 2), 0.0]

    # --- acting -------------------------------------------------------------------------
    def run(self) -> Iterator[np.ndarray]:  # pragma: no cover - every expert overrides it
        raise NotImplementedError

    def act(self) -> np.ndarray:
        if self._gen is None:
            self._gen = self.run()
        if not self._finished:
            try:
                self._last = next(self._gen)
            except StopIteration:
                self._finished = True
        if self._last is None:
            self._last = self.robot.hold_action(self.d)
        return self._last

    @property
    def done(self) -> bool:
        return self._finished

    def script(self, scripts: dict[str, list[Segment]], base: Iterator[np.ndarray] | None = None
               ) -> Iterator[np.ndarray]:
        """Runs arm scripts to their end (the base follows ``base`` targets while they last)."""
        s = ArmScript(self.robot, scripts, self.env.config.control_dt, self.iks)
        self._part = s
        while not s.done:
            a = s.step(self.d)
            if s.failure:
                self.failure = s.failure
                return
            if base is not None:
                b = next(base, None)
                if b is not None:
                    a[g1_model.ACTION_BASE] = b
            yield a
        self._part_done()

    def joint_track(self, side: str, points: np.ndarray, rot: np.ndarray, q0: np.ndarray,
                    speed: float) -> tuple[list[Segment], np.ndarray]:
        """One-tick joint segments that move the TCP along the polyline ``points`` (N, 3) world [m].

        IK is solved at points spaced ``speed * dt`` apart, each warm-started from the last, so the
        TCP follows the straight lines (a joint-space blend between far keyframes would not).
        """
        dt = self.env.config.control_dt
        base = self.robot.base_pose(self.d)
        segs, q = [], np.asarray(q0, float)
        for a, b in zip(points[:-1], points[1:]):
            n = max(1, int(math.ceil(np.linalg.norm(b - a) / (speed * dt))))
            for u in np.linspace(1.0 / n, 1.0, n):
                p, r = world_to_base(base, a + u * (b - a), rot)
                sol = self.iks[side].solve(p, LEVEL if r is None else r, q)
                if not sol.converged:
                    self.failure = f"{side}: IK failed on the track at {np.round(a + u * (b - a), 3).tolist()}"
                    return segs, q
                q = sol.q
                segs.append(Segment(dt, q=tuple(q), label="track"))
        return segs, q


# === wipe_table ===================================================================================
def pitched_rotation(direction_xy: np.ndarray, pitch: float) -> np.ndarray:
    """TCP rotation approaching along ``direction_xy`` tilted down by ``pitch`` [rad], fingers closing horizontally."""
    d = np.array([direction_xy[0], direction_xy[1], 0.0])
    d /= np.linalg.norm(d)
    z = math.cos(pitch) * d + math.sin(pitch) * np.array([0.0, 0.0, -1.0])
    y = np.array([-d[1], d[0], 0.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


class WipeTableExpert(_G1Expert):
    """Sweeps the closed gripper in lateral strokes over its half of the table's service-end strip.

    The gripper is pitched down ~40 deg so that its palm clears the top while the fingertips skim
    it at ~1.5 cm; strokes are spaced under the swept width (2 x WIPE_RADIUS), run back and
    forth (boustrophedon) from the far edge of the strip toward the robot. The task's counter
    (:class:`restaurant.tasks.library.WipeCounter`) fills ``TaskState.wiped_fraction`` from the TCP track.
    """

    def setup(self) -> None:
        p, t = self.params, self.view.layout.tables[self.params["table"]]
        self.side = p["side"]
        self.pose = self.place_robot(t.service_pose())
        # Everything on the table goes to its far (guest) half, clear of the strip and the arm.
        items = [n for n, h in self.view.props.items()
                 if h.surface == world_consts.table_body(p["table"]) and "/" not in n]
        self.scatter(items, (t.x - t.half_x + 0.04, t.y - t.half_y + 0.04), (t.x + 0.05, t.y + t.half_y - 0.04),
                     t.height, [])
        self.top = t.height

    def bind(self) -> str | None:
        """At the table's service end, its arm's half of the strip free of every prop (the last task's
        steamer, a cup a guest left): it wipes from where it stands."""
        p, t = self.params, self.view.layout.tables[self.params["table"]]
        self.side = p["side"]
        table = world_consts.table_body(p["table"])
        if not at_work_pose(self.robot, self.d, np.asarray(t.service_pose())):
            return f"{self.robot_id} is not at {table}'s service end"
        lo, hi = task_library.wipe_area(self.view, p)
        on_strip = []
        for n, h in self.view.props.items():
            if "/" in n or not task_library.on_surface(self.d, self.view, n, table):
                continue
            xy, r = prop_pose(self.d, self.view, n)[0][:2], props.SPECS[h.kind].radius
            if np.all(xy > lo - r) and np.all(xy < hi + r):
                on_strip.append(n)
        if on_strip:
            return f"{table}'s {self.side} wipe strip holds {', '.join(sorted(on_strip))}"
        self.pose, self.top = self.robot.base_pose(self.d), t.height
        return None

    def run(self) -> Iterator[np.ndarray]:
        lo, hi = task_library.wipe_area(self.view, self.params)
        rot = pitched_rotation(_fwd(self.pose[2]), float(self.rng.uniform(0.6, 0.8)))
        h = self.top + float(self.rng.uniform(0.012, 0.018))
        # The strokes keep half the swept radius inside the strip's far edge and its outer side, where the guests'
        # things may stand beside it, and run to its near edge (the table's edge at the service end) and its inner
        # side (the table's centre line) without inset: there the hand falls short of its track most (reaching
        # toward the robot and across toward its midline). one_world_service trial 72: a G1 bound 3 cm off the
        # service pose wiped 0.891 of the strip with the inset on every edge, the cells along those two edges missed.
        inset = task_library.WIPE_RADIUS * 0.5
        n_strokes = int(math.ceil((hi[0] - lo[0] - inset) / (1.6 * task_library.WIPE_RADIUS))) + 1
        xs = np.linspace(lo[0] + inset, hi[0], n_strokes)  # the service end is +x: from the strip's far (low x) edge
        inner_lo = self.side == "right"  # the right half lies at +y of the centre line (wipe_area)
        y0, y1 = (lo[1], hi[1] - inset) if inner_lo else (lo[1] + inset, hi[1])
        pts = []
        for k, x in enumerate(xs):
            ya, yb = (y0, y1) if k % 2 == 0 else (y1, y0)
            pts += [(x + self.rng.uniform(-0.004, 0.004), ya, h), (x + self.rng.uniform(-0.004, 0.004), yb, h)]
        pts = np.array(pts)
        above = pts[0] + [0.0, 0.0, 0.08]
        timing = self.timing()
        q_home = self.robot.arm_qpos(self.d, self.side)
        track, q_end = self.joint_track(self.side, pts, rot, self._ik_at(above, rot, q_home), float(self.rng.uniform(0.3, 0.4)))
        if self.failure:
            return
        segs = [Segment(timing.reach, pos=tuple(above), rot=rot, gripper=0.0, label="reach"),
                Segment(timing.approach, pos=tuple(pts[0]), rot=rot, label="touch down"),
                *track,
                Segment(timing.retreat, pos=tuple(pts[-1] + [0.0, 0.0, 0.08]), rot=rot, label="lift"),
                Segment(timing.home, q=g1_consts.ARM_HOME, gripper=1.0, label="home")]
        yield from self.script({self.side: segs})

    def _ik_at(self, pos, rot, q0) -> np.ndarray:
        p, r = world_to_base(self.robot.base_pose(self.d), pos, rot)
        return self.iks[self.side].solve(p, LEVEL if r is None else r, q0).q


# === counters =====================================================================================
def counter_work_pose(view, station: str, lateral: float, stand_off: float = COUNTER_STAND_OFF) -> np.ndarray:
    """(x, y, yaw) facing ``station`` from its approach side, base centre ``stand_off`` [m] from its edge.

    ``lateral`` [m] shifts the pose along the counter edge (toward the robot's left when > 0).
    The counter's approach point stands 0.75 m off the edge, beyond a G1 arm's reach (~0.75 m
    from the base centre at counter height), so the G1 works from closer in.
    """
    c = view.layout.counter(station)
    ca, sa = math.cos(c.approach_yaw), math.sin(c.approach_yaw)
    edge = abs(ca) * c.half_x + abs(sa) * c.half_y
    r = edge + stand_off
    yaw = c.approach_yaw + math.pi
    left = _lateral(yaw, "left")
    return np.array([c.x + r * ca + lateral * left[0], c.y + r * sa + lateral * left[1], yaw])


def counter_point(view, station: str, pose: np.ndarray, depth: float, lateral: float) -> np.ndarray:
    """World (x, y) on ``station``'s top, ``depth`` [m] in from the edge the robot at ``pose`` faces, ``lateral`` to its left."""
    c = view.layout.counter(station)
    f, left = _fwd(pose[2]), _lateral(pose[2], "left")
    edge_dist = abs(f[0]) * c.half_x + abs(f[1]) * c.half_y  # counter centre to the facing edge
    centre = np.array([c.x, c.y])
    along = float((centre - pose[:2]) @ f) - edge_dist  # base centre to the edge
    return pose[:2] + (along + depth) * f + lateral * left


def _counter_box(view, station: str, margin: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    c = view.layout.counter(station)
    return (np.array([c.x - c.half_x + margin, c.y - c.half_y + margin]),
            np.array([c.x + c.half_x - margin, c.y + c.half_y - margin]))


def _clear_counter(expert: "_G1Expert", station: str, keep: list[str], work: np.ndarray, work_r: float) -> None:
    """Moves every prop on ``station`` but ``keep`` to random spots farther than ``work_r`` from ``work`` (x, y)."""
    others = [n for n, h in expert.view.props.items() if h.surface == station and "/" not in n and n not in keep]
    lo, hi = _counter_box(expert.view, station)
    taken = [(*work, work_r)] + [(x, y, r + 0.02) for x, y, r in expert.env.keepout.get(station, [])]
    for n in keep:
        q = expert.d.qpos[expert.view.props[n].qpos:]
        taken.append((q[0], q[1], props.SPECS[expert.view.props[n].kind].radius))
    expert.scatter(others, lo, hi, expert.view.layout.counter(station).height, taken)


RESTOCK_DEPTH = (0.09, 0.15)  # a restocked cup stands this far in from the edge of the bar (staged draw) [m]
RESTOCK_LATERAL = (0.2, 0.28)  # ... and this far to the acting hand's side of the G1 taking it [m]
RESTOCK_REACH = ((0.06, 0.18), (0.16, 0.32))  # (depth, lateral) a bound restock takes a bar cup within [m]
RESTOCK_PASS_ALONG = (0.55, 0.65)  # the G1 sets the cup down standing this far along the pass counter [m]
RESTOCK_PLACE = ((0.1, 0.15), (0.2, 0.26))  # ... the cup this far in from its edge and to the hand's side [m]
RESTOCK_GAP = 0.03  # the cup's spot on the pass keeps this clear of every other prop [m]
STEP_ONTO_STEPS = 60  # a bound restock steps onto its work pose for at most this many control steps (3 s)


def counter_offset(view, station: str, pose: np.ndarray, xy) -> tuple[float, float]:
    """(depth in from the edge the robot at ``pose`` faces, lateral to its left) of world ``xy`` on
    ``station`` [m]: the inverse of :func:`counter_point`."""
    origin = counter_point(view, station, pose, 0.0, 0.0)
    d = np.asarray(xy[:2], float) - origin
    return float(d @ _fwd(pose[2])), float(d @ _lateral(pose[2], "left"))


def restock_work_pose(env, cup: str, side: str) -> np.ndarray:
    """Where a G1 stands to take bar cup ``cup`` with its ``side`` hand (restock_cups in the one world): on
    the tea bar's work line (``COUNTER_STAND_OFF``), the cup at the middle of the staged lateral draw."""
    v = env.view
    pose = counter_work_pose(v, world_consts.TEA_BAR, 0.0)
    _, lateral = counter_offset(v, world_consts.TEA_BAR, pose, env.data.xpos[v.props[cup].body])
    return counter_work_pose(v, world_consts.TEA_BAR, lateral - lateral_sign(side) * float(np.mean(RESTOCK_LATERAL)))


class RestockCupsExpert(_G1Expert):
    """Picks a tea-bar cup with the ``side`` arm, drives to the pass counter holding it, puts it down.

    The base backs off the bar, follows an A* path on the static occupancy grid (the other G1
    as an obstacle) with :class:`BasePathFollower`, and drives in to the pass counter's north
    end, where the cup goes down on the acting arm's side. In the one world (``bind``) it takes
    the cup from where it stands and the drive is a :class:`restaurant.traffic.Drive` among the
    other robots.
    """

    PARTS = 3  # carry the cup, drive to the pass, place it
    binds_from_hand = True
    _step_onto: np.ndarray | None = None  # the one world: the work pose the base steps onto before the pick
    _from_hand = False  # the one world: the cup is in the hand already (a retry after a failed drive), no pick

    def setup(self) -> None:
        p, v = self.params, self.view
        self.side = side = p["side"]
        self.cup = task_library._bar_cup(v, p)
        s = 1.0 if side == "left" else -1.0
        # Off the bar's centre, away from the station arm mounted there, toward the acting arm.
        nominal = counter_work_pose(v, world_consts.TEA_BAR, s * float(self.rng.uniform(0.3, 0.4)))
        self.pose = self.place_robot(nominal)
        xy = counter_point(v, world_consts.TEA_BAR, self.pose, float(self.rng.uniform(0.09, 0.15)),
                           s * float(self.rng.uniform(0.2, 0.28)))
        top = v.layout.counter(world_consts.TEA_BAR).height
        self.put(self.cup, xy, top, float(self.rng.uniform(-3, 3)))
        _clear_counter(self, world_consts.TEA_BAR, [self.cup], self.pose[:2] + 0.5 * _fwd(self.pose[2]), 0.42)
        # The pass counter's north end; the other G1 steps to its south end.
        self.move_other_g1s(counter_work_pose(v, world_consts.PASS_COUNTER, -0.65))
        self._pass_spot()
        _clear_counter(self, world_consts.PASS_COUNTER, [], self.place_xy, 0.3)

    def _pass_spot(self) -> None:
        """Where the G1 sets the cup down at the pass counter's north end: its pose and the cup's spot."""
        v, s = self.view, lateral_sign(self.side)
        self.goal = counter_work_pose(v, world_consts.PASS_COUNTER, float(self.rng.uniform(*RESTOCK_PASS_ALONG)))
        self.goal[2] += float(self.rng.uniform(-0.03, 0.03))
        (d0, d1), (l0, l1) = RESTOCK_PLACE
        self.place_xy = counter_point(v, world_consts.PASS_COUNTER, self.goal, float(self.rng.uniform(d0, d1)),
                                      s * float(self.rng.uniform(l0, l1)))

    def bind(self) -> str | None:
        """The one world: the G1 at its work pose for the bar cup (:func:`restock_work_pose`), the cup upright
        on the bar within the hand's reach there, and its spot at the pass counter's north end free."""
        p, v, d = self.params, self.view, self.d
        self.side = p["side"]
        self.cup = task_library._bar_cup(v, p)
        bar = world_consts.TEA_BAR
        if in_hand(self.robot, d, v, self.cup, self.side):  # a retry whose last attempt's drive failed with the cup in hand
            self._from_hand = True
            self.pose = self.robot.base_pose(d)
            return self._pass_spot_free()
        if not task_library.on_surface(d, v, self.cup, bar) or not task_library._upright(d, v, self.cup):
            return f"{self.cup} is not standing on the {bar}"
        work = restock_work_pose(self.env, self.cup, self.side)
        if not at_work_pose(self.robot, d, work):
            return f"{self.robot_id} is not at the {bar}'s work pose for {self.cup}"
        self._step_onto = work  # the drive stops within its tolerance: the base steps onto the pose first
        depth, lateral = counter_offset(v, bar, work, d.xpos[v.props[self.cup].body])
        (d0, d1), (l0, l1) = RESTOCK_REACH
        if not (d0 <= depth <= d1 and l0 <= lateral_sign(self.side) * lateral <= l1):
            return f"{self.cup} is out of the {self.side} hand's reach"
        return self._pass_spot_free()

    def _pass_spot_free(self) -> str | None:
        """Draws the cup's spot at the pass (``_pass_spot``); why it cannot go there, or None."""
        v, d = self.view, self.d
        self._pass_spot()
        r = props.CUP_SPEC.radius
        taken = sorted(n for n, h in v.props.items() if "/" not in n and n != self.cup
                       and task_library.on_surface(d, v, n, world_consts.PASS_COUNTER)
                       and math.dist(d.xpos[h.body][:2], self.place_xy) < r + props.SPECS[h.kind].radius + RESTOCK_GAP)
        if taken:
            return f"the {world_consts.PASS_COUNTER}'s spot for {self.cup} is taken by {', '.join(taken)}"
        return None

    def _path(self) -> np.ndarray:
        grid = build_occupancy_grid(self.m, self.d, GridConfig(robot_radius=g1_consts.ROBOT_RADIUS, margin=0.05))
        others = [r.base_pose(self.d)[:2] for rid, r in self.env.robots.items()
                  if rid != self.robot_id and isinstance(r, g1_model.G1Robot)]
        if others:
            grid = grid.with_circles(np.array(others), np.full(len(others), g1_consts.ROBOT_RADIUS))
        start = self.robot.base_pose(self.d)
        back = start[:2] - 0.3 * _fwd(start[2])
        pre = self.goal[:2] - 0.3 * _fwd(self.goal[2])
        try:
            mid = plan_path(grid, back, pre)
        except PlanningError as err:
            self.failure = f"no base path: {err}"
            return np.zeros((0, 2))
        return np.vstack([start[:2], mid, self.goal[:2]])

    def held_side(self) -> str | None:
        """The cup's hand once it is picked, while the jaw still holds something (not after the release)."""
        return self.side if self._parts_done >= 1 and jaw_holds(self.robot, self.d, self.side) else None

    def run(self) -> Iterator[np.ndarray]:
        if self._from_hand:  # the pick was the failed attempt's: on to the drive with the cup in hand
            self._part_done()
            yield from self._carry_to_pass(self.timing(), float(self.rng.uniform(0.08, 0.12)))
            return
        if self._step_onto is not None:  # the one world: onto the work pose, as a staged episode starts on it
            for _ in range(STEP_ONTO_STEPS):
                if at_work_pose(self.robot, self.d, self._step_onto, 0.01, 0.02):
                    break
                yield hold_base(self.robot, self.d, self._step_onto)
            self.pose = self._step_onto  # ... and held on it while the arm takes the cup (staged: placed on it)
        t, side = self.timing(), self.side
        bar, pas = (self.view.layout.counter(n).height for n in (world_consts.TEA_BAR, world_consts.PASS_COUNTER))
        grasp = self.grasp_point(self.cup, bar) + self.jitter()
        lift = float(self.rng.uniform(0.08, 0.12))
        segs = pick_place_segments(self.pose[:2], grasp, None, timing=t, lift=lift)
        # Carry close to the body, cup bottom above either counter top (2 cm farther out than
        # level: a pitched hand does not reach 0.36 m at this height).
        carry_b = np.array([0.38, 0.2 if side == "left" else -0.2, pas + 0.13])
        yaw = self.pose[2]
        carry = np.r_[self.pose[:2], 0.0] + np.r_[_fwd(yaw) * carry_b[0] + _lateral(yaw, "left") * carry_b[1], carry_b[2]]
        # Carried at the grasp's pitch: a hand levelled after the pitched grasp tipped the cup 15
        # degrees in the grip, and the tipped cup caught on the jaw as it let go (seed 31).
        segs.append(Segment(t.transfer, pos=tuple(carry), rot=side_grasp_rotation(carry[:2] - self.pose[:2]),
                            label="carry"))
        held = None if self._step_onto is None else itertools.repeat(tuple(self._step_onto))
        yield from self.script({side: segs}, base=held)
        if self.failure:
            return
        yield from self._carry_to_pass(t, lift)

    def _carry_to_pass(self, t: PickPlaceTiming, lift: float) -> Iterator[np.ndarray]:
        """The drive to the pass counter with the cup in hand, and its placing there."""
        side = self.side
        pas = self.view.layout.counter(world_consts.PASS_COUNTER).height
        if self.traffic is not None:  # the one world: a Drive among the other robots
            yield from self._drive_in_world()
        else:
            yield from self._drive_staged()
        if self.failure:
            return
        for _ in range(int(self.rng.integers(6, 12))):  # let the base settle on its target
            yield hold_base(self.robot, self.d, self.goal)
        base = self.robot.base_pose(self.d)
        place = np.r_[self.place_xy, pas + GRASP_Z[world_consts.CUP]] + self.jitter()
        r_p = side_grasp_rotation(place[:2] - base[:2])
        u = np.r_[_fwd(float(np.arctan2(*(place[:2] - base[:2])[::-1]))), 0.0]
        segs = [Segment(t.transfer, pos=tuple(place + [0, 0, lift]), rot=r_p, label="transfer"),
                Segment(t.lower, pos=tuple(place + [0, 0, 0.005]), rot=r_p, label="lower"),
                Segment(t.open, gripper=1.0, label="release"),
                Segment(t.retreat, pos=tuple(place - 0.12 * u + [0, 0, 0.03]), rot=r_p, label="retreat"),
                Segment(t.home, q=g1_consts.ARM_HOME, label="home")]
        yield from self.script({side: segs})

    def _drive_in_world(self) -> Iterator[np.ndarray]:
        from restaurant.traffic import Drive

        try:
            drive = Drive(self.env, self.robot_id, self.goal, traffic=self.traffic)
        except PlanningError as err:
            self.failure = f"no base path: {err}"
            return
        self._part = self._drive = drive
        hold = self.robot.hold_action(self.d)
        while not drive.done:
            base = drive.act()
            if drive.failure:
                self.failure = f"drive: {drive.failure}"
                return
            a = hold.copy()
            a[g1_model.ACTION_BASE] = base[g1_model.ACTION_BASE]
            yield a
        self._held_before += drive.waited_s
        self._drive = None
        self._part_done()

    def _drive_staged(self) -> Iterator[np.ndarray]:
        path = self._path()
        if self.failure:
            return
        follow = BasePathFollower(path, float(self.robot.base_pose(self.d)[2]), float(self.goal[2]),
                                  self.env.config.control_dt, speed=float(self.rng.uniform(0.3, 0.45)), accel=0.4)
        self._part = follow
        hold = self.robot.hold_action(self.d)
        while not follow.done:
            a = hold.copy()
            a[g1_model.ACTION_BASE] = follow.step()
            yield a
        self._part_done()


# === courier hand-offs ===========================================================================
# The courier is parked ahead of the G1, facing it (its rimmed tray fronts toward the G1, its
# column on the far side), so either arm reaches across the tray's width. The G1 works the pass
# counter facing it, and turns a quarter to the courier standing beside the counter's approach.
# A hand never moves up or down under the courier's upper tray: it holds the item at the tray's
# height clear of the trays while the base stands back (TURN_CLEAR), and the base drives in.
COURIER_AHEAD = (0.58, 0.62)  # courier yaw axis ahead of the G1's base centre [m] (chassis 0.32 + courier 0.25)
TRAY_INSET = (0.08, 0.11)  # an item's centre in from the tray's near edge [m]
TURN_BACK = 0.12  # the G1 backs off the pass counter this far before it turns [m]
TURN_CLEAR = 0.2  # ... and stands this much farther from the courier while it turns and lifts [m]
HANDOFF_CARRY = np.array([0.4, 0.2, 1.06])  # work-frame TCP while turning, level (y: the arm's side) [m]
OVER_RIM = 0.04  # an item rides this far above the tray while it moves over the rim [m]
STEAMER_GZ = 0.038  # side-grasp TCP above a steamer's bottom: above the palm's reach, under the lid [m]


def courier_tray_spot(cpose: np.ndarray, level: int, inset: float, lateral: float) -> np.ndarray:
    """World point on tray ``level`` of a courier at ``cpose`` that faces the G1 [m].

    ``inset`` [m] in from the tray's near (front) edge, ``lateral`` [m] along the tray's width
    to the courier's left.
    """
    f, left = _fwd(float(cpose[2])), _lateral(float(cpose[2]), "left")
    xy = cpose[:2] + (courier_consts.TRAY_CENTRE_X + courier_consts.TRAY_HALF[0] - inset) * f + lateral * left
    return np.r_[xy, courier_consts.TRAY_HEIGHTS[level]]


class _CourierHandoff(StagedG1Expert):
    """Shared poses of the hand-offs: at the pass counter, turned clear of the courier, at the courier."""

    def poses(self) -> None:
        """Draws the pass-counter work pose and the poses facing the courier, and parks the courier."""
        env, rng = self.env, self.rng
        c = env.config.layout.counter(world_consts.PASS_COUNTER)
        counter = np.array(c.approach_point())
        counter[:2] += float(rng.uniform(-0.3, 0.3)) * _lateral(float(counter[2]), "left")
        self.counter_pose = jitter_pose(counter, rng, 0.02, 0.03)
        back, yaw = self.turn_poses(float(rng.choice([-1.0, 1.0])))
        cxy = back + float(rng.uniform(*COURIER_AHEAD)) * _fwd(yaw)
        self.cpose = np.r_[cxy, yaw + math.pi + float(rng.uniform(-0.05, 0.05))]
        env.robots[self.params["courier"]].set_pose(env.data, *self.cpose)

    def turn_poses(self, turn: float) -> tuple[np.ndarray, float]:
        """Sets the poses at and turned clear of the courier for a quarter turn ``turn`` (+-1) from the
        counter pose; returns (the backed-off base point (2,), the turned yaw)."""
        yaw = float(self.counter_pose[2]) + turn * math.pi / 2
        back = self.counter_pose[:2] - TURN_BACK * _fwd(float(self.counter_pose[2]))
        self.at_courier = np.r_[back, yaw]
        self.turned = np.r_[back - TURN_CLEAR * _fwd(yaw), yaw]
        return back, yaw

    def turn_to_courier(self) -> list[DriveStage]:
        """Counter pose -> backed off -> turned in place, clear of the courier."""
        cp, tp = self.counter_pose, self.turned
        return [DriveStage((tp[0], tp[1], float(cp[2]))), DriveStage(tuple(tp))]

    def turn_to_counter(self) -> list[DriveStage]:
        cp, tp = self.counter_pose, self.turned
        return [DriveStage((tp[0], tp[1], float(cp[2]))), DriveStage(tuple(cp))]

    def held_at(self, world: np.ndarray) -> np.ndarray:
        """The world point where a hand at ``world`` (as seen from the pose at the courier) is while the
        base stands at the turned pose, TURN_CLEAR farther back [m]."""
        return work_to_world(self.turned, world_to_base(self.at_courier, world)[0])

    def carry_point(self, pose: np.ndarray, side: str) -> np.ndarray:
        return work_to_world(pose, HANDOFF_CARRY * [1.0, lateral_sign(side), 1.0])


def _level_rot(pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    return side_grasp_rotation(np.asarray(p[:2]) - pose[:2], pitch=0.0)


class HandToCourierExpert(_CourierHandoff):
    """Picks a pass-counter steamer with the ``side`` arm, turns to the courier and sets it on the tray.

    The steamer is side-grasped above the palm's reach to the counter, under its lid, carried
    level while the base backs off and turns; the hand then holds it just above the tray's
    height, the base drives in to the courier, and the hand sets it down and backs out.
    """

    KITCHEN_SHARE = 0.5  # staged hand-offs at kitchen 0's hot spot, where the one world's G1s take the cooked steamer
    HOT_SPOT_JITTER = 0.02  # a staged steamer stands this far off the hot spot's centre, each way [m]

    def setup(self) -> None:
        env, p, rng = self.env, self.params, self.rng
        self.side = p["side"]
        s = lateral_sign(self.side)
        steamer = self.task.target(env.view, p)
        if float(rng.uniform()) < self.KITCHEN_SHARE and self._stage_at_kitchen(steamer):
            return
        self.poses()
        start_g1(env, self.robot, self.counter_pose, rng)
        clear_work_area(env, world_consts.PASS_COUNTER, self.counter_pose, keep={steamer})
        top = env.config.layout.counter(world_consts.PASS_COUNTER).height
        obj = work_to_world(self.counter_pose, np.array([rng.uniform(0.5, 0.58), s * rng.uniform(0.1, 0.22), top]))
        place_prop(env, steamer, obj, float(rng.uniform(-math.pi, math.pi)))
        self._plan(obj)

    def _stage_at_kitchen(self, steamer: str) -> bool:
        """The hand-off as the one world asks for it: the cooked steamer on kitchen 0's hot spot, the G1 at the
        work pose a trial sends it to for that steamer (``restaurant.world.handoff_poses``), the courier waiting
        where the trial sends it, each jittered as the pass-counter staging is. False (nothing staged but the
        steamer, which the pass-counter staging places again) where the floor plan leaves no room for it: the
        courier's spot, or the G1's way back from the counter to turn (north_kitchen's kitchen 0)."""
        import mujoco

        from restaurant.world import handoff_poses

        env, p, rng = self.env, self.params, self.rng
        spot = task_library.cook_spot(env.data, env.view)
        obj = spot + np.r_[rng.uniform(-self.HOT_SPOT_JITTER, self.HOT_SPOT_JITTER, 2), 0.0]
        place_prop(env, steamer, obj, float(rng.uniform(-math.pi, math.pi)))
        mujoco.mj_kinematics(env.model, env.data)
        try:
            g1, cp = handoff_poses(env, world_consts.KITCHEN_0, steamer, self.side)
        except RuntimeError:
            return False
        turn = next(t for t in (1.0, -1.0) if np.allclose(self.courier_pose(g1, t), cp))
        self.counter_pose = jitter_pose(g1, rng, 0.02, 0.03)
        back, yaw = self.turn_poses(turn)
        try:  # the first leg of the turn to the courier (``turn_to_courier``), as its drive stage plans it
            plan_path(g1_grid(env), self.counter_pose[:2], self.turned[:2])
        except PlanningError:
            return False
        start_g1(env, self.robot, self.counter_pose, rng)
        clear_work_area(env, world_consts.KITCHEN_0, self.counter_pose, keep={steamer})
        cxy = back + float(rng.uniform(*COURIER_AHEAD)) * _fwd(yaw)
        self.cpose = np.r_[cxy, yaw + math.pi + float(rng.uniform(-0.05, 0.05))]
        env.robots[p["courier"]].set_pose(env.data, *self.cpose)
        self._plan(obj)
        return True

    # -- the one world: the hand-off from where the G1, the steamer and the courier stand --------------
    @staticmethod
    def courier_pose(g1_pose: np.ndarray, turn: float) -> np.ndarray:
        """Where the courier waits for the hand-off from a G1 at ``g1_pose``: ahead of the G1 once it has
        backed off and turned by ``turn`` (+-1: a quarter turn left or right), facing it [x, y, yaw]."""
        yaw = float(g1_pose[2]) + turn * math.pi / 2
        back = np.asarray(g1_pose[:2]) - TURN_BACK * _fwd(float(g1_pose[2]))
        return np.r_[back + float(np.mean(COURIER_AHEAD)) * _fwd(yaw), yaw + math.pi]

    SOURCES = (world_consts.PASS_COUNTER, world_consts.KITCHEN_0)  # where a bound steamer is taken from

    def bind(self) -> str | None:
        env, p = self.env, self.params
        self.side = p["side"]
        steamer = self.task.target(env.view, p)
        station = next((c for c in self.SOURCES if task_library.on_surface(env.data, env.view, steamer, c)), None)
        if station is None:
            return f"{steamer} is on neither {' nor '.join(self.SOURCES)}"
        pose = self.robot.base_pose(env.data)
        if not at_work_pose(self.robot, env.data, prop_work_pose(env, station, steamer, self.side)):
            return f"{self.robot_id} is not at the {station}'s work pose for {steamer}"
        why = reach_problem(pose, prop_pose(env.data, env.view, steamer)[0], self.side, steamer)
        if why:
            return f"{why} from the {station}"
        cpose = env.robots[p["courier"]].pose(env.data)
        turn = next((t for t in (-1.0, 1.0) if math.dist(cpose[:2], self.courier_pose(pose, t)[:2]) < 0.1 and abs(
            wrap_angle(cpose[2] - self.courier_pose(pose, t)[2])) < 0.2), None)
        if turn is None:
            return f"{p['courier']} is not waiting at the hand-off spot beside {self.robot_id}"
        held = next((h.name for h in env.view.props_of(world_consts.STEAMER) if h.name != steamer and
                     task_library.on_courier_tray(env.model, env.data, env.view, h.name, p["courier"], p["level"])), None)
        if held is not None:
            return f"{p['courier']}'s tray {p['level']} already holds {held}"
        self.counter_pose = pose
        self.turn_poses(turn)
        self.cpose = cpose
        obj = prop_pose(env.data, env.view, steamer)[0].copy()
        self._plan(obj)
        return None

    def _plan(self, obj: np.ndarray) -> None:
        p, rng, side = self.params, self.rng, self.side
        s = lateral_sign(side)
        t = PickPlaceTiming().scaled(rng, 0.2)
        opening = open_command(2 * props.STEAMER_SPEC.radius)
        pick = pick_place_segments(self.counter_pose[:2], obj + [0, 0, STEAMER_GZ], None, timing=t,
                                   lift=0.1, open_cmd=opening)
        carry = self.carry_point(self.counter_pose, side)
        pick.append(Segment(t.transfer, pos=tuple(carry), rot=_level_rot(self.counter_pose, carry), label="carry"))
        # The courier faces the G1: its left is the G1's right.
        spot = courier_tray_spot(self.cpose, p["level"], float(rng.uniform(*TRAY_INSET)),
                                 -s * float(rng.uniform(0.05, 0.1))) + [0, 0, STEAMER_GZ]
        ac = self.at_courier
        r = side_grasp_rotation(spot[:2] - ac[:2])
        hold = self.held_at(spot + [0, 0, OVER_RIM])
        lower = [Segment(t.transfer, pos=tuple(hold), rot=side_grasp_rotation(hold[:2] - self.turned[:2]),
                         label="to tray height")]
        u = np.r_[_fwd(float(np.arctan2(*(spot[:2] - ac[:2])[::-1]))), 0.0]
        out = spot - 0.12 * u + [0, 0, 0.01]
        place = [Segment(t.lower, pos=tuple(spot + [0, 0, 0.006]), rot=r, label="lower"),
                 Segment(t.open, gripper=opening, label="release"),
                 Segment(t.retreat, pos=tuple(out), rot=r, label="back out")]
        leave = [Segment(t.home, q=g1_consts.ARM_HOME, label="home")]
        self.stages = [ArmStage({side: pick}), *self.turn_to_courier(), ArmStage({side: lower}),
                       DriveStage(tuple(ac)), ArmStage({side: place}), DriveStage(tuple(self.turned)),
                       ArmStage({side: leave})]


class TakeFromCourierExpert(_CourierHandoff):
    """Takes the two cups off the courier's tray, one per hand at once, turns and stands them on the pass counter.

    The open hands wait at the cups' height while the base drives in to the courier, close on
    the cups, lift them over the rim, and the base backs out before the hands rise and it turns.
    """

    def setup(self) -> None:
        env, p, rng = self.env, self.params, self.rng
        self.poses()
        start_g1(env, self.robot, self.turned, rng)
        cups = task_library._courier_cups(env.view, p)
        t = PickPlaceTiming().scaled(rng, 0.2)
        opening = open_command(2 * props.CUP_SPEC.radius)
        inset = float(rng.uniform(*TRAY_INSET))
        top = env.config.layout.counter(world_consts.PASS_COUNTER).height
        ac, tp = self.at_courier, self.turned
        reach, grasp, carry, place = {}, {}, {}, {}
        for side, cup in zip(g1_consts.SIDES, cups):
            s = lateral_sign(side)
            spot = courier_tray_spot(self.cpose, p["level"], inset + float(rng.uniform(-0.01, 0.01)),
                                     -s * float(rng.uniform(0.08, 0.11)))
            place_prop(env, cup, spot + [0, 0, 0.001], float(rng.uniform(-math.pi, math.pi)))
            g = spot + [0, 0, GRASP_Z[world_consts.CUP]]
            r = side_grasp_rotation(g[:2] - ac[:2])
            u = np.r_[_fwd(float(np.arctan2(*(g[:2] - ac[:2])[::-1]))), 0.0]
            pre = self.held_at(g - 0.1 * u + [0, 0, 0.005])
            reach[side] = [Segment(t.reach, pos=tuple(pre), rot=side_grasp_rotation(pre[:2] - tp[:2]), gripper=opening,
                                   label="reach")]
            grasp[side] = [Segment(t.approach, pos=tuple(g), rot=r, label="approach"),
                           Segment(t.close, gripper=0.0, label="grasp"),
                           Segment(t.lift, pos=tuple(g + [0, 0, OVER_RIM]), rot=r, label="lift")]
            c = self.carry_point(tp, side)
            carry[side] = [Segment(t.lift, pos=tuple(c), rot=_level_rot(tp, c), label="carry")]
            dst = work_to_world(self.counter_pose, np.array([rng.uniform(0.5, 0.56), s * rng.uniform(0.14, 0.22),
                                                             top + GRASP_Z[world_consts.CUP]]))
            place[side] = pick_place_segments(self.counter_pose[:2], dst, dst, timing=t, lift=0.1,
                                              open_cmd=opening)[4:]
        clear_work_area(env, world_consts.PASS_COUNTER, self.counter_pose, keep=set())
        self.stages = [ArmStage(reach), DriveStage(tuple(ac)), ArmStage(grasp), DriveStage(tuple(tp)),
                       ArmStage(carry), *self.turn_to_counter(), ArmStage(place)]


# === desktop_organization ========================================================================
# The bin stands beyond the near items (its near wall 0.56 m ahead), so the open fingers around an
# item never reach alongside a wall; the farther items stand outboard of it.
BIN_AT = (0.72, 0.0)  # work-frame centre of the bussing bin, long side forward [m]
ITEM_DEPTH = (0.5, 0.54)  # an arm's lone item stands this far ahead of the base [m] ...
ITEM_LATERAL = (0.21, 0.27)  # ... and this far to its side [m]
DROP_X = (0.64, 0.75)  # work-frame x of drops over the bin's near and far halves [m]
DROP_LATERAL = 0.05  # each arm drops on its own side of the bin's centre line [m]
DROP_CLEAR = 0.03  # a held item's bottom this far above the bin's walls when released [m]
BIN_REACH = 0.05  # the one world: the bin may stand this far off BIN_AT in the frame of the table's service pose [m]
ITEMS_PER_ARM = 2  # ... and each arm clears at most this many items, its near one first (as staged)


class DesktopOrganizationExpert(StagedG1Expert):
    """Clears the table's cups, fruit and bottles into the bin with both arms, each arm its own side.

    The bin stands at the service end on the robot's midline; the items stand outboard of it,
    one or two per side. Both arms pick and lift at once, then drop in turn (the hands would
    meet over the bin), releasing each item DROP_CLEAR above the walls. ``ONLY`` names the one
    arm of a one-arm mode: every item stands on its side and it clears them one after the other.
    """

    ONLY: str | None = None

    def setup(self) -> None:
        env, p, rng, v = self.env, self.params, self.rng, self.env.view
        t = env.config.layout.tables[p["table"]]
        surface = world_consts.table_body(p["table"])
        pose = jitter_pose(t.service_pose(), rng, 0.02, 0.03)
        start_g1(env, self.robot, pose, rng)
        items = list(task_library._table_items(v, p))
        binn = task_library._receptacle(v, p)
        clear_work_area(env, surface, pose, keep=set(items))
        place_prop(env, binn, work_to_world(pose, np.array([BIN_AT[0] + rng.uniform(-0.01, 0.01),
                                                            BIN_AT[1] + rng.uniform(-0.01, 0.01), t.height])),
                   float(pose[2] + rng.uniform(-0.05, 0.05)))
        rng.shuffle(items)
        if self.ONLY is not None:
            sides = {self.ONLY: items}
        else:
            sides = {"left": [items[0]], "right": [items[1]]}
            for n in items[2:]:
                sides[g1_consts.SIDES[int(rng.integers(2))]].append(n)
        timing = PickPlaceTiming().scaled(rng, 0.2)
        wall_top = t.height + task_library.BIN_INNER[1]
        first, then = {}, []
        self._sides = sides  # which arm clears which item, in order (``replan`` keeps it)
        for side, names in sides.items():
            s = lateral_sign(side)
            # The table top starts 0.45 m ahead of the base: a second item stands farther in and outboard.
            spots = ([(rng.uniform(*ITEM_DEPTH), rng.uniform(*ITEM_LATERAL))] if len(names) == 1 else
                     [(rng.uniform(0.5, 0.53), rng.uniform(0.2, 0.23)), (rng.uniform(0.62, 0.66), rng.uniform(0.3, 0.32))])
            for k, (n, (x, y)) in enumerate(zip(names, spots)):
                obj = work_to_world(pose, np.array([x, s * y, t.height]))
                place_prop(env, n, obj, float(rng.uniform(-math.pi, math.pi)))
                self._item(pose, side, k, n, obj, timing, wall_top, first, then)
        # Both picks at once; the drops one arm at a time, second items last.
        then.sort(key=lambda st: len(next(iter(st.scripts.values()))))
        self.stages = [ArmStage(first), *then]

    def bind(self) -> str | None:
        """The one world: a G1 at the table's service end clears what the guests left there (the opening's
        ``clear``: ``restaurant.world.CLEAR_TABLE``'s items and the bin as a staged episode sets them out) from where
        everything stands: each item goes to the arm on its side (the near one first, at most ``ITEMS_PER_ARM``),
        each drop over the bin where it stands. Preconditions: the G1 at the service end, the table has items to
        clear, the bin upright on the table within ``BIN_REACH`` of ``BIN_AT`` from the service pose, every item upright
        on the table within its hand's reach."""
        if self.ONLY is not None:
            return super().bind()
        env, p, d, v = self.env, self.params, self.env.data, self.env.view
        t = env.config.layout.tables[p["table"]]
        surface = world_consts.table_body(p["table"])
        service = np.asarray(t.service_pose(), float)
        if not at_work_pose(self.robot, d, service):
            return f"{self.robot_id} is not at {surface}'s service end"
        items = list(task_library._table_items(v, p))
        if not items:
            return f"{surface} has nothing to clear"
        pose = self.robot.base_pose(d)

        def frame(xyz, at=pose):
            return (yaw_matrix(-float(at[2])) @ np.r_[np.asarray(xyz)[:2] - at[:2], 0.0])[:2]

        binn = task_library._receptacle(v, p)
        bin_pos, bin_quat = prop_pose(d, v, binn)
        if (not task_library.on_surface(d, v, binn, surface) or not upright(bin_quat)
                or float(np.abs(frame(bin_pos, service) - BIN_AT).max()) > BIN_REACH):
            return f"{binn} is not at {surface}'s service end"
        near: dict[str, list[tuple[float, str]]] = {"left": [], "right": []}
        for n in items:
            q = frame(prop_pose(d, v, n)[0])
            near["left" if q[1] > 0 else "right"].append((float(q[0]), n))
        for side, got in near.items():
            if len(got) > ITEMS_PER_ARM:
                return f"{surface}'s {side} side holds more than {ITEMS_PER_ARM} items"
        sides = {side: [n for _, n in sorted(got)] for side, got in near.items() if got}
        stages = self._stages_from_here(pose, sides, bin_shift=frame(bin_pos) - BIN_AT)  # the drops follow the bin
        if isinstance(stages, str):
            return stages
        self._sides, self.stages = sides, stages
        return None

    def _item(self, pose, side: str, k: int, n: str, obj, timing, wall_top: float, first: dict, then: list,
              bin_shift=(0.0, 0.0)) -> None:
        """The pick of item ``n`` standing at ``obj`` (its ``k``-th on ``side``) and its drop into the bin: the first
        item's pick into ``first`` (both arms pick at once) and its drop into ``then``, a later one's whole.
        ``bin_shift``: the bin's offset from ``BIN_AT`` in the work frame of ``pose`` (a bound clearing), the drops
        with it."""
        v, rng, s = self.env.view, self.rng, lateral_sign(side)
        kind = v.props[n].kind
        gz = GRASP_Z[kind]
        opening = open_command(2 * props.SPECS[kind].radius)
        grasp = obj + [0, 0, gz]
        lift = wall_top + DROP_CLEAR - self.env.config.layout.tables[self.params["table"]].height
        pick = pick_place_segments(pose[:2], grasp, None, timing=timing, lift=lift, open_cmd=opening)
        # The arms' drops alternate between the bin's halves, so items do not land on each other.
        near_half = (k + (side == "right")) % 2
        drop = work_to_world(pose, np.array([DROP_X[near_half] + rng.uniform(-0.01, 0.01) + bin_shift[0],
                                             s * DROP_LATERAL + bin_shift[1], wall_top + DROP_CLEAR + gz]))
        r = side_grasp_rotation(drop[:2] - pose[:2])
        release = [Segment(timing.transfer, pos=tuple(drop), rot=r, label="over bin"),
                   Segment(timing.open, gripper=opening, label="release"),
                   Segment(timing.retreat, pos=tuple(drop + [0, 0, 0.06]), rot=r, label="up"),
                   Segment(timing.home, q=g1_consts.ARM_HOME, label="home")]
        if k == 0:
            first[side] = pick
            then.append(ArmStage({side: release}))
        else:
            then.append(ArmStage({side: pick + release}))

    def replan(self) -> str | None:
        """The clearing planned afresh from the state reached (a takeover, before either arm has lifted an item):
        each arm's items as at setup, picked from where they stand now."""
        stages = self._stages_from_here(self.robot.base_pose(self.env.data), self._sides)
        if isinstance(stages, str):
            return stages
        self.restart(stages)
        return None

    def _stages_from_here(self, pose, sides: dict[str, list[str]], bin_shift=(0.0, 0.0)) -> list | str:
        """The clearing's stages for a G1 at ``pose`` with ``sides`` (each arm's items, in order), each picked from where
        it stands (``replan``, ``bind``), or why not: every item upright on the table within its hand's reach."""
        env, p = self.env, self.params
        t = env.config.layout.tables[p["table"]]
        surface = world_consts.table_body(p["table"])
        for names in sides.values():
            for n in names:
                if not task_library.on_surface(env.data, env.view, n, surface):
                    return f"{n} is not on the {surface}"
                if not upright(prop_pose(env.data, env.view, n)[1]):
                    return f"{n} is not upright"
        timing = PickPlaceTiming().scaled(self.rng, 0.2)
        wall_top = t.height + task_library.BIN_INNER[1]
        first, then = {}, []
        for side, names in sides.items():
            for k, n in enumerate(names):
                obj = prop_pose(env.data, env.view, n)[0].copy()
                why = reach_problem(pose, obj, side, n)
                if why:
                    return why
                self._item(pose, side, k, n, obj, timing, wall_top, first, then, bin_shift)
        then.sort(key=lambda st: len(next(iter(st.scripts.values()))))
        return [ArmStage(first), *then]


class DesktopOrganizationLeftExpert(DesktopOrganizationExpert):
    ONLY = "left"


class DesktopOrganizationRightExpert(DesktopOrganizationExpert):
    ONLY = "right"


def hold_base(robot: g1_model.G1Robot, data, goal) -> np.ndarray:
    a = robot.hold_action(data)
    a[g1_model.ACTION_BASE] = goal
    return a


EXPERTS: dict[str, type[Expert]] = {
    "wipe_table": WipeTableExpert,
    "restock_cups": RestockCupsExpert,
    "hand_to_courier": HandToCourierExpert,
    "take_from_courier": TakeFromCourierExpert,
    "desktop_organization": DesktopOrganizationExpert,
    "desktop_organization_left": DesktopOrganizationLeftExpert,
    "desktop_organization_right": DesktopOrganizationRightExpert,
}
