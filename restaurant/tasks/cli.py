"""``restaurant tasks``: the task table; with ``--check``, every expert's success table over seeds."""

from __future__ import annotations

import argparse


def _print_table(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from restaurant.tasks.registry import task_table

    table = Table(title="service tasks")
    for col, kw in (("name", {}), ("robots", {}), ("arm mode", {}), ("instructions", {"justify": "right"}),
                    ("budget \\[s]", {"justify": "right"})):
        table.add_column(col, **kw)
    for row in task_table():
        table.add_row(row["name"], ", ".join(row["robot_types"]), row["arm_mode"] or "-",
                      str(row["instructions"]), f"{row['time_budget']:g}")
    Console().print(table)
    return 0


BAR = 0.95  # the experts' acceptance bar: success share over the checked seeds


def _check(args: argparse.Namespace) -> int:
    import collections
    import os
    import statistics

    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from restaurant.env import EnvConfig, RestaurantEnv
    from restaurant.episode import run_episode
    from restaurant.errors import RestaurantError
    from restaurant.experts.registry import EXPERTS
    from restaurant.tasks.registry import TASKS, load

    if args.seeds < 1:
        raise RestaurantError(f"--seeds must be >= 1, got {args.seeds}")
    from worlds.layout import LayoutError, layout_by_name

    try:
        layout = layout_by_name(args.layout)
    except LayoutError as err:
        raise RestaurantError(f"--layout: {err}") from None
    names = args.task or list(TASKS)
    for n in names:
        load(n)  # an unknown name fails here, with the valid names
    env = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=600.0, layout=layout))
    rows = []
    columns = [TextColumn("[bold]check[/] {task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        job = bar.add_task("", total=len(names) * args.seeds)
        for name in names:
            bar.update(job, description=name)
            if name not in EXPERTS:
                rows.append((name, None, [], collections.Counter()))
                bar.advance(job, args.seeds)
                continue
            results = []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                results.append(run_episode(env, name, seed, EXPERTS[name]))
                bar.advance(job)
            rows.append((name, sum(r.success for r in results), [r.sim_time for r in results if r.success],
                         collections.Counter(r.reason for r in results if not r.success)))
    table = Table(title=f"expert success over {args.seeds} seeds (bar {BAR:.0%}, layout {args.layout})")
    for col, kw in (("task", {}), ("success", {"justify": "right"}), ("rate", {"justify": "right"}),
                    ("median sim t \\[s]", {"justify": "right"}), ("failures", {})):
        table.add_column(col, **kw)
    below = 0
    for name, ok, times, fails in rows:
        if ok is None:
            table.add_row(name, "-", "[red]no expert[/]", "-", "")
            below += 1
            continue
        rate = ok / args.seeds
        below += rate < BAR
        colour = "green" if rate >= BAR else "red"
        med = f"{statistics.median(times):.1f}" if times else "-"
        table.add_row(name, f"{ok}/{args.seeds}", f"[{colour}]{rate:.0%}[/]", med,
                      ", ".join(f"{k}: {v}" for k, v in sorted(fails.items())))
    Console().print(table)
    env.close()
    return 1 if below else 0


def _tasks(args: argparse.Namespace) -> int:
    return _check(args) if args.check else _print_table(args)


def add_subcommand(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Adds ``tasks`` to the CLI's subparsers; the handler is set as ``func``."""
    p = subparsers.add_parser("tasks", help="list the service-task library; --check runs every expert")
    p.add_argument("--check", action="store_true", help="run each task's expert and print the success table "
                   "(exit 1 when a task is below the 95%% bar)")
    p.add_argument("--seeds", type=int, default=50, help="seeds per task for --check")
    p.add_argument("--first-seed", type=int, default=0, help="first seed for --check")
    p.add_argument("--task", action="append", help="check only this task (repeatable)")
    p.add_argument("--layout", default="default", help="floor plan for --check: a shipped layout's name "
                   "(worlds.layout.LAYOUTS: default, north_kitchen)")
    p.set_defaults(func=_tasks)
    return p
