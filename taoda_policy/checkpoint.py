"""Checkpoints: `model.safetensors` + `config.json`, never pickles.

A checkpoint directory holds:
  config.json        {"format": "taoda-checkpoint", "format_version": 1,
                      "config": <TaoDaConfig.to_dict()>, "tokenizer": {...}, "extra": {...}}
  model.safetensors  the full `TaoDaModel.state_dict()` (encoder, heads, normalisation)

Loading checks, in order, and raises one `CheckpointError` naming what is wrong: the
files exist, the JSON parses and has the right format, the config equals the expected
one (if given), the tokenizer matches, the weights file is readable safetensors, no
tensor is missing or unexpected, and every shape matches the config.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from taoda_policy.config import TaoDaConfig
from taoda_policy.errors import CheckpointError, ConfigError
from taoda_policy.model import TaoDaModel

CHECKPOINT_FORMAT = "taoda-checkpoint"
CHECKPOINT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"

#: The shipped default checkpoint (Dual-Tower), trained by ``scripts/train-default``.
SHIPPED_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "dual_tower_default"


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def save_checkpoint(model: TaoDaModel, config: TaoDaConfig, out_dir: str | Path,
                    extra: dict[str, Any] | None = None) -> Path:
    """Write `model` with `config` to `out_dir` (created); returns the directory.

    extra: JSON-able metadata (e.g. training step, metrics) stored in config.json.
    """
    if model.cfg != config.model:
        raise CheckpointError("model was built from a different ModelConfig than the config being saved")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    _atomic(out / WEIGHTS_FILE, lambda p: save_file(tensors, str(p)))
    meta = {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, "config": config.to_dict(),
            "tokenizer": {"max_len": model.tokenizer.max_len, "hash_buckets": model.tokenizer.hash_buckets,
                          "vocab": list(model.tokenizer.vocab)},
            "extra": extra or {}}
    _atomic(out / CONFIG_FILE, lambda p: p.write_text(json.dumps(meta, indent=2) + "\n"))
    return out


def config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Every field where config dicts ``a`` (a checkpoint's) and ``b`` (the one expected) differ, as a phrase."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k} is {va!r} in the checkpoint, {vb!r} expected")
    return out


def read_checkpoint_meta(path: str | Path) -> dict[str, Any]:
    """Parse and check `config.json` of a checkpoint directory."""
    cfg_path = Path(path) / CONFIG_FILE
    if not cfg_path.is_file():
        raise CheckpointError(f"checkpoint {path} has no {CONFIG_FILE}")
    try:
        meta = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"checkpoint config {cfg_path} is not valid JSON: {exc.msg}") from None
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"checkpoint config {cfg_path} is not a {CHECKPOINT_FORMAT} file")
    if meta.get("format_version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"checkpoint config {cfg_path} has format_version {meta.get('format_version')!r}, "
                              f"expected {CHECKPOINT_VERSION}")
    return meta


def load_checkpoint(path: str | Path, expected: TaoDaConfig | None = None) -> tuple[TaoDaModel, TaoDaConfig, dict]:
    """Load a checkpoint → (model in eval mode with frozen encoder, config, extra).

    expected: if given, the checkpoint's config must equal it (every differing field
    is named in the error).
    """
    path = Path(path)
    meta = read_checkpoint_meta(path)
    try:
        config = TaoDaConfig.from_dict(meta.get("config", {}))
    except ConfigError as exc:
        raise CheckpointError(f"checkpoint config {path / CONFIG_FILE} is invalid: {exc}") from None
    if expected is not None and config != expected:
        diffs = config_diff(config.to_dict(), expected.to_dict())
        raise CheckpointError(f"checkpoint {path} does not match the expected config: " + "; ".join(diffs))
    model = TaoDaModel(config.model)
    tok = meta.get("tokenizer", {})
    want_tok = {"max_len": model.tokenizer.max_len, "hash_buckets": model.tokenizer.hash_buckets,
                "vocab": list(model.tokenizer.vocab)}
    if tok != want_tok:
        raise CheckpointError(f"checkpoint {path} was saved with a different tokenizer vocabulary or settings")
    weights = path / WEIGHTS_FILE
    if not weights.is_file():
        raise CheckpointError(f"checkpoint {path} has no {WEIGHTS_FILE}")
    try:
        tensors = load_file(str(weights))
    except Exception:  # safetensors raises SafetensorError / OSError / ValueError on bad bytes
        raise CheckpointError(f"checkpoint weights {weights} are corrupt: not a readable safetensors file") from None
    own = model.state_dict()
    missing = sorted(set(own) - set(tensors))
    if missing:
        raise CheckpointError(f"checkpoint weights {weights} lack {len(missing)} tensor(s) required by config "
                              f"{config.name!r}: {', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}")
    unexpected = sorted(set(tensors) - set(own))
    if unexpected:
        raise CheckpointError(f"checkpoint weights {weights} have {len(unexpected)} unexpected tensor(s): "
                              f"{', '.join(unexpected[:5])}{', ...' if len(unexpected) > 5 else ''}")
    for k, v in own.items():
        if tuple(tensors[k].shape) != tuple(v.shape):
            raise CheckpointError(f"checkpoint weights {weights}: tensor {k} has shape {list(tensors[k].shape)}, "
                                  f"config {config.name!r} expects {list(v.shape)}")
    model.load_state_dict(tensors)
    model.freeze_encoder()
    model.eval()
    return model, config, meta.get("extra", {})
