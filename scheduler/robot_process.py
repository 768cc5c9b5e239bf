"""A stand-in robot in its own process, talking to the scheduler only over Zenoh.

    python -m scheduler.robot_process --run R --robot courier_0 --connect tcp/127.0.0.1:7447 \\
        --xy 0,8 --speed 1.0 --durations '{"deliver_dishes": [2, 3]}' --seed 0

It steps on the scheduler's Clock (one step per tick) and exits when no Clock came for
``--idle-exit`` seconds of wall time, so an orphan never lingers. Prints ``ready`` on
stdout once the scheduler subscribes to what it publishes.
"""

from __future__ import annotations

import argparse
import json
import sys

from scheduler.bus import BusConfig, RobotClient
from scheduler.robots import StandInFault, TimedRobot


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scheduler.robot_process")
    ap.add_argument("--run", required=True)
    ap.add_argument("--robot", required=True)
    ap.add_argument("--connect", action="append", default=[], help="Zenoh endpoint (repeatable)")
    ap.add_argument("--config-file", default=None, help="Zenoh JSON5 config, replaces --connect")
    ap.add_argument("--xy", default="0,0", help="start position x,y [m]")
    ap.add_argument("--speed", type=float, default=0.5, help="[m/s]")
    ap.add_argument("--durations", default="{}", help='JSON: task -> [lo, hi] [s sim]')
    ap.add_argument("--default-duration", default="5,10", help="lo,hi [s sim]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.02)
    ap.add_argument("--fault", default=None, help='JSON StandInFault, e.g. {"kind": "stall"}')
    ap.add_argument("--lease-ms", type=int, default=1000)
    ap.add_argument("--idle-exit", type=float, default=20.0, help="exit after this long without a Clock [s wall]")
    a = ap.parse_args(argv)
    cfg = BusConfig(run=a.run, listen=(), connect=tuple(a.connect), lease_ms=a.lease_ms, config_file=a.config_file)
    x, y = (float(v) for v in a.xy.split(","))
    lo, hi = (float(v) for v in a.default_duration.split(","))
    durations = {k: (float(v[0]), float(v[1])) for k, v in json.loads(a.durations).items()}
    fault = StandInFault(**json.loads(a.fault)) if a.fault else None
    with RobotClient(cfg, a.robot) as client:
        client.wait_matched(timeout_s=10.0)
        print("ready", flush=True)
        robot = TimedRobot(a.robot, client, xy=(x, y), speed_mps=a.speed, durations=durations,
                           default_duration=(lo, hi), rng=a.seed, noise_sd=a.noise, fault=fault)
        while not robot.dead:
            tick = client.next_tick(timeout_s=a.idle_exit)
            if tick is None:
                break
            clock, cmds = tick
            robot.step(clock.k, clock.t, cmds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
