"""One inverse-kinematics solver over mink for every arm: a TCP site on a private kinematic model.

Each robot type compiles a small model of its arm alone (so a solve never touches the scene's
other joints) and wraps :class:`ChainIK` with its own frames and defaults: the G1's arms
(``agents.g1.controller.ArmIK``, rotation matrices in the base frame, posture pulled toward
home) and the station arm (``agents.arm.controller.ArmIK``, quaternions, world targets moved
into its base frame, posture pulled toward the warm start). The iteration is mink's
damped least squares (daqp) with a frame task and a posture task, the arm's joint limits as
constraints; ~0.3 ms an iteration for a 6–7-DoF chain.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import mink
import mujoco
import numpy as np


@dataclass(frozen=True)
class IKConfig:
    """Settings of one IK solve (the defaults are the G1 arms')."""

    iterations: int = 60
    """iterations per solve at most [-]."""
    step: float = 0.05
    """integration step of one iteration [s]."""
    position_tolerance: float = 0.002
    """the solve stops once the TCP is this close [m] ..."""
    orientation_tolerance: float = 0.02
    """... and its orientation error below this [rad] (ignored in a position-only solve)."""
    accept_factor: float = 2.0
    """a solve has converged when its final errors are within this many tolerances [-]."""
    orientation_cost: float = 0.5
    """weight of the orientation error against the position error's 1.0 [-]."""
    posture_cost: float = 1e-3
    """weight pulling toward the posture target, which resolves redundant DoF [-]."""
    damping: float = 1e-3
    """Levenberg-Marquardt damping of the QP [-], keeps steps finite near singularities."""
    gain: float = 1.0
    """frame-task gain: below 1 takes partial steps (slower near the goal, no overshoot into limits)."""
    frame_damping: float = 1.0
    """the frame task's own Levenberg-Marquardt damping [-]."""
    posture: Literal["home", "start"] = "home"
    """the posture target: the chain's home configuration, or each solve's warm start."""

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"IKConfig.iterations must be >= 1, got {self.iterations}")
        for name in ("step", "position_tolerance", "orientation_tolerance", "accept_factor", "gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IKConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("orientation_cost", "posture_cost", "damping", "frame_damping"):
            if getattr(self, name) < 0:
                raise ValueError(f"IKConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.posture not in ("home", "start"):
            raise ValueError(f"IKConfig.posture must be 'home' or 'start', got {self.posture!r}")


@dataclass(frozen=True)
class IKResult:
    """Outcome of one solve: the chain's joints and what error remained."""

    q: np.ndarray
    """(n,) joint positions [rad] (the best iterate when the target is out of reach)."""
    position_error: float
    """remaining TCP position error [m]."""
    orientation_error: float
    """remaining TCP orientation error [rad] (against the target's rotation even in a position-only solve)."""
    converged: bool


class ChainIK:
    """IK of one TCP site over the named joints of a private model.

    Args:
      model: the chain's own compiled model.
      site: the TCP site's name.
      joints: the chain's joint names, in the order of ``q``.
      config: solve settings.
      bounds: (n, 2) joint limits a warm start is clipped to (default: the model's ranges).
      home: (n,) the posture target when ``config.posture == "home"``.
    """

    def __init__(self, model: mujoco.MjModel, site: str, joints: Sequence[str], config: IKConfig,
                 bounds: np.ndarray | None = None, home: np.ndarray | None = None) -> None:
        self.model, self.config = model, config
        self.data = mujoco.MjData(model)
        self.site_id = model.site(site).id
        jids = [model.joint(n).id for n in joints]
        self.qadr = model.jnt_qposadr[jids]
        self.bounds = np.asarray(model.jnt_range[jids] if bounds is None else bounds, float)
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=config.orientation_cost,
                                         gain=config.gain, lm_damping=config.frame_damping)
        self.posture_task = mink.PostureTask(model, cost=config.posture_cost)
        self.limits = [mink.ConfigurationLimit(model)]
        if config.posture == "home":
            target = self.configuration.q.copy()
            if home is not None:
                target[self.qadr] = home
            self.posture_task.set_target(target)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position [m] and rotation matrix (3, 3) in the model's frame for chain joints ``q``."""
        self.data.qpos[:] = 0
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site_id].copy(), self.data.site_xmat[self.site_id].reshape(3, 3).copy()

    def solve_target(self, target: mink.SE3, q_init: np.ndarray, position_only: bool = False) -> IKResult:
        """Joints putting the TCP at ``target`` (the model's frame), warm-started from ``q_init``.

        ``position_only``: the orientation costs nothing and is not checked.
        """
        cfg = self.config
        q = np.zeros(self.model.nq)
        q[self.qadr] = np.clip(np.asarray(q_init, float), self.bounds[:, 0], self.bounds[:, 1])
        self.configuration.update(q)
        if cfg.posture == "start":
            self.posture_task.set_target(q)
        orientation_cost = 0.0 if position_only else cfg.orientation_cost
        self.frame_task.set_orientation_cost(orientation_cost)
        self.frame_task.set_target(target)
        tasks = [self.frame_task, self.posture_task]
        free_rotation = orientation_cost == 0
        for _ in range(cfg.iterations):
            err = self.frame_task.compute_error(self.configuration)
            pe, oe = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if pe < cfg.position_tolerance and (free_rotation or oe < cfg.orientation_tolerance):
                break
            vel = mink.solve_ik(self.configuration, tasks, cfg.step, "daqp", damping=cfg.damping, limits=self.limits)
            self.configuration.integrate_inplace(vel, cfg.step)
        err = self.frame_task.compute_error(self.configuration)
        pe, oe = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        k = cfg.accept_factor
        ok = pe < k * cfg.position_tolerance and (free_rotation or oe < k * cfg.orientation_tolerance)
        return IKResult(self.configuration.q[self.qadr].copy(), pe, oe, ok)
