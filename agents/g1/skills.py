"""Scripted G1 arm skills: Cartesian keyframes turned into smooth joint trajectories.

A skill is a list of :class:`Segment` per arm (move the TCP to a pose, move the joints,
open/close the gripper, hold), run by :class:`ArmScript` on the sequencing model every arm
shares (``agents.skills.MoveSequence``: IK when a segment starts, warm-started from the previous
segment's joint goal so the arm stays on one IK branch; each segment a minimum-jerk joint path)
step by step with the robot's proprioception; it returns the full G1 action (20,), so an expert
acts only through the actuators, exactly as a policy does.

Grasp frame convention (side grasp): the approach direction ``d`` is horizontal, pointing
from the robot toward the object; the fingers close along the horizontal normal of ``d``;
the palm's x axis points down. :func:`side_grasp_rotation` builds that rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from agents.errors import ControlError
from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from agents.g1.controller import LEVEL, ArmIK, interpolate_joints, world_to_base
from agents.skills import MoveSequence, Trajectory


GRASP_PITCH = math.radians(15)  # side grasps approach this far below horizontal [rad]


def side_grasp_rotation(direction_xy: np.ndarray, roll: float = 0.0, pitch: float = GRASP_PITCH) -> np.ndarray:
    """TCP rotation (3x3, columns = palm x, y, z) for a side approach along ``direction_xy``.

    The approach axis dips ``pitch`` [rad] below horizontal, so the forearm slopes down to the
    wrist from a raised elbow instead of lying along the table or counter edge; the fingers
    still close horizontally. ``roll`` [rad] turns the palm about the approach axis (used to
    tilt a held teapot).
    """
    d = np.array([direction_xy[0], direction_xy[1], 0.0])
    n = np.linalg.norm(d)
    if n < 1e-9:
        raise ControlError("approach direction must be non-zero in the horizontal plane")
    h = d / n
    y = np.array([-h[1], h[0], 0.0])
    z = math.cos(pitch) * h + np.array([0.0, 0.0, -math.sin(pitch)])
    x = np.cross(y, z)
    r = np.stack([x, y, z], axis=1)
    if roll:
        c, s = math.cos(roll), math.sin(roll)
        r = r @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return r


@dataclass(frozen=True)
class Segment:
    """One step of an arm script. Exactly one of ``pos`` (+``rot``), ``q`` or neither is set."""

    duration: float  # [s]
    pos: tuple[float, float, float] | Callable[[], np.ndarray] | None = None
    # ^ TCP target, world frame [m]; a callable is evaluated when the segment starts, so a
    #   target can follow what the robot sees (e.g. the cup's current position)
    rot: np.ndarray | None = None  # TCP rotation (3x3), world frame; None: the level hand (controller.LEVEL)
    q: tuple[float, ...] | None = None  # joint target (7,) [rad]
    gripper: float | None = None  # command at the segment's end in [0, 1] (0 close, 1 open)
    label: str = ""  # phase name, for progress and logs

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ControlError(f"segment duration must be > 0, got {self.duration}")
        if self.pos is not None and self.q is not None:
            raise ControlError("a segment targets either a TCP pose or joints, not both")


class ArmScript:
    """Runs per-arm segment lists on one G1 (one :class:`agents.skills.MoveSequence` per arm); the
    base holds its current target.

    A segment's IK is solved in the base frame when it starts; its joints follow a minimum-jerk path
    of ``round(duration / dt)`` rows; its gripper command (if set) ramps linearly over those rows.

    Args:
        robot: the G1 adapter (ids into the model).
        scripts: per side, the segments to run (a missing side holds still).
        dt: control period [s].
        iks: per side IK solvers (shared across scripts to avoid recompiling).
    """

    def __init__(self, robot: g1_model.G1Robot, scripts: dict[str, list[Segment]], dt: float,
                 iks: dict[str, ArmIK] | None = None) -> None:
        self.robot, self.dt = robot, dt
        self.iks = iks or {side: ArmIK(side) for side in scripts}
        self.runs = {side: MoveSequence(segs, lambda seg, q, data, side=side: self._plan(side, seg, q, data))
                     for side, segs in scripts.items()}
        self.total_time = max((sum(s.duration for s in segs) for segs in scripts.values()), default=0.0)
        self.elapsed = 0.0
        self.action: np.ndarray | None = None
        # Each arm's gripper command at the end of its last segment: the held action's at the first step
        # (open, 1.0, where the caller set the action beforehand).
        self._grippers = {side: 1.0 for side in scripts}

    @property
    def done(self) -> bool:
        return all(r.done for r in self.runs.values())

    @property
    def failure(self) -> str | None:
        """Why the script cannot go on (IK found no solution), or None."""
        return next((f"{side}: {r.failed}" for side, r in self.runs.items() if r.failed), None)

    @property
    def progress(self) -> float:
        """Elapsed script time over its total, in [0, 1]."""
        return min(1.0, self.elapsed / self.total_time) if self.total_time > 0 else 1.0

    def phase(self, side: str) -> str:
        return self.runs[side].label

    def _plan(self, side: str, seg: Segment, q_now: np.ndarray, data) -> Trajectory:
        if seg.pos is not None:
            base = self.robot.base_pose(data)
            target = np.asarray(seg.pos() if callable(seg.pos) else seg.pos, dtype=float)
            p, r = world_to_base(base, target, seg.rot, self.robot.torso_lift(data))
            sol = self.iks[side].solve(p, LEVEL if r is None else r, q_now)
            if not sol.converged:
                raise ControlError(f"IK failed for '{seg.label}' at {np.round(target, 3).tolist()} "
                                   f"(error {sol.position_error * 100:.1f} cm)")
            goal = sol.q
        elif seg.q is not None:
            goal = np.asarray(seg.q, dtype=float)
        else:
            goal = q_now
        return Trajectory(interpolate_joints(q_now, goal, seg.duration, self.dt), goal)

    def step(self, data) -> np.ndarray:
        """The next action (20,) for the current state ``data``."""
        if self.action is None:
            self.action = self.robot.hold_action(data)
            self._grippers = {side: float(self.action[g1_model.ACTION_GRIPPER[side]]) for side in self.runs}
        a = self.action
        for side, run in self.runs.items():
            row = run.step(data, lambda side=side: self.robot.arm_qpos(data, side))
            if row is None:  # done, or failed: the arm keeps its last targets
                continue
            seg, tr, k = row
            a[g1_model.ACTION_ARM[side]] = tr.q[k]
            if seg.gripper is not None:  # the gripper moves over the segment, linearly
                n = tr.q.shape[0]
                g = self._grippers[side]
                a[g1_model.ACTION_GRIPPER[side]] = g + (k + 1) / n * (seg.gripper - g)
                if k == n - 1:
                    self._grippers[side] = seg.gripper
        self.elapsed += self.dt
        return a.copy()


@dataclass(frozen=True)
class PickPlaceTiming:
    """Segment durations [s] of a side-grasp pick and place; experts randomise them."""

    reach: float = 1.4
    approach: float = 0.9
    close: float = 0.6
    lift: float = 0.8
    transfer: float = 1.6
    lower: float = 0.9
    open: float = 0.5
    retreat: float = 0.8
    home: float = 1.2

    def scaled(self, rng: np.random.Generator, spread: float = 0.25) -> "PickPlaceTiming":
        """Every duration scaled by an independent factor in [1 - spread, 1 + spread]."""
        vals = {k: v * float(rng.uniform(1 - spread, 1 + spread)) for k, v in self.__dict__.items()}
        return PickPlaceTiming(**vals)


def open_command(width: float, clearance: float = 0.035) -> float:
    """Gripper command in [0, 1] whose jaw gap is ``width`` + ``clearance`` [m]: open no wider
    than the object needs, so the fingers do not sweep into its neighbours."""
    cfg = g1_model.GRIPPER_CONFIG
    return float(np.clip((width + clearance - cfg.closed_gap) / (2 * cfg.stroke), 0.0, 1.0))


def pick_place_segments(base_xy: np.ndarray, grasp: np.ndarray, place: np.ndarray | None, *,
                        timing: PickPlaceTiming = PickPlaceTiming(), lift: float = 0.12, back_off: float = 0.12,
                        release: bool = True, go_home: bool = True, open_cmd: float = 1.0) -> list[Segment]:
    """Side-grasp pick at ``grasp`` (TCP point, world [m]) and place at ``place`` (or just lift if None).

    The approach direction is from the robot base toward the object; the object is carried
    ``lift`` above the surface and released at the place point (the same height offset as
    grasped), then the hand backs off along its approach and returns home.
    """
    grasp = np.asarray(grasp, dtype=float)
    d_g = grasp[:2] - np.asarray(base_xy)[:2]
    r_g = side_grasp_rotation(d_g)
    u_g = np.r_[d_g / np.linalg.norm(d_g), 0.0]
    segs = [
        Segment(timing.reach, pos=tuple(grasp - back_off * u_g + [0, 0, 0.02]), rot=r_g, gripper=open_cmd, label="reach"),
        Segment(timing.approach, pos=tuple(grasp), rot=r_g, label="approach"),
        Segment(timing.close, gripper=0.0, label="grasp"),
        Segment(timing.lift, pos=tuple(grasp + [0, 0, lift]), rot=r_g, label="lift"),
    ]
    if place is None:
        return segs
    place = np.asarray(place, dtype=float)
    d_p = place[:2] - np.asarray(base_xy)[:2]
    r_p = side_grasp_rotation(d_p)
    u_p = np.r_[d_p / np.linalg.norm(d_p), 0.0]
    segs += [
        Segment(timing.transfer, pos=tuple(place + [0, 0, lift]), rot=r_p, label="transfer"),
        Segment(timing.lower, pos=tuple(place + [0, 0, 0.005]), rot=r_p, label="lower"),
    ]
    if release:
        segs += [
            Segment(timing.open, gripper=open_cmd, label="release"),
            Segment(timing.retreat, pos=tuple(place - back_off * u_p + [0, 0, 0.03]), rot=r_p, label="retreat"),
        ]
        if go_home:
            segs.append(Segment(timing.home, q=g1_consts.ARM_HOME, label="home"))
    return segs
