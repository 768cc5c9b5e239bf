"""Memory soak: many trials in one worker process, resident memory sampled after each.

    python benchmarks/soak.py [--scenario smoke] [--trials 200] [--g1-policy expert] [--out soak.json]

Runs trials 0..N-1 of the scenario one after the other in this process (torch on one thread,
as every trial worker; no recording), and after each trial reads the process's resident set
size (``/proc/self/status`` VmRSS) and its peak (VmHWM). Prints the RSS after the first
trial, after the last, and the growth over the last ``--window`` trials (default 150) as a
share of the RSS at the window's start: the goal is at most 5%. With ``--out`` the per-trial
samples are written as JSON, with ``--plot`` as a PNG of RSS against the trial.

The figures are this machine's; trial results do not depend on them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def rss_mb() -> tuple[float, float]:
    """(resident, peak resident) of this process [MB] from /proc/self/status."""
    vals = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            vals[key] = int(rest.split()[0]) / 1024.0  # kB -> MB
    return vals["VmRSS"], vals["VmHWM"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="smoke", help="shipped scenario name or a scenario file")
    ap.add_argument("--trials", type=int, default=200, help="trials to run in this process")
    ap.add_argument("--window", type=int, default=150, help="growth is measured over the last this many trials")
    ap.add_argument("--g1-policy", default=None, help="override every G1's policy (e.g. expert)")
    ap.add_argument("--out", default=None, help="write the per-trial samples here (JSON)")
    ap.add_argument("--plot", default=None, help="write RSS per trial here (PNG)")
    args = ap.parse_args(argv)
    if args.trials < 2 or not 1 <= args.window < args.trials:
        ap.error("need --trials >= 2 and 1 <= --window < --trials")

    import torch
    from rich.progress import Progress

    from restaurant.run import with_policies
    from restaurant.scenario import SCENARIOS, load_scenario, scenario_path
    from restaurant.trial import run_trial

    torch.set_num_threads(1)
    source = str(scenario_path(args.scenario)) if args.scenario in SCENARIOS else args.scenario
    sc = load_scenario(source)
    if args.g1_policy:  # as `restaurant run --policy g1=...`: a path from the working directory
        sc = with_policies(sc, {"g1": args.g1_policy})
    samples = []
    t0 = time.perf_counter()
    with Progress(transient=True) as bar:
        task = bar.add_task("soak", total=args.trials)
        for i in range(args.trials):
            result = run_trial(sc, i)
            rss, peak = rss_mb()
            samples.append({"trial": i, "rss_mb": round(rss, 2), "peak_mb": round(peak, 2), "success": result.success,
                            "wall_s": round(time.perf_counter() - t0, 2)})
            bar.update(task, advance=1, description=f"soak: trial {i}, RSS {rss:.0f} MB")
            if args.out:  # after every trial: a run cut short still shows its samples
                Path(args.out).write_text(json.dumps({"scenario": sc.name, "samples": samples}, indent=1))
    first, last = samples[0]["rss_mb"], samples[-1]["rss_mb"]
    start = samples[-args.window - 1]["rss_mb"]
    growth = (last - start) / start
    per_trial = (last - start) / args.window
    print(f"scenario {sc.name}, {args.trials} trials in one process, {samples[-1]['wall_s']:.0f} s wall")
    print(f"RSS after trial 0: {first:.1f} MB; after trial {args.trials - 1}: {last:.1f} MB; "
          f"peak {samples[-1]['peak_mb']:.1f} MB")
    print(f"growth over the last {args.window} trials: {last - start:+.1f} MB = {100 * growth:+.2f}% "
          f"({per_trial:+.3f} MB a trial); goal at most +5%: {'met' if growth <= 0.05 else 'MISSED'}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot([s["trial"] for s in samples], [s["rss_mb"] for s in samples], lw=1.2)
        ax.axvspan(args.trials - args.window - 1, args.trials - 1, color="0.9", label=f"last {args.window} trials")
        ax.set_xlabel("trial")
        ax.set_ylabel("resident memory [MB]")
        ax.set_title(f"{sc.name}: {args.trials} trials in one worker ({100 * growth:+.2f}% over the window)")
        ax.legend(loc="lower right")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
