"""Median TAO-DA chunk latency vs the chunk's execution time at the control rate.

    .venv/bin/python benchmarks/policy_latency.py [--config dual_tower_tcp,dual_tower_default] [--threads 1] [--runs 50]

One chunk = 3 views (64×64) + both arms' state (and TCP poses) + instruction → (H, 8) or (H, 10)
per arm, with `flow_steps` Euler steps. Execution time of a chunk = exec_steps × dt = 8 × 0.05 s =
0.4 s; ratio < 1 means inference keeps up with receding-horizon execution (the issue's goal: at
most 0.1). For a task-space config the G1's IK of the executed steps (both arms, warm-started, as
`restaurant.closed_loop` runs it) is timed too, on a track that moves the hand 1 cm a step, and
counted in. Several configs are measured
side by side in one run. Untrained (randomly initialised) weights: latency does not depend on
the values.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from taoda_policy.config import DEFAULT_CONFIG, load
from taoda_policy.constants import CONTROL_DT
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy


def measure(config: str = DEFAULT_CONFIG, threads: int = 2, runs: int = 50, warmup: int = 5,
            instruction: str = "serve the tea", seed: int = 0) -> dict[str, float]:
    """→ {"median_ms", "p90_ms", "exec_time_ms", "ratio"}."""
    torch.set_num_threads(threads)
    cfg = load(config)
    torch.manual_seed(seed)
    policy = TaoDaPolicy(TaoDaModel(cfg.model), cfg, seed=seed)
    rng = np.random.default_rng(seed)
    obs = {k: rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for k in ("ego", "left_wrist", "right_wrist")}
    from agents.g1 import constants as g1_consts
    from agents.g1.controller import TcpKinematics

    kin = TcpKinematics()
    for side in ("left", "right"):
        obs[f"{side}_state"] = np.r_[g1_consts.ARM_HOME, 1.0].astype(np.float32)
        obs[f"{side}_tcp"] = kin.pose(side, np.asarray(g1_consts.ARM_HOME))
    times, ik_times = [], []
    for i in range(warmup + runs):
        policy.reset()  # stage 2 + both towers every call (dual route is the most work)
        t = time.perf_counter()
        chunk = policy.act(obs, "use both arms to " + instruction)
        t_policy = time.perf_counter() - t
        t = time.perf_counter()
        if chunk.space == "tcp":  # the robot side: IK of each executed step, warm-started
            # Untrained outputs are arbitrary poses; a trained chunk moves the hand ~1 cm a step (a reach
            # at 0.2 m/s), which is what is timed: the executed steps of such a track from home.
            for side in ("left", "right"):
                q = np.asarray(g1_consts.ARM_HOME, float)
                for k in range(1, cfg.model.exec_steps + 1):
                    q = kin.joints(side, obs[f"{side}_tcp"] + np.r_[0.01 * k, 0.0, -0.005 * k, np.zeros(6)], q)
        if i >= warmup:
            times.append(t_policy)
            ik_times.append(time.perf_counter() - t)
    med, ik = statistics.median(times), statistics.median(ik_times)
    exec_time = cfg.model.exec_steps * CONTROL_DT
    return {"median_ms": 1e3 * med, "p90_ms": 1e3 * float(np.percentile(times, 90)), "ik_ms": 1e3 * ik,
            "exec_time_ms": 1e3 * exec_time, "ratio": (med + ik) / exec_time}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=f"dual_tower_tcp,{DEFAULT_CONFIG}", help="comma-separated configs")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--runs", type=int, default=50)
    a = ap.parse_args()
    for name in a.config.split(","):
        r = measure(name, a.threads, a.runs)
        print(f"{name}: policy median {r['median_ms']:.1f} ms (p90 {r['p90_ms']:.1f} ms) + IK {r['ik_ms']:.1f} ms "
              f"per chunk, execution {r['exec_time_ms']:.0f} ms → ratio {r['ratio']:.3f}")


if __name__ == "__main__":
    main()
