"""A speed index of the machine, printed beside the benchmarks' timings (machines of this kind differ 3-5x)."""

from __future__ import annotations

import time


def speed_index() -> float:
    """Seconds for a 10 M-iteration Python loop on one core."""
    t0 = time.perf_counter()
    x = 0
    for i in range(10_000_000):
        x += i
    return time.perf_counter() - t0
