"""Shared machinery of the G1 experts: work frames, episode setup, and staged execution.

A G1 expert is a list of stages run in order: an :class:`ArmStage` (per-arm segment lists
through :class:`agents.g1.skills.ArmScript`) or a :class:`DriveStage` (base along a planned
path). Positions in setups are given in the robot's *work frame*: ``x`` forward from the base
centre, ``y`` to the robot's left, ``z`` up from the floor [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from agents.courier.controller import GridConfig, OccupancyGrid, build_occupancy_grid, plan_path
from agents.errors import PlanningError
from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from agents.g1.controller import ArmIK
from agents.g1.skills import ArmScript, Segment
from restaurant.experts.base import Expert, ExpertError, part_rolling_props
from restaurant.tasks.base import surface_box
from worlds.geometry import yaw_matrix
from worlds.scene import rest_qpos

_IKS: dict[str, ArmIK] = {}
_GRIDS: dict[int, OccupancyGrid] = {}


def shared_iks() -> dict[str, ArmIK]:
    """One IK solver per side for the process: compiling the arm model costs ~10 ms."""
    if not _IKS:
        _IKS.update({side: ArmIK(side) for side in g1_consts.SIDES})
    return _IKS


def g1_grid(env) -> OccupancyGrid:
    """The static occupancy grid of the env's model for a G1-sized base (built once per model)."""
    key = id(env.model)
    if key not in _GRIDS:
        mujoco.mj_forward(env.model, env.data)
        _GRIDS[key] = build_occupancy_grid(env.model, env.data,
                                           GridConfig(robot_radius=g1_consts.ROBOT_RADIUS, margin=0.08))
    return _GRIDS[key]


def work_to_world(pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A work-frame point (x fwd, y left, z up) [m] in the world, for a base at ``pose`` (x, y, yaw)."""
    q = yaw_matrix(float(pose[2])) @ np.array([p[0], p[1], 0.0])
    return np.array([pose[0] + q[0], pose[1] + q[1], p[2]])


def lateral_sign(side: str) -> float:
    """+1 for the left arm's side (the robot's +y), -1 for the right."""
    return 1.0 if side == "left" else -1.0


def place_prop(env, name: str, pos: np.ndarray, yaw: float = 0.0) -> None:
    """Sets a prop (and a steamer's lid) at rest at ``pos`` (bottom centre, world [m]) and ``yaw`` [rad]: setup only."""
    for n, q in rest_qpos(name, (pos[0], pos[1], pos[2] + 0.0005), yaw):
        h = env.view.props[n]
        env.data.qpos[h.qpos:h.qpos + 7] = q
        env.data.qvel[h.dof:h.dof + 6] = 0.0


def clear_work_area(env, surface: str, pose: np.ndarray, keep: set[str], reach: float = 0.72) -> None:
    """Moves the surface's other props at least ``reach`` [m] from the base (toward the far ends
    of the surface), clear of one another and of station-arm bases: setup only.

    The task's own objects go within ~0.65 m of the base, so nothing left is in the way. A
    prop with no free spot raises: a silently skipped prop would sit in the work area.
    """
    centre, half = surface_box(env.view, surface)
    others = [h for h in env.view.props.values() if h.surface == surface and h.name not in keep and "/" not in h.name]
    xs = np.linspace(centre[0] - half[0] + 0.07, centre[0] + half[0] - 0.07, 12)
    ys = np.linspace(centre[1] - half[1] + 0.07, centre[1] + half[1] - 0.07, 6)
    spots = sorted(((x, y) for x in xs for y in ys), key=lambda s: -math.hypot(s[0] - pose[0], s[1] - pose[1]))
    blocked = [(x, y, r + 0.06) for x, y, r in env.keepout.get(surface, [])]
    taken: list[tuple[float, float]] = []
    for h in others:
        for x, y in spots:
            if math.hypot(x - pose[0], y - pose[1]) < reach:
                raise ExpertError(f"no free spot on {surface} to clear {h.name} out of the work area")
            if all(math.hypot(x - a, y - b) > 0.16 for a, b in taken) and \
                    all(math.hypot(x - a, y - b) > r for a, b, r in blocked):
                taken.append((x, y))
                place_prop(env, h.name, np.array([x, y, centre[2]]))
                break


def jitter_pose(pose, rng: np.random.Generator, xy: float = 0.03, yaw: float = 0.05) -> np.ndarray:
    p = np.asarray(pose, dtype=float).copy()
    p[:2] += rng.uniform(-xy, xy, 2)
    p[2] += rng.uniform(-yaw, yaw)
    return p


def park_other_g1s(env, robot: g1_model.G1Robot) -> None:
    """Moves every other G1 to a spare charging dock, out of the episode's way: setup only."""
    spare = list(env.config.layout.docks)[::-1]
    for rid, r in env.robots.items():
        if r is not robot and isinstance(r, g1_model.G1Robot):
            r.home(env.model, env.data, spare.pop(0))


HAND_LATERAL = 0.16  # a prop is taken this far to the working hand's side of the base [m]
WORK_END_MARGIN = 0.1  # a G1 working along a counter stands at least this far in from its ends [m]


def counter_work_pose_for(env, station: str, prop_xy, side: str) -> np.ndarray:
    """Where a G1 stands to take a prop at ``prop_xy`` off counter ``station`` with its ``side`` hand: on
    the counter's approach line, the prop HAND_LATERAL to that side (the staged episodes draw it
    0.1-0.24 m out) and at most WORK_END_MARGIN in from the counter's ends [x, y, yaw]."""
    c = env.config.layout.counter(station)
    pose = np.array(c.approach_point())
    left = np.array([-math.sin(pose[2]), math.cos(pose[2])])
    along = float((np.asarray(prop_xy[:2]) - pose[:2]) @ left)
    half = abs(math.sin(c.approach_yaw)) * c.half_x + abs(math.cos(c.approach_yaw)) * c.half_y  # along the counter
    reach = half - WORK_END_MARGIN
    pose[:2] += float(np.clip(along - lateral_sign(side) * HAND_LATERAL, -reach, reach)) * left
    return pose


def prop_work_pose(env, station: str, prop: str, side: str) -> np.ndarray:
    """:func:`counter_work_pose_for` the prop ``prop`` where it stands now."""
    return counter_work_pose_for(env, station, env.data.xpos[env.view.props[prop].body], side)


HOLD_OPENING = 0.2  # a jaw commanded closed that stays wider than this holds something (a cup: ~0.5; empty: ~0)
IN_HAND_M = 0.06  # a prop whose centre is this near a hand's TCP, that hand's jaw closed on something, is in it [m]


def jaw_holds(robot: g1_model.G1Robot, data, side: str, closed_below: float = 0.5) -> bool:
    """Whether ``side``'s jaw, commanded closed (under ``closed_below`` of its stroke), is held open by something
    (the robot's own feel)."""
    g = robot.grippers[side]
    closed = data.ctrl[g.actuator_ids[0]] / g.config.stroke < closed_below
    return bool(closed and g.opening(data) > HOLD_OPENING)


def in_hand(robot: g1_model.G1Robot, data, view, name: str, side: str) -> bool:
    """Whether prop ``name`` is in ``side``'s hand: the jaw closed on something, the prop's centre at the TCP (a
    bound task's precondition: the retry of an attempt that failed with the prop in hand starts from there)."""
    tcp = data.site_xpos[robot.grippers[side].tcp_site_id]
    return jaw_holds(robot, data, side) and float(np.linalg.norm(data.xpos[view.props[name].body] - tcp)) < IN_HAND_M


def at_work_pose(robot: g1_model.G1Robot, data, want: np.ndarray, dist: float = 0.08, yaw: float = 0.08) -> bool:
    """Whether the G1's base stands at ``want`` (within ``dist`` [m] and ``yaw`` [rad]; by default 8 cm and
    0.08 rad: where a bound task starts)."""
    pose = robot.base_pose(data)
    yaw_err = abs((pose[2] - want[2] + math.pi) % (2 * math.pi) - math.pi)
    return math.dist(pose[:2], want[:2]) <= dist and yaw_err <= yaw


def reach_problem(pose: np.ndarray, obj: np.ndarray, side: str, name: str) -> str | None:
    """Why the ``side`` hand of a G1 at ``pose`` cannot side-grasp a prop at ``obj`` (world, bottom centre)
    as the staged episodes do (0.42-0.66 m ahead, 0.05-0.32 m to that side), or None."""
    q = yaw_matrix(-float(pose[2])) @ np.array([obj[0] - pose[0], obj[1] - pose[1], 0.0])
    if not (0.42 <= q[0] <= 0.66 and 0.05 <= lateral_sign(side) * q[1] <= 0.32):
        return f"{name} is out of the {side} hand's reach"
    return None


def lift_for(env, surface: str) -> float:
    """Waist lift [m] for working at ``surface``: tables at 0, counters higher by their extra height."""
    centre, _ = surface_box(env.view, surface)
    return float(np.clip(centre[2] - env.config.layout.tables[0].height, *g1_consts.TORSO_LIFT_RANGE))


def start_g1(env, robot: g1_model.G1Robot, pose: np.ndarray, rng: np.random.Generator, lift: float = 0.0) -> None:
    """Puts the G1 at ``pose`` with its arms near home (a varied initial state, as teleoperators leave it).

    Other G1s are parked at spare docks so that single-robot episodes do not collide, and the
    guests wait outside: a single-task episode stages its task, not a service (a guest walking
    into the robot's path would fail the task on guest contact for reasons the task is not about).
    """
    env.set_guest_plans([])
    park_other_g1s(env, robot)
    part_rolling_props(env)
    robot.home(env.model, env.data, tuple(pose), lift)
    lo, hi = np.array(g1_consts.ARM_RANGES).T
    for side in g1_consts.SIDES:
        q = np.clip(np.array(g1_consts.ARM_HOME) + rng.uniform(-0.06, 0.06, g1_consts.ARM_DOF), lo, hi)
        env.data.qpos[robot.arms[side].qpos] = q
        env.data.ctrl[robot.arms[side].ctrl] = q


@dataclass
class ArmStage:
    scripts: dict[str, list[Segment]]  # per side


@dataclass
class DriveStage:
    goal: tuple[float, float, float]  # base goal (x, y, yaw) [m, m, rad]
    tolerance: float = 0.03  # [m]
    lift: float | None = None  # waist lift to take on the way [m]; None keeps the current one
    lift_tolerance: float = 0.005  # the stage ends with the waist this close to ``lift`` [m] (at the top of its
    #   range it sags ~9 mm under the arms' weight)


class StagedG1Expert(Expert):
    """Runs ``self.stages`` in order; subclasses fill them in ``setup``."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.stages: list[ArmStage | DriveStage] = []
        self._i = 0
        self._script: ArmScript | None = None
        self._path: list[np.ndarray] | None = None
        self._drive_length = 0.0  # the running drive's planned path length [m]
        self._driven = 0.0  # the largest share of it covered so far (the base may sway back a little)
        self._last: np.ndarray | None = None
        self._t = 0.0
        self._settle = 0

    @property
    def done(self) -> bool:
        return self._i >= len(self.stages)

    def replan(self) -> str | None:
        """Plans the rest of the task afresh from the state reached in its own staged episode (a takeover:
        another controller drove the arms so far; nothing is placed, the robot stands at its work pose) and
        restarts its stages from there. Returns why it cannot (its prop no longer where a pick can start), or
        None. An expert that cannot says so (default)."""
        return f"{self.task.name}: its expert cannot take over mid-episode"

    def restart(self, stages: list) -> None:
        """Runs ``stages`` from now on, from the arms' current targets (``replan``)."""
        self.stages, self._i, self._script, self._path = list(stages), 0, None, None
        self._last = self.robot.hold_action(self.env.data)

    @property
    def progress(self) -> float:
        """Stages finished plus the running one's share (its arm script's planned time, or the drive's
        distance covered), over the stages, in [0, 1]."""
        if self._i >= len(self.stages):
            return 1.0
        part = 0.0
        if self._script is not None:
            part = self._script.progress
        elif self._path is not None or self._drive is not None:
            part = self._driven
        return (self._i + part) / len(self.stages)

    def act(self) -> np.ndarray:
        env, robot, data = self.env, self.robot, self.env.data
        if self._last is None:
            self._last = robot.hold_action(data)
        while self._i < len(self.stages):
            stage = self.stages[self._i]
            if isinstance(stage, ArmStage):
                if self._script is None:
                    self._script = ArmScript(robot, stage.scripts, env.config.control_dt, shared_iks())
                    self._script.action = self._last.copy()
                if self._script.failure:
                    self.failure = self._script.failure
                    return self._last
                if not self._script.done:
                    self._last = self._script.step(data)
                    if self._script.failure:
                        self.failure = self._script.failure
                    return self._last
                self._script = None
                self._i += 1
                continue
            # DriveStage: command the next path waypoint; the base adapter limits the speed.
            if self.traffic is not None and (self._drive is not None or self._long_leg(stage)):
                a = self._traffic_drive(stage)  # a shared world: the leg is a Drive among the other robots
                if a is None:
                    continue
                return a
            if self._path is None:
                start = robot.base_pose(data)
                try:
                    pts = plan_path(g1_grid(env), start[:2], np.asarray(stage.goal[:2]))
                except PlanningError as err:  # no way to the stage's goal: the episode ends with why, never a crash
                    self.failure = f"no base path: {err}"
                    return self._last
                self._path = [np.asarray(p) for p in pts[1:]] or [np.asarray(stage.goal[:2])]
                self._drive_length = float(np.linalg.norm(np.diff(np.vstack([start[:2], *self._path]), axis=0),
                                                          axis=1).sum())
                self._driven = 0.0
            pose = robot.base_pose(data)
            target = self._path[0]
            if len(self._path) > 1 and np.linalg.norm(pose[:2] - target) < 0.15:
                self._path.pop(0)
                target = self._path[0]
            if self._drive_length > 0:
                left = float(np.linalg.norm(self._path[0] - pose[:2])) + sum(
                    float(np.linalg.norm(b - a)) for a, b in zip(self._path[:-1], self._path[1:]))
                self._driven = max(self._driven, min(max(1.0 - left / self._drive_length, 0.0), 1.0))
            a = self._last.copy()
            a[g1_model.ACTION_BASE] = (target[0], target[1], stage.goal[2])
            if stage.lift is not None:
                a[g1_model.ACTION_LIFT] = stage.lift
            self._last = a
            yaw_err = abs((pose[2] - stage.goal[2] + math.pi) % (2 * math.pi) - math.pi)
            lifted = stage.lift is None or abs(robot.torso_lift(data) - stage.lift) < stage.lift_tolerance
            if len(self._path) == 1 and np.linalg.norm(pose[:2] - target) < stage.tolerance and yaw_err < 0.03 and lifted:
                self._path = None
                self._i += 1
                continue
            return a
        return self._last

    def _long_leg(self, stage: DriveStage) -> bool:
        """A leg across the floor (not a short move at the work spot: ``traffic.SHORT_MOVE_M``), not yet begun."""
        from restaurant.traffic import SHORT_MOVE_M

        if self._path is not None:
            return False  # begun as the expert's own
        return float(np.linalg.norm(self.robot.base_pose(self.env.data)[:2] - np.asarray(stage.goal[:2]))) > SHORT_MOVE_M

    def _traffic_drive(self, stage: DriveStage) -> np.ndarray | None:
        """One step of a drive stage as a :class:`restaurant.traffic.Drive` (wait, yield, keep the gap); the
        arms keep their last targets, the waist goes to the stage's lift. None once the stage is done."""
        from restaurant.traffic import Drive

        robot, data = self.robot, self.env.data
        if self._drive is None:
            self._drive = Drive(self.env, self.robot_id, stage.goal, tolerance=stage.tolerance, traffic=self.traffic)
        d = self._drive
        base = d.act()
        if d.failure:
            self.failure = f"drive: {d.failure}"
            return self._last
        self._driven = d.fraction
        a = self._last.copy()
        a[g1_model.ACTION_BASE] = base[g1_model.ACTION_BASE]
        if stage.lift is not None:
            a[g1_model.ACTION_LIFT] = stage.lift
        self._last = a
        lifted = stage.lift is None or abs(robot.torso_lift(data) - stage.lift) < stage.lift_tolerance
        if d.done and lifted:
            self._held_before += d.waited_s
            self._drive = None
            self._i += 1
            return None
        return a
