"""Step-wise courier skills: ``GoToSkill`` (plan + track) and ``DockSkill`` (go to the
pre-dock pose, then the straight final approach).

Usage: build the skill once, then every control tick
``action = skill.step(robot.observe(data))`` until ``skill.done``.
"""

from __future__ import annotations

import numpy as np

from agents.courier.controller import (DockConfig, DockController, OccupancyGrid, PathTracker,
                                       TrackerConfig, plan_path)
from agents.errors import ControlError


class GoToSkill:
    """Plan a path on ``grid`` from the first observed pose to ``goal`` and track it.

    Args:
      goal: (3,) pose (x [m], y [m], yaw [rad]); with ``face_goal_yaw=False`` the yaw is
        ignored and the robot stops facing along its path.
      grid: static occupancy grid (``build_occupancy_grid``), optionally with other robots.
      dt: control period [s].
    """

    def __init__(self, goal, grid: OccupancyGrid, dt: float, *, face_goal_yaw: bool = True,
                 tracker: TrackerConfig | None = None) -> None:
        self.goal = np.asarray(goal, float).reshape(3)
        self.grid = grid
        self.dt = dt
        self.face_goal_yaw = face_goal_yaw
        self.tracker_config = tracker
        self.path: np.ndarray | None = None
        self._tracker: PathTracker | None = None

    @property
    def done(self) -> bool:
        return self._tracker is not None and self._tracker.done

    PATH_SHARE = 0.9  # of the skill's progress: the path; the final turn and stop the rest

    @property
    def progress(self) -> float:
        """Share of the planned path driven (0 before it is planned), then 1 once stopped at the goal."""
        if self.done:
            return 1.0
        return 0.0 if self._tracker is None else self.PATH_SHARE * self._tracker.fraction

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (2,) float32 (v [m/s], omega [rad/s])."""
        if self._tracker is None:
            start = np.asarray(obs["pose"], float)
            self.path = plan_path(self.grid, start[:2], self.goal[:2])
            self._tracker = PathTracker(self.path, self.dt,
                                        self.goal[2] if self.face_goal_yaw else None,
                                        self.tracker_config)
        return self._tracker.step(obs)


class DockSkill:
    """Go to the pre-dock pose on the dock line, then dock within tight tolerance."""

    def __init__(self, dock_pose, grid: OccupancyGrid, dt: float, *,
                 config: DockConfig | None = None, tracker: TrackerConfig | None = None) -> None:
        if dt <= 0:
            raise ControlError(f"control period dt must be > 0 s, got {dt}")
        self.dock = DockController(dock_pose, dt, config, tracker)
        self.go_to = GoToSkill(self.dock.pre_dock_pose(), grid, dt, tracker=tracker)

    @property
    def done(self) -> bool:
        return self.dock.done

    @property
    def phase(self) -> str:
        return "done" if self.done else ("dock" if self.go_to.done else "go_to")

    DRIVE_SHARE = 0.8  # of the skill's progress: the drive to the pre-dock pose; the docking the rest

    @property
    def progress(self) -> float:
        """The drive's share of its path, then docking (counted whole once docked), in [0, 1]."""
        return 1.0 if self.done else self.DRIVE_SHARE * self.go_to.progress

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (2,) float32 (v [m/s], omega [rad/s])."""
        if not self.go_to.done:
            action = self.go_to.step(obs)
            if not self.go_to.done:
                return action
        return self.dock.step(obs)
