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

    from restaurant.demos import g1_tasks, record, record_relabelled, record_takeovers

    tasks = g1_tasks() if args.task == "all" else [t.strip() for t in args.task.split(",") if t.strip()]
    try:
        shard = tuple(int(v) for v in args.shard.split("/"))
        if len(shard) != 2:
            raise ValueError
    except ValueError:
        raise RestaurantError(f"--shard must be I/N (e.g. 0/2), got {args.shard!r}") from None
    if args.relabel is not None and args.takeover is not None:
        raise RestaurantError("--relabel and --takeover are two ways of recording a policy's rollouts: give one")
    if (args.relabel or args.takeover) and (args.dart_std or args.init_noise):
        raise RestaurantError("--relabel / --takeover record the policy's own rollouts: they take no --dart-std or "
                              "--init-noise")
    if args.takeover is not None:
        summary = record_takeovers(tasks, args.episodes, args.seed, args.out, args.takeover,
                                   show_progress=not args.no_progress, shard=shard)
    elif args.relabel is not None:
        summary = record_relabelled(tasks, args.episodes, args.seed, args.out, args.relabel,
                                    show_progress=not args.no_progress, shard=shard, follow_m=args.relabel_follow)
    else:
        summary = record(tasks, args.episodes, args.seed, args.out, show_progress=not args.no_progress, shard=shard,
                         dart_std=args.dart_std, init_noise=args.init_noise)
    table = Table(title=f"demonstrations in {args.out}")
    mine = args.relabel is not None or args.takeover is not None
    for col in ("task", "kept", "not kept" if mine else "expert failed", "frames"):
        table.add_column(col, justify="right" if col != "task" else "left")
    for t in tasks:
        s = summary.get(t, {"kept": 0, "failed": 0, "frames": 0})
        table.add_row(t, str(s["kept"]), str(s["failed"]), str(s["frames"]))
    console = Console()
    console.print(table)
    console.print(f"recording throughput: {summary['frames_per_s']:.1f} control steps/s")
    return 0


PRE_FIELD_FLOW_STEPS = 10  # flow steps of a closed-loop row written before rows recorded them


def _closed_loop(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import dataclasses
    import json
    from pathlib import Path

    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from restaurant.closed_loop import CONDITIONS, Cell, PolicyRunConfig, run_cells
    from restaurant.demos import g1_tasks
    from taoda_policy.checkpoint import load_checkpoint
    from taoda_policy.constants import TRANSFER_TASKS

    checkpoints = [c for c in args.checkpoint.split(",") if c]
    tasks = g1_tasks() if args.tasks == "all" else [t for t in args.tasks.split(",") if t]
    conditions = [c for c in args.conditions.split(",") if c]
    bad = [c for c in conditions if c not in CONDITIONS]
    if bad:
        raise RestaurantError(f"--conditions: unknown {bad}; expected some of {list(CONDITIONS)}")
    valid = g1_tasks() + list(TRANSFER_TASKS)  # 'all' is the recipe's tasks; the one-arm modes by name
    unknown = [t for t in tasks if t not in valid]
    if unknown:
        raise RestaurantError(f"--tasks: no G1 expert (initial state) for {unknown}; G1 tasks: {valid}")
    if args.workers < 1:
        raise RestaurantError(f"--workers must be >= 1, got {args.workers}")
    if args.flow_steps is not None and args.flow_steps < 1:
        raise RestaurantError(f"--flow-steps must be >= 1, got {args.flow_steps}")
    if not 0.0 <= args.gripper_close_below < 1.0:
        raise RestaurantError(f"--gripper-close-below must be in [0, 1) (0: off), got {args.gripper_close_below}")
    if not args.close_hold >= 0:
        raise RestaurantError(f"--close-hold must be >= 0 [s] (0: off), got {args.close_hold}")
    if args.samples < 1:
        raise RestaurantError(f"--samples must be >= 1 (1: one chunk sampled, no consensus), got {args.samples}")
    consensus = args.consensus if args.samples > 1 else "mean"  # one sample has no consensus to choose
    configs = {c: load_checkpoint(c)[1] for c in checkpoints}  # a bad checkpoint fails before any episode
    for c, cfg in configs.items():
        overlap = cfg.model.horizon - (args.exec_steps or cfg.model.exec_steps)
        if not 0 <= args.blend_steps <= overlap:
            raise RestaurantError(f"--blend-steps must be in [0, {overlap}] (the rows a chunk shares with the next "
                                  f"for {c}), got {args.blend_steps}")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    cells = [Cell(c, t, PolicyRunConfig(exec_steps=args.exec_steps or configs[c].model.exec_steps,
                                        latency_s=args.latency, condition=cond, tau_done=args.tau_done,
                                        privileged=configs[c].model.gt_context_dim > 0, close_hold_s=args.close_hold))
             for c in checkpoints for t in tasks for cond in conditions]
    rows: dict[int, dict] = {}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def key(row: dict) -> tuple:
        return (row["checkpoint"], row["task"], row["condition"], row["tau_done"], row.get("latency_s", 0.0),
                row.get("noise_scale", 1.0), row.get("noise", "fresh"), row.get("exec_steps"),
                row.get("progress_cap", False), row.get("blend_steps", 0),
                # Rows written before the field existed ran their checkpoint's own steps, 10 for every config
                # but the tiny test ones (the shipped checkpoint runs 4 since).
                row.get("flow_steps", PRE_FIELD_FLOW_STEPS), row.get("gripper_close_below", 0.0),
                row.get("samples", 1), row.get("consensus", "mean") if row.get("samples", 1) > 1 else "mean",
                row.get("close_hold_s", 0.0), tuple(o["seed"] for o in row.get("episodes_detail", [])))

    done: dict[tuple, dict] = {}
    if args.resume and (out / "closed_loop.json").is_file():  # cells measured before are kept, not rerun
        done = {key(r): r for r in json.loads((out / "closed_loop.json").read_text())}
    todo = []
    for i, c in enumerate(cells):
        k = (c.checkpoint, c.task, c.run.condition, args.tau_done, args.latency, args.noise_scale, args.noise,
             c.run.exec_steps, not args.no_progress_cap, args.blend_steps,
             args.flow_steps or configs[c.checkpoint].model.flow_steps, args.gripper_close_below, args.samples,
             consensus, args.close_hold, tuple(seeds))
        if k in done:
            rows[i] = done[k]
        else:
            todo.append(i)

    def on_cell(i: int, r) -> None:  # after every cell: a long run that is stopped keeps what it measured
        c = cells[i]
        cfg = configs[c.checkpoint]
        rows[i] = {"checkpoint": c.checkpoint, "config": cfg.name, "privileged": c.run.privileged,
                   "tau_done": args.tau_done, "latency_s": args.latency, "noise_scale": args.noise_scale,
                   "noise": args.noise, "progress_cap": not args.no_progress_cap, "blend_steps": args.blend_steps,
                   "flow_steps": args.flow_steps or cfg.model.flow_steps,
                   "gripper_close_below": args.gripper_close_below, "samples": args.samples,
                   "consensus": consensus, "close_hold_s": args.close_hold,
                   "exec_steps": c.run.exec_steps, "variant": cfg.model.variant,
                   "task": c.task, "condition": c.run.condition, "successes": r.successes, "episodes": r.episodes,
                   "rate": r.rate, "route_accuracy": r.route_accuracy, "reasons": r.reasons,
                   "episodes_detail": [dataclasses.asdict(o) for o in r.outcomes]}
        _write_json(out / "closed_loop.json", [rows[k] for k in sorted(rows)])

    with Progress(transient=True) as bar:
        job = bar.add_task("closed loop", total=len(todo) * len(seeds))
        run_cells([cells[i] for i in todo], seeds, workers=args.workers, threads=args.threads,
                  policy_seed=args.first_seed, on_cell=lambda j, r: on_cell(todo[j], r),
                  policy_kw={"noise_scale": args.noise_scale, "noise": args.noise,
                             "progress_cap": not args.no_progress_cap, "blend_steps": args.blend_steps,
                             "flow_steps": args.flow_steps, "gripper_close_below": args.gripper_close_below,
                             "samples": args.samples, "consensus": args.consensus},
                  on_episode=lambda: bar.advance(job))
    table = Table(title=f"closed loop, {len(seeds)} seeds per cell")
    for col in ("config", "task", "condition", "success", "route acc.", "outcomes"):
        table.add_column(col)
    for i in sorted(rows):
        r = rows[i]
        table.add_row(r["config"], r["task"], r["condition"], f"{r['successes']}/{r['episodes']}",
                      f"{r['route_accuracy']:.2f}", ", ".join(f"{k} {v}" for k, v in sorted(r["reasons"].items())))
    Console().print(table)
    return 0


def _write_json(path, obj) -> None:
    """``obj`` as JSON at ``path``, whole or not at all (a temp file, then renamed)."""
    import json

    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True))
    tmp.replace(path)


def _replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from restaurant.replay import replay_demos

    tasks = None if args.tasks == "all" else [t for t in args.tasks.split(",") if t]
    results = replay_demos(args.data, tasks, args.episodes, args.space, args.exec_steps,
                           show_progress=not args.no_progress)
    rows = [results[t].as_dict() for t in sorted(results)]
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        doc = {"data": str(args.data), "space": args.space, "exec_steps": args.exec_steps, "tasks": rows}
        _write_json(out / "replay.json", doc)
    table = Table(title=f"replayed labels ({args.space}, {args.exec_steps} steps per chunk), closed loop")
    for col in ("task", "success", "failures"):
        table.add_column(col)
    for r in rows:
        table.add_row(r["task"], f"{r['successes']}/{r['episodes']}",
                      ", ".join(f"{k} {v}" for k, v in r["reasons"].items()))
    total = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
    table.add_row("all", f"{total[0]}/{total[1]}", "")
    Console().print(table)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from taoda_policy.cli import add_subcommands

    from restaurant.cli import OneLineParser

    p = OneLineParser(prog="taoda", description="TAO-DA: demonstrations, training, evaluation")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demos", help="record scripted-expert demonstrations of G1 tasks (resumable)")
    d.add_argument("--task", default="all", help="task name, comma-separated names, or 'all' (every G1 task with an expert)")
    d.add_argument("--episodes", type=int, default=20, help="attempts per task")
    d.add_argument("--seed", type=int, default=0, help="run seed (episode seeds derive from it)")
    d.add_argument("--out", required=True, help="dataset directory; rerun the same command to resume")
    d.add_argument("--shard", default="0/1", help="I/N: record every N-th attempt from the I-th (parallel "
                   "processes, each into its own --out; training reads several datasets)")
    d.add_argument("--dart-std", type=float, default=0.0,
                   help="DART: std [rad] of the smooth noise on the executed arm targets (labels stay the expert's)")
    d.add_argument("--init-noise", type=float, default=0.0,
                   help="start every episode with both arms' joints moved by up to this much [rad] (the closed "
                        "loop's random_init start is 0.15)")
    d.add_argument("--relabel", default=None, metavar="CHECKPOINT",
                   help="DAgger: record this TAO-DA checkpoint's own closed-loop rollouts, each step labelled with "
                        "the expert's action, kept while the props are where the expert's episode has them")
    d.add_argument("--relabel-follow", type=float, default=0.04, metavar="M",
                   help="with --relabel: a prop the policy pushed before its grasp, up to this far [m], is followed "
                        "by its hand's labels (0: the labels end at the push)")
    d.add_argument("--takeover", default=None, metavar="CHECKPOINT",
                   help="recovery demonstrations: this TAO-DA checkpoint drives each attempt until a drawn step near "
                        "its grasp, then the expert replans the rest from the state reached; what the expert did is kept")
    d.add_argument("--no-progress", action="store_true")
    d.set_defaults(func=_demos)
    rp = sub.add_parser("replay", help="run recorded demonstrations' own action labels through the closed-loop "
                        "harness: the ceiling a perfect imitation of them reaches")
    rp.add_argument("--data", required=True, help="a dataset directory recorded by `taoda demos`")
    rp.add_argument("--tasks", default="all", help="comma-separated G1 tasks, or 'all' (those the data holds)")
    rp.add_argument("--episodes", type=int, default=20, help="plain demonstrations per task (0: all)")
    rp.add_argument("--space", choices=("tcp", "joint"), default="tcp",
                    help="which labels: the TCP poses (task space, through the G1's IK) or the joint targets")
    rp.add_argument("--exec-steps", type=int, default=8, help="chunk steps executed per call (the policies' 8)")
    rp.add_argument("--out", default=None, help="write replay.json here")
    rp.add_argument("--no-progress", action="store_true")
    rp.set_defaults(func=_replay)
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
    ev.add_argument("--threads", type=int, default=1, help="torch threads (per worker)")
    ev.add_argument("--workers", type=int, default=1, help="closed loop: episodes in this many processes")
    ev.add_argument("--noise-scale", type=float, default=1.0,
                    help="closed loop: scale of the flow's initial noise (0 = deterministic chunks)")
    ev.add_argument("--noise", choices=("fresh", "episode"), default="fresh",
                    help="closed loop: the flow's initial noise drawn anew for every chunk, or once per episode "
                         "(every chunk of an episode starts from the same draw)")
    ev.add_argument("--no-progress-cap", action="store_true",
                    help="closed loop: publish the progress head's raw estimate (no cap on its rise per step)")
    ev.add_argument("--blend-steps", type=int, default=0,
                    help="closed loop: crossfade this many first steps of each chunk from the previous chunk's "
                         "rows for the same steps (temporal ensembling; 0 = none)")
    ev.add_argument("--flow-steps", type=int, default=None,
                    help="closed loop: Euler steps of the flow per chunk (default: the checkpoint's)")
    ev.add_argument("--gripper-close-below", type=float, default=0.0,
                    help="closed loop: a gripper command below this becomes 0, fully closed (0 = off)")
    ev.add_argument("--close-hold", type=float, default=0.0, metavar="S",
                    help="closed loop: a grasp reflex: from a gripper's close onset (its command below 0.5) the arm "
                         "holds its joint targets S seconds while the jaw closes (0 = off)")
    ev.add_argument("--samples", type=int, default=1,
                    help="closed loop: chunks sampled per inference, the executed one their consensus (1 = off)")
    ev.add_argument("--consensus", choices=("mean", "medoid", "coherent"), default="mean",
                    help="closed loop, with --samples > 1: the rows' mean, the sample nearest the others, or the "
                         "one nearest the previous chunk's plan for the same steps")
    ev.add_argument("--resume", action="store_true", help="closed loop: keep the cells already in OUT/closed_loop.json")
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
