"""A one-world trial's wall time against bare physics of the same world, measured side by side.

    python benchmarks/world.py [--scenario one_world] [--trial 0] [--g1-policy NAME] [--record]

Runs one trial of a ``world: true`` scenario (restaurant/world_trial.py: the six robots in one
MuJoCo restaurant, the scheduler over Zenoh, every task from the world as it stands) in this
process, capturing every control step's actuator targets and mocap poses; then the same model
replays bare ``mj_step`` from the same opening state with those very controls (no robot logic,
no scheduler, no bus, no recording). It prints the trial's real-time factor, its parts
(physics = ``env.advance``; robots = the drives', experts' and tasks' logic, the IK of a policy's
task-space chunks included; policy = inference; rendering = a policy's three views; scheduler+bus;
recording) and **trial wall / bare physics wall** (the one-world trial's goal: at most 2), with
a speed index of this machine (a 10 M-iteration Python loop) to compare machines by.

The numbers are wall-clock measurements of this machine; nothing in a trial depends on them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def speed_index() -> float:
    """Seconds for a 10 M-iteration Python loop (machines of this kind differ 3-5x)."""
    t0 = time.perf_counter()
    x = 0
    for i in range(10_000_000):
        x += i
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="one_world", help="a world scenario: shipped name or file")
    ap.add_argument("--trial", type=int, default=0, help="trial index")
    ap.add_argument("--g1-policy", default=None, help="every G1's policy (e.g. dual_tower_tcp); default: the scenario's")
    ap.add_argument("--record", action="store_true", help="with a Rerun recording of the whole world")
    args = ap.parse_args(argv)

    import mujoco
    import torch

    from restaurant.run import with_policies
    from restaurant.scenario import SCENARIOS, load_scenario, scenario_path
    from restaurant.trial import Timers
    from restaurant.world_trial import _world_env, run_world_trial

    source = str(scenario_path(args.scenario)) if args.scenario in SCENARIOS else args.scenario
    torch.set_num_threads(1)  # as every trial worker
    sc = load_scenario(source)
    if args.g1_policy:
        sc = with_policies(sc, {"g1": args.g1_policy})
    if not sc.world:
        raise SystemExit(f"{args.scenario}: not a world scenario (world: true)")
    timers, capture = Timers(), {}
    with tempfile.TemporaryDirectory() as tmp:
        rrd = str(Path(tmp) / "trial.rrd") if args.record else None
        t0 = time.perf_counter()
        result = run_world_trial(sc, args.trial, rrd=rrd, timers=timers, capture=capture)
        wall = time.perf_counter() - t0
        size = Path(rrd).stat().st_size if rrd else 0
    controls = capture["controls"]
    env = _world_env(sc, Timers())
    sim = len(controls) * sc.control_dt

    # Bare physics: the same world from its opening state, driven by the very controls the robots gave.
    d = mujoco.MjData(env.model)
    mujoco.mj_setState(env.model, d, capture["opening"], mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(env.model, d)
    t0 = time.perf_counter()
    for ctrl, mpos, mquat in controls:
        d.ctrl[:], d.mocap_pos[:], d.mocap_quat[:] = ctrl, mpos, mquat
        mujoco.mj_step(env.model, d, nstep=env.n_substeps)
    bare = time.perf_counter() - t0

    parts = dict(timers.totals)
    if "robots" in parts:  # inference and rendering run inside a robot's step: counted once, under their own name
        parts["robots"] -= parts.get("policy", 0.0) + parts.get("render", 0.0)
    print(f"{sc.name} trial {args.trial}: success {result.success} ({result.failure_stage or 'served'}); "
          f"min gap {result.min_gap_m} m, robot contacts {result.robot_contacts}")
    print(f"  {sim:.1f} s of sim in {wall:.1f} s wall: real-time factor {sim / wall:.1f}")
    for name in ("physics", "robots", "policy", "render", "scheduler+bus", "recording", "setup"):
        if name in parts:
            print(f"    {name:14s} {parts[name]:7.1f} s  {100 * parts[name] / wall:5.1f}%")
    rest = wall - sum(parts.values())
    print(f"    {'other':14s} {rest:7.1f} s  {100 * rest / wall:5.1f}%")
    if size:
        print(f"  recording: {size / 1e6:.1f} MB")
    print(f"  bare mj_step replaying the same controls: {bare:.1f} s, real-time factor {sim / bare:.1f}")
    print(f"  trial wall / bare physics wall = {wall / bare:.2f} (goal: at most 2)")
    print(f"  speed index (10 M-iteration Python loop): {speed_index():.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
