"""Robots that share the floor: drives between stations in one world, negotiated, their separation measured.

The first part of the one-world trial (issue 11): every mobile robot (G1s and couriers) drives in
the same ``RestaurantEnv`` with its own controller, along a path planned on the floor plan with
networkx A* (``agents.courier.controller.plan_path``, the couriers' planner) over the static
occupancy grid (the first plan sees the furniture only: the others move). Three rules keep them apart:

- **wait**: a driving robot holds while another robot's footprint comes within ``SAFETY_M`` of its
  own anywhere on the next stretch of its path (``LOOK_M`` plus its stopping distance at its
  current speed: a courier brakes gently, cups ride its tray by friction), where the other is
  heading over its own next stretch counted (robots see where the drives of the same world go);
- **yield**: of two robots in each other's way, the one later in the fleet order holds; the
  earlier one, after ``REPLAN_S / 2``, plans again with every other robot as a disc (radius +
  ``SAFETY_M``) and goes round it. The later one goes round only after ``3 * REPLAN_S`` (the other
  stands working, or cannot pass). A robot that has waited ``GIVE_UP_S`` with no way round fails
  its drive ("blocked by ...");
- **keep the gap**: a step that would bring its footprint within ``SAFETY_M`` of another's, closer
  than it is, is not taken (two robots passing side by side on detours); if the other's drive holds
  for this one too, the later one steps aside after ``ASIDE_S`` and a drive held so ``GIVE_UP_S`` fails; held so
  by one standing aside for it (which will not move off), it plans round it every ``REPLAN_S`` and fails after ``GIVE_UP_S``;
- **make way**: two drives each in the other's way where neither can go round (a lane one G1 wide:
  on the default plan the way between table 1 and the pass): after ``ASIDE_S`` the later one drives
  to the nearest spot within ``ASIDE_M`` clear of the other's remaining path, waits there until the
  other has come by, then goes on. A robot that must make way for a guest and finds no spot (boxed in: the
  others stand round it) is given room: a robot waiting for it drives off where it stands (``ROOM_M`` beyond the gap).

Walking guests (``worlds.guests.GuestWalker``, in the same ``traffic`` mapping under their ids) count as
others under the same rules, with precedence: a robot holds for a guest in its way, plans round it
after ``REPLAN_S / 2``, and if there is no way round, steps aside off the rest of the guest's way (to a spot
clear of where the other guests on their feet stand, by a way round them) until the guest is seated or gone;
held on its way there while that guest waits for it, it chooses another spot. A step that would close the
gap to a guest is such a wait too (toward a robot it is not counted: the robot moves on; a seated guest does
not), and a first plan keeps clear of seated guests as of furniture: toward a seated guest the wait and gap
rules keep only the guests' own gap (``GUEST_GAP``), so a robot that has come to its safety distance from one
can still go round it. A guest waits for a robot in its way (it does not walk into one).

:class:`Separation` measures the smallest gap between any two robots' footprints over a run
(the trial's report will carry it). Nothing here reads the wall clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from agents.courier import constants as courier_consts
from agents.courier.controller import PathTracker, plan_path, reachable
from agents.errors import PlanningError
from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from restaurant.env import RestaurantEnv
from restaurant.experts.courier import static_grid
from restaurant.experts.g1_common import g1_grid
from worlds import constants as world_consts
from worlds.geometry import wrap_angle
from worlds.guests import GUEST_GAP, GuestWalker

SAFETY_M = 0.15  # the least gap two robots' footprints keep [m]
LOOK_M = 0.35  # how far ahead of its footprint a driving robot looks for another [m]
REPLAN_S = 1.0  # waiting this long, a robot plans round the others [s]
GIVE_UP_S = 20.0  # waiting this long with no way round, its drive fails [s]
ASIDE_S = 4.0  # two drives in each other's way this long (no way round): the later one steps aside [s]
ASIDE_M = 3.0  # ... to the nearest spot within this distance clear of the other's path [m]
ROOM_M = 1.0  # a robot making room for one boxed in while a guest waits for it keeps this much more than the gap [m]
BRAKE_FRACTION = 0.8  # a courier brakes at this share of its acceleration limit (its tracker's own braking)
APPROACH_M = 0.5  # a drive up to a hand-off partner ends with a straight leg this long [m]
SHORT_MOVE_M = 0.6  # a task's drive leg shorter than this (backing off a counter, turning to a courier) is
#                     the expert's own: it happens at the work spot, beside the robot it works with [m]
G1_WAYPOINT_M = 0.15  # a G1 heads for the next waypoint within this distance of the current one [m]
TRACK_MARGIN_M = 0.05  # a detour keeps this much more than the safety gap: a courier tracking it cuts the corners [m]
TURN_IN_PLACE_M = 1e-3  # a courier whose next run (a step and its stopping distance) is shorter turns in place [m]
LEAVE_MARGIN_M = 0.05  # a drive leaving its hand-off partner holds it to the rules again once this far past the gap [m]
SEATED_SLACK_M = 0.03  # a plan that starts this close to the distance kept from a seated guest may come this much
#   closer to that guest than the robot stood when it planned (``Drive._keep``) [m] ...
SEATED_FLOOR_M = 0.5 * GUEST_GAP  # ... never closer than this gap between footprint and guest [m]
GOAL_SLACK_M = 0.01  # ... and a goal nearer a seated guest than that distance may be driven to, this much inside [m]

PROGRESS_WINDOW_M = 1.0  # how far along its path ahead a drive looks for where it is (``Drive.fraction``) [m]
PARTNER_MODES = ("approach", "beside", "leave")  # how a drive treats its hand-off partner (``Drive``)
RADIUS = {"g1": g1_consts.ROBOT_RADIUS, "courier": courier_consts.FOOTPRINT_RADIUS}
"""Plan-view footprint radius of each mobile robot type [m] (station arms stand on counters: furniture)."""


def mobile_robots(env: RestaurantEnv) -> list[str]:
    """Ids of the robots that drive, in fleet order."""
    return [rid for rid, rtype in env.config.robots if rtype in RADIUS]


def robot_pose(env: RestaurantEnv, rid: str) -> np.ndarray:
    """(x, y, yaw) of a mobile robot's base in the world [m, m, rad]."""
    robot = env.robots[rid]
    return robot.base_pose(env.data) if isinstance(robot, g1_model.G1Robot) else robot.pose(env.data)


def drivable_with_every_seat_taken(env: RestaurantEnv, start, goal) -> bool:
    """Whether a G1 can plan from ``start`` to ``goal`` (x, y) [m] with a guest seated on every chair: its floor grid
    round each chair's seated guest as a first plan keeps clear of one (``Drive._plan``). A work pose chosen at opening
    must be reachable whoever sits down later (one_world_service trial 23: a bottle's work pose by table 1's chairs
    was blocked once its guests sat)."""
    from worlds.guests import GUEST_RADIUS

    seats = [(t.x + dx, t.y + dy) for t in env.config.layout.tables for dx, dy, _ in t.seat_offsets()]
    grid = g1_grid(env).with_circles(np.array(seats, dtype=float).reshape(-1, 2),
                                     np.full(len(seats), GUEST_RADIUS + SAFETY_M + TRACK_MARGIN_M))
    try:
        plan_path(grid, start, goal)
    except PlanningError:
        return False
    return True


def _rtype(env: RestaurantEnv, rid: str) -> str:
    return dict(env.config.robots)[rid]


class Separation:
    """The smallest gap between two mobile robots' footprints seen so far [m], and when and between whom."""

    def __init__(self, env: RestaurantEnv) -> None:
        self.env = env
        self.ids = mobile_robots(env)
        self.radii = np.array([RADIUS[_rtype(env, r)] for r in self.ids])
        self.min_gap = math.inf
        self.pair: tuple[str, str] | None = None
        self.t = 0.0

    def update(self, t: float, skip: frozenset[tuple[str, str]] = frozenset()) -> float:
        """Measures the current gaps at sim time ``t`` [s]; returns the smallest of them. ``skip``: pairs
        (in fleet order) not counted now: a G1 and the courier it hands to stand closer than the safety
        distance by design (their bodies do not touch: :class:`RobotContacts` says whether any do)."""
        xy = np.array([robot_pose(self.env, r)[:2] for r in self.ids])
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) - self.radii[:, None] - self.radii[None]
        np.fill_diagonal(gaps, np.inf)
        for a, b in skip:
            i, j = self.ids.index(a), self.ids.index(b)
            gaps[i, j] = gaps[j, i] = np.inf
        if not np.isfinite(gaps).any():
            return math.inf
        i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        now = float(gaps[i, j])
        if now < self.min_gap:
            self.min_gap, self.pair, self.t = now, (self.ids[min(i, j)], self.ids[max(i, j)]), float(t)
        return now


class RobotContacts:
    """Physical contacts between two robots' bodies (MuJoCo's contacts, not footprints): the ground truth
    of "no robot touches another". ``count`` control steps with one, the first (time, pair); the same for a
    robot touching a guest (``guest_count``, ``guest_first``)."""

    def __init__(self, env: RestaurantEnv) -> None:
        self.env = env
        m = env.model
        names = [rid for rid, _ in env.config.robots]
        owner = np.full(m.nbody, -1)
        for b in range(m.nbody):
            owner[b] = next((k for k, rid in enumerate(names) if m.body(b).name.startswith(f"{rid}/")), -1)
        self.names, self.geom_owner = names, owner[m.geom_bodyid]
        self.guest_geom = (m.geom_contype & world_consts.GUEST_BIT) != 0
        guest_of = np.array([mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in m.geom_bodyid])
        self.guest_name = guest_of
        self.count = 0
        self.first: tuple[float, tuple[str, str]] | None = None
        self.guest_count = 0  # control steps in which a robot touched a guest
        self.guest_first: tuple[float, tuple[str, str]] | None = None

    def update(self, t: float) -> None:
        d = self.env.data
        if d.ncon == 0:
            return
        g = d.contact.geom[:d.ncon]
        a, b = self.geom_owner[g[:, 0]], self.geom_owner[g[:, 1]]
        hit = (a >= 0) & (b >= 0) & (a != b)
        if hit.any():
            self.count += 1
            if self.first is None:
                k = int(np.argmax(hit))
                pair = tuple(sorted((self.names[a[k]], self.names[b[k]])))
                self.first = (float(t), pair)  # type: ignore[assignment]
        ga, gb = self.guest_geom[g[:, 0]], self.guest_geom[g[:, 1]]
        touch = ((a >= 0) & gb) | ((b >= 0) & ga)
        if touch.any():
            self.guest_count += 1
            if self.guest_first is None:
                k = int(np.argmax(touch))
                robot = self.names[a[k]] if a[k] >= 0 else self.names[b[k]]
                guest = self.guest_name[g[k, 1]] if gb[k] else self.guest_name[g[k, 0]]
                self.guest_first = (float(t), (robot, str(guest)))  # type: ignore[assignment]


def nearest_on_path(p: np.ndarray, xy: np.ndarray, first: int = 0, window: float = math.inf,
                    seg: np.ndarray | None = None) -> tuple[int, float]:
    """The point of polyline ``p`` (N, 2) nearest ``xy``, as (segment k, share t along it), sought from segment
    ``first`` on and no farther than ``window`` [m] of path past the end of that segment (``seg``: the segments'
    lengths, if known)."""
    best, k, t, ahead = math.inf, first, 0.0, 0.0
    for i in range(first, len(p) - 1):
        if window < math.inf and i > first + 1:  # the path from the end of segment ``first`` to this segment's start
            ahead += float(seg[i - 1] if seg is not None else np.linalg.norm(p[i] - p[i - 1]))
            if ahead > window:
                break
        ab = p[i + 1] - p[i]
        l2 = float(ab @ ab)
        u = 0.0 if l2 == 0 else float(np.clip((xy - p[i]) @ ab / l2, 0.0, 1.0))
        d = float(np.linalg.norm(p[i] + u * ab - xy))
        if d < best:
            best, k, t = d, i, u
    return k, t


@dataclass(frozen=True)
class DriveResult:
    robot: str
    arrived: bool
    reason: str  # "arrived" or why not
    waited_s: float  # time spent holding for another robot [s]
    replans: int


class Drive:
    """One mobile robot driving to ``goal`` (x, y, yaw) in the shared world; ``act()`` each control step.

    Progress is what the robot knows: the share of its planned path behind it (:attr:`fraction`).
    """

    def __init__(self, env: RestaurantEnv, rid: str, goal, tolerance: float = 0.05,
                 traffic: dict[str, "Drive"] | None = None, partner: str | None = None,
                 partner_mode: str = "approach") -> None:
        if rid not in mobile_robots(env):
            raise ValueError(f"{rid!r} is not a mobile robot of this restaurant (mobile: {mobile_robots(env)})")
        self.env, self.id, self.type = env, rid, _rtype(env, rid)
        self.goal = np.asarray(goal, dtype=float)
        self.tolerance = tolerance
        self.dt = env.config.control_dt
        self.radius = RADIUS[self.type]
        self.rank = mobile_robots(env).index(rid)  # the fleet order decides who swerves
        self.done = False
        self.failure = ""
        self.waited_s = 0.0
        self._waiting = 0.0  # the current wait [s]
        self._gap_for: str | None = None  # the robot whose gap this one holds at (see _gap_hold) ...
        self._gap_s = 0.0  # ... for this long [s]
        self.replans = 0
        self.no_way = ""  # why the last detour could not be planned
        self._aside_of: str | None = None  # stepping aside for this robot (see _step_aside) ...
        self.no_aside_for: str | None = None  # the robot (or guest) this one found no spot to step aside for, since
        #   its last step (an earlier robot then steps aside for it, where it can: two G1s in the lane between a
        #   table and a counter; for a guest, the robot waiting for this one makes room: ``boxed_for_guest``)
        self._resume_goal: np.ndarray | None = None  # ... then on to this goal
        self._aside_reached = False  # a courier's tracker has finished its path to the spot aside (it waits there)
        # A hand-off's partner, left out of the wait, yield and gap rules, ``partner_mode``:
        # "approach": the robot this one drives up to (its goal lies within the partner's safety distance
        #   by design): round it to a point APPROACH_M short of the goal, then a straight leg;
        # "beside": one waiting beside this robot's goal (a G1 going to the counter a courier waits at):
        #   planned on the furniture alone;
        # "leave": the one it sets off from (a courier leaving the G1 that loaded its tray): planned round it,
        #   and held to the rules again once clear of it (``LEAVE_MARGIN_M`` past the safety gap).
        if partner_mode not in PARTNER_MODES:
            raise ValueError(f"partner_mode must be one of {PARTNER_MODES}, got {partner_mode!r}")
        self.partner = partner
        self.partner_mode = partner_mode if partner is not None else ""
        # The drives under way in the same world (this one joins): a robot sees where another is heading.
        self.traffic = traffic if traffic is not None else {}
        self._frac_hi = 0.0  # the largest share of the drive reported so far (``fraction``)
        self._seated_floor: dict[str, float] = {}  # per seated guest, the distance this plan keeps (``_keep``) [m]
        self._plans = 0  # paths planned so far: with the sim time, what ``ahead``'s memo is valid for
        self._ahead_memo: tuple | None = None
        self._plan(around_all=False)  # raises PlanningError if there is no way: then it never joins the traffic
        self.traffic[rid] = self

    # planning ----------------------------------------------------------------------------------
    def _others(self) -> tuple[np.ndarray, np.ndarray]:
        """Discs of the other mobile robots and the guests where they stand now (see ``_discs``)."""
        return self._discs([r for r in mobile_robots(self.env) if r not in (self.id, self.partner)], self._walkers())

    def _discs(self, robots: list[str], walkers: list[GuestWalker]) -> tuple[np.ndarray, np.ndarray]:
        """Discs of ``robots`` and ``walkers`` where they stand now: radius + SAFETY_M + TRACK_MARGIN_M, less where
        this robot is already closer than that (its own start must stay free to plan from)."""
        xy = robot_pose(self.env, self.id)[:2]
        centres = np.array([robot_pose(self.env, r)[:2] for r in robots] + [w.xy for w in walkers]).reshape(-1, 2)
        room = np.linalg.norm(centres - xy, axis=1) - self.radius - 0.02
        radii = np.array([RADIUS[_rtype(self.env, r)] + SAFETY_M + TRACK_MARGIN_M for r in robots]
                         + [w.radius + SAFETY_M + TRACK_MARGIN_M for w in walkers])
        return centres, np.maximum(np.minimum(radii, room), 0.0)

    def _walkers(self) -> list[GuestWalker]:
        """The guests on the floor of this world (walking or seated), in the order they came in."""
        return [w for w in self.traffic.values() if isinstance(w, GuestWalker) and not w.gone]

    def _plan(self, around_all: bool) -> bool:
        """A path on the floor plan; ``around_all``: round every other robot as it stands now (a
        detour: if there is none, for instance the goal is taken, the robot keeps its path and waits).
        The first plan sees only the furniture: the others move, and the wait rule keeps them apart."""
        grid = g1_grid(self.env) if self.type == "g1" else static_grid(self.env)
        self._seated_floor = self._seated_floors()
        if around_all:
            grid = grid.with_circles(*self._others())
        else:  # seated guests stay where they are: the first plan keeps its distance from them as from furniture
            seated = [w for w in self._walkers() if w.seated]
            if seated:
                grid = grid.with_circles(*self._discs([], seated))
        start = robot_pose(self.env, self.id)
        goal, last = self.goal[:2], []
        if self.partner_mode == "leave":
            xy = robot_pose(self.env, self.id)[:2]
            other = robot_pose(self.env, self.partner)[:2]
            room = float(np.linalg.norm(other - xy)) - self.radius - 0.02
            reach = RADIUS[_rtype(self.env, self.partner)] + SAFETY_M
            grid = grid.with_circles(other[None], np.array([max(min(reach, room), 0.0)]))
        if self.partner_mode == "approach":
            # Up to a hand-off: round the partner to a point APPROACH_M behind the goal, then straight in,
            # heading as the goal does (the partner's footprint circle overlaps the goal's by design).
            goal = self.goal[:2] - APPROACH_M * np.array([math.cos(self.goal[2]), math.sin(self.goal[2])])
            last = [self.goal[:2]]
            grid = grid.with_circles(robot_pose(self.env, self.partner)[None, :2],
                                     np.array([RADIUS[_rtype(self.env, self.partner)] + SAFETY_M]))
        try:
            path = plan_path(grid, start[:2], goal)
        except PlanningError as err:
            if not around_all:
                raise
            self.no_way = str(err)
            return False
        path = np.vstack([path, *last]) if last else path
        base = self.fraction if self._plans else 0.0  # the share done when a new plan replaces the last one
        self.path = np.vstack([start[:2], path[1:]]) if len(path) > 1 else np.vstack([start[:2], self.goal[:2]])
        self._plans += 1
        self._seg_len = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.length = float(self._seg_len.sum())
        self._p_base, self._seg = base, 0
        self._left_after = np.r_[np.cumsum(self._seg_len[::-1])[::-1][1:], 0.0]  # path length after each segment
        self._k = 1
        if self.type == "courier":
            self.tracker = PathTracker(self.path, self.dt, goal_yaw=float(self.goal[2]))
        self._aside_reached = False
        return True

    @property
    def progress(self) -> float:
        """:attr:`fraction`: what a drive run as part of an expert reports of itself."""
        return self.fraction

    @property
    def fraction(self) -> float:
        """Share of the drive behind the robot, in [0, 1], by its own plan: the path length left from the
        nearest point of its path ahead of the last one (a path may double back: the nearest point is sought
        from the last one on), over the path's length; when a detour or a step aside replaces the path, the
        new path covers what was left. So it rises while the robot drives along any of its plans, a detour
        away from the goal included (measured as the straight distance to the goal, a detour read as no
        progress for its whole length, and the scheduler took a courier that drove round another for 30 s
        as stalled: one_world trial 21), holds while the robot waits, and never falls."""
        if self.done:
            return 1.0
        share = 1.0 - self._left_on_path() / max(self.length, 1e-9)
        # Never less than before: a base settling back a few millimetres while it waits has not undone its drive.
        self._frac_hi = max(self._frac_hi, float(np.clip(self._p_base + (1.0 - self._p_base) * share, 0.0, 1.0)))
        return self._frac_hi

    def _left_on_path(self) -> float:
        """Path length [m] from the robot's nearest point on its path to the path's end. The nearest point is
        sought from the last one's segment on, up to ``PROGRESS_WINDOW_M`` of path past that segment: a path that
        doubles back must not be read as driven where it passes near the robot again."""
        seg = self._seg_len
        k, t = nearest_on_path(self.path, robot_pose(self.env, self.id)[:2], self._seg, PROGRESS_WINDOW_M, seg)
        self._seg = k
        return float((1.0 - t) * seg[k] + self._left_after[k]) if len(seg) else 0.0

    # driving -----------------------------------------------------------------------------------
    def stopping_m(self) -> float:
        """How far this robot runs on once it starts to brake [m]: a courier at its gentle deceleration,
        a G1's position-driven base within a control step or two."""
        if self.type == "courier":
            v = abs(float(self.env.robots[self.id].velocity(self.env.data)[0]))
            return v * v / (2 * BRAKE_FRACTION * courier_consts.MAX_ACCEL) + v * self.dt
        return 2 * g1_consts.BASE_MAX_SPEED * self.dt

    def ahead(self, dist: float) -> np.ndarray:
        """(N, 2) points every 5 cm along the planned path from the robot's nearest point on it, ``dist`` [m] on.

        Within a control step every drive asks for every other's (``sweep``) and its own (``blocker``): the
        points are kept for the step's sim time, this path and ``dist`` (the robot does not move in between)."""
        key = (float(self.env.data.time), self._plans, float(dist))
        if self._ahead_memo is not None and self._ahead_memo[0] == key:
            return self._ahead_memo[1].copy()
        out = self._ahead(dist)
        self._ahead_memo = (key, out)
        return out.copy()

    def _ahead(self, dist: float) -> np.ndarray:
        xy, p = robot_pose(self.env, self.id)[:2], self.path
        k, t = nearest_on_path(p, xy)
        pts, left, pos = [xy], dist, p[k] + t * (p[k + 1] - p[k])
        while left > 0 and k < len(p) - 1:
            seg = p[k + 1] - pos
            n = float(np.linalg.norm(seg))
            take = min(n, left)
            if n > 1e-9:
                pts.extend(pos + seg / n * s for s in np.arange(0.05, take + 1e-9, 0.05))
            left -= take
            pos, k = p[k + 1], k + 1
        return np.array(pts)

    def blocker(self) -> str | None:
        """The robot whose footprint comes within the safety distance of this one's, anywhere on the next
        stretch of its path (its look-ahead plus stopping distance), if any: nearest first."""
        sweep = self.ahead(LOOK_M + self.stopping_m())
        near = []
        for other in mobile_robots(self.env):
            if other in (self.id, self.partner):
                continue
            reach = self._reach(other)
            theirs = self.traffic[other].sweep() if other in self.traffic else robot_pose(self.env, other)[None, :2]
            d = float(np.linalg.norm(sweep[:, None] - theirs[None], axis=2).min())
            here = float(np.linalg.norm(sweep[0] - theirs[0]))
            # Already within reach and not coming closer along the path (moving off): not in the way.
            if d < reach and not (here < reach and d >= here - 1e-6):
                near.append((d, other))
        for w in self._walkers():
            reach = self._keep(w)
            theirs = w.sweep()
            d = float(np.linalg.norm(sweep[:, None] - theirs[None], axis=2).min())
            here = float(np.linalg.norm(sweep[0] - theirs[0]))
            if d < reach and not (here < reach and d >= here - 1e-6):
                near.append((d, w.id))
        return min(near)[1] if near else None

    def sweep(self) -> np.ndarray:
        """Where this robot will be over its next stretch (its position alone once arrived or failed; holding, a
        courier still rolls on its stopping distance: one_world_service trial 93, two couriers crossing at 0.6 m/s,
        each read the other's braking as standing still, went on, and stopped 10.3 cm apart; a G1 stops at once)."""
        holding = self._waiting > 0
        if self.done or self.failure or (holding and self.type != "courier"):
            return robot_pose(self.env, self.id)[None, :2]
        return self.ahead((0.0 if holding else LOOK_M) + self.stopping_m())

    def act(self) -> np.ndarray:
        """This control step's action for the robot (it holds once done or failed)."""
        robot, data = self.env.robots[self.id], self.env.data
        if self.done or self.failure:
            return self._hold()
        pose = robot_pose(self.env, self.id)
        if self.partner_mode == "leave" and self._clear_of(self.partner, pose[:2]):
            self.partner, self.partner_mode = None, ""  # it has left the partner's side: the rules hold toward it
        at_goal = float(np.linalg.norm(pose[:2] - self.goal[:2])) < self.tolerance or self._aside_reached
        if self._aside_of is not None and (at_goal or self._waiting > 0):
            if self._may_resume():
                self.goal, self._aside_of = self._resume_goal, None
                self._plan(around_all=False)
                at_goal = float(np.linalg.norm(pose[:2] - self.goal[:2])) < self.tolerance
            elif at_goal or not self._holds_up_guest():
                self._waiting = 0.0
                return self._hold()  # stood aside (or on its way there): until the other has gone by
            # Else held on its way aside while the guest it makes way for waits for it (one_world trials 28, 39:
            # the next guest of the party, in single file behind the first, stands between it and its spot):
            # the wait counts, and ``_blocked`` chooses another spot.
        if not at_goal:
            other = self.blocker()
            if other is not None:
                return self._blocked(other)
        if self.type == "courier":
            commanded = self.tracker.limiter.last.copy()
            a = self.tracker.step(robot.observe(data))
            heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
            run_m = float(a[0]) * self.dt + self.stopping_m()
            # A footprint is a disc: turning in place does not close a gap (one_world trial 45: a courier facing
            # the courier it stepped aside for, its speed a few mm/s, was held by the gap rule from turning to go).
            other = self._closes_in(pose[:2] + heading * run_m) if abs(run_m) > TURN_IN_PLACE_M else None
            if other is not None:
                # Braking gently (the look-ahead includes the stopping distance), from the speed it had: the
                # tracker's step, not taken, must not count in the rate limit (it cancelled the braking).
                self.tracker.limiter.last = commanded
                return self._gap_hold(other)
            self._moved()
            if self._aside_of is not None:  # at the spot aside the drive is not over: it waits, then resumes
                self._aside_reached = bool(self.tracker.done)  # (one_world_service trial 17: a guide's drive
            else:  # ended where it had stepped aside for its own party at the entrance, 5 m from the table)
                self.done = bool(self.tracker.done)
            return a
        # G1: the base adapter moves toward the commanded pose at its bounded speed.
        while self._k < len(self.path) - 1 and float(np.linalg.norm(self.path[self._k] - pose[:2])) < G1_WAYPOINT_M:
            self._k += 1
        a = robot.hold_action(data)
        target = self.path[self._k]
        step = target - pose[:2]
        n = float(np.linalg.norm(step))
        other = self._closes_in(pose[:2] + step / n * min(n, g1_consts.BASE_MAX_SPEED * self.dt * 4)) if n > 1e-9 else None
        if other is not None:
            return self._gap_hold(other)
        self._moved()
        a[g1_model.ACTION_BASE] = (target[0], target[1], self.goal[2])
        yaw_err = abs(wrap_angle(pose[2] - self.goal[2]))
        if at_goal and yaw_err < 0.03:
            self.done = True
        return a

    def _blocked(self, other: str) -> np.ndarray:
        """Holds for ``other`` in its way: the wait counts, and the robot plans round it, steps aside, or gives
        up, as the rules say (module docstring)."""
        self._waiting += self.dt
        self.waited_s += self.dt
        # The robot earlier in the fleet order goes round the one in its way soon; the later one
        # holds (it is yielding) and goes round only if the other does not come by.
        # A guest goes first: the robot plans round it soon (the guest waits for it meanwhile).
        guest = isinstance(self.traffic.get(other), GuestWalker)
        patience = REPLAN_S * (0.5 if guest or self.rank < mobile_robots(self.env).index(other) else 3)
        if self._waiting >= patience and self._waiting - self.dt < patience:
            self.replans += 1
            self._plan(around_all=True)
        if (self._waiting >= (patience + REPLAN_S if guest else ASIDE_S) and (self._aside_of is None or self._holds_up_guest())
                and self._step_aside(other if self._aside_of is None else self._aside_of)):
            self._waiting = 0.0
            return self._hold()
        if self._waiting >= GIVE_UP_S:
            self.failure = f"blocked by {other} for {GIVE_UP_S:g} s" + (f" ({self.no_way})" if self.no_way else "")
        return self._hold()

    def _moved(self) -> None:
        """A step taken: no wait, no gap hold under way, and no longer boxed in (``no_aside_for``)."""
        self._waiting = 0.0
        self._gap_for, self._gap_s = None, 0.0
        self.no_aside_for = None

    def _gap_hold(self, other: str) -> np.ndarray:
        """A step would close the gap to ``other``: toward a guest it is a wait like any other (a seated guest does
        not move off: held for good, one_world trial 29); toward a robot it holds without counting as a wait (two
        robots passing on detours; the other moves on). Unless the other's drive holds at this one's gap or waits
        for it too (one_world trial 20: a courier setting off from a table and a G1 crossing toward its park, each
        a step from closing on the other): then after ``ASIDE_S`` the later one in the fleet order steps aside,
        and a robot still held so after ``GIVE_UP_S`` fails its drive. Toward one standing aside for this robot, it
        plans round it every ``REPLAN_S`` and fails after ``GIVE_UP_S``. (A robot that stands or moves under its
        task's own control, a courier backing into a dock, is waited for.)"""
        theirs = self.traffic.get(other)
        if isinstance(theirs, GuestWalker):
            return self._blocked(other)
        self._waiting = 0.0
        if self._gap_for != other:
            self._gap_for, self._gap_s = other, 0.0
        # Counted while the other waits for this one too: it holds at this one's gap, or this one is in its way, or it
        # stands aside for this one (it will not move off: its spot is clear of this one's path, but this robot, a
        # corner cut off that path, can pass it closer than the gap; one_world_service trial 82: a G1 held 33 s by a
        # courier 0.87 m off that waited aside for it, until the scheduler took the courier for stalled).
        aside = isinstance(theirs, Drive) and theirs._aside_of == self.id
        if (isinstance(theirs, Drive) and not (theirs.done or theirs.failure)
                and (aside or theirs._gap_for == self.id or theirs.blocker() == self.id)):
            self._gap_s += self.dt
            if aside:  # this robot goes round it (round every robot), every REPLAN_S it is held
                if int(self._gap_s / REPLAN_S + 1e-9) > int((self._gap_s - self.dt) / REPLAN_S + 1e-9):
                    self.replans += 1
                    self._plan(around_all=True)
            elif self._gap_s >= ASIDE_S > self._gap_s - self.dt and self._aside_of is None and self._step_aside(other):
                self._gap_for, self._gap_s = None, 0.0
                return self._hold()
            if self._gap_s >= GIVE_UP_S:
                which = ", which stood aside for it," if aside else ""
                self.failure = f"held at the gap to {other}{which} for {GIVE_UP_S:g} s" + (
                    f" ({self.no_way})" if aside and self.no_way else "")
        else:
            self._gap_s = 0.0
        return self._hold()

    # making way ---------------------------------------------------------------------------------
    def step_aside_for(self, other: str) -> bool:
        """Drives off the rest of ``other``'s way (a guest's, or a robot's drive that waits for this one) and back
        to this drive's goal once it has come by; returns whether there is such a spot (see ``_step_aside``)."""
        return self._step_aside(other)

    def _step_aside(self, other: str) -> bool:
        """Two drives each in the other's way, where neither can go round (a G1-wide lane): the later one in
        the fleet order drives to the nearest spot clear of the other's remaining path (and of where the
        other stands and is going) and waits there until it has gone by. Where the later one finds no such
        spot (it says so: ``no_aside_for``), the earlier one steps aside for it the same way (one_world with a
        restock: two G1s in the lane between table 1's service end and the pass counter, the later one
        boxed in by the tea bar). For one that must make way for a guest and has no spot (``boxed_for_guest``),
        this robot, waiting for it, drives off where it stands instead (``ROOM_M`` beyond the gap). Returns
        whether it stepped aside."""
        theirs = self.traffic.get(other)
        # Where the other guests on their feet stand: the spot keeps clear of them, and the way to it goes round
        # them (one_world trials 28, 39: the spot nearest to a robot making way for a party's first guest lay
        # beside the aisle the second one waited in, and the second one stood in the way to it).
        standing = [w for w in self._walkers() if w.walking and w.id != other]
        if isinstance(theirs, GuestWalker):  # off the rest of a guest's way, whoever is first in the fleet
            if not theirs.walking:
                return False
            reach = self._reach(other)
            route = theirs.route_ahead()
        else:
            if theirs is None or theirs.done or theirs.failure:
                return False
            if theirs.boxed_for_guest():
                # It must make way for a guest and has nowhere to go: this robot, waiting for it, makes room
                # (off where it stands by ROOM_M more than the safety gap), so that it can (one_world_guided
                # trial 54: a G1 on its way to its park held for a guest walking in, with no spot to step aside
                # to, and a courier waited behind it for the table end it stood on).
                reach = self._reach(other) + ROOM_M
                route = robot_pose(self.env, other)[None, :2]
            elif ((self.rank < theirs.rank and theirs.no_aside_for != self.id)
                    or (theirs.blocker() != self.id and theirs._gap_for != self.id)):
                return False
            else:
                reach = self._reach(other)
                route = np.vstack([theirs.ahead(theirs.length + 1.0), theirs.goal[None, :2]])
        grid = g1_grid(self.env) if self.type == "g1" else static_grid(self.env)
        here = robot_pose(self.env, self.id)[:2]
        h, w = grid.shape
        rows, cols = np.mgrid[0:h, 0:w]
        xy = np.stack([grid.origin[0] + cols * grid.resolution, grid.origin[1] + rows * grid.resolution],
                      -1).reshape(-1, 2)
        near = np.linalg.norm(xy - here, axis=1)
        ok = (near <= ASIDE_M) & (grid.clearance.reshape(-1) >= self.radius + 0.05)
        lay = self.env.config.layout
        ok &= (np.abs(xy[:, 0]) < lay.half_length) & (np.abs(xy[:, 1]) < lay.half_width)
        idx = np.flatnonzero(ok)
        if not len(idx):
            self.no_aside_for = other
            return False
        clear = np.linalg.norm(xy[idx, None] - route[None], axis=2).min(axis=1) >= reach + 0.05
        if standing:
            guests_xy = np.array([w.xy for w in standing])
            clear &= np.linalg.norm(xy[idx, None] - guests_xy[None], axis=2).min(axis=1) >= self._reach(standing[0].id) + 0.05
        # Reached round every other robot and guest, as the drive there will plan (``_plan(around_all=True)``).
        blocked = grid.with_circles(*self._others())
        idx = idx[clear & reachable(blocked, here).reshape(-1)[idx]]
        before = (self.goal.copy(), self._aside_of, self._resume_goal)
        for i in idx[np.argsort(near[idx], kind="stable")][:12]:
            try:
                plan_path(blocked, here, xy[i])
            except PlanningError:
                continue
            if self._aside_of is None:  # (choosing another spot on its way aside: the drive's own goal is kept)
                self._resume_goal = self.goal.copy()
            self._aside_of = other
            self.goal = np.array([xy[i][0], xy[i][1], self.goal[2]])
            self.replans += 1
            if not self._plan(around_all=True):
                self.goal, self._aside_of, self._resume_goal = before
                if self._aside_of is not None:
                    self._plan(around_all=True)
                break
            self.no_aside_for = None
            return True
        self.no_aside_for = other
        return False

    def boxed_for_guest(self) -> bool:
        """Holding for a walking guest in its way, with no spot to step aside to (``no_aside_for`` names the guest)."""
        w = self.traffic.get(self.no_aside_for or "")
        return isinstance(w, GuestWalker) and w.walking and self._waiting > 0

    def _holds_up_guest(self) -> bool:
        """On its way aside for a guest who waits for this robot (it is still in the guest's way)."""
        theirs = self.traffic.get(self._aside_of)
        return isinstance(theirs, GuestWalker) and theirs.walking and theirs.blocked_by == self.id

    def _may_resume(self) -> bool:
        """Stood aside: the other robot's drive is over, or it has come by (it no longer waits for this one)."""
        theirs = self.traffic.get(self._aside_of)
        if isinstance(theirs, GuestWalker):
            return not theirs.walking  # the guest is seated, or out of the door
        if theirs is None or theirs.done or theirs.failure:
            return True
        return theirs._waiting == 0.0 and theirs._gap_for != self.id and theirs.blocker() != self.id and float(np.linalg.norm(
            robot_pose(self.env, self._aside_of)[:2] - theirs.goal[:2])) < float(np.linalg.norm(
                robot_pose(self.env, self.id)[:2] - theirs.goal[:2]))

    def _reach(self, other: str) -> float:
        """Centre distance at which this robot's footprint and ``other``'s (a robot's or a guest's) are the
        safety gap apart [m]."""
        w = self.traffic.get(other)
        return self.radius + (w.radius if isinstance(w, GuestWalker) else RADIUS[_rtype(self.env, other)]) + SAFETY_M

    def _keep(self, w: GuestWalker) -> float:
        """Centre distance the wait and gap rules keep from guest ``w`` [m]: the safety gap from a guest on its
        feet; from a seated one, which does not move off, only the gap a walking guest keeps from a robot
        (``GUEST_GAP``). Plans keep the full safety gap (and ``TRACK_MARGIN_M``) from a seated guest as from
        furniture; a courier cutting a corner, or one whose path was planned before the guest sat down,
        would otherwise stand held at its safety distance for good (one_world trial 32: every step along
        the detour round the seated guest, planned from that point, came a millimetre closer)."""
        if w.seated:
            return self._seated_floor.get(w.id, self._keep_seated(w))
        return self._reach(w.id)

    def _keep_seated(self, w: GuestWalker) -> float:
        """The distance ``_keep`` keeps from seated guest ``w`` with no plan's floor: ``GUEST_GAP`` between them [m]."""
        return self.radius + w.radius + GUEST_GAP

    def _seated_floors(self) -> dict[str, float]:
        """Per guest seated as a plan is made, the distance its drive keeps from it [m]: ``_keep_seated``, lowered
        to ``SEATED_SLACK_M`` under where the robot stands (one_world_service trial 15: a courier setting off from
        its park 0.3 mm outside that distance, its plan, whose start the grid must leave free, a few mm inside it:
        held for good) and to ``GOAL_SLACK_M`` under where its goal is (a G1's work pose at the tea bar's end
        beside a guest seated at table 1, one_world_service with the canisters, trial 38: held 20 s, three
        attempts), never under ``SEATED_FLOOR_M``."""
        xy, goal = robot_pose(self.env, self.id)[:2], self.goal[:2]
        return {w.id: max(min(self._keep_seated(w), float(np.linalg.norm(w.xy - xy)) - SEATED_SLACK_M,
                              float(np.linalg.norm(w.xy - goal)) - GOAL_SLACK_M), self.radius + w.radius + SEATED_FLOOR_M)
                for w in self._walkers() if w.seated}

    def _clear_of(self, other: str, xy: np.ndarray) -> bool:
        """Whether this robot's footprint at ``xy`` is more than the safety gap (and LEAVE_MARGIN_M) from ``other``'s."""
        return float(np.linalg.norm(np.asarray(xy) - robot_pose(self.env, other)[:2])) > self._reach(other) + LEAVE_MARGIN_M

    def _closes_in(self, next_xy: np.ndarray) -> str | None:
        """The robot or guest that being at ``next_xy`` (a few steps on) would bring within SAFETY_M of this
        robot, closer than now, if any."""
        xy = robot_pose(self.env, self.id)[:2]
        for other in mobile_robots(self.env):
            if other in (self.id, self.partner):
                continue
            o = robot_pose(self.env, other)[:2]
            reach = self._reach(other)
            after = float(np.linalg.norm(next_xy - o))
            if after < reach and after < float(np.linalg.norm(xy - o)):
                return other
        for w in self._walkers():
            reach = self._keep(w)
            after = float(np.linalg.norm(next_xy - w.xy))
            if after < reach and after < float(np.linalg.norm(xy - w.xy)):
                return w.id
        return None

    def _hold(self) -> np.ndarray:
        robot, data = self.env.robots[self.id], self.env.data
        if self.type == "courier":
            return self.tracker.limiter(np.zeros(2)).astype(np.float32)
        a = robot.hold_action(data)
        a[g1_model.ACTION_BASE] = robot.base_pose(data)  # stop where it is
        return a

    def result(self) -> DriveResult:
        reason = "arrived" if self.done else (self.failure or "still driving")
        return DriveResult(self.id, self.done, reason, round(self.waited_s, 3), self.replans)


class TrafficGoTo:
    """A courier skill (``GoToSkill``'s interface) that drives as a :class:`Drive` among the other robots:
    a task's drive leg in a shared world (a delivery's way to the table) keeps the same rules as the
    trial's own drives between stations. Planned at its first step, from where the courier stands then."""

    def __init__(self, env: RestaurantEnv, rid: str, goal, traffic: dict[str, "Drive"],
                 leaving: str | None = None) -> None:
        self.env, self.id, self.goal, self.traffic = env, rid, np.asarray(goal, float), traffic
        self.leaving = leaving  # the robot it sets off from beside (the G1 that loaded its tray)
        self.drive: Drive | None = None

    @property
    def done(self) -> bool:
        return self.drive is not None and self.drive.done

    @property
    def progress(self) -> float:
        return 0.0 if self.drive is None else self.drive.fraction

    def step(self, obs) -> np.ndarray:
        if self.drive is None:
            self.drive = Drive(self.env, self.id, self.goal, traffic=self.traffic, partner=self.leaving,
                               partner_mode="leave")
        a = self.drive.act()
        if self.drive.failure:
            raise PlanningError(f"drive: {self.drive.failure}")
        return a


def drive_all(env: RestaurantEnv, goals: dict[str, tuple[float, float, float]], max_s: float = 60.0,
              separation: Separation | None = None, partners: dict[str, str] | None = None) -> dict[str, DriveResult]:
    """Drives each robot of ``goals`` to its goal at once in ``env`` (the others hold), until all have
    arrived or failed or ``max_s`` of sim time; ``separation`` (if given) is updated every step;
    ``partners``: robot -> the hand-off partner it drives up to."""
    traffic: dict[str, Drive] = {}
    partners = partners or {}
    drives = {rid: Drive(env, rid, g, traffic=traffic, partner=partners.get(rid)) for rid, g in goals.items()}
    sep = separation or Separation(env)
    t = 0.0
    while t < max_s and not all(d.done or d.failure for d in drives.values()):
        actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
        actions.update({rid: d.act() for rid, d in drives.items()})
        env.advance(actions)
        t += env.config.control_dt
        sep.update(t)
        if env.failure:
            raise RuntimeError(env.failure)
    return {rid: d.result() for rid, d in drives.items()}
