"""Offline evaluation on a dataset split and a checkpoint; tables as JSON / markdown, PNG plots.

- Routing (paper, "Arm-Intent Routing"): per-class accuracy and the row-normalised
  confusion matrix of (a) DAIR stage 2 alone on every frame, (b) full DAIR with the
  τ_hold rule, stepping each episode chunk by chunk as at deployment ("with progress"),
  and (c) the same without the progress module (no hold: "w/o Progress").
- Instruction ablation: Multi (routers trained on the dataset's varied instructions)
  vs Fixed (one instruction per task in training and evaluation); fresh stage-2
  routers are trained on the cached frozen features for both, same split.
- Inactive-arm disturbance (paper, Table "offline robustness"): on single-arm samples,
  MSE of the active arm's predicted chunk vs the recorded one, clean and with Gaussian
  noise on the inactive arm's 7-D joint state; ratio = MSE_disturbed / MSE_clean, per
  active arm (paper: Single 1.94/1.60, Dual-Mask 1.46/1.13, Dual-Tower 0.99/1.00).
- Progress error: mean absolute error of p̂ against t / (T − 1).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from taoda_policy.checkpoint import load_checkpoint  # noqa: E402
from taoda_policy.config import TaoDaConfig  # noqa: E402
from taoda_policy.errors import CheckpointError, DatasetError  # noqa: E402
from taoda_policy.constants import ROUTE_NAMES, class_to_route, route_to_class  # noqa: E402
from taoda_policy.data import DemoDataset, open_dataset  # noqa: E402
from taoda_policy.features import FeatureCache, batch_from_cache, build_feature_cache  # noqa: E402
from taoda_policy.model import TaoDaModel  # noqa: E402
from taoda_policy.routing import RouteHead, hold_rule, parse_arm_intent, route_loss  # noqa: E402


def confusion(true: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    """Per-class accuracy and row-normalised 3×3 confusion (rows = ground truth)."""
    m = np.zeros((3, 3))
    for t, p in zip(true, pred):
        m[int(t), int(p)] += 1
    rows = m.sum(1, keepdims=True)
    norm = np.divide(m, rows, out=np.zeros_like(m), where=rows > 0)
    return {"per_class_accuracy": {ROUTE_NAMES[i]: (float(norm[i, i]) if rows[i, 0] else None) for i in range(3)},
            "confusion_row_normalised": norm.round(4).tolist(), "counts": m.astype(int).tolist(),
            "accuracy": float((true == pred).mean()) if len(true) else None}


def _sequential_routing(model: TaoDaModel, cache: FeatureCache, use_progress: bool, seed: int) -> tuple[np.ndarray, np.ndarray, Counter]:
    """Step every episode chunk by chunk (every exec_steps frames) through DAIR."""
    instr_of: dict[int, str] = cache["_instructions"]  # type: ignore[assignment]
    true, pred, sources = [], [], Counter()
    gen = torch.Generator().manual_seed(seed)
    tau = model.cfg.tau_hold if use_progress else 2.0
    for ep in torch.unique(cache["episode"]).tolist():
        idx = torch.nonzero(cache["episode"] == ep)[:, 0][:: model.cfg.exec_steps]
        prev, p_prev = None, 0.0
        rule = parse_arm_intent(instr_of[ep])
        for i in idx.tolist():
            b = batch_from_cache(cache, torch.tensor([i]))
            with torch.no_grad():
                m_route = class_to_route(int(model.router(b["e_full"], b["valid_full"]).argmax(-1)))
                route, src = hold_rule(rule, m_route, prev, p_prev, tau)
                r = torch.tensor([route], dtype=torch.float32)
                er, vr = model.encoder.fuse(b["vis"], b["text_ids"], b["text_mask"], r)
                _, p_hat = model.generate(er, vr, b["e_full"], b["valid_full"], b["state"], r, gen, steps=b["frame"])
            prev, p_prev = route, float(p_hat[0])
            true.append(int(b["route_class"][0]))
            pred.append(route_to_class(route))
            sources[src] += 1
    return np.array(true), np.array(pred), sources


def routing_eval(model: TaoDaModel, cache: FeatureCache, seed: int = 0) -> dict[str, Any]:
    """Stage 2 on every frame; full DAIR with and without the progress hold."""
    with torch.no_grad():
        logits = model.router(cache["e_full"].float(), cache["valid_full"])
    out = {"stage2_every_frame": confusion(cache["route_class"].numpy(), logits.argmax(-1).numpy())}
    for name, use in (("dair_with_progress", True), ("dair_without_progress", False)):
        t, p, src = _sequential_routing(model, cache, use and model.cfg.use_progress, seed)
        out[name] = {**confusion(t, p), "route_sources": dict(src)}
    return out


def _train_router(model: TaoDaModel, cache: FeatureCache, steps: int, seed: int) -> RouteHead:
    g = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng():  # seeded init without disturbing the caller's global stream
        torch.manual_seed(seed)
        head = RouteHead(model.cfg.vl_dim, model.cfg.vl_heads, model.cfg.router_hidden)
    opt = torch.optim.AdamW(head.parameters(), lr=1e-3)
    n = cache["route_class"].shape[0]
    for _ in range(steps):
        idx = torch.randint(0, n, (min(256, n),), generator=g)
        loss = route_loss(head(cache["e_full"][idx].float(), cache["valid_full"][idx]), cache["route_class"][idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return head.eval()


@torch.no_grad()
def _refuse(model: TaoDaModel, cache: FeatureCache, text_of_episode: dict[int, str]) -> FeatureCache:
    """Copy of `cache` with E_VL recomputed from the cached visual tokens and new text."""
    out = dict(cache)
    ids = np.stack([model.tokenizer.encode(text_of_episode[int(e)])[0] for e in cache["episode"]])
    out["text_ids"] = torch.from_numpy(ids)
    out["text_mask"] = out["text_ids"] != 0
    e, v = model.encoder.fuse(cache["vis"].float(), out["text_ids"], out["text_mask"], None)
    out["e_full"], out["valid_full"] = e.half(), v
    return out


def instruction_ablation(model: TaoDaModel, train: FeatureCache, held: FeatureCache, steps: int = 500,
                         seed: int = 0) -> dict[str, Any]:
    """Multi vs Fixed instructions: fresh stage-2 routers, same frozen encoder and split."""
    instr = {**train["_instructions"], **held["_instructions"]}  # type: ignore[dict-item]
    task_of = {int(e): int(t) for e, t in zip(torch.cat([train["episode"], held["episode"]]),
                                              torch.cat([train["task"], held["task"]]))}
    counts: dict[int, Counter] = {}
    for e in torch.unique(train["episode"]).tolist():
        counts.setdefault(task_of[e], Counter())[instr[e]] += 1
    canonical = {t: c.most_common(1)[0][0] for t, c in counts.items()}
    fixed_text = {e: canonical.get(task_of[e], instr[e]) for e in task_of}
    out = {}
    for name, tr, ho in (("multi", train, held),
                         ("fixed", _refuse(model, train, fixed_text), _refuse(model, held, fixed_text))):
        head = _train_router(model, tr, steps, seed)
        with torch.no_grad():
            pred = head(ho["e_full"].float(), ho["valid_full"]).argmax(-1).numpy()
        out[name] = confusion(ho["route_class"].numpy(), pred)
    return out


@torch.no_grad()
def disturbance_eval(model: TaoDaModel, cache: FeatureCache, noise_std: float = 0.2, seed: int = 0,
                     max_samples: int = 512) -> dict[str, Any]:
    """Active-arm MSE clean vs noisy inactive-arm joint state (7-D, std `noise_std` [rad])."""
    out: dict[str, Any] = {"noise_std_rad": noise_std}
    for arm, cls in (("left", 0), ("right", 1)):
        idx = torch.nonzero(cache["route_class"] == cls)[:, 0]
        if len(idx) == 0:
            out[arm] = None
            continue
        idx = idx[:: max(1, len(idx) // max_samples)][:max_samples]
        b = batch_from_cache(cache, idx)
        inactive = 1 - cls
        noisy = b["state"].clone()
        g = torch.Generator().manual_seed(seed)
        noisy[:, inactive, :7] += noise_std * torch.randn(noisy[:, inactive, :7].shape, generator=g)
        mse = []
        for state in (b["state"], noisy):
            # same flow noise for both conditions: the difference is the disturbance alone
            chunks, _ = model.generate(b["e_route"], b["valid_route"], b["e_full"], b["valid_full"], state,
                                       b["route"], torch.Generator().manual_seed(seed + 1), steps=b["frame"])
            mse.append(float(((chunks[:, cls] - b["chunk"][:, cls]) ** 2).mean()))
        out[arm] = {"clean_mse": mse[0], "disturbed_mse": mse[1], "ratio": mse[1] / max(mse[0], 1e-12),
                    "samples": int(len(idx))}
    return out


@torch.no_grad()
def progress_eval(model: TaoDaModel, cache: FeatureCache, seed: int = 0, max_samples: int = 1024) -> dict[str, Any]:
    """MAE of p̂ vs t / (T − 1) with the annotated route; also returns the pairs for plotting."""
    n = cache["progress"].shape[0]
    idx = torch.arange(n)[:: max(1, n // max_samples)][:max_samples]
    b = batch_from_cache(cache, idx)
    _, p_hat = model.generate(b["e_route"], b["valid_route"], b["e_full"], b["valid_full"], b["state"], b["route"],
                              torch.Generator().manual_seed(seed), steps=b["frame"])
    return {"mae": float((p_hat - b["progress"]).abs().mean()), "samples": int(len(idx)),
            "_pairs": (b["progress"].numpy(), p_hat.numpy())}


def _plot_confusion(m: list[list[float]], title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(3.6, 3.2))
    ax.imshow(np.array(m), vmin=0, vmax=1, cmap="Blues")
    for i in range(3):
        for j in range(3):
            ax.text(j, i, f"{100 * m[i][j]:.1f}%", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(3), ROUTE_NAMES)
    ax.set_yticks(range(3), ROUTE_NAMES)
    ax.set_xlabel("predicted")
    ax.set_ylabel("ground truth")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _markdown(metrics: dict[str, Any]) -> str:
    lines = [f"# TAO-DA offline evaluation — {metrics['config']} ({metrics['variant']})", "",
             f"Held-out episodes: {metrics['episodes']}, frames: {metrics['frames']}", "",
             "## Routing per-class accuracy", "", "| setting | left | right | dual |", "|---|---|---|---|"]

    def f(x):
        return "–" if x is None else f"{100 * x:.2f}%"

    for name, r in {**metrics["routing"], **{f"instructions_{k}": v for k, v in metrics["instructions"].items()}}.items():
        a = r["per_class_accuracy"]
        lines.append(f"| {name} | {f(a['left'])} | {f(a['right'])} | {f(a['dual'])} |")
    lines += ["", "## Inactive-arm disturbance", "", "| active arm | clean MSE | disturbed MSE | ratio |", "|---|---|---|---|"]
    for arm in ("right", "left"):
        d = metrics["disturbance"][arm]
        if d:
            lines.append(f"| {arm} | {d['clean_mse']:.3e} | {d['disturbed_mse']:.3e} | {d['ratio']:.2f} |")
    lines += ["", "## Progress", "", f"MAE of p̂: {metrics['progress']['mae']:.4f}", ""]
    return "\n".join(lines)


def evaluate(checkpoint: str | Path, dataset_dir: str | Path, out_dir: str | Path, *, episodes: list[int] | None = None,
             seed: int = 0, router_steps: int = 500, noise_std: float = 0.2,
             held_out_fraction: float | None = None) -> dict[str, Any]:
    """Run every offline evaluation; write metrics.json, metrics.md, confusion_*.png, progress.png.

    episodes: evaluation episodes (default: the checkpoint's held-out split if recorded,
    else the seeded 10% split); the rest trains the Multi/Fixed ablation routers.
    held_out_fraction: evaluate on the dataset's own seeded split with this share held out
    instead: for demonstrations the checkpoint never saw (recorded from another ``--seed``),
    where the checkpoint's held-out indices would name other episodes.
    """
    model, cfg, extra = load_checkpoint(checkpoint)
    ds = open_dataset(dataset_dir)
    if episodes is None and held_out_fraction is not None:
        episodes = ds.split(cfg.train.seed, held_out_fraction)[1]
    if episodes is None:
        held = extra.get("split", {}).get("held_out")
        episodes = held if held else ds.split(cfg.train.seed, cfg.train.held_out_fraction)[1]
    beyond = [i for i in episodes if not 0 <= i < len(ds)]
    if beyond:
        raise DatasetError(f"{dataset_dir} has {len(ds)} episodes but the evaluation names episode {beyond[0]}: the "
                         "checkpoint's held-out split belongs to other data (pass its training data in the same "
                         "order, or --held-out-fraction for data it never saw)")
    train_ids = [i for i in range(len(ds)) if i not in set(episodes)]
    caches = {}
    for name, ids in (("held", episodes), ("train", train_ids)):
        c = build_feature_cache(model, ds, ids)
        c["_instructions"] = {i: ds.episodes[i].instruction for i in ids}  # type: ignore[assignment]
        caches[name] = c
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prog = progress_eval(model, caches["held"], seed)
    pairs = prog.pop("_pairs")
    metrics = {"config": cfg.name, "variant": cfg.model.variant, "episodes": list(episodes),
               "frames": int(caches["held"]["progress"].shape[0]),
               "routing": routing_eval(model, caches["held"], seed),
               "instructions": instruction_ablation(model, caches["train"], caches["held"], router_steps, seed)
               if train_ids else {},
               "disturbance": disturbance_eval(model, caches["held"], noise_std, seed), "progress": prog}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "metrics.md").write_text(_markdown(metrics))
    for name, r in metrics["routing"].items():
        _plot_confusion(r["confusion_row_normalised"], name, out / f"confusion_{name}.png")
    fig, ax = plt.subplots(figsize=(3.6, 3.2))
    ax.scatter(pairs[0], pairs[1], s=4)
    ax.plot([0, 1], [0, 1], "k--", lw=0.8)
    ax.set_xlabel("t / (T − 1)")
    ax.set_ylabel("predicted progress p̂")
    fig.tight_layout()
    fig.savefig(out / "progress.png", dpi=120)
    plt.close(fig)
    return metrics


def disturbance_table(checkpoints: dict[str, str | Path], dataset_dir: str | Path, out_dir: str | Path,
                      episodes: list[int] | None = None, noise_std: float = 0.2, seed: int = 0) -> dict[str, Any]:
    """The paper's variant comparison: one disturbance row per checkpoint (name → path)."""
    ds = open_dataset(dataset_dir)
    rows = {}
    for name, path in checkpoints.items():
        model, cfg, extra = load_checkpoint(path)
        eps = episodes or extra.get("split", {}).get("held_out") or ds.split(cfg.train.seed)[1]
        rows[name] = disturbance_eval(model, build_feature_cache(model, ds, eps), noise_std, seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "disturbance.json").write_text(json.dumps(rows, indent=2) + "\n")
    md = ["| model | active arm | clean MSE | disturbed MSE | ratio |", "|---|---|---|---|---|"]
    for name, r in rows.items():
        for arm in ("right", "left"):
            if r[arm]:
                md.append(f"| {name} | {arm} | {r[arm]['clean_mse']:.3e} | {r[arm]['disturbed_mse']:.3e} | {r[arm]['ratio']:.2f} |")
    (out / "disturbance.md").write_text("\n".join(md) + "\n")
    fig, ax = plt.subplots(figsize=(4, 3))
    names = list(rows)
    for k, arm in enumerate(("right", "left")):
        ax.bar(np.arange(len(names)) + 0.4 * k, [rows[n][arm]["ratio"] if rows[n][arm] else 0 for n in names], 0.4,
               label=arm)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xticks(np.arange(len(names)) + 0.2, names, fontsize=7)
    ax.set_ylabel("MSE ratio disturbed / clean")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "disturbance.png", dpi=120)
    plt.close(fig)
    return rows


PROBE_GROUPS = {"prop": slice(0, 3), "left TCP": slice(15, 18), "right TCP": slice(18, 21)}
"""Ground-truth groups the localisation probe reports (positions [m] in the torso frame): the
task's first handled prop and both TCPs (``restaurant.demos.ground_truth`` layout)."""
NEAR_M = 0.10
"""A hand within this distance of the prop is approaching or holding it (the probe's grasp-precision frames)."""


def probe_localisation(run_dir: str | Path, steps: int = 3000, seed: int = 0) -> dict[str, Any]:
    """Held-out localisation error of a run's frozen encoder, in cm.

    A probe (2-layer MLP) is trained on the cached frozen features of the training frames to
    regress the ground-truth positions, then measured on the held-out trajectories' frames: what
    the features the DAE reads (E_VL's visual tokens; V when the encoder was pretrained on V) can
    tell about where the prop and each hand are, and the prop's offset from the nearer hand while that
    hand is within 10 cm (the precision a grasp needs). Returns {group: {"mean_cm", "median_cm", "p90_cm"}}
    (the near-hand group also holds its "frames" count).
    """
    from safetensors.torch import load_file

    run = Path(run_dir)
    caches = {}
    for split in ("train", "held_out"):
        path = run / "cache" / f"{split}.safetensors"
        if not path.is_file():
            raise CheckpointError(f"{path} is missing: train the run first")
        caches[split] = load_file(str(path))
    if "targets" not in caches["train"]:
        raise CheckpointError(f"{run}: the cache holds no ground truth (dataset without targets)")
    if (run / "run_config.json").is_file():
        model_cfg = json.loads((run / "run_config.json").read_text())["model"]
    elif (run / "last").is_dir():
        model_cfg = json.loads((run / "last" / "config.json").read_text())["config"]["model"]
    else:
        raise CheckpointError(f"{run}: no run_config.json or last/ checkpoint: which encoder made the cache is unknown")
    from_vl = bool(model_cfg.get("pretrain_from_vl"))
    nv = caches["train"]["vis"].shape[1]

    def feats(c):
        return (c["e_full"][:, :nv] if from_vl else c["vis"]).float().flatten(1)

    x_tr, y_tr = feats(caches["train"]), caches["train"]["targets"].float()
    x_te, y_te = feats(caches["held_out"]), caches["held_out"]["targets"].float()
    mu, sd = y_tr.mean(0), y_tr.std(0).clamp_min(1e-6)
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    probe = torch.nn.Sequential(torch.nn.Linear(x_tr.shape[1], 256), torch.nn.GELU(), torch.nn.Linear(256, y_tr.shape[1]))
    opt = torch.optim.AdamW(probe.parameters(), lr=1e-3)
    for _ in range(steps):
        idx = torch.randint(0, len(x_tr), (256,), generator=g)
        loss = torch.nn.functional.mse_loss(probe(x_tr[idx]), (y_tr[idx] - mu) / sd)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = probe(x_te) * sd + mu
    out: dict[str, Any] = {"held_out_frames": int(len(x_te)), "features": "E_VL visual tokens" if from_vl else "V"}
    def summary(err: np.ndarray) -> dict[str, float]:
        return {"mean_cm": float(err.mean()), "median_cm": float(np.median(err)), "p90_cm": float(np.percentile(err, 90))}

    for name, sl in PROBE_GROUPS.items():
        out[name] = summary((pred[:, sl] - y_te[:, sl]).norm(dim=1).numpy() * 100.0)
    # What a grasp needs: the prop's offset from the nearer hand, on the frames where that hand is
    # within NEAR_M of it (the approach and the grasp), as the difference of the two predictions.
    prop = PROBE_GROUPS["prop"]
    offsets = torch.stack([y_te[:, prop] - y_te[:, PROBE_GROUPS[h]] for h in ("left TCP", "right TCP")], 1)
    pred_offsets = torch.stack([pred[:, prop] - pred[:, PROBE_GROUPS[h]] for h in ("left TCP", "right TCP")], 1)
    dist = offsets.norm(dim=2)  # (N, 2)
    nearer = dist.argmin(1)
    rows = torch.arange(len(y_te))
    near = dist[rows, nearer] < NEAR_M
    err = (pred_offsets[rows, nearer] - offsets[rows, nearer]).norm(dim=1)[near].numpy() * 100.0
    key = f"prop from the nearer hand (within {NEAR_M * 100:.0f} cm)"
    out[key] = {"frames": int(near.sum())} | (summary(err) if len(err) else {})
    return out
