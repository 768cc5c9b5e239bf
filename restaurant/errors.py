"""Exception root of the ``restaurant`` package."""

from __future__ import annotations


class RestaurantError(Exception):
    """Root of every error the ``restaurant`` package raises on purpose."""


class ScenarioError(RestaurantError):
    """A scenario file or value that cannot be run; the message names the field."""
