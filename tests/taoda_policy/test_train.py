"""Training: one head step lowers the loss; the full pipeline trains, resumes, evaluates."""

from __future__ import annotations

import dataclasses

import torch

from taoda_policy.config import load
from taoda_policy.data import DemoDataset
from taoda_policy.features import batch_from_cache, build_feature_cache
from taoda_policy.model import TaoDaModel
from taoda_policy.train import LR_FLOOR, head_lr, head_step, make_optimizer, train


def test_one_training_step_lowers_the_loss(tiny_dataset):
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, head_lr=1e-3))
    torch.manual_seed(0)
    model = TaoDaModel(cfg.model)
    model.freeze_encoder()
    ds = DemoDataset(tiny_dataset)
    cache = build_feature_cache(model, ds, list(range(len(ds))))
    model.set_normalization(cache["state"], cache["chunk"])
    batch = batch_from_cache(cache, torch.arange(64))
    opt = make_optimizer(model, cfg)

    def loss() -> float:
        model.eval()
        with torch.no_grad():
            return model.head_loss(batch, torch.Generator().manual_seed(0))[0].item()

    before = loss()
    head_step(model, opt, batch, torch.Generator().manual_seed(0), cfg)
    assert loss() < before
    # the encoder is frozen: no step touches it
    assert all(p.grad is None for p in model.encoder.parameters())


def test_train_resume_matches_uninterrupted_run(tiny_dataset, tmp_path):
    full = train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    part = train("tiny_test", tiny_dataset, tmp_path / "b", stop_after=10, show_progress=False)
    assert part.step == 10 and not (tmp_path / "b/checkpoint").exists()
    resumed = train("tiny_test", tiny_dataset, tmp_path / "b", show_progress=False)
    assert resumed.step == full.step == 20
    a = load_checkpoint_tensors(full.checkpoint)
    b = load_checkpoint_tensors(resumed.checkpoint)
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    assert full.history and "val_route_acc" in full.history[-1]


def load_checkpoint_tensors(path):
    from safetensors.torch import load_file

    return load_file(str(path / "model.safetensors"))


def test_cosine_schedule_decays_from_peak_to_floor():
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, head_lr=1e-3, head_lr_schedule="cosine",
                                                             head_steps=100))
    lrs = [head_lr(cfg, s) for s in range(101)]
    assert lrs[0] == 1e-3 and abs(lrs[-1] - LR_FLOOR * 1e-3) < 1e-12
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))
    assert head_lr(load("tiny_test"), 7) == load("tiny_test").train.head_lr  # constant schedule


def test_train_on_a_task_subset(tiny_dataset, tmp_path):
    import json

    ds = DemoDataset(tiny_dataset)
    task = ds.episodes[0].task
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, tasks=(task,), head_steps=2, val_every=1,
                                                             checkpoint_every=1, state_noise_std=0.05))
    train(cfg, tiny_dataset, tmp_path, show_progress=False)
    split = json.loads((tmp_path / "split.json").read_text())
    assert split["train"] and all(ds.episodes[i].task == task for i in split["train"] + split["held_out"])


def test_aux_batch_trains_router_and_progress_on_the_first_samples(tiny_dataset):
    # The router and progress losses of a head step with aux_batch k are those of the batch's first k samples.
    cfg = load("tiny_test")
    torch.manual_seed(0)
    model = TaoDaModel(cfg.model)
    model.freeze_encoder()
    ds = DemoDataset(tiny_dataset)
    cache = build_feature_cache(model, ds, list(range(len(ds))))
    model.set_normalization(cache["state"], cache["chunk"])
    model.eval()
    batch = batch_from_cache(cache, torch.arange(64))
    head = {k: v[:16] for k, v in batch.items()}
    with torch.no_grad():
        _, part = model.head_loss(batch, torch.Generator().manual_seed(0), aux_samples=16)
        _, first = model.head_loss(head, torch.Generator().manual_seed(0))
        _, whole = model.head_loss(batch, torch.Generator().manual_seed(0))
    assert abs(part["L_route"] - first["L_route"]) < 1e-6 and abs(part["L_progress"] - first["L_progress"]) < 1e-6
    assert abs(part["L_route"] - whole["L_route"]) > 1e-6  # it is not the whole batch's
    assert abs(part["L_act"] - whole["L_act"]) < 1e-6  # the DAE still sees every sample


def test_encoder_from_a_checkpoint_takes_its_encoder_and_builds_new_caches(tiny_dataset, tmp_path):
    first = train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, head_steps=2, seed=5))
    train(cfg, tiny_dataset, tmp_path / "b", show_progress=False, encoder_from=first.checkpoint)
    a = load_checkpoint_tensors(first.checkpoint)
    b = load_checkpoint_tensors(tmp_path / "b/checkpoint")
    enc = [k for k in a if k.startswith("encoder.")]
    assert enc and all(torch.equal(a[k], b[k]) for k in enc)
    assert not (tmp_path / "b/cache/train.safetensors").is_symlink()  # built for this run, not linked
    assert any(not torch.equal(a[k], b[k]) for k in a if k.startswith("dae."))


def test_encoder_from_a_checkpoint_of_another_shape_is_refused(tiny_dataset, tmp_path):
    import pytest

    from taoda_policy.errors import CheckpointError

    first = train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, vl_dim=64))
    with pytest.raises(CheckpointError, match="encoder does not fit"):
        train(cfg, tiny_dataset, tmp_path / "b", show_progress=False, encoder_from=first.checkpoint)
