"""The explicit expert registry: task name -> expert class, merged from each robot's module."""

from __future__ import annotations

import difflib

from restaurant.experts import arm, courier, g1_paper, g1_service
from restaurant.experts.base import Expert, ExpertError

EXPERTS: dict[str, type[Expert]] = {**g1_paper.EXPERTS, **g1_service.EXPERTS, **courier.EXPERTS, **arm.EXPERTS}


def load(name: str) -> type[Expert]:
    """The expert of task ``name``; an unknown name raises with the valid names and a close match."""
    try:
        return EXPERTS[name]
    except KeyError:
        close = difflib.get_close_matches(name, EXPERTS, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ExpertError(f"no expert for task {name!r}: experts exist for {sorted(EXPERTS)}{hint}") from None
