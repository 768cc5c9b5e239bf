"""``restaurant`` command line.

- ``restaurant run [SCENARIO]``: full-service trials -> report JSON, plots, optional ``.rrd``;
- ``restaurant demo``: build the default scenario, step it, write an overview picture;
- ``restaurant validate FILE``: check a scenario file, run nothing;
- ``restaurant inspect FILE.rrd``: summarise a recording (entities, sim-time range, events, layout);
- ``restaurant view FILE.rrd``: open it in the Rerun viewer, on the layout the file holds;
- ``restaurant report REPORT.json``: print a trial report's summary table, optionally plot it.

Every error the package raises on purpose prints ``restaurant: error: <one line>`` and exits 2;
every argument and output path is checked before the first trial, so a bad one runs nothing and
writes nothing. ``run`` exits 3 when the report holds lost trials (a worker process died or
stopped answering on every attempt; ``--resume`` runs them again). Ctrl-C (or SIGTERM) prints ``restaurant: interrupted; resume with --resume`` and
exits 130: the report holds every trial finished so far.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from restaurant.errors import RestaurantError


def _demo(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import numpy as np
    from PIL import Image
    from rich.console import Console
    from rich.progress import Progress

    from restaurant.env import EnvConfig, RestaurantEnv

    console = Console(stderr=True)
    if args.seconds <= 0:
        raise RestaurantError(f"--seconds must be > 0, got {args.seconds}")
    from worlds import constants as world_consts
    from worlds.layout import LayoutError, layout_by_name

    try:
        layout = layout_by_name(args.layout)
    except LayoutError as err:
        raise RestaurantError(f"--layout: {err}") from None
    camera = {"overview": world_consts.OVERVIEW_CAMERA, "top": world_consts.TOPDOWN_CAMERA}[args.camera]
    env = RestaurantEnv(EnvConfig(episode_seconds=args.seconds + 1.0, cameras=False,
                                  render_width=args.width, render_height=args.height, layout=layout))
    env.reset(seed=args.seed)
    steps = int(round(args.seconds / env.config.control_dt))
    hold = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    for a in env.agents:
        if env._types[a] == "g1":
            hold[a] = env.robots[a].hold_action(env.data)
        elif env._types[a] == "arm":
            obs = env.robots[a].observe(env.data)
            hold[a] = np.r_[obs["qpos"], 1.0].astype(np.float32)
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task(f"stepping {args.seconds:g} s of service (seed {args.seed})", total=steps)
        for _ in range(steps):
            *_, infos = env.step(hold)
            bar.advance(task)
            if env.failure:
                raise RestaurantError(f"episode ended early: {env.failure}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.png")
    Image.fromarray(env.render(camera)).save(tmp)
    tmp.replace(out)  # atomic: never a half-written picture
    env.close()
    console.print(f"[green]wrote[/] {out}  ({len(env.possible_agents)} robots: {', '.join(env.possible_agents)}; "
                  f"sim time {env.data.time:.1f} s)")
    return 0


def _run(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from restaurant.report import Report
    from restaurant.run import check_output_path, check_run_args, run_trials, with_policies
    from restaurant.scenario import SCENARIOS, load_scenario, scenario_path

    source = str(scenario_path(args.scenario)) if args.scenario in SCENARIOS else args.scenario
    policies = {}
    for item in args.policy:
        rtype, sep, name = item.partition("=")
        if not sep or not rtype or not name:
            raise RestaurantError(f"--policy: expected TYPE=NAME (e.g. g1=expert), got {item!r}")
        policies[rtype] = name
    sc = with_policies(load_scenario(source), policies)  # validate first: a bad file runs nothing, writes nothing
    n = sc.trials if args.trials is None else args.trials
    seed = sc.seed if args.seed is None else args.seed
    check_run_args(trials=n, workers=args.workers, seed=seed, worker_timeout_s=args.worker_timeout,
                   trial_timeout_s=args.trial_timeout, max_attempts=args.attempts)
    if args.resume and args.force:
        raise RestaurantError("--resume and --force: pass one (continue the report, or start over)")
    if args.ray is not None and args.workers != 1:
        raise RestaurantError("--ray and --workers: Ray places the trials itself; pass one")
    tag = "".join(f"_{k}-{Path(v).name}" for k, v in sorted(policies.items()))
    out = Path(args.out) if args.out else Path("out") / f"{sc.name}_seed{seed}{tag}"
    check_output_path("--out", out, folder=True)
    report_path = out / "report.json"
    check_output_path("--out", report_path, folder=False)
    if report_path.exists() and not args.resume and not args.force:
        raise RestaurantError(f"{report_path} exists: pass --resume to continue it or --force to start over")
    for name in ("task_success.png", "gantt.png"):
        check_output_path("--out", out / name, folder=False)
    console = Console(stderr=True)
    use_ray = args.ray is not None
    if args.rrd is None and sc.record:  # the scenario asks for recordings
        args.rrd = str(out / "trial.rrd")
    if args.rrd is not None:  # the recordings (FILE-<trial>.rrd with several trials) lie beside it
        check_output_path("--rrd", args.rrd, folder=False)
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[ok]}"), TimeElapsedColumn(), console=console,
                  disable=args.no_progress, transient=True) as bar:
        job = bar.add_task(f"{sc.name} trials", total=n, ok="")

        def on_trial(trial, rep: Report) -> None:
            bar.update(job, completed=rep.n, ok=f"{rep.successes}/{rep.n} succeeded")

        if args.resume and report_path.exists():
            bar.update(job, completed=Report.load(report_path).n)
        def on_notice(line: str) -> None:
            console.print(f"restaurant: {line}", markup=False, highlight=False, soft_wrap=True)

        rep = run_trials(source, trials=n, seed=seed, report_path=report_path, workers=args.workers,
                         use_ray=use_ray, ray_address=args.ray or None, resume=args.resume, rrd=args.rrd,
                         policies=policies, on_trial=on_trial, worker_timeout_s=args.worker_timeout,
                         trial_timeout_s=args.trial_timeout, max_attempts=args.attempts, on_notice=on_notice)
    rep.plot_task_success(out / "task_success.png")
    rep.plot_gantt(out / "gantt.png")
    Console().print(rep.summary_table())
    console.print(f"[green]wrote[/] {report_path}, {out / 'task_success.png'}, {out / 'gantt.png'}"
                  + (f", recordings at {args.rrd}" if args.rrd else ""))
    lost = rep.lost_indices()
    if lost:  # recorded with their reason; the exit status tells a script the run is not complete
        console.print(f"restaurant: {len(lost)} trial(s) lost ({', '.join(map(str, lost))}); --resume runs them again",
                      markup=False, highlight=False, soft_wrap=True)
        return 3
    return 0


def _validate(args: argparse.Namespace) -> int:
    from restaurant.scenario import load_scenario

    sc = load_scenario(args.file)
    print(f"ok: {sc.name} ({len(sc.robots)} robots, {len(sc.service.menu)} menu items, "
          f"{len(sc.task_types())} task types)")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from restaurant.inspect_rrd import format_summary, summarize

    print(format_summary(summarize(args.file), max_events=args.events))
    return 0


def viewer_command(path: str, web: bool = False) -> list[str]:
    """The Rerun viewer command that opens a recording (the ``rerun`` of this environment)."""
    import shutil
    from pathlib import Path

    from restaurant.inspect_rrd import InspectError

    p = Path(path)
    if not p.is_file():
        raise InspectError(f"no recording at {path!r}")
    with p.open("rb") as f:
        if f.read(4) != b"RRF2":
            raise InspectError(f"{path!r} is not a Rerun recording (.rrd)")
    exe = Path(sys.executable).with_name("rerun")
    cmd = [str(exe)] if exe.is_file() else [shutil.which("rerun") or "rerun"]
    return cmd + (["--web-viewer"] if web else []) + [str(p)]


def _view(args: argparse.Namespace) -> int:
    cmd = viewer_command(args.file, web=args.web)
    if args.print_command:
        print(" ".join(cmd))
        return 0
    os.execv(cmd[0], cmd)  # the viewer replaces this process (its window, its exit code)
    return 0


def _report(args: argparse.Namespace) -> int:
    from rich.console import Console

    from restaurant.report import Report

    from restaurant.run import check_output_path

    rep = Report.load(args.file)
    d = Path(args.plots) if args.plots else None
    # Everything is checked before anything is written: never a half-written set of plots.
    if args.trial is not None:
        if d is None:
            raise RestaurantError("--trial: needs --plots (it picks the trial of the Gantt chart)")
        rep.gantt_trial(args.trial)
    if d is not None:
        check_output_path("--plots", d, folder=True)
        for name in ("task_success.png", "gantt.png"):
            check_output_path("--plots", d / name, folder=False)
    Console().print(rep.summary_table())
    if d is not None:
        rep.plot_task_success(d / "task_success.png")
        if rep.trials:
            rep.plot_gantt(d / "gantt.png", args.trial)
        print(f"wrote plots to {d}")
    return 0


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (``PROG: error: ...``) and exit 2, like every
    other error of the CLI; ``--help`` still prints the full usage."""

    def error(self, message: str):  # type: ignore[override]
        root = self.prog.split()[0]
        self.exit(2, f"{root}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="restaurant", description="TAO-DA restaurant simulator")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run full-service trials; report, plots, optional Rerun recording")
    run.add_argument("scenario", nargs="?", default="default",
                     help="scenario file, or a shipped scenario name (default, north_kitchen, one_world, one_world_guided, one_world_service, smoke)")
    run.add_argument("--trials", type=int, default=None, help="number of trials (default: the scenario's)")
    run.add_argument("--seed", type=int, default=None, help="scenario seed (default: the scenario's)")
    run.add_argument("--workers", type=int, default=1, help="trials in parallel worker processes")
    run.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                     help="run trials on Ray (optional extra); no address = a local Ray")
    run.add_argument("--policy", action="append", default=[], metavar="TYPE=NAME",
                     help="policy of every robot of a type, overriding the scenario (e.g. g1=expert for the "
                          "scripted oracle, g1=path/to/checkpoint); repeatable")
    run.add_argument("--out", default=None, help="output folder (default: out/<scenario>_seed<seed>[_<type>-<policy>])")
    run.add_argument("--rrd", default=None, help="Rerun recording; with several trials FILE-<trial>.rrd each")
    run.add_argument("--resume", action="store_true", help="continue the report in --out: run only missing trials")
    run.add_argument("--force", action="store_true", help="overwrite an existing report in --out")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--worker-timeout", type=float, default=None, metavar="SECONDS",
                     help="a worker process silent this long (stopped, frozen) is killed and its trial run again "
                          "(default 120)")
    run.add_argument("--trial-timeout", type=float, default=None, metavar="SECONDS",
                     help="wall-clock limit of one trial in a worker process (default: none)")
    run.add_argument("--attempts", type=int, default=None,
                     help="attempts of a trial whose worker process was lost before it is recorded as lost "
                          "(default 2)")
    run.set_defaults(func=_run)
    d = sub.add_parser("demo", help="build the restaurant, step it, write an overview PNG")
    d.add_argument("--seed", type=int, default=0, help="scenario seed (prop placement, guests)")
    d.add_argument("--seconds", type=float, default=12.0, help="sim time to step before the picture [s]")
    d.add_argument("--out", default="out/overview.png", help="PNG to write")
    d.add_argument("--width", type=int, default=960)
    d.add_argument("--height", type=int, default=720)
    d.add_argument("--layout", default="default", help="floor plan: a shipped layout's name (default, north_kitchen)")
    d.add_argument("--camera", choices=("overview", "top"), default="overview",
                   help="overview (from the south-west, with shadows) or top (straight down)")
    d.set_defaults(func=_demo)
    from restaurant.tasks.cli import add_subcommand as add_tasks
    add_tasks(sub)
    v = sub.add_parser("validate", help="check a scenario file (writes nothing, runs nothing)")
    v.add_argument("file", help="scenario YAML")
    v.set_defaults(func=_validate)
    i = sub.add_parser("inspect", help="summarise a Rerun recording: entities, sim-time range, events per robot")
    i.add_argument("file", help=".rrd file written by a trial")
    i.add_argument("--events", type=int, default=5, help="events to list per robot (the rest are counted)")
    i.set_defaults(func=_inspect)
    w = sub.add_parser("view", help="open a recording in the Rerun viewer, on the trial's layout (its blueprint)")
    w.add_argument("file", help=".rrd file written by a trial")
    w.add_argument("--web", action="store_true", help="serve the web viewer instead of opening a window")
    w.add_argument("--print-command", action="store_true", help="print the viewer command instead of running it")
    w.set_defaults(func=_view)
    r = sub.add_parser("report", help="print a trial report's summary (ours beside the paper's 93/101)")
    r.add_argument("file", help="report JSON written by a run")
    r.add_argument("--plots", default=None, help="folder to write task_success.png and gantt.png into")
    r.add_argument("--trial", type=int, default=None, help="trial whose robot activity the Gantt chart shows")
    r.set_defaults(func=_report)
    return p


def _sigterm(signum, frame) -> None:
    raise KeyboardInterrupt  # a polite kill ends the run like Ctrl-C: workers ended, the report whole


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        from restaurant.run import MAX_ATTEMPTS, WORKER_TIMEOUT_S

        args.worker_timeout = WORKER_TIMEOUT_S if args.worker_timeout is None else args.worker_timeout
        args.attempts = MAX_ATTEMPTS if args.attempts is None else args.attempts
    import signal

    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    try:
        return args.func(args)
    except RestaurantError as err:
        print(f"restaurant: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = "; resume with --resume" if args.command == "run" else ""
        print(f"restaurant: interrupted{hint}", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
