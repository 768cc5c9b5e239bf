"""Median TAO-DA chunk latency vs the chunk's execution time at the control rate.

    .venv/bin/python benchmarks/policy_latency.py [--config dual_tower_tcp,taoda_policy/checkpoints/dual_tower_tcp]
        [--flow-steps 10,5] [--samples 1,8] [--threads 1] [--runs 50] [--rounds 5]

One chunk = 3 views (64×64) + both arms' state (and TCP poses) + instruction → (H, 8) or (H, 10)
per arm, with `flow_steps` Euler steps. Execution time of a chunk = exec_steps × dt = 8 × 0.05 s =
0.4 s; ratio < 1 means inference keeps up with receding-horizon execution (the issue's goal: at
most 0.1). For a task-space config the G1's IK of the executed steps (both arms, warm-started, as
`restaurant.closed_loop` runs it) is timed too, on a track that moves the hand 1 cm a step, and
counted in.

Each ``--config`` is a registered config (randomly initialised weights: latency does not depend on
the values) or a checkpoint directory (its config and weights, ``model.time_input`` included);
``--flow-steps`` runs each at these step counts (default: its own), ``--samples`` with this many chunks
sampled per inference in one batched pass (their consensus executed: `TaoDaPolicy` step 7). Every variant is measured side
by side in one run, in ``--rounds`` interleaved rounds (a machine's speed drifts over a run), and a
speed index of the machine is printed beside the figures (machines of this kind differ 3-5x).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from taoda_policy.config import DEFAULT_CONFIG, TaoDaConfig, load
from taoda_policy.constants import CONTROL_DT
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from speed import speed_index  # noqa: E402


class Variant:
    """One config (or checkpoint) at one flow-step count, its policy and inputs built once."""

    def __init__(self, name: str, flow_steps: int | None, samples: int = 1, seed: int = 0) -> None:
        import dataclasses

        from agents.g1 import constants as g1_consts
        from agents.g1.controller import TcpKinematics

        if Path(name).is_dir():
            self.policy = TaoDaPolicy.from_checkpoint(name, seed=seed, flow_steps=flow_steps, samples=samples,
                                                      consensus="coherent")
            cfg: TaoDaConfig = self.policy.config
        else:
            cfg = load(name)
            if flow_steps is not None:
                cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, flow_steps=flow_steps))
            torch.manual_seed(seed)
            self.policy = TaoDaPolicy(TaoDaModel(cfg.model), cfg, seed=seed, samples=samples, consensus="coherent")
        self.cfg = cfg
        self.label = f"{name} ({cfg.model.flow_steps} flow steps" + (f", {samples} samples)" if samples > 1 else ")")
        rng = np.random.default_rng(seed)
        self.obs = {k: rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for k in ("ego", "left_wrist", "right_wrist")}
        self.kin = TcpKinematics()
        self.home = np.asarray(g1_consts.ARM_HOME, float)
        for side in ("left", "right"):
            self.obs[f"{side}_state"] = np.r_[g1_consts.ARM_HOME, 1.0].astype(np.float32)
            self.obs[f"{side}_tcp"] = self.kin.pose(side, self.home)
        self.times: list[float] = []
        self.ik_times: list[float] = []

    def once(self, instruction: str, keep: bool) -> None:
        self.policy.reset()  # stage 2 + both towers every call (dual route is the most work)
        t = time.perf_counter()
        chunk = self.policy.act(self.obs, "use both arms to " + instruction)
        t_policy = time.perf_counter() - t
        t = time.perf_counter()
        if chunk.space == "tcp":  # the robot side: IK of each executed step, warm-started
            # Untrained outputs are arbitrary poses; a trained chunk moves the hand ~1 cm a step (a reach
            # at 0.2 m/s), which is what is timed: the executed steps of such a track from home.
            for side in ("left", "right"):
                q = self.home
                for k in range(1, self.cfg.model.exec_steps + 1):
                    q = self.kin.joints(side, self.obs[f"{side}_tcp"] + np.r_[0.01 * k, 0.0, -0.005 * k, np.zeros(6)], q)
        if keep:
            self.times.append(t_policy)
            self.ik_times.append(time.perf_counter() - t)

    def result(self) -> dict[str, float]:
        med, ik = statistics.median(self.times), statistics.median(self.ik_times)
        exec_time = self.cfg.model.exec_steps * CONTROL_DT
        return {"median_ms": 1e3 * med, "p90_ms": 1e3 * float(np.percentile(self.times, 90)), "ik_ms": 1e3 * ik,
                "exec_time_ms": 1e3 * exec_time, "ratio": (med + ik) / exec_time}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=f"dual_tower_tcp,{DEFAULT_CONFIG}",
                    help="comma-separated registered configs or checkpoint directories")
    ap.add_argument("--flow-steps", default="", help="comma-separated flow-step counts (default: each config's own)")
    ap.add_argument("--samples", default="1", help="comma-separated chunks sampled per inference (1: one)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--runs", type=int, default=50, help="timed chunks per variant")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds the runs are split into")
    a = ap.parse_args()
    if a.runs < 1 or a.rounds < 1 or a.threads < 1:
        ap.error("--runs, --rounds and --threads must be >= 1")
    try:
        steps = [int(s) for s in a.flow_steps.split(",") if s] or [None]
    except ValueError:
        ap.error(f"--flow-steps must be comma-separated integers, got {a.flow_steps!r}")
    if any(s < 1 for s in steps if s is not None):
        ap.error(f"--flow-steps must be >= 1, got {a.flow_steps!r}")
    try:
        samples = [int(s) for s in a.samples.split(",") if s] or [1]
    except ValueError:
        ap.error(f"--samples must be comma-separated integers, got {a.samples!r}")
    if any(k < 1 for k in samples):
        ap.error(f"--samples must be >= 1, got {a.samples!r}")
    torch.set_num_threads(a.threads)
    variants = [Variant(name, s, k) for name in a.config.split(",") if name for s in steps for k in samples]
    for v in variants:  # warm-up
        for _ in range(5):
            v.once("serve the tea", keep=False)
    per_round = max(1, a.runs // a.rounds)
    index = speed_index()
    for _ in range(a.rounds):
        for v in variants:
            for _ in range(per_round):
                v.once("serve the tea", keep=True)
    index = (index + speed_index()) / 2
    print(f"speed index: {index:.2f} s for a 10 M-iteration Python loop (before and after, averaged); "
          f"{a.threads} thread(s), {per_round * a.rounds} chunks per variant")
    for v in variants:
        r = v.result()
        print(f"{v.label}: policy median {r['median_ms']:.1f} ms (p90 {r['p90_ms']:.1f} ms) + IK {r['ik_ms']:.1f} ms "
              f"per chunk, execution {r['exec_time_ms']:.0f} ms → ratio {r['ratio']:.3f}")


if __name__ == "__main__":
    main()
