"""`taoda` command line: `train`, offline `eval`, `probe`, and `serve` (a policy over Zenoh).

    taoda train --config NAME --data DIR --out DIR [--stop-after N] [--no-progress]
    taoda eval  --checkpoint DIR --data DIR --out DIR [--router-steps N] [--noise-std RAD]
    taoda serve --checkpoint DIR | --py FILE.py:CLASS [--listen tcp/127.0.0.1:7450] [--name g1]

A wrapper elsewhere (e.g. the `restaurant` CLI) can mount these subcommands on its own
parser with `add_subcommands(subparsers)`; each parsed namespace carries `func`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from taoda_policy.errors import PolicyError


def _train(args: argparse.Namespace) -> int:
    from taoda_policy.train import train

    from taoda_policy.config import load, with_overrides

    cfg = with_overrides(load(args.config), args.set) if args.set else args.config
    r = train(cfg, args.data, args.out, stop_after=args.stop_after, show_progress=not args.no_progress,
              encoder_from=args.encoder_from, encoder_only=args.encoder_only, heads_from=args.heads_from)
    if args.encoder_only:
        print(f"encoder: {Path(args.out) / 'encoder.safetensors'}")
        return 0
    print(f"step {r.step}, {r.samples_per_s:.0f} samples/s; checkpoint: {r.checkpoint if r.checkpoint.exists() else 'not yet (resume to finish)'}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from taoda_policy.evaluate import evaluate

    if args.held_out_fraction is not None and not 0.0 < args.held_out_fraction < 1.0:
        raise PolicyError(f"--held-out-fraction must be in (0, 1); got {args.held_out_fraction}")
    evaluate(args.checkpoint, args.data, args.out, router_steps=args.router_steps, noise_std=args.noise_std,
             seed=args.seed, held_out_fraction=args.held_out_fraction)
    print(f"wrote {args.out}/metrics.json, metrics.md and plots")
    return 0


def _probe(args: argparse.Namespace) -> int:
    from taoda_policy.evaluate import probe_localisation

    res = probe_localisation(args.run, steps=args.steps)
    (Path(args.run) / "probe.json").write_text(json.dumps(res, indent=1))
    print(f"held-out localisation error of the frozen encoder ({res['features']}, {res['held_out_frames']} frames):")
    for k, v in res.items():
        if isinstance(v, dict) and "mean_cm" in v:
            print(f"  {k:10s} mean {v['mean_cm']:.2f} cm, median {v['median_cm']:.2f} cm, p90 {v['p90_cm']:.2f} cm")
    return 0


def _serve(args: argparse.Namespace) -> int:
    from taoda_policy.serving import PolicyServer, serve_forever

    if args.checkpoint:
        from taoda_policy.policy import TaoDaPolicy
        import torch

        torch.set_num_threads(args.threads)
        base = TaoDaPolicy.from_checkpoint(args.checkpoint)

        def factory():  # one instance per client (robot), the weights shared
            return base.spawn()
    else:
        from taoda_policy.client import load_policy_class

        try:
            factory = load_policy_class(args.py)
        except PolicyError as err:
            raise PolicyError(f"--py {err}") from None
    server = PolicyServer(factory, name=args.name, listen=(args.listen,), max_batch=args.max_batch,
                          batch_window_s=args.batch_window_ms / 1000.0)
    serve_forever(server, ready=lambda line: print(f"{line}; listening on {args.listen}", flush=True))
    return 0


def add_subcommands(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Register `train` and `eval` on an argparse subparsers object."""
    from taoda_policy.config import REGISTRY

    p = subparsers.add_parser("train", help="train TAO-DA on a demonstration dataset (resumable)")
    p.add_argument("--config", required=True, help=f"registered config: {', '.join(sorted(REGISTRY))}")
    p.add_argument("--data", required=True, help="dataset directory (DatasetWriter format), or several, comma-separated")
    p.add_argument("--out", required=True, help="run directory; rerun the same command to resume")
    p.add_argument("--stop-after", type=int, default=None, help="stop after N head steps in this call")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override one config field (JSON value), e.g. train.episodes_per_task=50; repeatable. "
                        "The run's config is named NAME+overrides")
    p.add_argument("--encoder-from", default=None, metavar="RUN|CHECKPOINT|ENCODER_FILE",
                   help="reuse another run's frozen encoder and feature caches (head-only studies), or take "
                        "the encoder of a checkpoint or an encoder.safetensors (caches built for --data)")
    p.add_argument("--heads-from", default=None, metavar="RUN|CHECKPOINT",
                   help="start the heads (and normalisation) from this checkpoint's trained ones, same model config: "
                        "a second learning-rate schedule over them (warm restart)")
    p.add_argument("--encoder-only", action="store_true",
                   help="stop once the pretrained encoder is saved (OUT/encoder.safetensors)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_train)
    p = subparsers.add_parser("eval", help="offline evaluation of a checkpoint on a dataset")
    p.add_argument("--checkpoint", required=True, help="checkpoint directory (model.safetensors + config.json)")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="directory for metrics.json / metrics.md / PNG plots")
    p.add_argument("--router-steps", type=int, default=500, help="steps of the Multi/Fixed ablation routers")
    p.add_argument("--noise-std", type=float, default=0.2, help="inactive-arm joint noise std [rad]")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed")
    p.add_argument("--held-out-fraction", type=float, default=None,
                   help="evaluate on this share of --data (its own seeded split; the rest trains the ablation "
                        "routers) instead of the checkpoint's held-out split: for data the checkpoint never saw")
    p.set_defaults(func=_eval)
    p = subparsers.add_parser("probe", help="held-out localisation error [cm] of a run's frozen encoder")
    p.add_argument("--run", required=True, help="training run directory (its cache/ is read)")
    p.add_argument("--steps", type=int, default=3000, help="probe training steps")
    p.set_defaults(func=_probe)

    p = subparsers.add_parser("serve", help="serve a G1 policy over Zenoh (restaurant run --policy g1=zenoh:ENDPOINT)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="TAO-DA checkpoint directory (model.safetensors + config.json)")
    src.add_argument("--py", metavar="MODULE:CLASS|FILE.py:CLASS", help="an outside BasePolicy class")
    p.add_argument("--listen", default="tcp/127.0.0.1:7450", help="Zenoh endpoint to listen on")
    p.add_argument("--name", default="g1", help="policy name: the key segment taoda/policy/<name>/...")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (1: the same arithmetic as an in-process trial worker)")
    p.add_argument("--max-batch", type=int, default=1,
                   help="answer up to N waiting requests (from different robots) in one forward pass (default 1: "
                        "each alone, chunks bit for bit as in process; >1 batches, equal up to float rounding)")
    p.add_argument("--batch-window-ms", type=float, default=0.0,
                   help="with --max-batch > 1: wait up to this long after a request for others to join it")
    p.set_defaults(func=_serve)


def build_parser() -> argparse.ArgumentParser:
    """The standalone `taoda` parser."""
    parser = argparse.ArgumentParser(prog="taoda", description="TAO-DA policy: training and offline evaluation")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; a `PolicyError` is printed as one line with exit status 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except PolicyError as exc:
        print(f"taoda: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
