"""Experts of the paper's G1 tasks: steamer delivery (left/right), bottle and fruit grasping,
tea pouring, green / black tea, collaborative tea.

Each expert stands the G1 at its work pose, puts the task's objects at random poses in the
acting arm's workspace (work frame: x forward, y to the robot's left), and then works only
through the actuators: side grasps planned with IK, minimum-jerk joint paths, randomised
timing, as a teleoperator's demonstrations vary.
"""

from __future__ import annotations

import math

import numpy as np

from agents.g1 import constants as g1_consts
from agents.g1.skills import PickPlaceTiming, Segment, open_command, pick_place_segments, side_grasp_rotation
from restaurant.experts.base import Expert
from restaurant.experts.g1_common import (ArmStage, DriveStage, StagedG1Expert, at_work_pose, clear_work_area,
                                          in_hand, jaw_holds, jitter_pose, lateral_sign, lift_for, place_prop,
                                          prop_work_pose, reach_problem, start_g1, work_to_world)
from restaurant.tasks.base import on_surface, prop_pose, surface_box, upright
from worlds import constants as world_consts
from worlds import props
from worlds.geometry import yaw_matrix
from worlds.liquid import PourModel, rim_centre

CARRY = np.array([0.42, 0.0, 1.2])  # work-frame TCP point an object is carried at while driving [m]


def _station_pose(env, surface: str) -> np.ndarray:
    for i, t in enumerate(env.config.layout.tables):
        if surface == world_consts.table_body(i):
            return np.array(t.service_pose())
    return np.array(env.config.layout.counter(surface).approach_point())


def teapot_yaw(pose, rng: np.random.Generator) -> float:
    """Teapot yaw [rad] with its handle toward the robot (handle is -y local) and spout to the robot's right."""
    return float(pose[2] - math.pi / 2 + rng.uniform(-0.2, 0.2))


def _grasp_z(kind: str) -> float:
    """Height of the side-grasp point above a prop's bottom [m]."""
    # The palm reaches ~2 cm below the TCP in a 15-degree side grasp, so nothing is grasped
    # lower than 3 cm; the steamer is held below its lid's rim (at 5 cm) so the lid rides free.
    return {world_consts.STEAMER: 0.03, world_consts.BOTTLE: 0.08, world_consts.CUP: 0.05,
            world_consts.FRUIT: props.FRUIT_SPEC.radius, world_consts.TEA_CANISTER: 0.06}[kind]


SERVING_CLEAR = 0.72  # a table's serving end is free when no prop on it lies this close to the service pose [m]
#   (a G1 at the service pose places within 0.53-0.6 m ahead, 0.08-0.2 m to the side)


class _PickPlaceExpert(StagedG1Expert):
    """Pick one prop at ``surface`` with ``side`` and place it (or hold it lifted)."""

    kind: str = ""
    surface: str = ""
    side: str = "left"

    def sample_object(self, pose) -> np.ndarray:
        """Work-frame spot (x, y) of the object on its surface."""
        s = lateral_sign(self.side)
        return np.array([self.rng.uniform(0.5, 0.6), s * self.rng.uniform(0.1, 0.24)])

    def begin(self) -> tuple[np.ndarray, np.ndarray]:
        """Stands the robot and places the object; returns (pose, object bottom centre world)."""
        env = self.env
        pose = jitter_pose(_station_pose(env, self.surface), self.rng)
        start_g1(env, self.robot, pose, self.rng, lift_for(env, self.surface))
        target = self.task.target(env.view, self.params)
        centre, _ = surface_box(env.view, self.surface)
        clear_work_area(env, self.surface, pose, keep={target})
        xy = self.sample_object(pose)
        obj = work_to_world(pose, np.array([xy[0], xy[1], centre[2]]))
        place_prop(env, target, obj, float(self.rng.uniform(-math.pi, math.pi)))
        return pose, obj

    def timing(self) -> PickPlaceTiming:
        return PickPlaceTiming().scaled(self.rng)

    def pick_from_here(self, name: str, surface: str) -> tuple[np.ndarray, np.ndarray] | str:
        """(base pose, prop bottom centre) to plan a pick of ``name`` from the state reached (``replan``), or why
        not: the prop must still stand upright on its surface within the arm's reach."""
        env = self.env
        if not on_surface(env.data, env.view, name, surface):
            return f"{name} is not on the {surface}"
        pos, quat = prop_pose(env.data, env.view, name)
        if not upright(quat):
            return f"{name} is not upright"
        pose, obj = self.robot.base_pose(env.data), np.array(pos, dtype=float)
        return reach_problem(pose, obj, self.side, name) or (pose, obj)

    def reach_from(self, work: np.ndarray, name: str, where: str) -> np.ndarray | str:
        """The one world: prop ``name``'s bottom centre (world [m]) if the G1 stands at ``work`` (``where`` names it in
        the reason) and the prop is within the ``side`` hand's reach from there, else why not."""
        if not at_work_pose(self.robot, self.env.data, work):
            return f"{self.robot_id} is not at the {where}"
        obj = np.array(prop_pose(self.env.data, self.env.view, name)[0], dtype=float)
        return reach_problem(work, obj, self.side, name) or obj

    def pick_place(self, pose, grasp, place, **kw):
        """Side-grasp segments with randomised timing and a jaw opened just enough for this prop."""
        width = 2 * props.SPECS[self.kind].radius
        return pick_place_segments(pose[:2], grasp, place, timing=self.timing(), open_cmd=open_command(width), **kw)


class SteamerDelivery(_PickPlaceExpert):
    """Steamer from the pass counter to the table's serving strip, with one named arm."""

    kind = world_consts.STEAMER
    surface = world_consts.PASS_COUNTER
    binds_from_hand = True
    _pick_stage = -1  # the index of the pick's stage in ``stages`` (-1: none: the steamer was in hand already)

    def setup(self) -> None:
        self.side = self.task.arm_mode
        pose, obj = self.begin()
        self._plan(pose, obj, staged=True)

    def held_side(self) -> str | None:
        """The steamer's hand once its pick stage is done, until the place stage is (its jaw closed on something)."""
        picked = 0 <= self._pick_stage < self._i < len(self.stages)
        return self.side if picked and jaw_holds(self.robot, self.env.data, self.side) else None

    def bind(self) -> str | None:
        env = self.env
        self.side = self.task.arm_mode
        steamer = self.task.target(env.view, self.params)
        held = in_hand(self.robot, env.data, env.view, steamer, self.side)  # a retry after a failed drive: no pick
        if not held and not on_surface(env.data, env.view, steamer, self.surface):
            return f"{steamer} is not on the {self.surface}"
        if not held and not at_work_pose(self.robot, env.data, prop_work_pose(env, self.surface, steamer, self.side)):
            return f"{self.robot_id} is not at the {self.surface}'s work pose for {steamer}"
        pose = self.robot.base_pose(env.data)
        obj = prop_pose(env.data, env.view, steamer)[0].copy()
        why = None if held else reach_problem(pose, obj, self.side, steamer)
        if why:
            return why
        table = world_consts.table_body(self.params["table"])
        taken = [n for n, h in env.view.props.items() if "/" not in n and on_surface(env.data, env.view, n, table)
                 and math.dist(prop_pose(env.data, env.view, n)[0][:2], env.config.layout.tables[
                     self.params["table"]].service_pose()[:2]) < SERVING_CLEAR]
        if taken:
            return f"{table}'s serving end is taken by {', '.join(taken)}"
        self._plan(pose, obj, staged=False)
        if held:  # on from the hand: the drive to the table and the place (the carry pose is the arm's now)
            self.stages = self.stages[self._pick_stage + 1:]
            self._pick_stage = -1
        return None

    def replan(self) -> str | None:
        pose_obj = self.pick_from_here(self.task.target(self.env.view, self.params), self.surface)
        if isinstance(pose_obj, str):
            return pose_obj
        self.restart([])
        self._plan(*pose_obj, staged=False)  # staged False: nothing is cleared (the strip was, at setup)
        return None

    def _plan(self, pose: np.ndarray, obj: np.ndarray, staged: bool) -> None:
        grasp = obj + [0, 0, _grasp_z(self.kind)]
        pick = self.pick_place(pose, grasp, None)
        carry_y = lateral_sign(self.side) * 0.18
        carry = work_to_world(pose, CARRY + [0, carry_y, 0])
        pick.append(Segment(1.0, pos=tuple(carry), rot=side_grasp_rotation(carry[:2] - pose[:2], pitch=0.0), label="carry"))
        table = self.env.config.layout.tables[self.params["table"]]
        serve = np.array(table.service_pose())
        serve = jitter_pose(serve, self.rng, 0.02, 0.03)
        if staged:  # the serving strip must be free: what the table holds moves to the guests' end
            clear_work_area(self.env, world_consts.table_body(self.params["table"]), serve, keep=set())
        (ox, oy), (hx, hy) = table.serving_zone()
        s = lateral_sign(self.side)
        # The serving strip starts 5 cm in from the table end, which is 0.45 m ahead of the base.
        spot = work_to_world(serve, np.array([self.rng.uniform(0.53, 0.6), s * self.rng.uniform(0.08, min(hy, 0.2)),
                                              table.height + _grasp_z(self.kind)]))
        place = self.pick_place(serve, spot, spot)[4:]  # from "transfer" on
        self.stages = [ArmStage({self.side: pick}),
                       DriveStage(tuple(serve), lift=lift_for(self.env, world_consts.table_body(0))),
                       ArmStage({self.side: place})]
        self._pick_stage = 0
        if not staged:  # the waist rises to the counter's height where the robot stands (staged: it starts there)
            self.stages.insert(0, DriveStage(tuple(pose), lift=lift_for(self.env, self.surface), lift_tolerance=0.015))
            self._pick_stage = 1


class BottleGrasping(_PickPlaceExpert):
    kind = world_consts.BOTTLE

    def setup(self) -> None:
        self.side = self.params["side"]
        self.surface = self.params["source"]
        pose, obj = self.begin()
        self._plan(pose, obj)

    def _plan(self, pose: np.ndarray, obj: np.ndarray, lift: float = 0.1) -> None:
        segs = self.pick_place(pose, obj + [0, 0, _grasp_z(self.kind)], None, lift=lift)
        segs.append(Segment(0.6, label="hold"))
        self.stages = [ArmStage({self.side: segs})]

    def bind(self) -> str | None:
        """The one world: a G1 at the tea bar lifts the bar's bottle (``source``) where it stands and holds it, then
        puts it back where it took it as it stows (``WorldRobot``); it lifts ``WORLD_BOTTLE_LIFT`` (the staged
        episodes 0.1 m) so that the hand rises clear of the bottle's top after the put-back. Preconditions: the
        bottle upright on that surface, the G1 at the work pose the bottle sets for the hand
        (``prop_work_pose``), the bottle within the hand's reach there."""
        env, d, v = self.env, self.env.data, self.env.view
        self.side, self.surface = self.params["side"], self.params["source"]
        bottle = self.task.target(v, self.params)
        if not on_surface(d, v, bottle, self.surface) or not upright(prop_pose(d, v, bottle)[1]):
            return f"{bottle} is not standing on the {self.surface}"
        work = prop_work_pose(env, self.surface, bottle, self.side)
        obj = self.reach_from(work, bottle, f"{self.surface}'s work pose for {bottle}")
        if isinstance(obj, str):
            return obj
        self._plan(work, obj, lift=WORLD_BOTTLE_LIFT)
        self.stages.insert(0, DriveStage(tuple(work), lift=lift_for(env, self.surface), lift_tolerance=0.015))
        return None

    def replan(self) -> str | None:
        pose_obj = self.pick_from_here(self.task.target(self.env.view, self.params), self.surface)
        if isinstance(pose_obj, str):
            return pose_obj
        self.restart([])
        self._plan(*pose_obj)
        return None


WORLD_BOTTLE_LIFT = 0.17  # a bound bottle_grasping lifts the bottle this far [m]: above the put-back's 0.15 m
#   (world_trial.PUT_BACK_UP_M), so the open hand rises over the 20 cm bottle's top before it stows


class FruitGrasping(_PickPlaceExpert):
    kind = world_consts.FRUIT
    surface = world_consts.table_body(1)

    def setup(self) -> None:
        self.side = self.params["side"]
        pose, obj = self.begin()
        from restaurant.tasks.library import _fruit_plate
        plate_name = _fruit_plate(self.env.view, self.params)
        s = lateral_sign(self.side)
        # The plate nearer the robot's midline, the fruit outboard of it on the same side.
        pxy = np.array([self.rng.uniform(0.5, 0.56), s * self.rng.uniform(0.0, 0.06)])
        fxy = np.array([self.rng.uniform(0.48, 0.58), s * self.rng.uniform(0.24, 0.3)])
        centre, _ = surface_box(self.env.view, self.surface)
        place_prop(self.env, plate_name, work_to_world(pose, np.r_[pxy, centre[2]]))
        fruit = work_to_world(pose, np.r_[fxy, centre[2]])
        place_prop(self.env, self.task.target(self.env.view, self.params), fruit)
        plate_top = work_to_world(pose, np.r_[pxy, centre[2] + 0.008])
        grasp = fruit + [0, 0, _grasp_z(self.kind)]
        place = plate_top + [0, 0, _grasp_z(self.kind) + 0.006]
        self.stages = [ArmStage({self.side: self.pick_place(pose, grasp, place)})]

    def bind(self) -> str | None:
        """The one world: a G1 plates a fruit at kitchen 1 (``FRUIT_STATION``, the counter no arm works), from the
        work pose of :func:`fruit_pose`, the plate and the fruit where the opening set them (``FRUIT_PLATE``,
        ``FRUIT_AT``: as a staged episode sets them on table 1 in the robot's work frame). Preconditions: both on
        that counter, the plate flat, the G1 at the pose, the fruit within the hand's reach and the plate ahead."""
        from restaurant.tasks.library import _fruit_plate
        env, d, v = self.env, self.env.data, self.env.view
        self.side = self.params["side"]
        fruit, plate = self.task.target(v, self.params), _fruit_plate(v, self.params)
        for n in (fruit, plate):
            if not on_surface(d, v, n, FRUIT_STATION):
                return f"{n} is not on the {FRUIT_STATION}"
        if not upright(prop_pose(d, v, plate)[1]):
            return f"{plate} is not lying flat on the {FRUIT_STATION}"
        work = fruit_pose(env)
        obj = self.reach_from(work, fruit, f"{FRUIT_STATION}'s work pose")
        if isinstance(obj, str):
            return obj
        top = np.array(prop_pose(d, v, plate)[0], dtype=float)
        rel = yaw_matrix(-float(work[2])) @ np.r_[top[:2] - work[:2], 0.0]
        (d0, d1), (l0, l1) = FRUIT_PLATE_REACH
        if not (d0 <= rel[0] <= d1 and l0 <= rel[1] <= l1):
            return f"{plate} is not ahead of {self.robot_id} within reach"
        grasp = obj + [0, 0, _grasp_z(self.kind)]
        place = top + [0, 0, 0.008 + _grasp_z(self.kind) + 0.006]
        self.stages = [DriveStage(tuple(work), lift=lift_for(env, FRUIT_STATION), lift_tolerance=0.015),
                       ArmStage({self.side: self.pick_place(work, grasp, place)})]
        return None


FRUIT_STATION = world_consts.KITCHEN_1
"""The one world: where a G1 puts a fruit on a plate (fruit_grasping; staged on table 1, whose serving end a world keeps
free for the dishes): kitchen 1, the kitchen counter no station arm works, where the scene keeps a plate and two fruits."""
FRUIT_PLATE = ((0.5, 0.56), (-0.02, 0.02))  # where the opening sets that plate in the work frame of fruit_pose
#   (depth, lateral to the left) [m] (staged: 0.5-0.56 ahead, 0-0.06 to the working hand's side)
FRUIT_AT = ((0.48, 0.58), (0.24, 0.3))  # ... and each fruit, the first to the left, the second to the right [m] (staged)
FRUIT_PLATE_REACH = ((0.45, 0.62), (-0.08, 0.08))  # ... where the plate may lie for a bound fruit_grasping [m]


def fruit_pose(env) -> np.ndarray:
    """Where a G1 stands to plate a fruit in the one world: facing ``FRUIT_STATION`` at its centre [x, y, yaw]."""
    from restaurant.experts.g1_service import counter_work_pose

    return counter_work_pose(env.view, FRUIT_STATION, 0.0)


class CanisterTea(_PickPlaceExpert):
    """Green (left) or black (right) tea canister lifted and held over the teapot."""

    kind = world_consts.TEA_CANISTER
    surface = world_consts.TEA_BAR

    def sample_object(self, pose) -> np.ndarray:
        # Outboard of the pot (which stands near the midline, or left of it for the right arm).
        s = lateral_sign(self.side)
        lat = self.rng.uniform(0.18, 0.26) if self.side == "left" else self.rng.uniform(0.1, 0.24)
        return np.array([self.rng.uniform(0.5, 0.6), s * lat])

    def setup(self) -> None:
        self.side = self.task.arm_mode
        pose, obj = self.begin()
        from restaurant.tasks.library import _teapot
        pot = _teapot(self.env.view, self.params)
        centre, _ = surface_box(self.env.view, self.surface)
        # The pot's spout points to the robot's right: it sits left of the canister for the
        # right arm, and just left of the midline for the left arm, so the spout never blocks.
        pot_y = self.rng.uniform(0.0, 0.05) if self.side == "left" else self.rng.uniform(0.1, 0.15)
        pot_xy = np.array([self.rng.uniform(0.54, 0.6), pot_y])
        pot_w = work_to_world(pose, np.r_[pot_xy, centre[2]])
        place_prop(self.env, pot, pot_w, teapot_yaw(pose, self.rng))
        self.stages = [ArmStage({self.side: self._segments(pose, obj, pot_xy, centre[2])})]

    def _segments(self, pose, obj, pot_xy, top: float) -> list[Segment]:
        """Pick the canister (bottom centre ``obj``, world) and hold it over the pot (work-frame ``pot_xy``)."""
        s = lateral_sign(self.side)
        # Held with its bottom 5 cm above the pot's lid, beside the pot's axis toward the robot.
        hold = work_to_world(pose, np.r_[pot_xy + [-0.04, s * 0.03], top + props.TEAPOT_SPEC.height + 0.06
                                         + _grasp_z(self.kind)])
        segs = self.pick_place(pose, obj + [0, 0, _grasp_z(self.kind)], None, lift=0.2)
        d = hold[:2] - pose[:2]
        return segs + [Segment(1.2, pos=tuple(hold), rot=side_grasp_rotation(d), label="over pot"),
                       Segment(0.6, label="hold")]

    def bind(self) -> str | None:
        """The one world: the canister and the pot upright on the bar, the G1 at the work pose the pot sets for the
        task's hand (:func:`canister_pose`), the canister within that hand's reach there, as staged."""
        from restaurant.tasks.library import _teapot
        env, d, v = self.env, self.env.data, self.env.view
        self.side = self.task.arm_mode
        can, pot = self.task.target(v, self.params), _teapot(v, self.params)
        for n in (can, pot):
            if not on_surface(d, v, n, self.surface) or not upright(prop_pose(d, v, n)[1]):
                return f"{n} is not standing on the {self.surface}"
        pot_pos, pot_quat = prop_pose(d, v, pot)
        work = canister_pose(pot_pos[:2], yaw_of(pot_quat), self.side)
        if not at_work_pose(self.robot, d, work):
            return f"{self.robot_id} is not at the {self.surface}'s work pose for {can}"
        obj = np.array(prop_pose(d, v, can)[0], dtype=float)
        rel = yaw_matrix(-float(work[2])) @ np.r_[obj[:2] - work[:2], 0.0]
        (d0, d1), (l0, l1) = CANISTER_REACH[self.side]
        if not (d0 <= rel[0] <= d1 and l0 <= rel[1] <= l1):
            return f"{can} is out of the {self.side} hand's reach"
        top = surface_box(v, self.surface)[0][2]
        self.stages = [DriveStage(tuple(work), lift=lift_for(env, self.surface), lift_tolerance=0.015),
                       ArmStage({self.side: self._segments(work, obj, np.array(CANISTER_POT[self.side]), top)})]
        return None


CANISTER_POT = {"left": (0.57, 0.025), "right": (0.57, 0.125)}
"""The one world: where the pot stands in the work frame of a G1 that brings a canister to it with that hand [m]
(staged: 0.54-0.6 ahead, 0.0-0.05 / 0.1-0.15 to the left)."""
CANISTER_SPOT = {"left": (0.55, 0.22), "right": (0.55, -0.17)}  # ... and where the canister stands [m]
CANISTER_REACH = {"left": ((0.48, 0.62), (0.16, 0.28)), "right": ((0.48, 0.62), (-0.26, -0.08))}
"""... and where it may stand for that hand: (depth, lateral to the left) bounds [m] (staged: 0.5-0.6 ahead,
0.18-0.26 / -0.24 to -0.1)."""


def canister_pose(pot_xy, pot_yaw: float, side: str) -> np.ndarray:
    """Where a G1 stands to bring a tea canister to a teapot at ``pot_xy`` (world [m]), ``pot_yaw`` [rad] with its
    ``side`` hand (green_tea / black_tea in the one world): the pot where a staged ``CanisterTea`` puts it
    (``CANISTER_POT``), its handle toward the robot (the robot's yaw the pot's + 90 degrees)."""
    yaw = float(pot_yaw) + math.pi / 2
    off = work_to_world(np.array([0.0, 0.0, yaw]), np.array([*CANISTER_POT[side], 0.0]))
    return np.array([float(pot_xy[0]) - off[0], float(pot_xy[1]) - off[1], math.atan2(math.sin(yaw), math.cos(yaw))])


HANDLE_REACH = props.TEAPOT_SPEC.radius + props.TEAPOT_HANDLE_HALF_LENGTH - 0.005  # pot axis to handle centre [m]
SPOUT_OUT = props.TEAPOT_SPEC.radius + 0.055  # pot axis to spout tip, toward the robot's right [m]
POUR_LIFT = 0.13  # the pot is lifted this far to pour over a cup's rim [m]
POUR_ROLL = math.radians(38)  # wrist roll that tips the spout down to pour [rad]
POUR_HOLD = 2.2  # time spent tipped [s]
HANDLE_ROLL = 0.0  # palm roll about the handle axis while carrying [rad]
POUR_SIGN = 1.0
# Largest spout correction per aim [m]. 3 cm left a held cup's 9 cm offer (aimed first at where
# the cup stood) 4-5 cm off the spout after the three aims: spilled.
AIM_STEP = 0.08
# The pot stops pouring at ~20 degrees of tip (TEAPOT_FILL_HEIGHT): an untip eased to here with the
# spout kept over the cup spills nothing on the way.
EASE_ROLL = math.radians(14)  # [rad]
CUP_GAP = 0.06  # at rest the cup stands this far beyond where the spout will pour [m]


class _TeaExpert(_PickPlaceExpert):
    """Teapot handling shared by the pouring tasks: set the pot and cup out, then pour."""

    kind = world_consts.TEAPOT
    surface = world_consts.TEA_BAR

    def lay_out(self, pose, pot_lat: float, gap: float = CUP_GAP) -> tuple[np.ndarray, np.ndarray]:
        """Places the pot (handle to the robot) at lateral ``pot_lat`` and its cup beyond the spout.

        Returns work-frame (pot centre (x, y), cup centre (x, y)).
        """
        from restaurant.tasks.library import _bar_cup, _teapot
        env = self.env
        centre, _ = surface_box(env.view, self.surface)
        self.pot, self.cup = _teapot(env.view, self.params), _bar_cup(env.view, self.params)
        clear_work_area(env, self.surface, pose, keep={self.pot, self.cup})
        pot_xy = np.array([self.rng.uniform(0.56, 0.6), pot_lat])
        cup_xy = pot_xy + [self.rng.uniform(-0.01, 0.01), -(SPOUT_OUT + gap)]
        yaw = float(pose[2] - math.pi / 2)  # exact: the pour geometry below assumes it
        place_prop(env, self.pot, work_to_world(pose, np.r_[pot_xy, centre[2]]), yaw)
        place_prop(env, self.cup, work_to_world(pose, np.r_[cup_xy, centre[2]]))
        m = env.model
        self.stream = PourModel(m, env.view.props[self.pot].body,
                                m.site(f"{self.pot}/{world_consts.TEAPOT_SPOUT_SUFFIX}").id,
                                env.view.props[self.cup].body, props.TEAPOT_FILL_HEIGHT)
        self.bar_z = centre[2]
        return pot_xy, cup_xy

    def spout_over(self, rot: np.ndarray, rise: float):
        """TCP target (callable) that puts the spout over the cup's opening, ``rise`` [m] above
        where it is now, with the hand at ``rot``: from the pot's pose in the hand, measured when
        the segment starts."""
        tcp = self.robot.grippers[self.side].tcp_site_id
        cup_body = self.env.view.props[self.cup].body

        def pos() -> np.ndarray:
            d = self.env.data
            p, mat = d.site_xpos[tcp], d.site_xmat[tcp].reshape(3, 3)
            spout = d.site_xpos[self.stream.spout]
            rim = rim_centre(d, cup_body)
            return np.r_[rim[:2], spout[2] + rise] - rot @ (mat.T @ (spout - p))
        return pos

    def pour_segments(self, pose, pot_xy, cup_xy, wait: float = 0.0, extra_lift: float = 0.0,
                      hold: float = POUR_HOLD, ease: bool = False) -> list[Segment]:
        """Grasp the handle, lift, bring the spout over the cup, tip, pour ``hold`` [s], untip, set
        the pot back. With ``ease`` the untip starts with the spout kept over the cup until the
        stream stops (EASE_ROLL): a held cup is smaller game than the margin a plain untip swings."""
        t = self.timing()
        z = self.bar_z + props.TEAPOT_HANDLE_Z
        lift = POUR_LIFT + extra_lift
        grasp_xy = pot_xy - [HANDLE_REACH, 0.0]
        w = lambda xy, zz: tuple(work_to_world(pose, np.r_[xy, zz]))
        scatter = self.rng.uniform(-0.004, 0.004, 2)
        cup_body = self.env.view.props[self.cup].body

        spout = self.stream.spout
        last: list[np.ndarray] = []

        def over_cup(correct: bool = True) -> np.ndarray:
            # Aligned on the cup where it is now, as an operator watching it would: the first
            # target puts the spout (SPOUT_OUT right of the pot axis) over the cup's opening by
            # the pot's geometry; later ones correct by where the spout actually is, which a
            # sagging grip or a held cup moves.
            data = self.env.data
            rim = rim_centre(data, cup_body)
            if last and not correct:
                return last[-1]
            if last:
                # Damped and bounded: the arm may still be settling on the previous target.
                err = rim[:2] - data.site_xpos[spout][:2] + scatter
                n = float(np.linalg.norm(err))
                err = 0.7 * err * min(1.0, AIM_STEP / n) if n > 0 else err
                target = last[-1] + np.r_[err, 0.0]
            else:
                rel = yaw_matrix(float(pose[2])).T @ (rim - np.array([pose[0], pose[1], 0.0]))
                target = np.asarray(w(rel[:2] + [-HANDLE_REACH, SPOUT_OUT] + scatter, z + lift))
            last.append(target)
            return target

        fwd = work_to_world(pose, np.array([1.0, 0.0, 0.0]))[:2] - pose[:2]
        level = side_grasp_rotation(fwd, roll=HANDLE_ROLL, pitch=0.0)
        tipped = side_grasp_rotation(fwd, roll=HANDLE_ROLL + POUR_SIGN * POUR_ROLL, pitch=0.0)
        segs = [Segment(wait, label="wait")] if wait > 0 else []
        segs += [
            Segment(t.reach, pos=w(grasp_xy - [0.1, 0.0], z), rot=level, gripper=open_command(0.018, 0.05),
                    label="reach"),
            Segment(t.approach, pos=w(grasp_xy, z), rot=level, label="approach"),
            Segment(t.close, gripper=0.0, label="grasp"),
            Segment(0.3, label="squeeze"),  # full grip before the pot's weight comes on
            Segment(t.lift, pos=w(grasp_xy, z + lift), rot=level, label="lift"),
            Segment(t.transfer, pos=over_cup, rot=level, label="over cup"),
            Segment(0.5, pos=over_cup, rot=level, label="align"),  # on the cup as it is now
            Segment(0.4, pos=over_cup, rot=level, label="settle"),
            Segment(0.4, pos=over_cup, rot=level, label="settle"),
            Segment(1.4, pos=lambda: over_cup(correct=False), rot=tipped, label="tip"),
            Segment(hold * float(self.rng.uniform(1.0, 1.15)), label="pour"),
        ]
        if ease:
            eased = side_grasp_rotation(fwd, roll=HANDLE_ROLL + POUR_SIGN * EASE_ROLL, pitch=0.0)
            segs.append(Segment(0.8, pos=self.spout_over(eased, 0.01), rot=eased, label="ease"))
        segs += [
            Segment(1.4, pos=lambda: over_cup(correct=False), rot=level, label="untip"),
            Segment(t.transfer, pos=w(grasp_xy, z + lift), rot=level, label="back"),
            Segment(t.lower, pos=w(grasp_xy, z + 0.004), rot=level, label="lower"),
            Segment(t.open, gripper=open_command(0.018, 0.05), label="release"),
            Segment(t.retreat, pos=w(grasp_xy - [0.1, 0.0], z), rot=level, label="retreat"),
            Segment(t.home, q=g1_consts.ARM_HOME, label="home"),
        ]
        return segs


POUR_DEPTH = 0.58  # the one world: the pot's centre this far ahead of a pouring G1's base [m] (staged: 0.56-0.6)
POUR_LATERAL = {"left": 0.12, "right": -0.04}  # ... and this far to its left [m] (staged: 0.1-0.14, -0.06 to -0.02)
POUR_CUP_LATERAL = (0.12, 0.25)  # ... the cup this far to the pot's right, where the spout pours [m] (staged: 0.175)
POUR_CUP_DEPTH = 0.04  # ... give or take this much of the pot's depth [m] (staged: 0.01)


def yaw_of(quat) -> float:
    """Yaw [rad] of a (w, x, y, z) quaternion of a prop standing upright."""
    w, x, y, z = (float(v) for v in quat)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pour_pose(pot_xy, pot_yaw: float, side: str) -> np.ndarray:
    """Where a G1 stands to pour from a teapot at ``pot_xy`` (world [m]), ``pot_yaw`` [rad] with its ``side``
    hand (tea_pouring in the one world): the pot where a staged ``TeaPouring`` puts it, ``POUR_DEPTH`` ahead and
    ``POUR_LATERAL`` to the left, its handle toward the robot (the robot's yaw the pot's + 90 degrees)."""
    yaw = float(pot_yaw) + math.pi / 2
    off = work_to_world(np.array([0.0, 0.0, yaw]), np.array([POUR_DEPTH, POUR_LATERAL[side], 0.0]))
    return np.array([float(pot_xy[0]) - off[0], float(pot_xy[1]) - off[1], math.atan2(math.sin(yaw), math.cos(yaw))])


class TeaPouring(_TeaExpert):
    """One arm pours from the side-handle pot into the cup on the spout side (the robot's right).

    In the one world (``bind``) it pours from the tea bar's pot where it stands into the cup bound to the task,
    from the work pose the pot sets (:func:`pour_pose`: the staged episodes' geometry): the base first steps
    onto that pose, the waist rises to the bar, then the arm pours as staged."""

    def setup(self) -> None:
        self.side = self.params["side"]
        pose = jitter_pose(_station_pose(self.env, self.surface), self.rng)
        start_g1(self.env, self.robot, pose, self.rng, lift_for(self.env, self.surface))
        pot_lat = self.rng.uniform(0.1, 0.14) if self.side == "left" else self.rng.uniform(-0.06, -0.02)
        pot_xy, cup_xy = self.lay_out(pose, pot_lat)
        self.stages = [ArmStage({self.side: self.pour_segments(pose, pot_xy, cup_xy)})]

    def bind(self) -> str | None:
        """The one world: the pot and the cup upright on the bar, the cup empty and at the pot's spout side, the
        G1 at the pot's work pose for its hand."""
        from restaurant.tasks.library import _bar_cup, _teapot
        env, d, v = self.env, self.env.data, self.env.view
        self.side = self.params["side"]
        self.pot, self.cup = _teapot(v, self.params), _bar_cup(v, self.params)
        for n in (self.pot, self.cup):
            if not on_surface(d, v, n, self.surface) or not upright(prop_pose(d, v, n)[1]):
                return f"{n} is not standing on the {self.surface}"
        if env.tea.get(v.props[self.cup].body, 0):
            return f"{self.cup} already holds tea"
        pot_pos, pot_quat = prop_pose(d, v, self.pot)
        work = pour_pose(pot_pos[:2], yaw_of(pot_quat), self.side)
        if not at_work_pose(self.robot, d, work):
            return f"{self.robot_id} is not at the {self.surface}'s work pose for {self.pot}"
        rel = yaw_matrix(-float(work[2])) @ np.r_[d.xpos[v.props[self.cup].body][:2] - work[:2], 0.0]
        right = POUR_LATERAL[self.side] - float(rel[1])  # the cup's distance to the pot's right
        if not (POUR_CUP_LATERAL[0] <= right <= POUR_CUP_LATERAL[1] and abs(float(rel[0]) - POUR_DEPTH) <= POUR_CUP_DEPTH):
            return f"{self.cup} is not at the {self.pot}'s spout"
        m = env.model
        self.stream = PourModel(m, v.props[self.pot].body, m.site(f"{self.pot}/{world_consts.TEAPOT_SPOUT_SUFFIX}").id,
                                v.props[self.cup].body, props.TEAPOT_FILL_HEIGHT)
        self.bar_z = surface_box(v, self.surface)[0][2]
        pot_xy, cup_xy = np.array([POUR_DEPTH, POUR_LATERAL[self.side]]), rel[:2]
        self.stages = [DriveStage(tuple(work), lift=lift_for(env, self.surface), lift_tolerance=0.015),
                       ArmStage({self.side: self.pour_segments(work, pot_xy, cup_xy)})]
        return None


class CollaborativeTea(_TeaExpert):
    """Dual arm: the left hand lifts the pot, the right brings the cup under its spout, the
    left pours, then each puts its vessel down."""

    HOLD_LIFT = 0.04  # the cup is held this far above the bar while tea is poured [m]
    # 6 cm let the right hand's open jaw brush the pot as it took the cup (pot pushed: not done).
    CUP_OUT = 0.09  # at rest the cup stands this far beyond where it is held for the pour [m]
    # Tipped, the pot pours at the stream's 12 drops/s: 2.2 s emptied it (35-39 of its 40 drops)
    # and the stream was still running when the untip swung the spout off the cup.
    POUR_HOLD = 1.0  # [s]

    def setup(self) -> None:
        self.side = "left"
        pose = jitter_pose(_station_pose(self.env, self.surface), self.rng)
        start_g1(self.env, self.robot, pose, self.rng, lift_for(self.env, self.surface))
        # The cup starts further out than for a one-arm pour: the right hand's open jaw must
        # not brush the pot while it takes the cup.
        pot_xy, cup_xy = self.lay_out(pose, self.rng.uniform(0.1, 0.14), gap=self.CUP_OUT)
        t = self.timing()
        cup_grasp_z = self.bar_z + 0.065  # above its centre of mass: the held cup hangs upright
        cup_w = work_to_world(pose, np.r_[cup_xy, cup_grasp_z])
        held_xy = cup_xy + [0.0, self.CUP_OUT]  # under the spout once the pot is over it
        held_w = work_to_world(pose, np.r_[held_xy, cup_grasp_z + self.HOLD_LIFT])
        # The grasp's own pitch: a hand levelled after a pitched grasp tipped the held cup 14 degrees
        # toward the pot (its rim, and the stream's target, tilted with it).
        rot_hold = side_grasp_rotation(held_w[:2] - pose[:2])
        cup_open = open_command(2 * props.CUP_SPEC.radius, 0.025)
        # The pot pours from 3 cm higher than over a resting cup: its tipped rim must clear the held cup.
        left = self.pour_segments(pose, pot_xy, held_xy, extra_lift=self.HOLD_LIFT + 0.03, hold=self.POUR_HOLD,
                                  ease=True)
        right = pick_place_segments(pose[:2], cup_w, None, timing=t, lift=self.HOLD_LIFT, open_cmd=cup_open)

        def dur(segs):
            return sum(seg.duration for seg in segs)

        # The cup moves in only once the pot is up (its spout would otherwise be in the way).
        pot_up = dur(left[:[seg.label for seg in left].index("lift") + 1])
        if dur(right) < pot_up + 0.2:
            right.append(Segment(pot_up + 0.2 - dur(right), label="wait for pot"))
        right.append(Segment(t.transfer, pos=tuple(held_w), rot=rot_hold, label="offer cup"))
        # ... and the pot tips only once the cup is in place.
        cup_in = dur(right) + 0.3
        i_tip = [seg.label for seg in left].index("align")
        if dur(left[:i_tip]) < cup_in:
            left.insert(i_tip, Segment(cup_in - dur(left[:i_tip]), label="wait for cup"))
        untipped = dur(left[:[seg.label for seg in left].index("untip") + 1])
        # Back where it stood: the pot returns to its own spot, next to where the cup was held.
        put_back = work_to_world(pose, np.r_[cup_xy, cup_grasp_z + 0.004])
        back = put_back[:2] - pose[:2]
        back = np.r_[back / np.linalg.norm(back), 0.0]
        right += [Segment(max(0.2, untipped - dur(right) + 0.6), label="hold cup"),
                  Segment(t.lower, pos=tuple(put_back + [0, 0, 0.02]), rot=rot_hold, label="step aside"),
                  Segment(t.lower, pos=tuple(put_back), rot=rot_hold, label="put down"),
                  Segment(t.open, gripper=cup_open, label="release"),
                  Segment(t.retreat, pos=tuple(put_back - 0.1 * back + [0, 0, 0.03]), rot=rot_hold, label="retreat"),
                  Segment(t.home, q=g1_consts.ARM_HOME, label="home")]
        self.stages = [ArmStage({"left": left, "right": right})]


EXPERTS: dict[str, type[Expert]] = {
    "tea_pouring": TeaPouring,
    "collaborative_tea": CollaborativeTea,
    "steamer_delivery_left": SteamerDelivery,
    "steamer_delivery_right": SteamerDelivery,
    "bottle_grasping": BottleGrasping,
    "fruit_grasping": FruitGrasping,
    "green_tea": CanisterTea,
    "black_tea": CanisterTea,
}
