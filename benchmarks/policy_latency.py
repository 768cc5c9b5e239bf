"""Median TAO-DA chunk latency vs the chunk's execution time at the control rate.

    .venv/bin/python benchmarks/policy_latency.py [--config dual_tower_default] [--threads 2] [--runs 50]

One chunk = 3 views (64×64) + both arms' state + instruction → (H, 8) per arm, with
`flow_steps` Euler steps. Execution time of a chunk = exec_steps × dt = 8 × 0.05 s = 0.4 s;
ratio < 1 means inference keeps up with receding-horizon execution. Untrained
(randomly initialised) weights: latency does not depend on the values.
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
    obs["left_state"] = np.zeros(8, np.float32)
    obs["right_state"] = np.zeros(8, np.float32)
    times = []
    for i in range(warmup + runs):
        policy.reset()  # stage 2 + both towers every call (dual route is the most work)
        t = time.perf_counter()
        policy.act(obs, "use both arms to " + instruction)
        if i >= warmup:
            times.append(time.perf_counter() - t)
    med = statistics.median(times)
    exec_time = cfg.model.exec_steps * CONTROL_DT
    return {"median_ms": 1e3 * med, "p90_ms": 1e3 * float(np.percentile(times, 90)), "exec_time_ms": 1e3 * exec_time,
            "ratio": med / exec_time}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=DEFAULT_CONFIG)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=50)
    a = ap.parse_args()
    r = measure(a.config, a.threads, a.runs)
    print(f"{a.config}: median {r['median_ms']:.1f} ms (p90 {r['p90_ms']:.1f} ms) per chunk, "
          f"execution {r['exec_time_ms']:.0f} ms → ratio {r['ratio']:.3f}")


if __name__ == "__main__":
    main()
