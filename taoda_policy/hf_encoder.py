"""Real SigLIP weights from a local directory, behind the `VisualTokenizer` interface.

`load_siglip_visual(path, cfg)` returns a module with the keypoint encoder's contract:
images (B, 3, H, W, 3) uint8 → tokens (B, 3·tokens_per_view, cfg.vl_dim). The SigLIP
vision tower runs frozen at its own resolution; its patch tokens are average-pooled to
`tokens_per_view` per view and linearly projected to D (the projection is trained with
the backbone). `transformers` is imported lazily: it is an optional dependency, and
this package must import without it. Pass the result as `TaoDaModel(cfg, visual=...)`.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from taoda_policy.config import ModelConfig
from taoda_policy.errors import EncoderError


class SiglipVisual(nn.Module):
    """Frozen SigLIP vision tower + pooling to few tokens + trainable projection."""

    def __init__(self, vision_model: nn.Module, image_size: int, hidden: int, cfg: ModelConfig, num_views: int = 3):
        super().__init__()
        self.vision = vision_model.eval().requires_grad_(False)
        self.image_size = image_size
        self.tokens_per_view = cfg.tokens_per_view
        self.out_dim = cfg.vl_dim
        self.proj = nn.Linear(hidden, cfg.vl_dim)
        self.view_embed = nn.Parameter(torch.zeros(num_views, 1, cfg.vl_dim))
        # SigLIP's normalisation: pixels in [-1, 1] (mean 0.5, std 0.5).

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, v = images.shape[:2]
        x = images.reshape(b * v, *images.shape[2:]).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        x = nn.functional.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear", align_corners=False)
        with torch.no_grad():
            patches = self.vision(pixel_values=x).last_hidden_state  # (B·V, P, hidden)
        pooled = nn.functional.adaptive_avg_pool1d(patches.transpose(1, 2), self.tokens_per_view).transpose(1, 2)
        tok = self.proj(pooled).reshape(b, v, self.tokens_per_view, self.out_dim) + self.view_embed
        return tok.reshape(b, v * self.tokens_per_view, self.out_dim)


def load_siglip_visual(path: str | Path, cfg: ModelConfig) -> SiglipVisual:
    """Load a SigLIP (or SigLIP-2) vision tower saved with `save_pretrained` at `path`."""
    try:
        import transformers  # noqa: F401  (optional dependency)
        from transformers import AutoConfig, SiglipVisionModel
    except ImportError:
        raise EncoderError("loading SigLIP weights needs the optional package 'transformers' (pip install transformers)") from None
    path = Path(path)
    if not path.is_dir():
        raise EncoderError(f"SigLIP weights directory does not exist: {path}")
    try:
        conf = AutoConfig.from_pretrained(str(path), local_files_only=True)
        vision_conf = getattr(conf, "vision_config", conf)
        model = SiglipVisionModel.from_pretrained(str(path), config=vision_conf, local_files_only=True)
    except Exception as exc:  # transformers raises OSError / ValueError / KeyError on bad dirs
        raise EncoderError(f"cannot load SigLIP weights from {path}: {exc}") from None
    return SiglipVisual(model, vision_conf.image_size, vision_conf.hidden_size, cfg)
