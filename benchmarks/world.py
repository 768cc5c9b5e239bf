"""A one-world trial's wall time against bare physics of the same world, measured side by side.

    python benchmarks/world.py [--scenario one_world] [--trial 0] [--g1-policy NAME] [--record] [--levers]

Runs one trial of a ``world: true`` scenario (restaurant/world_trial.py: the six robots in one
MuJoCo restaurant, the scheduler over Zenoh, every task from the world as it stands) in this
process, capturing every control step's actuator targets and mocap poses; then the same model
replays bare ``mj_step`` from the same opening state with those very controls (no robot logic,
no scheduler, no bus, no recording). It prints the trial's real-time factor, its parts
(physics = ``env.advance``; robots = the drives', experts' and tasks' logic, the IK of a policy's
task-space chunks included; policy = inference; rendering = a policy's three views; scheduler+bus;
recording) and **trial wall / bare physics wall** (the one-world trial's goal: at most 2), with
a speed index of this machine (a 10 M-iteration Python loop) to compare machines by.

``--levers`` then replays the same controls under the physics levers the issue names, side by side
(interleaved, best of two): collision filtering (robots against the floor plane, the steamers' lids,
which nest in their baskets, the G1s' arm links, the station arms, the couriers: each switched off as an
upper bound of what filtering or a simpler shape could save)
and the step size (4 ms, half the substeps per control step). Each row prints MuJoCo's own timers per
physics step (collision broad / narrow phase, constraint solver) and the speed-up over the world as
shipped. A lever that changes the physics (every one here) replays the same controls open loop: its
row is what the step costs, not what a trial with it would do.

The numbers are wall-clock measurements of this machine; nothing in a trial depends on them.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from speed import speed_index  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="one_world", help="a world scenario: shipped name or file")
    ap.add_argument("--trial", type=int, default=0, help="trial index")
    ap.add_argument("--g1-policy", default=None, help="every G1's policy (e.g. dual_tower_tcp); default: the scenario's")
    ap.add_argument("--record", action="store_true", help="with a Rerun recording of the whole world")
    ap.add_argument("--levers", action="store_true", help="then the physics levers, replayed side by side")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds of the levers' replays (best of them)")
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
    if args.levers:
        levers(env.model, capture, env.n_substeps, tuple(env.config.robots), args.rounds)
    return 0


def _replay(model, capture, n_substeps: int) -> tuple[float, float, dict[str, float]]:
    """Bare physics of the captured controls: (wall [s], mean contacts, MuJoCo timers [us per physics step])."""
    import mujoco

    d = mujoco.MjData(model)
    mujoco.mj_setState(model, d, capture["opening"], mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(model, d)
    for t in d.timer:
        t.duration, t.number = 0.0, 0
    ncon = 0
    t0 = time.perf_counter()
    for ctrl, mpos, mquat in capture["controls"]:
        d.ctrl[:], d.mocap_pos[:], d.mocap_quat[:] = ctrl, mpos, mquat
        mujoco.mj_step(model, d, nstep=n_substeps)
        ncon += d.ncon
    wall = time.perf_counter() - t0
    steps = len(capture["controls"]) * n_substeps
    timers = {mujoco.mjtTimer(i).name.removeprefix("mjTIMER_"): d.timer[i].duration / steps * 1e6
              for i in range(len(d.timer))}
    return wall, ncon / len(capture["controls"]), timers


def levers(model, capture, n_substeps: int, robots: tuple[tuple[str, str], ...], rounds: int = 2) -> None:
    """The physics levers, each replayed from the same opening with the same controls (see the docstring)."""
    import mujoco
    import numpy as np

    from worlds import constants as world_consts

    body = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) or "" for g in range(model.ngeom)]
    robot = np.array([b.split("/")[0] in dict(robots) for b in body])
    g1 = np.array([b.split("/")[0] in {r for r, t in robots if t == "g1"} for b in body])
    arm_link = g1 & np.array([any(k in b for k in ("shoulder", "elbow", "arm_", "wrist", "gripper")) for b in body])
    of_type = {t: np.array([b.split("/")[0] in {r for r, rt in robots if rt == t} for b in body])
               for t in ("arm", "courier")}
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, world_consts.FLOOR_GEOM)
    ct, ca = model.geom_contype.copy(), model.geom_conaffinity.copy()

    def off(mask):
        def apply():
            model.geom_contype[mask] = 0
            model.geom_conaffinity[mask] = 0
        return apply

    def floor_props_only():
        # The floor gets a bit of its own that only free bodies (props) answer to: robots are never checked.
        bit = 8
        model.geom_contype[floor] = model.geom_conaffinity[floor] = bit
        free = {model.jnt_bodyid[j] for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}
        for g in range(model.ngeom):
            if model.geom_bodyid[g] in free:
                model.geom_conaffinity[g] |= bit

    lids = np.array([b.endswith("/" + world_consts.STEAMER_LID_SUFFIX) for b in body])
    variants = [("as shipped", None, 1), ("floor: props only", floor_props_only, 1),
                (f"steamer lids off ({int(lids.sum())} geoms)", off(lids), 1),
                (f"G1 arm links off ({int(arm_link.sum())} geoms)", off(arm_link), 1),
                (f"station arms off ({int(of_type['arm'].sum())})", off(of_type["arm"]), 1),
                (f"couriers off ({int(of_type['courier'].sum())})", off(of_type["courier"]), 1),
                (f"every robot off ({int(robot.sum())})", off(robot), 1),
                ("timestep 4 ms", None, 2)]
    best: dict[str, tuple[float, float, dict[str, float]]] = {}
    dt0 = model.opt.timestep
    for _ in range(rounds):  # interleaved: drift on a shared machine hits every row alike
        for name, apply, k in variants:
            model.geom_contype[:], model.geom_conaffinity[:] = ct, ca
            if apply is not None:
                apply()
            model.opt.timestep = dt0 * k
            r = _replay(model, capture, n_substeps // k)
            if name not in best or r[0] < best[name][0]:
                best[name] = r
    model.geom_contype[:], model.geom_conaffinity[:] = ct, ca
    model.opt.timestep = dt0
    base = best["as shipped"][0]
    print(f"  physics levers (bare replay of the same {len(capture['controls'])} control steps, best of {rounds}):")
    print(f"    {'lever':32s} {'wall s':>7s} {'speed-up':>8s} {'contacts':>8s} {'broad':>6s} {'narrow':>6s} "
          f"{'solver':>6s} {'us/step':>7s}")
    for name, _, k in variants:
        wall, ncon, t = best[name]
        print(f"    {name:32s} {wall:7.1f} {base / wall:7.2f}x {ncon:8.1f} {t['COL_BROAD']:6.0f} "
              f"{t['COL_NARROW']:6.0f} {t['CONSTRAINT']:6.0f} {t['STEP']:7.0f}")
    print("    (contacts: mean per control step; timers: MuJoCo's, us per physics step, of 4 ms in the last row)")


if __name__ == "__main__":
    raise SystemExit(main())
