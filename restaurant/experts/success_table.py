"""Success table of experts over many seeds: ``python -m restaurant.experts.success_table [task ...]``.

One env (``EnvConfig(cameras=False, episode_seconds=200)``) reused across seeds, as the
acceptance bar asks; prints successes/N, the median sim time and the failure reasons.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import time

from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.episode import run_episode
from restaurant.experts.registry import EXPERTS


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("tasks", nargs="*", help="task names (default: every task with an expert)")
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=200))
    print(f"{'task':18s} {'success':>9s} {'median t [s]':>12s} {'wall [s]':>9s}  failures")
    for name in args.tasks or sorted(EXPERTS):
        t0 = time.perf_counter()
        results = [run_episode(env, name, s, EXPERTS[name])
                   for s in range(args.first_seed, args.first_seed + args.seeds)]
        ok = [r for r in results if r.success]
        med = statistics.median(r.sim_time for r in ok) if ok else float("nan")
        fails = collections.Counter(r.reason for r in results if not r.success)
        bad = [r.seed for r in results if not r.success][:8]
        print(f"{name:18s} {len(ok):>4d}/{len(results):<4d} {med:12.1f} {time.perf_counter() - t0:9.1f}  "
              f"{dict(fails)} {bad if bad else ''}", flush=True)


if __name__ == "__main__":
    main()
