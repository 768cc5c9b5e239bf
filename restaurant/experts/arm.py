"""Experts of the station-arm tasks: top-down pick-and-place chains through the arm's joints.

``setup`` draws the task's objects at random free spots within the arm's comfortable reach
(0.35-0.6 m from its base) on its station top, keeping the other props where the env put
them (one that covers the cooking spot is moved off it): that is the episode's initial
state. From the first tick on, the arm acts through its joint targets and gripper command
only (``agents.arm.skills.PickPlaceSkill``: IK once per segment, minimum-jerk joint moves).

``cook_dumplings`` times the steamer standing upright on the hot spot (its monitor) and waits
for COOK_SECONDS.

``brew_tea`` and ``dispense_drink`` pour: the arm side-grasps the vessel (canister, bottle),
tips it with its mouth aimed over the pot or cup (``agents.arm.skills.ArmScript`` moves; the vessel's pose in
the hand is measured when each move starts), holds it tipped until its monitor has counted the
leaves (``worlds.liquid.LeafModel``) or drink (``BottleStream``) in, and puts it back where it
stood. The scene has no leaf or liquid particles: what the scorer reads is counted into
``TaskState`` by the task's own counter (``TaskSpec.counter``), not by the expert.
"""

from __future__ import annotations

import math
from typing import Callable

import mujoco
import numpy as np

from agents.arm import constants as arm_consts
from agents.arm.controller import ArmIK, JointInterpolator, move_duration
from agents.arm.skills import ArmScript, Move, PickPlaceConfig, PickPlaceSkill
from agents.skills import MoveSequence, Trajectory, settle_times
from agents.ik import IKResult
from restaurant.experts.base import Expert, ExpertError, SkillQueueExpert, part_rolling_props
from restaurant.tasks import library as task_library
from restaurant.tasks.base import near_site, prop_pose, started_on, upright
from worlds import constants as world_consts
from worlds import props
from worlds.liquid import MOUTH, BottleStream, LeafModel, rim_centre

REACH = (0.35, 0.6)  # objects start this far from the arm's base in plan [m]
GAP = 0.03  # free space kept between a drawn spot and any other prop [m]
# Closing at full speed, the fingers tunnel through the 4-5 mm walls of cups and steamers in
# one physics step and hook inside them; ramping the close command keeps them slow.
CLOSE_RATE = 2.5  # fastest change of the gripper command toward closed [1/s]
COOK_WAIT_MARGIN = 0.5  # the expert waits this much past COOK_SECONDS [s]
FRUIT_SPACING = 0.045  # the two fruits go this far either side of the plate centre [m]
# TCP height above a prop's bottom when grasped: pads (4 cm) on the side walls, palm clear of the top.
# The steamer's lid overhangs its basket by 2 mm: pads centred 3 cm up (top edge at the lid's
# bottom) squeezed the lid's rim and dragged it off the basket during the carry; 2.5 cm keeps
# the pads' top edge 5 mm below the lid.
GRASP_HEIGHT = {world_consts.STEAMER: 0.025, world_consts.FRUIT: props.FRUIT_SPEC.radius, world_consts.CUP: 0.045}
# The loose lid rests on the basket's thin rim on friction alone and walked off it under the
# default carry (1.5 rad/s peak joint speed: 3-4 of 20 seeds ended with the lid 2-3 cm off);
# a steamer is carried slower.
CARRY_SPEED = {world_consts.STEAMER: 0.7}  # peak joint speed of moves while holding this kind [rad/s]

class WrappingArmIK(ArmIK):
    """``ArmIK`` that retries a failed solve from equivalent warm starts.

    The pan seed turns wrist_3 in step with the pan, so over a few radial top-down moves
    wrist_3 winds up against its ±2π limit and the solve stalls there (16-53 cm errors on
    7 of 50 plate_fruit and 9 of 50 load_dish_rack seeds). The same TCP pose is reached with
    wrist_3 (and the pan) a full turn back: a failed solve is retried from the warm start with
    those joints wrapped into (-π, π], then from HOME_QPOS, and the converged solution nearest
    the warm start is kept.
    """

    def solve(self, target_pos, target_quat, q_init, base_pos=None, base_quat=None) -> IKResult:
        res = super().solve(target_pos, target_quat, q_init, base_pos, base_quat)
        if res.converged:
            return res
        q = np.asarray(q_init, float)
        wrapped = q.copy()
        wrapped[[0, 5]] = (wrapped[[0, 5]] + math.pi) % (2 * math.pi) - math.pi
        tries = [super(WrappingArmIK, self).solve(target_pos, target_quat, s, base_pos, base_quat)
                 for s in (wrapped, np.array(arm_consts.HOME_QPOS))]
        good = [r for r in tries if r.converged]
        return min(good, key=lambda r: float(np.max(np.abs(r.q - q)))) if good else res


_IK: ArmIK | None = None


def shared_ik() -> ArmIK:
    """One IK model for every arm expert (each ``ArmIK`` compiles a small model)."""
    global _IK
    if _IK is None:
        _IK = WrappingArmIK()
    return _IK


# Footprint radii that differ from PropSpec.radius: the bin's spec gives its half length
# (0.16 m), but its 32 x 24 cm box reaches its half diagonal.
# A teapot's stick handle reaches 13.5 cm from its axis (worlds.props.add_teapot).
FOOTPRINT = {world_consts.BIN: math.hypot(0.16, 0.12),
             world_consts.TEAPOT: props.TEAPOT_SPEC.radius + 2 * props.TEAPOT_HANDLE_HALF_LENGTH - 0.005}  # [m]


def _radius(view, name: str) -> float:
    kind = view.props[name].kind
    return FOOTPRINT.get(kind, props.SPECS[kind].radius)


class StowSkill:
    """The arm's joints back to HOME_QPOS, gripper open (minimum-jerk at the joints' speed limit): in a shared
    world a station arm that is done leaves its counter's working area to the robots that come next. One
    joint-space move on the arms' shared sequencing model (``agents.skills.MoveSequence``)."""

    label = "stow"

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self._seq = MoveSequence([self], self._plan)
        self._last: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self._seq.done

    @property
    def progress(self) -> float:
        return self._seq.progress

    def _plan(self, _move, q0: np.ndarray, _obs) -> Trajectory:
        home = np.array(arm_consts.HOME_QPOS)
        end = move_duration(q0, home)
        interp = JointInterpolator(q0, home, end)
        times = settle_times(self.dt, end)
        return Trajectory(np.array([interp(t) for t in times]), home, np.minimum(1.0, np.array(times) / end))

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        row = self._seq.step(obs, lambda: np.asarray(obs["qpos"], float))
        if row is not None:
            _, tr, k = row
            self._last = tr.q[k]
        q = self._last if self._last is not None else np.array(arm_consts.HOME_QPOS, float)
        return np.array([*q, 1.0], np.float32)


class ArmExpert(SkillQueueExpert):
    """Base of the station-arm experts: free-spot sampling and a queue of pick-place skills."""

    station = world_consts.KITCHEN_0

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._reserved: list[tuple[float, float, float]] = []  # extra discs (x, y, r) kept free [m]
        # The one world's opening, setting this task out around another's (the tea pour at the bar): props its
        # setup leaves where they stand, and discs (x, y, r) [m] it keeps free besides its own. Staged: none.
        self.hold: frozenset[str] = frozenset()
        self.reserve: tuple[tuple[float, float, float], ...] = ()

    # --- setup helpers ------------------------------------------------------------------
    def base_xy(self) -> np.ndarray:
        return self.robot.base_pose(self.env.data)[0][:2]

    def _others(self, exclude: set[str]) -> list[tuple[float, float, float]]:
        view, d = self.env.view, self.env.data
        out = list(self._reserved) + list(self.reserve)
        for n, h in view.props.items():
            if "/" in n or n in exclude:
                continue
            pos, _ = prop_pose(d, view, n)
            top = task_library.surface_box(view, self.station)[0][2]
            if abs(pos[2] - top) < 0.05 and task_library.on_surface(d, view, n, self.station, 0.05):
                out.append((pos[0], pos[1], _radius(view, n)))
        return out

    def free_spot(self, name: str, reach=REACH, behind: float = 0.0) -> np.ndarray:
        """A random free (x, y, top z) on the station within ``reach`` of the arm base [m].

        ``behind`` > 0 also keeps the point that far from the spot toward the base clear (by
        the other props' radii + GAP): the way in of a side grasp [m].
        """
        view = self.env.view
        centre, half = task_library.surface_box(view, self.station)
        r = _radius(view, name)
        others = self._others({name})
        bx, by = self.base_xy()
        for _ in range(3000):
            rho, a = self.rng.uniform(*reach), self.rng.uniform(-math.pi, math.pi)
            x, y = bx + rho * math.cos(a), by + rho * math.sin(a)
            if abs(x - centre[0]) > half[0] - r - 0.02 or abs(y - centre[1]) > half[1] - r - 0.02:
                continue
            if math.hypot(x - bx, y - by) < 0.14 + r + GAP:
                continue
            wx, wy = x - behind * math.cos(a), y - behind * math.sin(a)
            if all(math.hypot(x - ox, y - oy) > r + orad + GAP and (
                    behind <= 0 or math.hypot(wx - ox, wy - oy) > orad + GAP) for ox, oy, orad in others):
                return np.array([x, y, centre[2]])
        raise ExpertError(f"{self.task.name}: no free spot for {name} on {self.station}")

    def tidy(self) -> None:
        """Moves apart station props that the scene left touching (setup only).

        The scene may set a fruit against the bin; pushed by the contact, a sphere rolls off
        the counter. The smaller of two overlapping props goes to a free spot.
        """
        part_rolling_props(self.env)
        view, d = self.env.view, self.env.data
        names = [k for k, h in view.props.items() if "/" not in k and h.surface == self.station]
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                if math.dist(prop_pose(d, view, a)[0][:2], prop_pose(d, view, b)[0][:2]) < (
                        _radius(view, a) + _radius(view, b) + 0.005):
                    small = min((a, b), key=lambda k: (k in self.hold, _radius(view, k)))
                    if small not in self.hold:
                        self.place(small, self.free_spot(small, (0.3, 0.9)))

    def clear_disc(self, xy, radius: float, keep: set[str]) -> None:
        """Moves every station prop (but ``keep``) whose footprint overlaps the disc (xy, radius) [m].

        A crowded counter may leave a big prop (the bin) no free spot: then every station prop
        but ``keep`` is laid out anew, biggest first (setup only).
        """
        view, d = self.env.view, self.env.data
        names = [k for k, h in view.props.items() if "/" not in k and k not in keep and k not in self.hold
                 and h.surface == self.station]
        hit = [k for k in names if math.dist(prop_pose(d, view, k)[0][:2], xy[:2]) < _radius(view, k) + radius]
        self._reserved.append((xy[0], xy[1], radius))
        try:
            for k in hit:
                self.place(k, self.free_spot(k, (0.3, 0.9)))
        except ExpertError:
            for k in names:  # lifted clear of the top: no longer counted as on the station
                self.place(k, prop_pose(d, view, k)[0] + np.array([0.0, 0.0, 1.0]))
            for k in sorted(names, key=lambda k: -_radius(view, k)):
                self.place(k, self.free_spot(k, (0.3, 0.9)))
        self._reserved.pop()

    def spot_or_relay(self, name: str, reach=REACH) -> np.ndarray:
        """``free_spot(name, reach)``; on a counter too crowded for it, the other station props are
        lifted clear, ``name``'s spot drawn, and they are laid out anew around it, biggest first."""
        try:
            return self.free_spot(name, reach)
        except ExpertError:
            pass
        view, d = self.env.view, self.env.data
        names = [k for k, h in view.props.items() if "/" not in k and k != name and k not in self.hold
                 and h.surface == self.station]
        for k in names:  # lifted clear of the top: no longer counted as on the station
            self.place(k, prop_pose(d, view, k)[0] + np.array([0.0, 0.0, 1.0]))
        xyz = self.free_spot(name, reach)
        self._reserved.append((xyz[0], xyz[1], _radius(view, name)))
        for k in sorted(names, key=lambda k: -_radius(view, k)):
            self.place(k, self.free_spot(k, (0.3, 0.9)))
        self._reserved.pop()
        return xyz

    def place(self, name: str, xyz: np.ndarray, yaw: float | None = None) -> None:
        """Puts prop ``name`` (and its lid) at rest with its bottom at ``xyz`` [m] (setup only)."""
        view, d = self.env.view, self.env.data
        yaw = float(self.rng.uniform(-math.pi, math.pi)) if yaw is None else yaw
        quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        for n, dz in ((name, 0.0005), (f"{name}/{world_consts.STEAMER_LID_SUFFIX}", props.STEAMER_SPEC.height + 0.001)):
            if n in view.props:
                h = view.props[n]
                d.qpos[h.qpos:h.qpos + 7] = [xyz[0], xyz[1], xyz[2] + dz, *quat]
                d.qvel[h.dof:h.dof + 6] = 0.0
        mujoco.mj_forward(self.env.model, d)

    def pick_place(self, name: str, goal_bottom: np.ndarray, yaw: float | None = None) -> PickPlaceSkill:
        """Skill that moves prop ``name`` so that its bottom rests at ``goal_bottom`` (3,) [m]."""
        pos, _ = prop_pose(self.env.data, self.env.view, name)
        up = np.array([0.0, 0.0, GRASP_HEIGHT[self.env.view.props[name].kind]])
        if yaw is None:  # radial: the most comfortable wrist pose
            rel = pos[:2] - self.base_xy()
            yaw = float(math.atan2(rel[1], rel[0]))
        kind = self.env.view.props[name].kind
        config = PickPlaceConfig(max_joint_speed=CARRY_SPEED[kind]) if kind in CARRY_SPEED else None
        return PickPlaceSkill(pos + up, np.asarray(goal_bottom, float) + up, self.dt, yaw=yaw, ik=shared_ik(),
                              config=config)

    def missing(self, *names: str) -> str | None:
        """World: why the props ``names`` cannot be worked on where they stand (not standing upright on
        this station), or None."""
        d, view = self.env.data, self.env.view
        for n in names:
            if not task_library.on_surface(d, view, n, self.station):
                return f"{n} is not on {self.station}"
            if not upright(prop_pose(d, view, n)[1]):
                return f"{n} is not upright"
        return None

    # --- Expert -------------------------------------------------------------------------
    def shape(self, action: np.ndarray) -> np.ndarray:
        return self._ramp(action)

    def _ramp(self, action: np.ndarray) -> np.ndarray:
        prev = getattr(self, "_grip", 1.0)
        action[6] = max(action[6], prev - CLOSE_RATE * self.dt)
        self._grip = float(action[6])
        return action



class CookDumplings(ArmExpert):
    """Steamer from a random spot to the hot spot; wait there COOK_SECONDS (counted by monitor)."""

    def spot(self) -> np.ndarray:
        return task_library.cook_spot(self.env.data, self.env.view)

    def setup(self) -> None:
        self.tidy()
        n = self.task.target(self.env.view, self.params)
        spot = self.spot()
        # Nothing else stands on the hot spot at the start (a stove is kept clear).
        self.clear_disc(spot, props.STEAMER_SPEC.radius + 0.06, set())  # the steamer is placed below
        self._reserved = [(spot[0], spot[1], 0.25)]  # the steamer starts well off the spot
        self.place(n, self.free_spot(n))
        self._reserved = []
        self._plan(n, spot)

    def bind(self) -> str | None:
        view, d = self.env.view, self.env.data
        n, spot = self.task.target(view, self.params), self.spot()
        why = self.missing(n)
        if why:
            return why
        for k, h in view.props.items():  # the hot spot must be free for the steamer
            if "/" in k or k == n or h.surface is None:
                continue
            if task_library.on_surface(d, view, k, self.station) and math.dist(
                    prop_pose(d, view, k)[0][:2], spot[:2]) < props.STEAMER_SPEC.radius + _radius(view, k):
                return f"{k} stands on the hot spot"
        self._plan(n, spot)
        self._skills.append(StowSkill(self.dt))
        return None

    def _plan(self, n: str, spot: np.ndarray) -> None:
        self._target = n
        self._skills = [self.pick_place(n, spot)]
        self.cooked = 0.0

    def monitor(self, dt: float) -> None:
        d, view = self.env.data, self.env.view
        if (near_site(d, view, self._target, self.spot(), task_library.COOK_RADIUS)
                and upright(prop_pose(d, view, self._target)[1])):
            self.cooked += dt

    @property
    def done(self) -> bool:
        return self._finished and self.cooked >= task_library.COOK_SECONDS + COOK_WAIT_MARGIN

    MOVE_SHARE = 0.6  # of the progress: putting the steamer on the spot; the cooking wait the rest

    @property
    def progress(self) -> float:
        """The pick-and-place's share, then the time cooked so far against the time it waits."""
        cooked = min(1.0, getattr(self, "cooked", 0.0) / (task_library.COOK_SECONDS + COOK_WAIT_MARGIN))
        return 1.0 if self.done else self.MOVE_SHARE * super().progress + (1 - self.MOVE_SHARE) * cooked


class PlateFruit(ArmExpert):
    """Plate and both fruits at random spots; each fruit onto the plate, either side of its centre."""

    def setup(self) -> None:
        self.tidy()
        view = self.env.view
        plate = started_on(view, world_consts.PLATE, world_consts.KITCHEN_0)[0]
        fruits = started_on(view, world_consts.FRUIT, world_consts.KITCHEN_0)
        self.place(plate, self.spot_or_relay(plate, (0.4, 0.55)))
        for f in fruits:
            self.place(f, self.free_spot(f))
        self._plan(plate, fruits)

    def bind(self) -> str | None:
        view = self.env.view
        plate = started_on(view, world_consts.PLATE, world_consts.KITCHEN_0)[0]
        fruits = started_on(view, world_consts.FRUIT, world_consts.KITCHEN_0)
        why = self.missing(plate, *fruits)
        if why:
            return why
        self._plan(plate, fruits)
        self._skills.append(StowSkill(self.dt))
        return None

    def _plan(self, plate: str, fruits: list[str]) -> None:
        ppos, _ = prop_pose(self.env.data, self.env.view, plate)
        rel = ppos[:2] - self.base_xy()
        v = np.array([*(rel / np.linalg.norm(rel)), 0.0])
        yaw = float(math.atan2(v[1], v[0]))  # fingers close across v: clear of the fruit beside
        base = ppos + np.array([0.0, 0.0, 0.008])  # plate base top
        self._skills = [self.pick_place(f, base + s * FRUIT_SPACING * v, yaw) for f, s in zip(fruits, (1, -1))]


class LoadDishRack(ArmExpert):
    """The table's used cup (brought back to kitchen 0) from a random spot into the rack (bin)."""

    def setup(self) -> None:
        self.tidy()
        view = self.env.view
        rack = task_library._rack(view)
        cup = self.task.target(view, self.params)
        self.place(rack, self.spot_or_relay(rack, (0.42, 0.55)), float(self.rng.uniform(-0.3, 0.3)))
        self.place(cup, self.free_spot(cup))
        rpos, _ = prop_pose(self.env.data, view, rack)
        self._skills = [self.pick_place(cup, rpos + np.array([0.0, 0.0, 0.0105]))]


# --- side grasps, tipping and pouring (brew_tea, dispense_drink) ---------------------------------
SIDE_PITCH = 0.45  # a side grasp's approach is pitched this far below horizontal: the wrist clears the top [rad]
SIDE_IN = 0.1  # a side grasp comes in from this far back (toward the base) and as far up [m]
SIDE_REACH = (0.46, 0.62)  # side-grasped vessels start this far from the arm's base [m]
# Bystanders next to the base are swept by the forearm and wrist of side grasps (cups 0.23 m off it were).
BASE_CLEAR = 0.32  # [m]
POUR_CLEAR = 0.32  # no other prop within this of the hand while it pours [m]
WAY_BACK, WAY_RADIUS = 0.17, 0.11  # disc kept free behind a side grasp, toward the base [m]
NEAR_ANGLE = math.radians(70)  # a vessel starts within this of its receptacle, about the arm's base [rad]
SIDE_HIGH = 0.15  # a side grasp's way in starts this far above its start [m]
SIDE_LIFT = 0.15  # a side-grasped vessel is lifted this far before it is carried [m]
SIDE_CARRY_SPEED = 1.3  # peak joint speed of moves with a vessel in hand [rad/s]
# TCP height above the bottom in a side grasp [m]
SIDE_GRASP_Z = {world_consts.TEA_CANISTER: 0.06, world_consts.BOTTLE: 0.09}
POUR_HEIGHT = 0.07  # the bottle pours from this far above the cup's rim: its neck and shoulder clear the cup [m]
POUR_TARGET = 18  # drops the arm pours before it tips the bottle back (FILL_COUNT + a margin)
BOTTLE_TIP = math.radians(105)  # tip of the bottle while pouring [rad]
CANISTER_TIP = math.radians(125)  # tip of the canister while leaves fall [rad]
LEAF_TARGET = 2  # portions the arm tips into the pot before it tips the canister back
POUR_AIM, POUR_AIMS = 0.8, 6  # the tipped vessel is re-aimed this often [s], at most this many times
STOW_RISE = 0.2  # in a shared world a side grasp's hand rises this far straight up before the arm stows [m]


def side_grasp_quat(direction: np.ndarray, tip: float = 0.0, pitch: float = SIDE_PITCH) -> np.ndarray:
    """TCP orientation (w, x, y, z) of a side grasp approaching along the plan ``direction`` (2,).

    The approach (TCP z) is pitched ``pitch`` [rad] below horizontal; the fingers close
    horizontally across it (TCP y), so a held upright vessel turned by ``tip`` [rad] about the
    horizontal approach direction tilts toward one pad, a turn the pads hold by their normal
    forces (not the weak torsional friction a turn about the closing axis would need). A positive
    ``tip`` tilts the vessel's top toward -y of the TCP.
    """
    r = np.array([direction[0], direction[1], 0.0])
    r /= np.linalg.norm(r)
    up = np.array([0.0, 0.0, 1.0])
    a = math.cos(pitch) * r - math.sin(pitch) * up
    c = np.cross(up, r)
    mat = np.column_stack([np.cross(c, a), c, a])
    if tip:
        k = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        mat = (np.eye(3) + math.sin(tip) * k + (1 - math.cos(tip)) * k @ k) @ mat
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, mat.reshape(-1))
    return q


def _quat_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, float))
    return m.reshape(3, 3)


class _TipExpert(ArmExpert):
    """Side-grasps a vessel, tips its mouth over a receptacle until the pour is done, puts it back."""

    station = world_consts.TEA_BAR
    tip = 0.0  # tip while pouring [rad]

    def tcp(self) -> tuple[np.ndarray, np.ndarray]:
        d, sid = self.env.data, self.robot.tcp_site_id
        return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()

    def radial(self, xy) -> np.ndarray:
        return np.asarray(xy[:2], float) - self.base_xy()

    def held(self, name: str, point: Callable[[], np.ndarray], local: tuple[float, float], direction, tip: float):
        """Target of a move that puts the held vessel's point ``local`` = (height, lip) (see mouth_point)
        at ``point()`` with the vessel tilted by ``tip`` [rad] about the plan ``direction`` (2,).

        The vessel's pose in the hand is measured when the move starts: wherever the grasp holds
        it, the mouth (or bottom) goes where it is aimed, as an operator watching it would aim.
        """
        body = self.env.view.props[name].body

        def target():
            d = self.env.data
            p, mat = self.tcp()
            u = d.xmat[body].reshape(3, 3)[:, 2]
            axis_tcp = mat.T @ (d.xpos[body] + local[0] * u - p)
            u_tcp = mat.T @ u
            # ``tip`` is the vessel's tilt about ``direction``: less what it already leans in the hand.
            rh = np.r_[np.asarray(direction[:2], float) / np.linalg.norm(direction[:2]), 0.0]
            c = np.cross([0.0, 0.0, 1.0], rh)
            u0 = _quat_mat(side_grasp_quat(direction)) @ u_tcp
            quat = side_grasp_quat(direction, tip - math.atan2(-u0 @ c, u0[2]))
            m1 = _quat_mat(quat)
            u1 = m1 @ u_tcp
            low = np.array([0.0, 0.0, -1.0]) + u1[2] * u1
            n = float(np.linalg.norm(low))
            lip = local[1] * low / n if n > 1e-6 else np.zeros(3)
            return np.asarray(point(), float) - m1 @ axis_tcp - lip, quat
        return target

    def grasp_moves(self, name: str) -> list[Move]:
        pos, _ = prop_pose(self.env.data, self.env.view, name)
        kind = self.env.view.props[name].kind
        r = self.radial(pos)
        rh = np.r_[r / np.linalg.norm(r), 0.0]
        grasp = pos + [0.0, 0.0, SIDE_GRASP_Z[kind]]
        q = side_grasp_quat(r)
        back = grasp - SIDE_IN * rh + [0.0, 0.0, SIDE_IN]
        # From high above the way in: a low swing from wherever the arm is sweeps the props beside it.
        return [Move(lambda: (back + [0.0, 0.0, SIDE_HIGH], q), 1.0, label="reach", wrap=True),
                Move(lambda: (back, q), 1.0, 0.8, label="reach"),
                Move(lambda: (grasp, q), 1.0, 1.0, label="approach"),
                Move(None, 0.0, 0.6, label="grasp"),
                Move(lambda: (grasp + [0.0, 0.0, SIDE_LIFT], q), 0.0, 0.9, label="lift")]

    def put_back_moves(self, name: str, spot: np.ndarray) -> list[Move]:
        """Carry the vessel over ``spot`` (its bottom's rest point) upright, lower, release, back out."""
        r = self.radial(spot)
        rh = np.r_[r / np.linalg.norm(r), 0.0]
        rest = np.asarray(spot, float) + [0.0, 0.0, 0.004]
        above = self.held(name, lambda: rest + [0.0, 0.0, SIDE_LIFT], (0.0, 0.0), r, 0.0)
        down = self.held(name, lambda: rest, (0.0, 0.0), r, 0.0)
        q = side_grasp_quat(r)

        def out():
            p, _ = self.tcp()
            return p - SIDE_IN * rh + [0.0, 0.0, SIDE_IN], q
        return [Move(above, 0.0, speed=SIDE_CARRY_SPEED, label="carry back"),
                Move(down, 0.0, 1.0, label="lower"),
                Move(None, 1.0, 0.6, label="release"),
                Move(out, 1.0, 0.8, label="retreat")]

    def pour_moves(self, name: str, mouth_at: np.ndarray, side: float, done: Callable[[], bool]) -> list[Move]:
        """Upright over the receptacle, tip in two steps with the mouth over ``mouth_at`` (3,) [m],
        hold until ``done()`` (re-aimed POUR_AIMS times at most), tip back. ``side`` (+1 / -1) picks the tip direction."""
        kind = self.env.view.props[name].kind
        r = self.radial(mouth_at)
        mouth = MOUTH[kind]
        tip = side * self.tip
        final = self.held(name, lambda: mouth_at, mouth, r, tip)

        def upright():
            # Upright above where the final tipped pose holds the TCP: the vessel hangs beside the
            # receptacle, its bottom above the rim (a lower one brushed the cup on the way back).
            p, _ = final()
            return p + [0.0, 0.0, 0.06], side_grasp_quat(r)
        def path(fracs):
            # Mouth on its aim all the way: over the receptacle, coming down as the vessel tips.
            steps = [self.held(name, lambda h=0.05 * (1 - f) / 0.55: mouth_at + [0.0, 0.0, h], mouth, r, f * tip)
                     for f in fracs]
            return lambda: [f() for f in steps]
        down = np.linspace(0.45, 1.0, 7)
        return [Move(upright, 0.0, speed=SIDE_CARRY_SPEED, label="over"),
                Move(path(down[:1]), 0.0, 0.9, label="tip"),
                Move(path(down[1:]), 0.0, 2.2, label="tip"),
                # Aimed afresh every POUR_AIM: a vessel that turns in the grip as it tips
                # (a bottle leaned 15 degrees back in some seeds) is tipped on and re-centred.
                *[Move(final, 0.0, POUR_AIM, until=done, label="pour") for _ in range(POUR_AIMS)],
                Move(path(down[::-1][1:]), 0.0, 1.2, label="untip"),
                Move(upright, 0.0, 0.8, label="upright")]

    def script(self, name: str, start: np.ndarray, mouth_at: np.ndarray, side: float, done) -> None:
        moves = self.grasp_moves(name) + self.pour_moves(name, mouth_at, side, done) + self.put_back_moves(name, start)
        self._skills = [ArmScript(moves, self.dt, shared_ik())]

    def spot_near(self, name: str, xy: np.ndarray) -> np.ndarray:
        """A free spot for vessel ``name`` (clear way in) on the same side of the arm as ``xy``.

        Within NEAR_ANGLE of ``xy`` about the base: a carry half round the arm swung the held
        vessel through the arm's own base and the props beside it (4 of 10 dispense_drink seeds).
        """
        rel = np.asarray(xy[:2]) - self.base_xy()
        aim = math.atan2(rel[1], rel[0])
        for _ in range(200):
            spot = self.free_spot(name, SIDE_REACH, behind=SIDE_IN + 0.02)
            r = spot[:2] - self.base_xy()
            if abs((math.atan2(r[1], r[0]) - aim + math.pi) % (2 * math.pi) - math.pi) <= NEAR_ANGLE:
                return spot
        raise ExpertError(f"{self.task.name}: no free spot for {name} near {np.round(xy[:2], 2).tolist()}")

    def keep_clear(self, xy, radius: float, keep: set[str]) -> None:
        """Moves the props (but ``keep``) off the disc (xy, radius) [m] and keeps it free for the
        rest of the setup (setup only)."""
        self.clear_disc(xy, radius, keep)
        self._reserved.append((float(xy[0]), float(xy[1]), radius))

    def pour_clear(self, mouth_at: np.ndarray, side: float, reach: float, keep: set[str]) -> None:
        """Clears the bar where the hand and vessel hang while pouring (setup only)."""
        r = self.radial(mouth_at)
        r = r / np.linalg.norm(r)
        c = np.array([-r[1], r[0]])  # the TCP's y: a positive tip puts the mouth toward -y
        # The wrist swings down beside the tipping hand, as far as 0.3 m from it (it struck a canister).
        self.keep_clear(np.asarray(mouth_at[:2]) + side * reach * c, POUR_CLEAR, keep)

    def way_clear(self, spot: np.ndarray, keep: set[str]) -> None:
        """Clears the way of a side grasp at ``spot``: the wrist comes down WAY_BACK behind the hand,
        where it struck cups and bottles (setup only)."""
        r = self.radial(spot)
        self.keep_clear(np.asarray(spot[:2]) - WAY_BACK * r / np.linalg.norm(r), WAY_RADIUS, keep)

    def rise_and_stow(self) -> list:
        """World: the hand straight up by STOW_RISE, then the joints home (``StowSkill``). A side grasp retreats
        low beside the vessel it put back, and the joint-space way home from there swept the hand through it
        (one_world trials 30, 36, 71: the bar's bottle knocked over after the pour, "tipped")."""
        def up():
            p, rot = self.tcp()
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, rot.reshape(-1))
            return p + [0.0, 0.0, STOW_RISE], q
        return [ArmScript([Move(up, 1.0, 0.8, label="rise")], self.dt, shared_ik()), StowSkill(self.dt)]

    def begin(self, keep: set[str]) -> None:
        """Tidies the bar and keeps BASE_CLEAR around the arm's base free (setup only)."""
        self.tidy()
        self.keep_clear(self.base_xy(), BASE_CLEAR, keep)
        self._reserved = []


class BrewTea(_TipExpert):
    """The tea's canister side-grasped, tipped over the teapot until leaves are in, put back."""

    tip = CANISTER_TIP

    def setup(self) -> None:
        view, d = self.env.view, self.env.data
        pot, can = task_library._teapot(view, self.params), task_library._canister(view, self.params)
        self.begin(set())
        self.place(pot, self.spot_or_relay(pot, (0.42, 0.55)))
        side = float(self.rng.choice((-1.0, 1.0)))
        ppos, _ = prop_pose(d, view, pot)
        mouth_at = ppos + [0.0, 0.0, props.TEAPOT_SPEC.height + 0.08]
        self.place(can, self.spot_near(can, mouth_at))
        start, _ = prop_pose(d, view, can)
        self.way_clear(start, {pot, can})
        self.pour_clear(mouth_at, side, 0.04, {pot, can})
        self._reserved = []
        self._plan(pot, can, side)

    def bind(self) -> str | None:
        view = self.env.view
        pot, can = task_library._teapot(view, self.params), task_library._canister(view, self.params)
        why = self.missing(pot, can)
        if why:
            return why
        self._plan(pot, can, float(self.rng.choice((-1.0, 1.0))))
        self._skills += self.rise_and_stow()
        return None

    def _plan(self, pot: str, can: str, side: float) -> None:
        view, d = self.env.view, self.env.data
        start, _ = prop_pose(d, view, can)
        mouth_at = prop_pose(d, view, pot)[0] + [0.0, 0.0, props.TEAPOT_SPEC.height + 0.08]
        self.leaves = LeafModel(view.props[can].body, view.props[pot].body)
        self.script(can, start, mouth_at, side, lambda: self.leaves.in_pot >= LEAF_TARGET)

    def monitor(self, dt: float) -> None:
        self.leaves.update(self.env.data, dt)  # its own count of the leaves it tipped in: when to stop


class DispenseDrink(_TipExpert):
    """The bar's bottle side-grasped, tipped over the cup until it holds POUR_TARGET drops, put back."""

    tip = BOTTLE_TIP

    def setup(self) -> None:
        view, d = self.env.view, self.env.data
        cup, bottle = task_library._bar_cup(view, self.params), task_library._bar_bottle(view, self.params)
        self.begin(set())
        self.place(cup, self.spot_or_relay(cup, (0.42, 0.55)))
        side = float(self.rng.choice((-1.0, 1.0)))
        mouth_at = rim_centre(d, view.props[cup].body) + [0.0, 0.0, POUR_HEIGHT]
        self.place(bottle, self.spot_near(bottle, mouth_at))
        start, _ = prop_pose(d, view, bottle)
        self.way_clear(start, {cup, bottle})
        self.pour_clear(mouth_at, side, 0.12, {cup, bottle})
        self._reserved = []
        self._plan(cup, bottle, side)

    def bind(self) -> str | None:
        view = self.env.view
        cup, bottle = task_library._bar_cup(view, self.params), task_library._bar_bottle(view, self.params)
        why = self.missing(cup, bottle)
        if why:
            return why
        self._plan(cup, bottle, self.roomier_side(cup, {cup, bottle}))
        self._skills += self.rise_and_stow()
        return None

    def roomier_side(self, cup: str, keep: set[str]) -> float:
        """World: the side to pour on (+-1, as ``pour_clear``) whose wrist swing has most room: the other
        props' farthest-off nearest distance from where the wrist hangs."""
        view, d = self.env.view, self.env.data
        mouth_at = rim_centre(d, view.props[cup].body)
        r = self.radial(mouth_at)
        r = r / np.linalg.norm(r)
        c = np.array([-r[1], r[0]])
        others = [prop_pose(d, view, k)[0][:2] for k, h in view.props.items()
                  if "/" not in k and k not in keep and h.surface == self.station]

        def room(side: float) -> float:
            at = np.asarray(mouth_at[:2]) + side * 0.12 * c
            return min((float(np.linalg.norm(o - at)) for o in others), default=math.inf)

        return max((-1.0, 1.0), key=room)

    def _plan(self, cup: str, bottle: str, side: float) -> None:
        view, d = self.env.view, self.env.data
        start, _ = prop_pose(d, view, bottle)
        mouth_at = rim_centre(d, view.props[cup].body) + [0.0, 0.0, POUR_HEIGHT]
        self.stream = BottleStream(self.env.model, view.props[bottle].body, view.props[cup].body)
        self.script(bottle, start, mouth_at, side, lambda: self.stream.in_cup >= POUR_TARGET)

    def monitor(self, dt: float) -> None:
        self.stream.update(self.env.data, dt)  # its own count of the drops it poured: when to stop


EXPERTS: dict[str, type[Expert]] = {
    "cook_dumplings": CookDumplings,
    "plate_fruit": PlateFruit,
    "load_dish_rack": LoadDishRack,
    "brew_tea": BrewTea,
    "dispense_drink": DispenseDrink,
}
