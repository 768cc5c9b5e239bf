"""Experts of the station-arm tasks: top-down pick-and-place chains through the arm's joints.

``setup`` draws the task's objects at random free spots within the arm's comfortable reach
(0.35-0.6 m from its base) on its station top, keeping the other props where the env put
them (one that covers the cooking spot is moved off it): that is the episode's initial
state. From the first tick on, the arm acts through its joint targets and gripper command
only (``agents.arm.skills.PickPlaceSkill``: IK once per segment, minimum-jerk joint moves).

``cook_dumplings`` counts the time the steamer stands upright on the hot spot into
``TaskState.cook_seconds`` (its monitor), then waits for COOK_SECONDS.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from agents.arm import constants as AC
from agents.arm.controller import ArmIK, IKResult
from agents.arm.skills import PickPlaceConfig, PickPlaceSkill
from restaurant.experts.base import Expert, ExpertError, SkillQueueExpert
from restaurant.tasks import library as L
from restaurant.tasks.base import TaskState, near_site, prop_pose, started_on, upright
from worlds import constants as WC
from worlds import props as WP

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
GRASP_HEIGHT = {WC.STEAMER: 0.025, WC.FRUIT: WP.FRUIT_SPEC.radius, WC.CUP: 0.045}
# The loose lid rests on the basket's thin rim on friction alone and walked off it under the
# default carry (1.5 rad/s peak joint speed: 3-4 of 20 seeds ended with the lid 2-3 cm off);
# a steamer is carried slower.
CARRY_SPEED = {WC.STEAMER: 0.7}  # peak joint speed of moves while holding this kind [rad/s]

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
                 for s in (wrapped, np.array(AC.HOME_QPOS))]
        good = [r for r in tries if r.converged]
        return min(good, key=lambda r: float(np.max(np.abs(r.qpos - q)))) if good else res


_IK: ArmIK | None = None


def shared_ik() -> ArmIK:
    """One IK model for every arm expert (each ``ArmIK`` compiles a small model)."""
    global _IK
    if _IK is None:
        _IK = WrappingArmIK()
    return _IK


# Footprint radii that differ from PropSpec.radius: the bin's spec gives its half length
# (0.16 m), but its 32 x 24 cm box reaches its half diagonal.
FOOTPRINT = {WC.BIN: math.hypot(0.16, 0.12)}  # [m]


def _radius(view, name: str) -> float:
    kind = view.props[name].kind
    return FOOTPRINT.get(kind, WP.SPECS[kind].radius)


class ArmExpert(SkillQueueExpert):
    """Base of the station-arm experts: free-spot sampling and a queue of pick-place skills."""

    station = WC.KITCHEN_0

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._reserved: list[tuple[float, float, float]] = []  # extra discs (x, y, r) kept free [m]

    # --- setup helpers ------------------------------------------------------------------
    def base_xy(self) -> np.ndarray:
        return self.robot.base_pose(self.env.data)[0][:2]

    def _others(self, exclude: set[str]) -> list[tuple[float, float, float]]:
        view, d = self.env.view, self.env.data
        out = list(self._reserved)
        for n, h in view.props.items():
            if "/" in n or n in exclude:
                continue
            pos, _ = prop_pose(d, view, n)
            top = L.surface_box(view, self.station)[0][2]
            if abs(pos[2] - top) < 0.05 and L.on_surface(d, view, n, self.station, 0.05):
                out.append((pos[0], pos[1], _radius(view, n)))
        return out

    def free_spot(self, name: str, reach=REACH) -> np.ndarray:
        """A random free (x, y, top z) on the station within ``reach`` of the arm base [m]."""
        view = self.env.view
        centre, half = L.surface_box(view, self.station)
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
            if all(math.hypot(x - ox, y - oy) > r + orad + GAP for ox, oy, orad in others):
                return np.array([x, y, centre[2]])
        raise ExpertError(f"{self.task.name}: no free spot for {name} on {self.station}")

    def tidy(self) -> None:
        """Moves apart station props that the scene left touching (setup only).

        The scene may set a fruit against the bin; pushed by the contact, a sphere rolls off
        the counter. The smaller of two overlapping props goes to a free spot.
        """
        view, d = self.env.view, self.env.data
        names = [k for k, h in view.props.items() if "/" not in k and h.surface == self.station]
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                if math.dist(prop_pose(d, view, a)[0][:2], prop_pose(d, view, b)[0][:2]) < (
                        _radius(view, a) + _radius(view, b) + 0.005):
                    small = min((a, b), key=lambda k: _radius(view, k))
                    self.place(small, self.free_spot(small, (0.3, 0.9)))

    def clear_disc(self, xy, radius: float, keep: set[str]) -> None:
        """Moves every station prop (but ``keep``) whose footprint overlaps the disc (xy, radius) [m].

        A crowded counter may leave a big prop (the bin) no free spot: then every station prop
        but ``keep`` is laid out anew, biggest first (setup only).
        """
        view, d = self.env.view, self.env.data
        names = [k for k, h in view.props.items() if "/" not in k and k not in keep and h.surface == self.station]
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
        names = [k for k, h in view.props.items() if "/" not in k and k != name and h.surface == self.station]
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
        for n, dz in ((name, 0.0005), (f"{name}/{WC.STEAMER_LID_SUFFIX}", WP.STEAMER_SPEC.height + 0.001)):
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
        top = self.env.data.site_xpos[self.env.view.station_tops[WC.KITCHEN_0]]
        return top + np.array([*L.COOK_SPOT_OFFSET, 0.0])

    def setup(self) -> None:
        self.tidy()
        n = self.task.target(self.env.view, self.params)
        spot = self.spot()
        # Nothing else stands on the hot spot at the start (a stove is kept clear).
        self.clear_disc(spot, WP.STEAMER_SPEC.radius + 0.06, set())  # the steamer is placed below
        self._reserved = [(spot[0], spot[1], 0.25)]  # the steamer starts well off the spot
        self.place(n, self.free_spot(n))
        self._reserved = []
        self._target = n
        self._skills = [self.pick_place(n, spot)]
        self.cooked = 0.0

    def monitor(self, state: TaskState, dt: float) -> None:
        d, view = self.env.data, self.env.view
        if near_site(d, view, self._target, self.spot(), L.COOK_RADIUS) and upright(prop_pose(d, view, self._target)[1]):
            state.cook_seconds += dt
        self.cooked = state.cook_seconds

    @property
    def done(self) -> bool:
        return self._finished and self.cooked >= L.COOK_SECONDS + COOK_WAIT_MARGIN


class PlateFruit(ArmExpert):
    """Plate and both fruits at random spots; each fruit onto the plate, either side of its centre."""

    def setup(self) -> None:
        self.tidy()
        view = self.env.view
        plate = started_on(view, WC.PLATE, WC.KITCHEN_0)[0]
        fruits = started_on(view, WC.FRUIT, WC.KITCHEN_0)
        self.place(plate, self.spot_or_relay(plate, (0.4, 0.55)))
        for f in fruits:
            self.place(f, self.free_spot(f))
        ppos, _ = prop_pose(self.env.data, view, plate)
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
        rack = L._rack(view)
        cup = self.task.target(view, self.params)
        self.place(rack, self.spot_or_relay(rack, (0.42, 0.55)), float(self.rng.uniform(-0.3, 0.3)))
        self.place(cup, self.free_spot(cup))
        rpos, _ = prop_pose(self.env.data, view, rack)
        self._skills = [self.pick_place(cup, rpos + np.array([0.0, 0.0, 0.0105]))]


EXPERTS: dict[str, type[Expert]] = {
    "cook_dumplings": CookDumplings,
    "plate_fruit": PlateFruit,
    "load_dish_rack": LoadDishRack,
}
