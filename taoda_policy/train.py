"""Training: encoder pretrain → freeze → feature cache → heads (router, DAE, progress).

`train(config, dataset_dir, out_dir)` lays out `out_dir` as::

    split.json                 trajectory-level split {"train": [...], "held_out": [...]}
    encoder.safetensors        pretrained, frozen encoder (stage 1 result)
    cache/train.safetensors    cached frozen features (stage 2), + .json fingerprint
    cache/held_out.safetensors
    last/                      latest resumable checkpoint (model.safetensors + config.json)
    train_state.safetensors    AdamW state and torch RNG states of the heads stage
    train_state.json           step, optimiser param groups, history
    checkpoint/                the final checkpoint (what `TaoDaPolicy.from_checkpoint` reads)

Every stage is skipped when its output exists, so an interrupted run resumes where it
stopped; the heads stage resumes at its last checkpoint with the same optimiser state
and random streams, giving the same weights as an uninterrupted run.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from safetensors.torch import load_file, save_file

from taoda_policy.checkpoint import config_diff, load_checkpoint, save_checkpoint
from taoda_policy.config import TaoDaConfig, load, scheduled_lr
from taoda_policy.constants import TASK_NAMES, TRANSFER_TASKS, VIEW_KEYS
from taoda_policy.data import DemoDataset, open_dataset, progress_rate
from taoda_policy.encoder import pretrain_encoder
from taoda_policy.errors import CheckpointError, DatasetError
from taoda_policy.features import (FeatureCache, batch_from_cache, build_feature_cache, encoder_fingerprint,
                                   cache_holds, episode_keys, load_cache, merge_caches, restate_cache,
                                   save_cache, select_episodes)
from taoda_policy.model import TaoDaModel

@dataclass(frozen=True)
class TrainResult:
    """What `train` returns: the final checkpoint, the step reached, and metrics."""

    checkpoint: Path
    step: int
    samples_per_s: float  # heads stage, measured over this call's steps
    history: list[dict[str, Any]]


def _progress(show: bool) -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    TextColumn("{task.fields[info]}"), disable=not show, transient=False)


LOG_EVERY = 100
"""Without progress bars, pretraining prints a line every this many steps (and the heads every validation)."""

G1_TARGET_SLOTS = 3
G1_TARGET_DIM = 5 * G1_TARGET_SLOTS + 7
"""Prop slots in the G1 demonstrations' targets: per slot xyz [m] + cos, sin of yaw; then the left and
right TCP xyz [m], all in the torso frame; last the poured tea's share of a vessel
(``restaurant.demos.ground_truth``, 22 numbers)."""
RELATIVE_SCALE_M = 0.05
"""Offsets from a TCP are squashed as tanh(offset / this): linear within a few cm, saturated far away."""


def relative_targets(targets: np.ndarray) -> np.ndarray:
    """(N, 22) G1 targets → (N, 18): tanh((prop_j − TCP_s) / 5 cm) for each prop slot j and arm s (xyz)."""
    k = G1_TARGET_DIM
    if targets.ndim != 2 or targets.shape[1] != k:
        raise DatasetError(f"relative pretraining targets need the G1 demonstrations' {k}-number targets; "
                           f"got shape {targets.shape}")
    tcps = [targets[:, 5 * G1_TARGET_SLOTS + 3 * s:5 * G1_TARGET_SLOTS + 3 * s + 3] for s in range(2)]
    out = [np.tanh((targets[:, 5 * j:5 * j + 3] - tcp) / RELATIVE_SCALE_M) for tcp in tcps
           for j in range(G1_TARGET_SLOTS)]
    return np.concatenate(out, axis=1).astype(np.float32)


def pretrain_targets(targets: np.ndarray, tea: bool) -> np.ndarray:
    """The dataset's targets the encoder regresses: all of them with ``tea``; without, the G1 layout's
    last column (the poured tea's share) is left out (the shipped recipe predates it). Other layouts
    are used whole, and cannot say tea."""
    if targets.ndim == 2 and targets.shape[1] == G1_TARGET_DIM:
        return targets if tea else targets[:, :-1]
    if tea:
        raise DatasetError(f"train.pretrain_tea needs the G1 demonstrations' {G1_TARGET_DIM}-number targets; "
                           f"got shape {targets.shape}")
    return targets


def _pretrain(model: TaoDaModel, config: TaoDaConfig, ds: DemoDataset, train_ids: list[int], show: bool) -> list[float]:
    rng = np.random.default_rng([config.train.seed, 1])
    per_ep = max(1, config.train.pretrain_frames // max(1, len(train_ids)))
    frames, ids, masks, targets, tasks = [], [], [], [], []
    for e in train_ids:
        length = ds.episodes[e].length
        pick = np.sort(rng.choice(length, size=min(per_ep, length), replace=False))
        ep = ds.episode(e, image_frames=pick)  # decode only the picked frames' views
        frames.append(np.stack([ep.images[k] for k in VIEW_KEYS], axis=1))
        i, m = model.tokenizer.encode(ep.meta.instruction)
        ids.append(np.repeat(i[None], len(pick), 0))
        masks.append(np.repeat(m[None], len(pick), 0))
        # Targets: the simulator's (object and TCP positions) and, with pretrain_progress, the
        # normalised trajectory time. Positions alone cannot tell a task's start from its end
        # (the object sits in front of the base in both); a frozen encoder that cannot, makes
        # the heads confuse "about to start" with "finished, hold still".
        tgt = [pretrain_targets(ep.targets[pick], config.train.pretrain_tea)] if ep.targets is not None else []
        if config.train.pretrain_relative:
            if ep.targets is None:
                raise DatasetError("train.pretrain_relative needs the dataset's ground-truth targets")
            tgt.append(relative_targets(ep.targets[pick]))
        if config.train.pretrain_progress:
            tgt.append(ep.progress[pick, None])
        if tgt:
            targets.append(np.concatenate(tgt, axis=1).astype(np.float32))
        tasks.append(np.full(len(pick), ep.meta.task_index))
    with _progress(show) as bar:
        task = bar.add_task("pretrain encoder", total=config.train.pretrain_steps, info="")

        def on_step(step: int, loss: float) -> None:
            bar.update(task, advance=1, info=f"loss {loss:.4f}")
            if not show and (step + 1) % LOG_EVERY == 0:  # no bar (--no-progress, a log file): a line now and then
                print(f"pretrain encoder: step {step + 1}/{config.train.pretrain_steps}, loss {loss:.4f}", flush=True)

        task_ids = np.concatenate(tasks)
        # A class per task id up to the largest in the data, at least the 13 service tasks: the recipe's
        # task head (and so the random stream of its initialisation) is the same as before the
        # transfer study's one-arm tasks were appended to TASK_NAMES.
        num_tasks = max(len(TASK_NAMES) - len(TRANSFER_TASKS), int(task_ids.max()) + 1)
        return pretrain_encoder(
            model.encoder, np.concatenate(frames), np.concatenate(ids), np.concatenate(masks),
            np.concatenate(targets) if targets else None, task_ids, num_tasks,
            steps=config.train.pretrain_steps, batch_size=config.train.pretrain_batch, lr=config.train.pretrain_lr,
            seed=config.train.seed, weight_decay=config.train.weight_decay, on_step=on_step,
            from_vl=config.model.pretrain_from_vl, lr_schedule=config.train.pretrain_lr_schedule,
            shift=config.train.pretrain_shift)


def _reuse_encoder(src: Path, out: Path) -> None:
    """Link another run's encoder and caches into ``out`` (the fingerprint check still guards them);
    from an encoder file (a run's encoder.safetensors) or a checkpoint folder (model.safetensors +
    config.json) take only the encoder's weights: the caches are then built for this run's data."""
    dst = out / "encoder.safetensors"
    if src.is_file() or ((src / "model.safetensors").is_file() and not (src / "encoder.safetensors").is_file()):
        if not dst.exists():
            if src.is_file():
                enc = load_file(str(src))
            else:
                enc = {k.removeprefix("encoder."): v for k, v in load_file(str(src / "model.safetensors")).items()
                       if k.startswith("encoder.")}
            if not enc:
                raise CheckpointError(f"--encoder-from {src}: holds no encoder weights")
            save_file(enc, str(dst))
        return
    if not (src / "encoder.safetensors").is_file():
        raise CheckpointError(f"--encoder-from {src}: encoder.safetensors is missing (train that run first)")
    # A run stopped after its encoder (--encoder-only) has no caches yet: they are built here, for this
    # run's data; a finished run's caches are shared (linked).
    rels = ["encoder.safetensors"]
    cached = ("cache/train.safetensors", "cache/train.safetensors.json", "cache/held_out.safetensors",
              "cache/held_out.safetensors.json")
    if all((src / rel).is_file() for rel in cached):
        rels += cached
    for rel in rels:
        s, d = src / rel, out / rel
        if not d.exists():
            d.parent.mkdir(parents=True, exist_ok=True)
            d.symlink_to(s.resolve())


def sample_weights(cache: FeatureCache, balance_tasks: bool) -> torch.Tensor | None:
    """Cumulative sampling weights of the cache's rows (None = uniform): with ``balance_tasks`` each task
    is drawn equally often, and a row uniformly within its task."""
    if not balance_tasks:
        return None
    task = cache["task"]
    _, inverse, counts = torch.unique(task, return_inverse=True, return_counts=True)
    w = 1.0 / counts[inverse].double()
    return torch.cumsum(w / w.sum(), 0)


def draw_rows(n: int, batch: int, cumulative: torch.Tensor | None, generator: torch.Generator) -> torch.Tensor:
    """``batch`` row indices in [0, n): uniform, or by the cumulative weights of `sample_weights`."""
    if cumulative is None:
        return torch.randint(0, n, (batch,), generator=generator)
    u = torch.rand(batch, generator=generator, dtype=torch.float64)
    return torch.searchsorted(cumulative, u).clamp_max(n - 1)


def make_optimizer(model: TaoDaModel, config: TaoDaConfig) -> torch.optim.Optimizer:
    """AdamW over the head parameters (the encoder is frozen)."""
    return torch.optim.AdamW(model.head_parameters(), lr=config.train.head_lr, weight_decay=config.train.weight_decay)


def head_lr(config: TaoDaConfig, step: int) -> float:
    """Learning rate of head step `step` (0-based) under `config.train.head_lr_schedule`."""
    tc = config.train
    return scheduled_lr(tc.head_lr_schedule, tc.head_lr, step, tc.head_steps)


def head_step(model: TaoDaModel, opt: torch.optim.Optimizer, batch: dict[str, torch.Tensor],
              generator: torch.Generator, config: TaoDaConfig, step: int = 0) -> dict[str, float]:
    """One optimiser step of the heads on one cached batch; returns the loss parts + total.

    With `state_noise_std` > 0 the input joint states are perturbed (the chunk offsets are
    then taken from the perturbed state, so the head learns to steer back to the
    demonstrated targets instead of copying its own state: closed loop drifts off the
    demonstrated states, and a policy that only extrapolates its state stalls). With
    `time_jitter` > 0 each sample's elapsed-steps input is scaled by exp(U(-j, j)).
    """
    model.train()
    model.encoder.eval()
    for g in opt.param_groups:
        g["lr"] = head_lr(config, step)
    std = config.train.state_noise_std
    if std > 0:  # joint space: the joints [rad]; task space: the TCP position [m]
        sl = slice(8, 11) if config.model.action_space == "tcp" else slice(0, 7)
        state = batch["state"].clone()
        state[..., sl] += std * torch.randn(state[..., sl].shape, generator=generator)
        batch = {**batch, "state": state}
    jitter = config.train.time_jitter
    if jitter > 0 and "frame" in batch:  # the clock read roughly: its phase cue, not the exact step of a close
        u = torch.rand(batch["frame"].shape, generator=generator) * 2 - 1
        batch = {**batch, "frame": batch["frame"].to(torch.float32) * torch.exp(jitter * u)}
    loss, parts = model.head_loss(batch, generator, config.train.route_weight, config.train.progress_weight,
                                  config.train.aux_batch)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.head_parameters(), 1.0)
    opt.step()
    parts["loss"] = loss.item()
    return parts


@torch.no_grad()
def validate(model: TaoDaModel, cache: FeatureCache, config: TaoDaConfig, max_samples: int = 2048) -> dict[str, float]:
    """Held-out head losses (fixed noise seed, so values compare across steps) and route accuracy."""
    model.eval()
    n = cache["state"].shape[0]
    idx = torch.arange(n)[:: max(1, n // max_samples)][:max_samples]
    batch = batch_from_cache(cache, idx)
    loss, parts = model.head_loss(batch, torch.Generator().manual_seed(12345), config.train.route_weight,
                                  config.train.progress_weight)
    acc = (model.router(batch["e_full"], batch["valid_full"]).argmax(-1) == batch["route_class"]).float().mean()
    return {**{f"val_{k}": v for k, v in parts.items()}, "val_loss": float(loss), "val_route_acc": float(acc)}


def _save_train_state(out: Path, opt: torch.optim.Optimizer, step: int, gens: dict[str, torch.Generator],
                      history: list[dict]) -> None:
    sd = opt.state_dict()
    tensors = {f"opt.{i}.{k}": (v if v.dim() else v.reshape(1)).contiguous()
               for i, st in sd["state"].items() for k, v in st.items()}
    tensors.update({f"rng.{k}": g.get_state() for k, g in gens.items()})
    tmp = out / "train_state.safetensors.tmp"
    save_file(tensors, str(tmp))
    tmp.replace(out / "train_state.safetensors")
    meta = {"step": step, "param_groups": sd["param_groups"], "history": history}
    (out / "train_state.json.tmp").write_text(json.dumps(meta))
    (out / "train_state.json.tmp").replace(out / "train_state.json")


def _load_train_state(out: Path, opt: torch.optim.Optimizer, gens: dict[str, torch.Generator]) -> tuple[int, list]:
    meta = json.loads((out / "train_state.json").read_text())
    tensors = load_file(str(out / "train_state.safetensors"))
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, i, name = key.split(".", 2)
            state.setdefault(int(i), {})[name] = v.reshape(()) if name == "step" else v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    for k, g in gens.items():
        g.set_state(tensors[f"rng.{k}"])
    return int(meta["step"]), list(meta["history"])


def _start_heads_from(model: TaoDaModel, path: Path, cfg: TaoDaConfig) -> None:
    """Sets ``model``'s heads and normalisation to those of the checkpoint at ``path`` (``train``'s heads_from)."""
    if not (path / "config.json").is_file() and (path / "checkpoint" / "config.json").is_file():
        path = path / "checkpoint"  # a run's folder: its finished checkpoint
    init, init_cfg, _ = load_checkpoint(path)
    if init_cfg.model != cfg.model:
        diffs = config_diff(init_cfg.to_dict()["model"], cfg.to_dict()["model"], "model.")
        raise CheckpointError(f"heads_from {path}: its model differs from this run's: " + "; ".join(diffs))
    heads = {k: v for k, v in init.state_dict().items() if not k.startswith("encoder.")}
    model.load_state_dict(heads, strict=False)


def train(config: str | TaoDaConfig, dataset_dir: str | Path, out_dir: str | Path, *, stop_after: int | None = None,
          show_progress: bool = True, encoder_from: str | Path | None = None,
          encoder_only: bool = False, heads_from: str | Path | None = None) -> TrainResult:
    """Train TAO-DA on the dataset at `dataset_dir`, writing into `out_dir` (resumable).

    config: a registry name or a `TaoDaConfig`; stop_after: stop the heads stage after
    this many steps *in this call* (the run stays resumable); show_progress: rich bars;
    encoder_from: another run's folder whose frozen encoder and feature caches this run reuses
    (head-only studies: the cache rows are selected by this run's split, tasks and
    episodes_per_task; on more data only the episodes its caches lack are encoded), or an encoder file / checkpoint folder whose encoder
    this run takes (frozen; the caches are built for this run's data); encoder_only: stop once
    the pretrained encoder is saved (`out/encoder.safetensors`: a recipe may pretrain on a subset
    of the data and train the heads on all of it); heads_from: a checkpoint folder (or a run's, its
    `checkpoint/`) of the same model whose trained heads (router, DAE, progress head) and normalisation
    this run starts from instead of fresh ones: a second learning-rate schedule over trained heads (a warm
    restart). Its model config must equal this run's; the encoder stays this run's own.
    """
    cfg = load(config) if isinstance(config, str) else config
    tc = cfg.train
    torch.set_num_threads(tc.threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds = open_dataset(dataset_dir)
    train_ids, held_ids = ds.split(tc.seed, tc.held_out_fraction)
    if tc.tasks:  # e.g. the dual-to-single transfer study: bimanual demonstrations only
        keep = {i for i, m in enumerate(ds.episodes) if m.task in tc.tasks}
        train_ids, held_ids = [i for i in train_ids if i in keep], [i for i in held_ids if i in keep]
        if not train_ids:
            raise DatasetError(f"{dataset_dir}: no training episodes of tasks {list(tc.tasks)}")
    if tc.episodes_per_task:  # the data-scaling study: the first N training episodes of each task
        seen: dict[str, int] = {}
        capped = []
        for i in train_ids:
            t = ds.episodes[i].task
            if seen.get(t, 0) < tc.episodes_per_task:
                seen[t] = seen.get(t, 0) + 1
                capped.append(i)
        train_ids = capped
    (out / "split.json").write_text(json.dumps({"train": train_ids, "held_out": held_ids}))
    (out / "run_config.json").write_text(json.dumps(cfg.to_dict(), indent=1))  # what the run's files were made by
    if encoder_from is not None:
        _reuse_encoder(Path(encoder_from), out)

    torch.manual_seed(tc.seed)  # module initialisers draw from the global stream; seed it explicitly
    model = TaoDaModel(cfg.model)
    enc_path = out / "encoder.safetensors"
    if enc_path.is_file():
        try:
            model.encoder.load_state_dict(load_file(str(enc_path)))
        except RuntimeError as exc:  # another config's encoder (e.g. --encoder-from a mismatched checkpoint)
            raise CheckpointError(f"{enc_path}: encoder does not fit config {cfg.name!r}: "
                                  f"{str(exc).splitlines()[0]}") from None
    else:
        _pretrain(model, cfg, ds, train_ids, show_progress)
        save_file({k: v.contiguous() for k, v in model.encoder.state_dict().items()}, str(enc_path))
    if encoder_only:
        return TrainResult(out / "checkpoint", 0, 0.0, [])
    model.freeze_encoder()

    fp = encoder_fingerprint(model)
    caches: dict[str, FeatureCache] = {}
    splits = {"train": train_ids, "held_out": held_ids}
    sources = [out / "cache" / f"{split}.safetensors" for split in splits]
    # Either split's cache may hold an episode of either split (more data: a new split): both are
    # read once, for both splits, before either is rewritten.
    reused, _ = load_cache(sources, fp, episode_keys(ds, train_ids + held_ids))
    reused_ids = set() if reused is None else set(reused["episode"].unique().tolist())
    for split, ids in splits.items():
        path = out / "cache" / f"{split}.safetensors"
        keys = episode_keys(ds, ids)
        mine = set(ids) & reused_ids
        cache = select_episodes(reused, mine) if mine else None
        missing = [i for i in ids if i not in mine]
        if missing:
            with _progress(show_progress) as bar:
                t = bar.add_task(f"cache {split} features", total=len(missing), info="")
                built = build_feature_cache(model, ds, missing, on_episode=lambda _: bar.update(t, advance=1),
                                            frame_stride=tc.frame_stride)
            try:
                cache = merge_caches([cache, built])
            except ValueError:  # the reused rows lack a field the new ones have (or the reverse): build all
                cache = build_feature_cache(model, ds, ids, frame_stride=tc.frame_stride)
                missing = list(ids)
        if missing or (cache is not None and not cache_holds(path, fp, keys)):
            save_cache(cache, path, fp, keys)
            if not show_progress:
                print(f"cached {split} features of {len(missing)} episodes ({len(ids) - len(missing)} reused)",
                      flush=True)
        if cache is not None:
            caches[split] = cache
    del reused
    caches["train"] = restate_cache(model, ds, caches["train"])  # load_cache / the build hold exactly these ids
    if "held_out" in caches:
        caches["held_out"] = restate_cache(model, ds, caches["held_out"])
    tr = caches["train"]
    model.set_normalization(tr["state"], tr["chunk"], tr.get("targets"))

    resuming = (out / "train_state.json").is_file() and (out / "last").is_dir()
    if heads_from is not None and not resuming:
        _start_heads_from(model, Path(heads_from), cfg)
    opt = make_optimizer(model, cfg)
    gens = {"batch": torch.Generator().manual_seed(tc.seed + 1), "flow": torch.Generator().manual_seed(tc.seed + 2)}
    step, history = 0, []
    if resuming:
        last, _, _ = load_checkpoint(out / "last", cfg)
        model.load_state_dict(last.state_dict())
        step, history = _load_train_state(out, opt, gens)
    n = tr["state"].shape[0]
    cumulative = sample_weights(tr, tc.balance_tasks)
    end = tc.head_steps if stop_after is None else min(tc.head_steps, step + stop_after)
    t0, s0 = time.perf_counter(), step
    with _progress(show_progress) as bar:
        task = bar.add_task("train heads", total=tc.head_steps, completed=step, info="")
        while step < end:
            idx = draw_rows(n, tc.head_batch, cumulative, gens["batch"])
            parts = head_step(model, opt, batch_from_cache(tr, idx), gens["flow"], cfg, step)
            step += 1
            bar.update(task, advance=1, info=f"loss {parts['loss']:.4f}")
            if step % tc.val_every == 0 or step == tc.head_steps:
                rec = {"step": step, **parts}
                if "held_out" in caches:
                    rec.update(validate(model, caches["held_out"], cfg))
                history.append(rec)
                if not show_progress:
                    print(f"train heads: step {step}/{tc.head_steps}, loss {parts['loss']:.4f}"
                          + (f", held-out loss {rec['val_loss']:.4f}" if "val_loss" in rec else ""), flush=True)
            if step % tc.checkpoint_every == 0 or step == end:
                save_checkpoint(model, cfg, out / "last", extra={"step": step})
                _save_train_state(out, opt, step, gens, history)
    elapsed = time.perf_counter() - t0
    sps = (step - s0) * tc.head_batch / elapsed if step > s0 else 0.0
    if step >= tc.head_steps:
        rate = progress_rate([ds.episodes[i].timeline_length for i in train_ids])
        save_checkpoint(model, cfg, out / "checkpoint", extra={"step": step, "history": history, "progress_rate": rate,
                                                               "samples_per_s": sps, "split": {"held_out": held_ids}})
    return TrainResult(out / "checkpoint", step, sps, history)
