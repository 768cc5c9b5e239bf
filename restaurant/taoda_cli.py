"""``taoda`` command line: TAO-DA's train / eval (from taoda_policy) plus the simulator-side
``demos`` recorder. It lives in ``restaurant`` so that ``taoda_policy`` imports nothing of
the simulator."""

from __future__ import annotations

import argparse
import os
import sys

from restaurant.errors import RestaurantError


def _demos(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console
    from rich.table import Table

    from restaurant.demos import g1_tasks, record

    tasks = g1_tasks() if args.task == "all" else [t.strip() for t in args.task.split(",") if t.strip()]
    summary = record(tasks, args.episodes, args.seed, args.out, show_progress=not args.no_progress)
    table = Table(title=f"demonstrations in {args.out}")
    for col in ("task", "kept", "expert failed", "frames"):
        table.add_column(col, justify="right" if col != "task" else "left")
    for t in tasks:
        s = summary.get(t, {"kept": 0, "failed": 0, "frames": 0})
        table.add_row(t, str(s["kept"]), str(s["failed"]), str(s["frames"]))
    console = Console()
    console.print(table)
    console.print(f"recording throughput: {summary['frames_per_s']:.1f} frames/s (3 views each)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from taoda_policy.cli import add_subcommands

    p = argparse.ArgumentParser(prog="taoda", description="TAO-DA: demonstrations, training, evaluation")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demos", help="record scripted-expert demonstrations of G1 tasks (resumable)")
    d.add_argument("--task", default="all", help="task name, comma-separated names, or 'all' (every G1 task with an expert)")
    d.add_argument("--episodes", type=int, default=20, help="attempts per task")
    d.add_argument("--seed", type=int, default=0, help="run seed (episode seeds derive from it)")
    d.add_argument("--out", required=True, help="dataset directory; rerun the same command to resume")
    d.add_argument("--no-progress", action="store_true")
    d.set_defaults(func=_demos)
    add_subcommands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from taoda_policy.errors import PolicyError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (RestaurantError, PolicyError) as err:
        print(f"taoda: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
