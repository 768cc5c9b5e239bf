"""Bus benchmark: publish -> deliver latency and messages/s for the scheduler's payloads.

    .venv/bin/python benchmarks/bus.py [--n 20000] [--latency-n 2000]

Two Zenoh sessions in one process, one listening on 127.0.0.1 and one connected to it
(the same TCP loopback path a robot in another process uses; one clock, so one-way
latency is measured directly). For each payload of ``scheduler.protocol`` it reports
one-way latency (one message in flight at a time: p50 / p99 [us]) and throughput
(a burst of ``--n`` messages: messages/s), plus the payload size [bytes].
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time

import zenoh
from rich.console import Console
from rich.table import Table

from scheduler.bus import BusConfig, free_tcp_port, open_session
from scheduler.protocol import Claim, Clock, Command, Progress, State

PAYLOADS = {
    "command": Command(3, "p12.deliver#1", "deliver_dishes", (8.0, 5.0), (3.0, 2.0), 30.0, True).encode(),
    "clock": Clock(123456, 6172.8).encode(),
    "progress": Progress("courier_0", 123456, 9876, "p12.deliver#1", 0.4231).encode(),
    "state": State("courier_0", 123456, 9877, "work", "p12.deliver#1", (5.512, 3.25)).encode(),
    "claim": Claim("courier_0", 123456, 9878, "p12.deliver#1", 0.9876).encode(),
}


class _Sink:
    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.n = 0
        self.t_last = 0.0

    def __call__(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter()
        with self.cv:
            self.n += 1
            self.t_last = t
            self.cv.notify_all()

    def wait(self, n: int, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        with self.cv:
            while self.n < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cv.wait(left)
        return True


def bench(pub_s: zenoh.Session, sub_s: zenoh.Session, key: str, payload: bytes, n: int, lat_n: int) -> dict:
    sink = _Sink()
    sub = sub_s.declare_subscriber(key, zenoh.handlers.Callback(sink, indirect=False))
    pub = pub_s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        deadline = time.monotonic() + 5
        while not pub.matching_status.matching:  # declarations propagate asynchronously
            if time.monotonic() > deadline:
                raise RuntimeError("subscriber never matched")
            time.sleep(0.001)
        lat = []
        for i in range(lat_n):
            t0 = time.perf_counter()
            pub.put(payload)
            if not sink.wait(i + 1, 5.0):
                raise RuntimeError("latency message lost")
            lat.append((sink.t_last - t0) * 1e6)
        base = sink.n
        t0 = time.perf_counter()
        for _ in range(n):
            pub.put(payload)
        if not sink.wait(base + n, 60.0):
            raise RuntimeError(f"burst: {sink.n - base}/{n} delivered")
        dt = sink.t_last - t0
        lat.sort()
        return {"bytes": len(payload), "p50_us": statistics.median(lat), "p99_us": lat[int(0.99 * (len(lat) - 1))],
                "msgs_per_s": n / dt}
    finally:
        pub.undeclare()
        sub.undeclare()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="messages per throughput burst")
    ap.add_argument("--latency-n", type=int, default=2000, help="messages for the latency sample")
    a = ap.parse_args(argv)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    a_s = open_session(BusConfig(run="bench", listen=(ep,)))
    b_s = open_session(BusConfig(run="bench", listen=(), connect=(ep,)))
    con = Console()
    try:
        time.sleep(0.2)  # let the link come up before the first declaration
        tab = Table("payload", "path", "bytes", "p50 (us)", "p99 (us)", "msgs/s")
        for name, payload in PAYLOADS.items():
            for path, (p, s) in (("tcp loopback", (b_s, a_s)), ("same session", (a_s, a_s))):
                r = bench(p, s, f"restaurant/bench/{name}/{path.replace(' ', '_')}", payload, a.n, a.latency_n)
                tab.add_row(name, path, str(r["bytes"]), f"{r['p50_us']:.0f}", f"{r['p99_us']:.0f}",
                            f"{r['msgs_per_s']:,.0f}")
        con.print(tab)
    finally:
        b_s.close()
        a_s.close()


if __name__ == "__main__":
    main()
