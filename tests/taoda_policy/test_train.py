"""Training: one head step lowers the loss; the full pipeline trains, resumes, evaluates."""

from __future__ import annotations

import dataclasses
import math
import re

import pytest
import torch

from taoda_policy.checkpoint import load_checkpoint
from taoda_policy.config import LR_FLOOR, load
from taoda_policy.data import DemoDataset
from taoda_policy.features import batch_from_cache, build_feature_cache
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy
from taoda_policy.train import head_lr, head_step, make_optimizer, train


def _tiny_model_and_batch(tiny_dataset, cfg):
    """A tiny model with a frozen encoder, normalised on the tiny dataset, and its first 64 cached samples."""
    torch.manual_seed(0)
    model = TaoDaModel(cfg.model)
    model.freeze_encoder()
    ds = DemoDataset(tiny_dataset)
    cache = build_feature_cache(model, ds, list(range(len(ds))))
    model.set_normalization(cache["state"], cache["chunk"])
    return model, batch_from_cache(cache, torch.arange(64))


def test_one_training_step_lowers_the_loss(tiny_dataset):
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, head_lr=1e-3))
    model, batch = _tiny_model_and_batch(tiny_dataset, cfg)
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


def test_train_resume_matches_uninterrupted_run(tiny_dataset, tmp_path, capsys):
    full = train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    # without bars (a log file) each stage says where it is: tiny_test validates at steps 10 and 20
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("cached train features of ") and lines[-1].startswith("train heads: step 20/20, loss ")
    assert "held-out loss" in lines[-1]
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
    # the checkpoint carries the fastest progress rise of the episodes it was trained on
    _, _, extra = load_checkpoint(tmp_path / "checkpoint")
    shortest = min(ds.episodes[i].length for i in split["train"])
    assert extra["progress_rate"] == pytest.approx(1.0 / (shortest - 1))
    assert TaoDaPolicy.from_checkpoint(tmp_path / "checkpoint").progress_rate == extra["progress_rate"]
    assert TaoDaPolicy.from_checkpoint(tmp_path / "checkpoint", progress_cap=False).progress_rate == 0.0


def test_aux_batch_trains_router_and_progress_on_the_first_samples(tiny_dataset):
    # The router and progress losses of a head step with aux_batch k are those of the batch's first k samples.
    model, batch = _tiny_model_and_batch(tiny_dataset, load("tiny_test"))
    model.eval()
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
    # an encoder-only run stops at its encoder; another run takes that file
    only = train("tiny_test", tiny_dataset, tmp_path / "c", show_progress=False, encoder_only=True)
    assert only.step == 0 and sorted(p.name for p in (tmp_path / "c").iterdir()) == [
        "encoder.safetensors", "run_config.json", "split.json"]
    train(cfg, tiny_dataset, tmp_path / "d", show_progress=False, encoder_from=tmp_path / "c/encoder.safetensors")
    d = load_checkpoint_tensors(tmp_path / "d/checkpoint")
    assert all(torch.equal(a[k], d[k]) for k in enc)  # same data, seed and config: the same encoder
    # ... or that run's folder, as the recipe names it (it has no caches yet: they are built for the new run)
    train(cfg, tiny_dataset, tmp_path / "e", show_progress=False, encoder_from=tmp_path / "c")
    e = load_checkpoint_tensors(tmp_path / "e/checkpoint")
    assert all(torch.equal(a[k], e[k]) for k in enc) and not (tmp_path / "e/cache/train.safetensors").is_symlink()


def test_a_linked_cache_is_used_only_for_the_episodes_it_holds(tiny_dataset, tmp_path, capsys):
    """--encoder-from a run on more data: its cache does not hold the new episodes, so only those are
    built (it used to be narrowed silently to the episodes both had), and the merged cache equals one
    built anew; on a subset of its data it is reused."""
    import json

    from safetensors.torch import load_file

    from taoda_policy.data import open_dataset
    from taoda_policy.synthetic import write_synthetic_dataset

    train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    more = write_synthetic_dataset(tmp_path / "more", num_episodes=6, length=20, seed=1)
    both = f"{tiny_dataset},{more}"
    capsys.readouterr()
    train("tiny_test", both, tmp_path / "b", show_progress=False, encoder_from=tmp_path / "a")
    b_cache = tmp_path / "b/cache/train.safetensors"
    assert not b_cache.is_symlink()  # written for this run's episodes, the linked one left as it was
    log = capsys.readouterr().out.splitlines()
    split = json.loads((tmp_path / "b/split.json").read_text())
    n_first = len(DemoDataset(tiny_dataset))
    assert len(log) >= 2
    for line, ids in zip(log, (split["train"], split["held_out"])):  # train, then held-out
        built, reused = map(int, re.match(r"cached \w+ features of (\d+) episodes \((\d+) reused\)", line).groups())
        # only what the linked caches lack is encoded: the first run held every one of its episodes
        # in one of its two caches, whichever split it had them in
        assert reused == sum(i < n_first for i in ids) and built == len(ids) - reused
    # the case that needs both caches read before either is rewritten: held out now, trained on then
    assert set(split["held_out"]) & set(json.loads((tmp_path / "a/split.json").read_text())["train"])
    model = TaoDaModel(load("tiny_test").model)
    model.encoder.load_state_dict(load_file(str(tmp_path / "a/encoder.safetensors")))
    fresh = build_feature_cache(model, open_dataset(both), split["train"],
                                frame_stride=load("tiny_test").train.frame_stride)
    merged = load_file(str(b_cache))
    assert fresh.keys() == merged.keys() and all(torch.equal(fresh[k], merged[k]) for k in fresh)
    held = json.loads((tmp_path / "b/cache/train.safetensors.json").read_text())["episodes"]
    assert sorted(map(int, held)) == split["train"] and any(i >= 12 for i in split["train"])
    assert str(more) in " ".join(held.values())
    a_side = json.loads((tmp_path / "a/cache/train.safetensors.json").read_text())
    assert all(str(more) not in k for k in a_side["episodes"].values())
    # A study on the first run's own data with fewer head steps reuses its cache (still a link).
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, head_steps=2))
    train(cfg, tiny_dataset, tmp_path / "c", show_progress=False, encoder_from=tmp_path / "a")
    assert (tmp_path / "c/cache/train.safetensors").is_symlink()


def test_encoder_from_a_checkpoint_of_another_shape_is_refused(tiny_dataset, tmp_path):
    import pytest

    from taoda_policy.errors import CheckpointError

    first = train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, vl_dim=64))
    with pytest.raises(CheckpointError, match="encoder does not fit"):
        train(cfg, tiny_dataset, tmp_path / "b", show_progress=False, encoder_from=first.checkpoint)


def test_heads_from_a_trained_run_start_a_second_schedule_from_its_heads(tiny_dataset, tmp_path):
    """--heads-from: a run whose heads start from another run's trained ones (a warm restart). With a learning
    rate of 1e-12 its checkpoint's heads are that run's (and differ from a fresh run's); the encoder is the run's
    own (here the same, --encoder-from); a model that differs is refused, naming the field."""
    import pytest

    from taoda_policy.errors import CheckpointError

    first = train("tiny_test", tiny_dataset, tmp_path / "a", show_progress=False)
    cfg = load("tiny_test")
    still = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, head_steps=2, head_lr=1e-12, seed=5))
    train(still, tiny_dataset, tmp_path / "b", show_progress=False, encoder_from=tmp_path / "a", heads_from=tmp_path / "a")
    train(still, tiny_dataset, tmp_path / "c", show_progress=False, encoder_from=tmp_path / "a")
    a, b, c = (load_checkpoint_tensors(tmp_path / f"{r}/checkpoint") for r in "abc")
    heads = [k for k in a if not k.startswith("encoder.")]
    assert any(k.startswith("dae.") for k in heads) and all(torch.allclose(a[k], b[k], atol=1e-8) for k in heads)
    assert any(not torch.allclose(a[k], c[k], atol=1e-3) for k in heads if k.startswith("dae."))
    other = dataclasses.replace(still, model=dataclasses.replace(cfg.model, router_hidden=16))
    with pytest.raises(CheckpointError, match="router_hidden"):
        train(other, tiny_dataset, tmp_path / "d", show_progress=False, heads_from=first.checkpoint)


def test_balanced_sampling_draws_every_task_equally_often():
    from taoda_policy.train import draw_rows, sample_weights

    task = torch.tensor([0] * 900 + [1] * 100)  # one task has 9x the frames of the other
    g = torch.Generator().manual_seed(0)
    assert sample_weights({"task": task}, False) is None
    uniform = task[draw_rows(1000, 20000, None, g)]
    balanced = task[draw_rows(1000, 20000, sample_weights({"task": task}, True), g)]
    assert abs(float((uniform == 1).float().mean()) - 0.1) < 0.01
    assert abs(float((balanced == 1).float().mean()) - 0.5) < 0.02
    rows = draw_rows(1000, 20000, sample_weights({"task": task}, True), g)
    assert len(torch.unique(rows[task[rows] == 1])) == 100  # within a task, every frame is drawn


def test_relative_targets_are_squashed_offsets_from_each_tcp():
    import numpy as np
    import pytest

    from taoda_policy.errors import DatasetError
    from taoda_policy.train import relative_targets

    t = np.zeros((1, 22), np.float32)
    t[0, 0:3] = (0.50, 0.10, 0.0)  # prop slot 0
    t[0, 15:18] = (0.48, 0.10, 0.03)  # left TCP: 2 cm behind, 3 cm above the prop
    t[0, 18:21] = (0.50, -0.40, 0.0)  # right TCP far away
    r = relative_targets(t)
    assert r.shape == (1, 18)
    np.testing.assert_allclose(r[0, 0:3], np.tanh(np.array([0.02, 0.0, -0.03]) / 0.05), atol=1e-6)
    assert r[0, 10] > 0.99  # right arm, slot 0, y: 50 cm away saturates
    with pytest.raises(DatasetError, match="22-number"):
        relative_targets(np.zeros((2, 21), np.float32))


def test_the_poured_tea_is_a_pretraining_target_only_when_asked():
    import numpy as np
    import pytest

    from taoda_policy.errors import DatasetError
    from taoda_policy.train import pretrain_targets

    t = np.arange(44, dtype=np.float32).reshape(2, 22)
    np.testing.assert_array_equal(pretrain_targets(t, tea=True), t)
    np.testing.assert_array_equal(pretrain_targets(t, tea=False), t[:, :21])  # the shipped recipe's 21
    other = np.zeros((2, 2), np.float32)  # another dataset's targets are used whole, and hold no tea
    np.testing.assert_array_equal(pretrain_targets(other, tea=False), other)
    with pytest.raises(DatasetError, match="pretrain_tea needs"):
        pretrain_targets(other, tea=True)


def test_view_shift_moves_each_view_by_at_most_the_shift():
    from taoda_policy.encoder import shift_views

    frames = torch.zeros((2, 3, 64, 64, 3), dtype=torch.uint8)
    frames[:, :, 32, 32] = 255  # one bright pixel per view
    out = shift_views(frames, 4, torch.Generator().manual_seed(0))
    assert out.shape == frames.shape and out.dtype == torch.uint8
    moved = set()
    for b in range(2):
        for v in range(3):
            ys, xs = torch.nonzero(out[b, v, :, :, 0], as_tuple=True)
            assert len(ys) == 1 and abs(int(ys[0]) - 32) <= 4 and abs(int(xs[0]) - 32) <= 4
            moved.add((int(ys[0]), int(xs[0])))
    assert len(moved) > 1  # views are shifted independently


def test_pretraining_with_relative_targets_cosine_and_shift_runs(tiny_dataset, tmp_path):
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, pretrain_lr_schedule="cosine",
                                                             pretrain_shift=2))
    r = train(cfg, tiny_dataset, tmp_path, show_progress=False, encoder_only=True)
    assert r.step == 0 and (tmp_path / "encoder.safetensors").is_file()


def test_merged_caches_are_in_episode_and_frame_order_and_must_share_fields():
    from taoda_policy.features import merge_caches

    def part(episodes, frames, extra=()):
        c = {"episode": torch.tensor(episodes), "frame": torch.tensor(frames),
             "x": torch.tensor([10 * e + f for e, f in zip(episodes, frames)], dtype=torch.float32)}
        c.update({k: torch.zeros(len(episodes)) for k in extra})
        return c

    merged = merge_caches([part([3, 3], [0, 2]), None, part([1, 1, 2], [0, 2, 0])])
    assert merged["episode"].tolist() == [1, 1, 2, 3, 3] and merged["frame"].tolist() == [0, 2, 0, 0, 2]
    assert merged["x"].tolist() == [10, 12, 20, 30, 32]  # every field moved with its row
    assert merge_caches([None]) is None
    with pytest.raises(ValueError, match=r"different fields cannot be merged: \['targets'\]"):
        merge_caches([part([1], [0]), part([2], [0], extra=("targets",))])


def test_time_jitter_scales_the_clock_the_heads_read_and_nothing_else(tiny_dataset):
    # train.time_jitter j: each sample's elapsed-steps input is scaled by exp(U(-j, j)); 0 leaves the batch as cached.
    cfg = load("tiny_test")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, dae_backbone="mlp", time_input=True))
    model, batch = _tiny_model_and_batch(tiny_dataset, cfg)
    seen = []
    real = model.head_loss

    def spy(b, *args, **kwargs):  # records what the real loss is given, then computes it
        seen.append({k: v.clone() for k, v in b.items()})
        return real(b, *args, **kwargs)

    model.head_loss = spy
    for jitter in (0.0, 0.3):
        c = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, time_jitter=jitter))
        head_step(model, make_optimizer(model, c), dict(batch), torch.Generator().manual_seed(0), c)
    exact, rough = seen
    assert torch.equal(exact["frame"], batch["frame"])
    frame = batch["frame"].to(torch.float32)
    moved = frame > 0
    ratio = rough["frame"][moved] / frame[moved]
    assert bool((ratio >= math.exp(-0.3) - 1e-6).all() and (ratio <= math.exp(0.3) + 1e-6).all())
    assert float(ratio.std()) > 0.05  # drawn per sample, not one factor for the batch
    for k in batch:
        if k != "frame":
            assert torch.equal(rough[k], batch[k]), k
    with pytest.raises(ValueError, match="time_jitter"):
        dataclasses.replace(cfg.train, time_jitter=-0.1)
