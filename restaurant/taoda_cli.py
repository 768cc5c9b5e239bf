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
    try:
        shard = tuple(int(v) for v in args.shard.split("/"))
        if len(shard) != 2:
            raise ValueError
    except ValueError:
        raise RestaurantError(f"--shard must be I/N (e.g. 0/2), got {args.shard!r}") from None
    summary = record(tasks, args.episodes, args.seed, args.out, show_progress=not args.no_progress, shard=shard)
    table = Table(title=f"demonstrations in {args.out}")
    for col in ("task", "kept", "expert failed", "frames"):
        table.add_column(col, justify="right" if col != "task" else "left")
    for t in tasks:
        s = summary.get(t, {"kept": 0, "failed": 0, "frames": 0})
        table.add_row(t, str(s["kept"]), str(s["failed"]), str(s["frames"]))
    console = Console()
    console.print(table)
    console.print(f"recording throughput: {summary['frames_per_s']:.1f} control steps/s")
    return 0


def _closed_loop(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import json
    from pathlib import Path

    import torch
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from restaurant.closed_loop import CONDITIONS, PolicyRunConfig, evaluate_task
    from restaurant.demos import g1_env_config, g1_tasks
    from restaurant.env import RestaurantEnv
    from taoda_policy.policy import TaoDaPolicy

    torch.set_num_threads(args.threads)
    checkpoints = [c for c in args.checkpoint.split(",") if c]
    tasks = g1_tasks() if args.tasks == "all" else [t for t in args.tasks.split(",") if t]
    conditions = [c for c in args.conditions.split(",") if c]
    bad = [c for c in conditions if c not in CONDITIONS]
    if bad:
        raise RestaurantError(f"--conditions: unknown {bad}; expected some of {list(CONDITIONS)}")
    unknown = [t for t in tasks if t not in g1_tasks()]
    if unknown:
        raise RestaurantError(f"--tasks: no G1 expert (initial state) for {unknown}; G1 tasks: {g1_tasks()}")
    env = RestaurantEnv(g1_env_config())
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    rows = []
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def save() -> None:  # after every cell: a long run that is stopped keeps what it measured
        tmp = out / "closed_loop.json.tmp"
        tmp.write_text(json.dumps(rows, indent=1, sort_keys=True))
        tmp.replace(out / "closed_loop.json")

    with Progress(transient=True) as bar:
        job = bar.add_task("closed loop", total=len(checkpoints) * len(tasks) * len(conditions))
        for ckpt in checkpoints:
            policy = TaoDaPolicy.from_checkpoint(ckpt, seed=args.first_seed)
            for task in tasks:
                for cond in conditions:
                    privileged = policy.model.cfg.gt_context_dim > 0  # a ceiling-study model reads ground truth
                    r = evaluate_task(env, policy, task, seeds,
                                      PolicyRunConfig(exec_steps=args.exec_steps or policy.model.cfg.exec_steps,
                                                      latency_s=args.latency, condition=cond, tau_done=args.tau_done,
                                                      privileged=privileged))
                    rows.append({"checkpoint": ckpt, "config": policy.config.name, "privileged": privileged,
                                 "tau_done": args.tau_done, "variant": policy.model.cfg.variant, "task": task,
                                 "condition": cond, "successes": r.successes, "episodes": r.episodes,
                                 "rate": r.rate, "route_accuracy": r.route_accuracy, "reasons": r.reasons})
                    save()
                    bar.advance(job)
    table = Table(title=f"closed loop, {len(seeds)} seeds per cell")
    for col in ("variant", "task", "condition", "success", "route acc."):
        table.add_column(col)
    for r in rows:
        table.add_row(r["variant"], r["task"], r["condition"], f"{r['successes']}/{r['episodes']}",
                      f"{r['route_accuracy']:.2f}")
    Console().print(table)
    env.close()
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
    d.add_argument("--shard", default="0/1", help="I/N: record every N-th attempt from the I-th (parallel "
                   "processes, each into its own --out; training reads several datasets)")
    d.add_argument("--no-progress", action="store_true")
    d.set_defaults(func=_demos)
    add_subcommands(sub)
    # `taoda eval --closed-loop`: the same subcommand runs the policy in the simulator instead.
    ev = sub.choices["eval"]
    for action in ev._actions:
        if action.dest == "data":
            action.required = False
    ev.add_argument("--closed-loop", action="store_true", help="run the checkpoint(s) in the restaurant instead "
                    "(comma-separated checkpoints compare variants)")
    ev.add_argument("--tasks", default="all", help="closed loop: G1 tasks (comma-separated) or 'all'")
    ev.add_argument("--conditions", default="nominal", help="closed loop: nominal,random_init,inactive_disturbance")
    ev.add_argument("--seeds", type=int, default=20, help="closed loop: seeds per task and condition")
    ev.add_argument("--first-seed", type=int, default=1000, help="closed loop: first seed (demos used others)")
    ev.add_argument("--latency", type=float, default=0.0, help="closed loop: modelled inference latency [s]")
    ev.add_argument("--tau-done", type=float, default=0.9,
                    help="closed loop: the policy's episode ends when its progress estimate reaches this")
    ev.add_argument("--exec-steps", type=int, default=None,
                    help="closed loop: chunk steps executed per inference (default: the checkpoint's exec_steps)")
    ev.add_argument("--threads", type=int, default=1, help="torch threads")
    offline = ev.get_default("func")

    def dispatch(args: argparse.Namespace) -> int:
        if args.closed_loop:
            return _closed_loop(args)
        if not args.data:
            raise RestaurantError("eval: --data is required (or pass --closed-loop)")
        return offline(args)

    ev.set_defaults(func=dispatch)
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
