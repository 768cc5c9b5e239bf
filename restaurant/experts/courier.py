"""Experts of courier tasks (filled in as each expert lands)."""

from __future__ import annotations

from restaurant.experts.base import Expert

EXPERTS: dict[str, type[Expert]] = {}
