"""Checkpoints: save → load gives identical outputs; corrupt / mismatched files fail clearly."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from taoda_policy.checkpoint import load_checkpoint, save_checkpoint
from taoda_policy.config import load
from taoda_policy.errors import CheckpointError
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy


@pytest.fixture
def saved(tmp_path):
    cfg = load("tiny_test")
    torch.manual_seed(0)
    model = TaoDaModel(cfg.model)
    with torch.no_grad():  # non-trivial normalisation buffers must survive too
        model.state_std.fill_(0.5)
        model.delta_mean.fill_(0.1)
    return save_checkpoint(model, cfg, tmp_path / "ckpt"), model, cfg


@pytest.mark.parametrize("variant", ["single_tower", "dual_mask", "dual_tower"])
def test_save_load_identical_outputs(tmp_path, variant, fake_observation):
    base = load("tiny_test")
    cfg = dataclasses.replace(base, model=dataclasses.replace(base.model, variant=variant))
    torch.manual_seed(1)
    model = TaoDaModel(cfg.model).eval()
    path = save_checkpoint(model, cfg, tmp_path / "c")
    loaded, cfg2, _ = load_checkpoint(path, cfg)
    assert cfg2 == cfg
    for (k, a), (k2, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(a, b)
    obs = fake_observation(3)
    for instr in ("use both arms to organize the desk", "serve the tea"):
        a = TaoDaPolicy(model, cfg, seed=7).act(obs, instr)
        b = TaoDaPolicy.from_checkpoint(path, seed=7).act(obs, instr)
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)
        assert (a.route, a.route_source, a.progress) == (b.route, b.route_source, b.progress)


def test_corrupt_weights(saved):
    path, _, _ = saved
    (path / "model.safetensors").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path)
    assert str(exc.value) == f"checkpoint weights {path / 'model.safetensors'} are corrupt: not a readable safetensors file"


def test_truncated_weights(saved):
    path, _, _ = saved
    data = (path / "model.safetensors").read_bytes()
    (path / "model.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path)
    assert str(exc.value) == f"checkpoint weights {path / 'model.safetensors'} are corrupt: not a readable safetensors file"


def test_missing_key(saved):
    path, _, _ = saved
    t = load_file(str(path / "model.safetensors"))
    del t["router.query"]
    save_file(t, str(path / "model.safetensors"))
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path)
    assert str(exc.value) == (f"checkpoint weights {path / 'model.safetensors'} lack 1 tensor(s) required by config "
                              f"'tiny_test': router.query")


def test_shape_mismatch(saved):
    path, _, _ = saved
    t = load_file(str(path / "model.safetensors"))
    t["router.query"] = torch.zeros(1, 1, 7)
    save_file(t, str(path / "model.safetensors"))
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path)
    assert str(exc.value) == (f"checkpoint weights {path / 'model.safetensors'}: tensor router.query has shape "
                              f"[1, 1, 7], config 'tiny_test' expects [1, 1, 32]")


def test_config_mismatch(saved):
    path, _, cfg = saved
    other = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, dit_dim=64, flow_steps=5))
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path, other)
    assert str(exc.value) == (f"checkpoint {path} does not match the expected config: "
                              f"model.dit_dim is 32 in the checkpoint, 64 expected; "
                              f"model.flow_steps is 4 in the checkpoint, 5 expected")


def test_bad_config_json(saved):
    path, _, _ = saved
    (path / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path)
    assert str(exc.value) == f"checkpoint config {path / 'config.json'} is not valid JSON: Expecting property name enclosed in double quotes"
    meta = {"format": "taoda-checkpoint", "format_version": 1, "config": {"name": "x", "model": {"horizon": 4}}}
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(path)
    assert str(exc.value) == (f"checkpoint config {path / 'config.json'} is invalid: "
                              f"invalid config: horizon must be >= 16 (the simulator interface); got 4")


def test_missing_files(tmp_path):
    with pytest.raises(CheckpointError) as exc:
        load_checkpoint(tmp_path)
    assert str(exc.value) == f"checkpoint {tmp_path} has no config.json"
