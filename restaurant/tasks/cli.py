"""``restaurant tasks``: prints the task table (the lead wires ``add_subcommand`` into restaurant/cli.py)."""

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


def add_subcommand(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Adds ``tasks`` to the CLI's subparsers; the handler is set as ``func``."""
    p = subparsers.add_parser("tasks", help="list the service-task library")
    p.set_defaults(func=_print_table)
    return p
