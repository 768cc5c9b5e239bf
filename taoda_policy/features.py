"""Frozen-feature cache: encode every frame once, then train the heads at high samples/s.

For each control step of the chosen episodes the cache holds, with N = 3·tpv + L:

| key | shape / dtype | meaning |
|---|---|---|
| vis | (F, 3·tpv, D) float16 | visual tokens V (lets ablations re-fuse with other text cheaply) |
| text_ids, text_mask | (F, L) int64 / bool | tokenized instruction |
| e_full, valid_full | (F, N, D) float16 / (F, N) bool | unmasked E_VL (routing, progress) |
| e_route, valid_route | (F, N, D) float16 / (F, N) bool | Ẽ_VL(r) for the annotated route (action conditioning) |
| state | (F, 2, S) float32 | arm states (L, R); S = 8, or 17 in task space (+ TCP pose) |
| chunk | (F, 2, H, A) float32 | action chunk targets a[t : t+H], padded with the last action; A = 8, or 10 in task space |
| route, route_class | (F, 2) float32 / (F,) int64 | annotated r and its class |
| progress | (F,) float32 | t / (T − 1) |
| targets | (F, K) float32 | ground-truth prop / TCP poses, when the dataset has them |
| episode, frame, task | (F,) int64 | provenance; ``frame`` is the timeline's step (the episode's + its ``frame_offset``), also the elapsed-steps input of a ``time_input`` model |

Stored as one safetensors file; a JSON sidecar records the encoder fingerprint so a
cache made by another encoder is rebuilt, never silently reused.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from taoda_policy.constants import route_to_class
from taoda_policy.data import DemoDataset
from taoda_policy.errors import DatasetError
from taoda_policy.model import TaoDaModel

FeatureCache = dict[str, torch.Tensor]


def action_chunks(actions: np.ndarray, horizon: int) -> np.ndarray:
    """(T, 8) actions → (T, H, 8) chunks a[t : t+H], padded with the last action."""
    t = actions.shape[0]
    idx = np.minimum(np.arange(t)[:, None] + np.arange(horizon)[None], t - 1)
    return actions[idx]


CACHE_FIELDS = ("image_size", "conv_channels", "num_keypoints", "tokens_per_view", "vl_dim", "vl_layers", "vl_heads",
                "max_text_tokens", "hash_buckets", "horizon")
"""The `ModelConfig` fields a feature cache depends on (encoder shape, tokenizer, chunk length);
head-only fields (DAE width, action_patch, action space: see `restate_cache`) can change without
re-encoding the demos."""


CACHE_VERSION = 2
"""Bumped when the cache's contents change (2: ground-truth targets, frame stride): older caches are rebuilt."""


def encoder_fingerprint(model: TaoDaModel) -> str:
    """SHA-256 over the encoder's weights and the config fields in `CACHE_FIELDS` (cache validity key)."""
    fields = {k: getattr(model.cfg, k) for k in CACHE_FIELDS}
    fields["cache_version"] = CACHE_VERSION
    h = hashlib.sha256(json.dumps(fields, sort_keys=True).encode())
    for k, v in sorted(model.encoder.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


@torch.no_grad()
def arm_arrays(model: TaoDaModel, ep) -> tuple[np.ndarray, np.ndarray]:
    """An episode's per-step states (T, 2, S) and actions (T, 2, A) in the model's action space."""
    if model.cfg.action_space == "tcp":
        if ep.tcp_state is None:
            raise DatasetError("this config acts in task space (action_space 'tcp'); the dataset has no TCP "
                               "columns (record it again with `taoda demos`)")
        states = np.stack([np.concatenate([ep.left_state, ep.tcp_state["left"]], 1),
                           np.concatenate([ep.right_state, ep.tcp_state["right"]], 1)], axis=1)
        return states, np.stack([ep.tcp_action["left"], ep.tcp_action["right"]], axis=1)
    return np.stack([ep.left_state, ep.right_state], axis=1), np.stack([ep.left_action, ep.right_action], axis=1)


@torch.no_grad()
def build_feature_cache(model: TaoDaModel, dataset: DemoDataset, episodes: list[int], batch_size: int = 128,
                        on_episode: Callable[[int], None] | None = None, frame_stride: int = 1) -> FeatureCache:
    """Encode `episodes` of `dataset` with the frozen encoder of `model` (see module doc).

    frame_stride: keep every this many steps of each episode (chunks still span H consecutive steps).
    """
    model.encoder.eval()
    h = model.cfg.horizon
    parts: dict[str, list[torch.Tensor]] = {}
    for ep_id in episodes:
        keep = np.arange(0, dataset.episodes[ep_id].length, frame_stride)
        ep = dataset.episode(ep_id, image_frames=keep)  # decode only the kept steps' views
        t = len(keep)
        ids, mask = model.tokenizer.encode(ep.meta.instruction)
        images = torch.from_numpy(np.stack([ep.images[k] for k in ("ego", "left_wrist", "right_wrist")], axis=1))
        route = torch.tensor([ep.meta.route], dtype=torch.float32).expand(t, 2)
        ids_t = torch.from_numpy(ids)[None].expand(t, -1)
        mask_t = torch.from_numpy(mask)[None].expand(t, -1)
        out: dict[str, list[torch.Tensor]] = {k: [] for k in ("vis", "e_full", "valid_full", "e_route", "valid_route")}
        for s in range(0, t, batch_size):
            sl = slice(s, s + batch_size)
            vis = model.encoder.visual_tokens(images[sl])
            e, v = model.encoder.fuse(vis, ids_t[sl], mask_t[sl], None)
            er, vr = model.encoder.fuse(vis, ids_t[sl], mask_t[sl], route[sl])
            for k, x in zip(out, (vis, e, v, er, vr)):
                out[k].append(x)
        rec = {k: torch.cat(v) for k, v in out.items()}
        for k in ("vis", "e_full", "e_route"):
            rec[k] = rec[k].half()  # halves the cache; heads compute in float32
        rec["text_ids"], rec["text_mask"] = ids_t.clone(), mask_t.clone()
        states, actions = arm_arrays(model, ep)
        rec["state"] = torch.from_numpy(np.ascontiguousarray(states[keep]))
        rec["chunk"] = torch.from_numpy(np.ascontiguousarray(np.stack([action_chunks(actions[:, 0], h),
                                                                       action_chunks(actions[:, 1], h)], axis=1)[keep]))
        rec["route"] = route.clone()
        rec["route_class"] = torch.full((t,), route_to_class(ep.meta.route), dtype=torch.int64)
        rec["progress"] = torch.from_numpy(ep.progress[keep])
        if ep.targets is not None:  # ground truth: the ceiling study's context and the localisation probe
            rec["targets"] = torch.from_numpy(np.ascontiguousarray(ep.targets[keep]))
        rec["episode"] = torch.full((t,), ep_id, dtype=torch.int64)
        rec["frame"] = torch.from_numpy(keep.astype(np.int64) + ep.meta.frame_offset)  # the timeline's step
        rec["task"] = torch.full((t,), ep.meta.task_index, dtype=torch.int64)
        for k, v in rec.items():
            parts.setdefault(k, []).append(v)
        if on_episode is not None:
            on_episode(ep_id)
    return {k: torch.cat(v) for k, v in parts.items()}


def episode_keys(dataset: DemoDataset, episodes) -> dict[int, str]:
    """What each episode id of ``dataset`` stands for (``DemoDataset.episode_key``: its data file, its row of
    meta/episodes, its length).

    A cache row names its episode by id; the same id in another dataset list (more shards,
    other files) is another episode, so a cache is reused only where these keys match.
    """
    return {int(i): dataset.episode_key(int(i)) for i in episodes}


def save_cache(cache: FeatureCache, path: Path, fingerprint: str, episodes: dict[int, str]) -> None:
    """Write a cache (safetensors) and its sidecar (`<path>.json`: the encoder fingerprint and the
    :func:`episode_keys` of the episodes it holds). A symlinked cache (another run's) is replaced, never
    written through."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file({k: v.contiguous() for k, v in cache.items()}, str(tmp))
    tmp.replace(path)
    side = path.with_name(path.name + ".json")
    tmp = side.with_name(side.name + ".tmp")
    tmp.write_text(json.dumps({"fingerprint": fingerprint, "episodes": {str(k): v for k, v in sorted(episodes.items())}}))
    tmp.replace(side)


def load_cache(paths: Path | list[Path], fingerprint: str,
               episodes: dict[int, str]) -> tuple[FeatureCache | None, list[int]]:
    """The rows of ``episodes`` (id → :func:`episode_keys` key) that the caches at ``paths`` hold →
    (those rows in (episode, frame) order, or None if none; the ids no cache holds, to be built).

    A cache serves an episode only if it was made by the encoder with ``fingerprint`` and holds that
    id as the same episode (a study on a subset of a run's data reuses the run's cache; a run on
    more data builds only the new episodes). A damaged cache serves nothing: its rows can be rebuilt.
    Rows are built per episode (``build_feature_cache`` batches within an episode), so a cache merged
    from others equals one built anew.
    """
    wanted = dict(episodes)
    parts: list[FeatureCache] = []
    for path in [paths] if isinstance(paths, Path) else paths:
        side = path.with_name(path.name + ".json")
        if not wanted or not path.is_file() or not side.is_file():
            continue
        try:
            meta = json.loads(side.read_text())
            held = meta.get("episodes") or {}
            if meta.get("fingerprint") != fingerprint:
                continue
            here = {i for i, key in wanted.items() if held.get(str(i)) == key}
            if here:
                parts.append(select_episodes(load_file(str(path)), here))
                wanted = {i: k for i, k in wanted.items() if i not in here}
        except Exception:  # noqa: BLE001 - a damaged cache holds nothing that cannot be recomputed
            continue
    return merge_caches(parts), sorted(wanted)


def cache_holds(path: Path, fingerprint: str, episodes: dict[int, str]) -> bool:
    """Whether the cache at ``path`` alone serves every one of ``episodes`` (see :func:`load_cache`)."""
    side = path.with_name(path.name + ".json")
    try:
        meta = json.loads(side.read_text())
    except (OSError, ValueError):
        return False
    held = meta.get("episodes") or {}
    return (path.is_file() and meta.get("fingerprint") == fingerprint
            and all(held.get(str(i)) == key for i, key in episodes.items()))


def merge_caches(parts: list[FeatureCache]) -> FeatureCache | None:
    """One cache of ``parts`` (disjoint episodes), rows in (episode, frame) order; None if no parts."""
    parts = [c for c in parts if c is not None and c["episode"].numel()]
    if not parts:
        return None
    odd = set().union(*(set(c) ^ set(parts[0]) for c in parts))
    if odd:  # e.g. one from a dataset without ground truth
        raise ValueError(f"caches with different fields cannot be merged: {sorted(odd)}")
    merged = parts[0] if len(parts) == 1 else {k: torch.cat([c[k] for c in parts]) for k in parts[0]}
    order = np.lexsort((merged["frame"].numpy(), merged["episode"].numpy()))
    if np.array_equal(order, np.arange(len(order))):
        return merged
    idx = torch.from_numpy(order)
    return {k: v[idx] for k, v in merged.items()}


def batch_from_cache(cache: FeatureCache, idx: torch.Tensor) -> dict[str, torch.Tensor]:
    """Select samples `idx` and upcast features to float32 for `TaoDaModel.head_loss`."""
    out = {k: v[idx] for k, v in cache.items() if isinstance(v, torch.Tensor)}
    for k in ("vis", "e_full", "e_route"):
        out[k] = out[k].float()
    return out


def select_episodes(cache: FeatureCache, episodes: set[int]) -> FeatureCache:
    """The rows of ``cache`` that belong to ``episodes``."""
    rows = torch.from_numpy(np.isin(cache["episode"].numpy(), sorted(episodes)))
    if bool(rows.all()):
        return cache
    return {k: v[rows] for k, v in cache.items()}


def restate_cache(model: TaoDaModel, dataset: DemoDataset, cache: FeatureCache) -> FeatureCache:
    """``cache`` with its states and chunks in ``model``'s action space (re-read from ``dataset``; no
    re-encoding): the features depend on the encoder only, so one cache serves joint- and
    task-space heads (the action-space study)."""
    if cache["state"].shape[-1] == model.cfg.arm_state_dim and cache["chunk"].shape[-1] == model.cfg.arm_action_dim:
        return cache
    h = model.cfg.horizon
    episodes, frames = cache["episode"].numpy(), cache["frame"].numpy()
    states = np.zeros((len(episodes), 2, model.cfg.arm_state_dim), np.float32)
    chunks = np.zeros((len(episodes), 2, h, model.cfg.arm_action_dim), np.float32)
    for ep_id in np.unique(episodes):
        rows = np.nonzero(episodes == ep_id)[0]
        ep = dataset.episode(int(ep_id), images=False)
        st, act = arm_arrays(model, ep)
        at = frames[rows] - ep.meta.frame_offset  # the episode's own steps
        states[rows] = st[at]
        chunks[rows] = np.stack([action_chunks(act[:, 0], h), action_chunks(act[:, 1], h)], axis=1)[at]
    return {**cache, "state": torch.from_numpy(states), "chunk": torch.from_numpy(chunks)}
