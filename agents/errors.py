"""Exception root of the ``agents`` package.

Every error raised on purpose by a robot builder, adapter, controller or skill derives
from :class:`AgentError`, so callers can catch the package's failures in one place.
"""

from __future__ import annotations


class AgentError(Exception):
    """Root of every error the ``agents`` package raises on purpose."""


class ModelError(AgentError):
    """A robot spec cannot be built or a compiled model lacks an expected element."""


class ControlError(AgentError):
    """A controller or skill got an input it cannot act on (bad shape, unreachable goal)."""


class PlanningError(ControlError):
    """A path planner found no collision-free path to the goal."""
