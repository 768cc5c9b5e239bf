"""CLI (train → eval) end to end on tiny data; the optional SigLIP loader; the light client."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys

import pytest
import torch

from taoda_policy.cli import add_subcommands, build_parser, main


def test_cli_train_then_eval(tiny_dataset, tmp_path, capsys):
    assert main(["train", "--config", "tiny_test", "--data", str(tiny_dataset), "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 0
    ckpt = tmp_path / "run" / "checkpoint"
    assert (ckpt / "model.safetensors").is_file()
    assert main(["eval", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--out", str(tmp_path / "ev"),
                 "--router-steps", "5"]) == 0
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert set(m["routing"]) == {"stage2_every_frame", "dair_with_progress", "dair_without_progress"}
    assert set(m["instructions"]) == {"multi", "fixed"}
    # every held-out frame is scored (fewer than the 1,024 cap), and the report states the same MAE
    assert m["progress"]["samples"] == m["frames"]
    assert f"MAE of p̂: {m['progress']['mae']:.4f}" in (tmp_path / "ev" / "metrics.md").read_text()
    for arm in ("left", "right"):
        d = m["disturbance"][arm]
        assert d is None or d["ratio"] == pytest.approx(1.0, abs=1e-6)  # Dual-Tower: isolated by construction
    for png in ("confusion_dair_with_progress.png", "progress.png"):
        assert (tmp_path / "ev" / png).stat().st_size > 0
    assert "Routing per-class accuracy" in (tmp_path / "ev" / "metrics.md").read_text()
    # Data the checkpoint never saw: its own seeded split, not the checkpoint's held-out indices.
    from taoda_policy.data import open_dataset

    assert main(["eval", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--out", str(tmp_path / "ev2"),
                 "--router-steps", "5", "--held-out-fraction", "0.5"]) == 0
    m2 = json.loads((tmp_path / "ev2" / "metrics.json").read_text())
    assert m2["episodes"] == open_dataset(tiny_dataset).split(0, 0.5)[1] != m["episodes"]
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--out", str(tmp_path / "ev3"),
                 "--held-out-fraction", "1.5"]) == 2
    assert capsys.readouterr().err == "taoda: error: --held-out-fraction must be in (0, 1); got 1.5\n"
    assert not (tmp_path / "ev3").exists()


def test_eval_names_an_episode_the_data_lacks(tiny_dataset, tmp_path):
    from taoda_policy.errors import DatasetError
    from taoda_policy.evaluate import evaluate

    assert main(["train", "--config", "tiny_test", "--data", str(tiny_dataset), "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 0
    with pytest.raises(DatasetError, match="has .* episodes but the evaluation names episode 999"):
        evaluate(tmp_path / "run" / "checkpoint", tiny_dataset, tmp_path / "ev", episodes=[999])
    assert not (tmp_path / "ev").exists()


def test_cli_error_is_one_line(tmp_path, capsys):
    assert main(["train", "--config", "tiny_tset", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("taoda: error: unknown config 'tiny_tset'") and err.count("\n") == 1


def test_subcommands_mount_on_another_parser():
    parser = argparse.ArgumentParser(prog="restaurant")
    sub = parser.add_subparsers(dest="command")
    sub.add_parser("run")
    add_subcommands(sub)
    args = parser.parse_args(["eval", "--checkpoint", "c", "--data", "d", "--out", "o"])
    assert callable(args.func) and args.checkpoint == "c"
    assert build_parser().parse_args(["train", "--config", "x", "--data", "d", "--out", "o"]).command == "train"


def test_client_module_is_light():
    code = "import sys, taoda_policy.client; print('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"


@pytest.mark.skipif(importlib.util.find_spec("transformers") is None,
                    reason="optional dependency 'transformers' is not installed: the SigLIP loader cannot be exercised")
def test_siglip_loader_with_random_weights(tmp_path):
    from transformers import SiglipVisionConfig, SiglipVisionModel

    from taoda_policy.config import load
    from taoda_policy.hf_encoder import load_siglip_visual
    from taoda_policy.model import TaoDaModel

    conf = SiglipVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                              image_size=32, patch_size=8)
    torch.manual_seed(0)
    SiglipVisionModel(conf).save_pretrained(tmp_path / "siglip")
    cfg = load("tiny_test").model
    visual = load_siglip_visual(tmp_path / "siglip", cfg)
    tokens = visual(torch.zeros(2, 3, 64, 64, 3, dtype=torch.uint8))
    assert tokens.shape == (2, 3 * cfg.tokens_per_view, cfg.vl_dim)
    model = TaoDaModel(cfg, visual=visual)
    ids, mask = model.tokenizer.encode("serve the tea")
    e, v, _, _ = model.encode(torch.zeros(1, 3, 64, 64, 3, dtype=torch.uint8), torch.from_numpy(ids)[None],
                              torch.from_numpy(mask)[None], None)
    assert e.shape[1] == 3 * cfg.tokens_per_view + cfg.max_text_tokens


def test_siglip_loader_error_without_weights(tmp_path):
    from taoda_policy.config import load
    from taoda_policy.errors import EncoderError
    from taoda_policy.hf_encoder import load_siglip_visual

    with pytest.raises(EncoderError):
        load_siglip_visual(tmp_path / "missing", load("tiny_test").model)
