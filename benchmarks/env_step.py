"""Env step rate vs bare physics, measured side by side on the same compiled model.

Prints: bare ``mj_step`` rate (control steps/s, each ``n_substeps`` physics steps), ``env.step``
without cameras, ``env.step`` with every G1's three policy views, and the ratios.
Target (issue 2): env overhead without cameras <= 1.2x bare physics.

    MUJOCO_GL=egl python benchmarks/env_step.py [--steps 400] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from restaurant.env import EnvConfig, RestaurantEnv  # noqa: E402


def _hold_actions(env: RestaurantEnv) -> dict[str, np.ndarray]:
    out = {}
    for a in env.agents:
        robot = env.robots[a]
        if a.startswith("g1"):
            out[a] = robot.hold_action(env.data)
        elif a.startswith("arm"):
            out[a] = np.r_[robot.observe(env.data)["qpos"], 1.0].astype(np.float32)
        else:
            out[a] = np.array([0.2, 0.1], np.float32)  # couriers creep forward and turn
    return out


def _rate(fn, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=400, help="control steps per measurement")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    env = RestaurantEnv(EnvConfig(cameras=True, episode_seconds=1e6))
    m, d = env.model, env.data
    results = {}
    for rep in range(2):  # interleaved twice so drift on a shared machine hits both alike
        env.reset(seed=args.seed)
        acts = _hold_actions(env)
        results.setdefault("bare", []).append(_rate(lambda: mujoco.mj_step(m, d, nstep=env.n_substeps), args.steps))
        env.reset(seed=args.seed)
        env.policy_views = False
        results.setdefault("env", []).append(_rate(lambda: env.step(acts), args.steps))
        env.reset(seed=args.seed)
        env.policy_views = True
        results.setdefault("env+cams", []).append(_rate(lambda: env.step(acts), max(20, args.steps // 10)))
    best = {k: max(v) for k, v in results.items()}
    sub = env.n_substeps
    print(f"model: nq={m.nq} nu={m.nu} nbody={m.nbody}; control dt {env.config.control_dt} s = {sub} physics steps")
    print(f"bare mj_step            : {best['bare']:8.1f} control steps/s ({best['bare'] * sub:9.0f} physics steps/s)")
    print(f"env.step, no cameras    : {best['env']:8.1f} control steps/s")
    print(f"env.step, {2 * 3} G1 views  : {best['env+cams']:8.1f} control steps/s")
    print(f"overhead no cameras     : {best['bare'] / best['env']:.3f}x bare physics (target <= 1.2x)")
    print(f"overhead with cameras   : {best['bare'] / best['env+cams']:.3f}x bare physics")
    print(f"real-time factor, no cams: {best['env'] * env.config.control_dt:.1f}x")
    env.close()


if __name__ == "__main__":
    main()
