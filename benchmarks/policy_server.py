"""Chunks per second from one TAO-DA policy server: each request alone against batched, side by side.

    .venv/bin/python benchmarks/policy_server.py [--clients 4] [--rounds 20] [--threads 1] [--window-ms 20]

N clients (robots) each ask for a chunk at the same moment, wait for it, and ask again, `rounds`
times, over real Zenoh sessions on loopback TCP, against a server that answers each request alone
(`--max-batch 1`, the default) and one that answers the waiting ones in one forward pass
(`--max-batch N`). Prints chunks/s for both and their ratio. The shipped checkpoint's weights;
random views (the arithmetic does not depend on them).
"""

from __future__ import annotations

import argparse
import threading
import time

import torch

from taoda_policy.checkpoint import SHIPPED_CHECKPOINT
from taoda_policy.policy import TaoDaPolicy
from taoda_policy.client import random_observation
from scheduler.bus import free_tcp_port
from taoda_policy.serving import PolicyServer, RemotePolicy

CHECKPOINT = SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"


def measure(max_batch: int, clients: int, rounds: int, window_s: float) -> dict[str, float]:
    """→ {"chunks_per_s", "mean_batch"} for `clients` robots asking in lockstep `rounds` times."""
    base = TaoDaPolicy.from_checkpoint(CHECKPOINT)
    port = free_tcp_port()
    with PolicyServer(base.spawn, listen=(f"tcp/127.0.0.1:{port}",), max_batch=max_batch,
                      batch_window_s=window_s if max_batch > 1 else 0.0) as server:
        remotes = [RemotePolicy(f"tcp/127.0.0.1:{port}", client=f"g1_{k}", timeout_s=60) for k in range(clients)]
        obs = [random_observation(k) for k in range(clients)]
        instr = "Carry the steamer with both hands."
        for r in remotes:
            r.reset()
            r.act(obs[0], instr)  # warm-up: the server's first pass
        barrier = threading.Barrier(clients)

        def robot(k: int) -> None:
            for _ in range(rounds):
                barrier.wait()
                remotes[k].act(obs[k], instr)

        server.batches.clear()
        t0 = time.perf_counter()
        threads = [threading.Thread(target=robot, args=(k,)) for k in range(clients)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        elapsed = time.perf_counter() - t0
        for r in remotes:
            r.close()
        return {"chunks_per_s": clients * rounds / elapsed, "mean_batch": sum(k * n for k, n in server.batches.items()) / sum(server.batches.values())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the server")
    ap.add_argument("--window-ms", type=float, default=20.0, help="the batched server's --batch-window-ms")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    alone = measure(1, args.clients, args.rounds, 0.0)
    batched = measure(args.clients, args.clients, args.rounds, args.window_ms / 1000.0)
    print(f"{args.clients} clients x {args.rounds} rounds, {args.threads} torch thread(s)")
    print(f"  each request alone (--max-batch 1): {alone['chunks_per_s']:7.1f} chunks/s")
    print(f"  batched (--max-batch {args.clients}, window {args.window_ms:g} ms): {batched['chunks_per_s']:7.1f} "
          f"chunks/s, mean batch {batched['mean_batch']:.2f}")
    print(f"  ratio batched / alone: {batched['chunks_per_s'] / alone['chunks_per_s']:.2f}")


if __name__ == "__main__":
    main()
