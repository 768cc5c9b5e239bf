"""Wall time of a full-service trial per simulated minute, split into its parts.

    python benchmarks/trial.py [--scenario default] [--trial 0] [--g1-policy NAME] [--no-record]

Runs one trial of the scenario in this process (torch on one thread, as every trial worker),
with a Rerun recording unless ``--no-record``, and prints:

- wall time per part: physics (MuJoCo stepping plus the experts' IK and skill logic),
  rendering (G1 policy views), policy (TAO-DA inference), scheduler+bus (SimPy, the Zenoh
  session, the tick barrier), recording (Rerun), and the rest (setup: building the six
  restaurants, loading the checkpoint);
- the trial's simulated time and wall seconds per simulated minute, each part's share;
- the paper-scale projection: 101 trials at this trial's wall time on 1 and 2 workers
  against the 30-minute goal (one trial is a sample: trials differ in length).

The numbers are wall-clock measurements of this machine; nothing in a trial's result
depends on them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="default", help="shipped scenario name or a scenario file")
    ap.add_argument("--trial", type=int, default=0, help="trial index to run")
    ap.add_argument("--g1-policy", default=None, help="override every G1's policy (e.g. expert)")
    ap.add_argument("--no-record", action="store_true", help="no Rerun recording")
    args = ap.parse_args(argv)

    import torch

    from restaurant.run import with_policies
    from restaurant.scenario import SCENARIOS, load_scenario, scenario_path
    from restaurant.trial import Timers, run_trial

    torch.set_num_threads(1)
    source = str(scenario_path(args.scenario)) if args.scenario in SCENARIOS else args.scenario
    sc = load_scenario(source)
    if args.g1_policy:  # as `restaurant run --policy g1=...`: a path from the working directory
        sc = with_policies(sc, {"g1": args.g1_policy})
    timers = Timers()
    with tempfile.TemporaryDirectory() as tmp:
        rrd = None if args.no_record else str(Path(tmp) / "trial.rrd")
        t0 = time.perf_counter()
        result = run_trial(sc, args.trial, rrd=rrd, timers=timers)
        wall = time.perf_counter() - t0
        size = Path(rrd).stat().st_size if rrd else 0
    sim_min = result.makespan_s / 60.0
    parts = dict(timers.totals)
    physics = parts.get("physics", 0.0) - parts.get("render", 0.0) - parts.get("policy", 0.0)
    split = {"physics": physics, "rendering": parts.get("render", 0.0), "policy": parts.get("policy", 0.0),
             "scheduler+bus": parts.get("scheduler+bus", 0.0), "recording": parts.get("recording", 0.0)}
    split["other (setup)"] = wall - sum(split.values())
    g1 = {r.policy for r in sc.robots if r.type == "g1"}
    print(f"scenario {sc.name}, trial {args.trial}, G1 policy {', '.join(sorted(g1))}, "
          f"recording {'off' if args.no_record else f'on ({size / 1e6:.1f} MB)'}")
    print(f"trial: {'success' if result.success else 'failed at ' + (result.failure_stage or '?')}; "
          f"{len(result.tasks)} robot tasks, {sum(t.success for t in result.tasks)} succeeded; "
          f"simulated {result.makespan_s:.1f} s")
    print(f"wall {wall:.1f} s = {wall / max(sim_min, 1e-9):.1f} s per simulated minute "
          f"(real-time factor {result.makespan_s / wall:.1f}x)")
    print(f"{'part':<16}{'wall [s]':>10}{'share':>8}{'s / sim min':>13}")
    for k, v in split.items():
        print(f"{k:<16}{v:>10.2f}{100 * v / wall:>7.1f}%{v / max(sim_min, 1e-9):>13.2f}")
    for workers in (1, 2):
        proj = 101 * wall / workers / 60.0
        print(f"101 trials on {workers} worker{'s' if workers > 1 else ''}: ~{proj:.0f} min "
              f"({proj / 30.0:.2f}x the 30-minute goal)")


if __name__ == "__main__":
    main()
