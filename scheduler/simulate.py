"""Scheduler-only simulation: a whole service with stand-in robots, no MuJoCo.

    python -m scheduler.simulate --parties 1000 --seed 0 [--dispatcher earliest_finish]
                                 [--bus local|zenoh] [--dt 1.0] [--drop 0.0]

Prints throughput (parties per wall-clock second), the sim makespan and per-task
outcome counts. ``--bus local`` (default) uses the in-memory twin of the Zenoh bus (same
payload bytes, same barrier); ``--bus zenoh`` sends every message through a real
loopback Zenoh session.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from dataclasses import replace

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from scheduler.bus import BusConfig, FaultInjector, FaultSpec, LocalBus, RobotClient, ZenohSchedulerBus
from scheduler.config import default_service_config
from scheduler.core import ServiceScheduler
from scheduler.dispatch import DISPATCHERS
from scheduler.events import Outcome
from scheduler.lockstep import build_standins, run_lockstep


def simulate(parties: int, seed: int, dispatcher: str = "nearest_idle", bus_kind: str = "local", dt: float = 1.0,
             drop: float = 0.0, show_progress: bool = True) -> dict:
    """Run one service; returns the summary plus wall time [s] and makespan [s sim]."""
    base = default_service_config()
    cfg = replace(base, arrivals=replace(base.arrivals, parties=parties))
    injector = FaultInjector(FaultSpec(drop=drop), seed + 1) if drop > 0 else None
    closers = []
    if bus_kind == "local":
        bus = LocalBus("sim", injector=injector)
        links = {r.id: bus.link(r.id) for r in cfg.robots}
    elif bus_kind == "zenoh":
        bus = ZenohSchedulerBus(BusConfig(run="sim", listen=()), injector=injector)
        links = {r.id: RobotClient(BusConfig(run="sim", listen=()), r.id, session=bus.session) for r in cfg.robots}
        closers = list(links.values())
        bus.wait_for_robots([r.id for r in cfg.robots], timeout_s=5.0)
    else:
        raise SystemExit(f"--bus: expected local or zenoh, got {bus_kind!r}")
    sched = ServiceScheduler(cfg, bus, dispatcher, seed=seed)
    robots = build_standins(cfg, links, seed)
    t0 = time.perf_counter()
    try:
        with Progress(TextColumn("parties"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      disable=not show_progress, transient=True) as bar:
            job = bar.add_task("service", total=parties)

            def on_tick(k: int, t: float) -> None:
                if k % 500 == 0:
                    bar.update(job, completed=sched.summary()["parties_left"])

            # Bound: generous multiple of the arrival span, so a broken run still ends.
            span = cfg.arrivals.first_arrival_s + parties * cfg.arrivals.mean_interarrival_s
            run_lockstep(sched, bus, robots, dt=dt, max_ticks=int(4 * span / dt) + 10_000, on_tick=on_tick)
    finally:
        for c in closers:
            c.close()
        bus.close()
    wall = time.perf_counter() - t0
    sched.end_service("simulation ended")
    out = dict(sched.summary())
    out.update(wall_s=wall, makespan_s=sched.now, parties_per_wall_s=out["parties_left"] / wall)
    counts: Counter[tuple[str, str]] = Counter((o.name, o.outcome.value) for o in sched.outcomes())
    out["per_task"] = {name: {oc.value: counts[(name, oc.value)] for oc in Outcome}
                       for name in sorted({n for n, _ in counts})}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m scheduler.simulate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--parties", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dispatcher", default="nearest_idle", choices=sorted(DISPATCHERS))
    ap.add_argument("--bus", default="local", choices=["local", "zenoh"])
    ap.add_argument("--dt", type=float, default=1.0, help="control period [s sim]")
    ap.add_argument("--drop", type=float, default=0.0, help="message drop probability")
    a = ap.parse_args(argv)
    r = simulate(a.parties, a.seed, a.dispatcher, a.bus, a.dt, a.drop)
    con = Console()
    con.print(f"[bold]{r['parties_left']}/{a.parties} parties[/] left ({r['parties_served']} served) "
              f"in {r['wall_s']:.2f} s wall: [bold]{r['parties_per_wall_s']:.1f} parties/s[/]; "
              f"sim makespan {r['makespan_s']:.0f} s ({r['makespan_s'] / 3600:.1f} h); "
              f"dispatcher {a.dispatcher}, bus {a.bus}, dt {a.dt} s")
    tab = Table("task", "done", "failed")
    for name, c in r["per_task"].items():
        tab.add_row(name, str(c["done"]), str(c["failed"]))
    con.print(tab)
    con.print({k: r[k] for k in ("tasks_done", "tasks_failed", "events", "duplicates", "stale", "resends")})


if __name__ == "__main__":
    main()
