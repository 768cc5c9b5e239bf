"""A G1's three 64 px policy views with the floor drawn as a box against the floor plane, side by side.

Software EGL (llvmpipe) draws a plane geom as a fine grid of quads whatever its size; the policy
renderer draws the floor as a box whose top face is the plane (``RestaurantEnv._floor_as_box``). Prints
the median time of the three views both ways on the same states, their ratio, and how far the pictures
differ (pixels and levels of 255), with a speed index of the machine.

    MUJOCO_GL=egl python benchmarks/render.py [--tasks steamer_delivery_right,fruit_grasping] [--rounds 4]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
from speed import speed_index  # noqa: E402


def main() -> None:
    from restaurant.demos import g1_env_config
    from restaurant.env import RestaurantEnv
    from restaurant.episode import EpisodeStepper
    from restaurant.experts.registry import EXPERTS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="steamer_delivery_right,fruit_grasping,desktop_organization")
    p.add_argument("--rounds", type=int, default=4, help="interleaved rounds of 20 renders per way per state")
    p.add_argument("--seed", type=int, default=11)
    a = p.parse_args()
    if a.rounds < 1:
        p.error("--rounds must be >= 1")
    env = RestaurantEnv(g1_env_config())
    times: dict[bool, list[float]] = {True: [], False: []}
    pixels, levels, views = 0, 0, 0
    index = speed_index()
    for task in [t for t in a.tasks.split(",") if t]:
        ep = EpisodeStepper(env, task, a.seed, EXPERTS[task])
        for k in range(241):  # states along the expert's episode: every 120th step
            if ep.step():
                break
            if k % 120:
                continue
            plane = env._render_views(ep.robot_id, floor_as_box=False)
            box = env._render_views(ep.robot_id)
            for v in plane:
                diff = np.abs(plane[v].astype(int) - box[v].astype(int))
                pixels += int(diff.any(axis=2).sum())
                levels = max(levels, int(diff.max()))
                views += 1
            for _ in range(a.rounds):
                for as_box in (False, True):
                    ts = []
                    for _ in range(20):
                        t = time.perf_counter()
                        env._render_views(ep.robot_id, floor_as_box=as_box)
                        ts.append(time.perf_counter() - t)
                    times[as_box].append(statistics.median(ts))
    env.close()
    index = (index + speed_index()) / 2
    plane_ms, box_ms = 1e3 * statistics.median(times[False]), 1e3 * statistics.median(times[True])
    print(f"speed index: {index:.2f} s for a 10 M-iteration Python loop")
    print(f"three 64 px policy views, floor plane : {plane_ms:6.1f} ms")
    print(f"three 64 px policy views, floor box   : {box_ms:6.1f} ms   ({plane_ms / box_ms:.2f}x faster)")
    print(f"pictures: {pixels} pixels of {views} views x 4096 differ, by at most {levels} of 255")


if __name__ == "__main__":
    main()
