"""Vision encoder and VL backbone: the small stand-in for SigLIP + Eagle-2.5-VL.

`KeypointEncoder` (shared by the three views) is a CNN ending in a spatial softmax:
each of K feature maps becomes an expected image position (x, y) ∈ [-1, 1]², which
localises objects precisely (what made closed-loop control work on this CPU, FACTS).
A view's keypoints plus a pooled appearance vector become `tokens_per_view` tokens.

`VLBackbone` is a pre-LN transformer over [V_ego, V_L, V_R, E_lang] producing
E_VL (B, N, D), N = 3·tokens_per_view + max_text_tokens. A view can be masked at the
input (arm-conditioned view masking): its tokens are replaced by a learned mask token
*and* excluded as attention keys, and flagged invalid in the output mask, so they take
no part in the fusion used for action conditioning.

`pretrain_encoder` trains both on rendered frames against simulator targets (e.g.
object / end-effector positions in the camera frame) and task-id classification; the
result is frozen and its features cached (`taoda_policy.features`).
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np
import torch
from torch import nn

from taoda_policy.config import ModelConfig, scheduled_lr


class VisualTokenizer(Protocol):
    """What the backbone needs from a vision encoder (keypoint CNN or real SigLIP).

    forward(images (B, 3, H, W, 3) uint8) -> tokens (B, 3·tokens_per_view, out_dim).
    """

    tokens_per_view: int
    out_dim: int

    def __call__(self, images: torch.Tensor) -> torch.Tensor: ...


class SpatialSoftmax(nn.Module):
    """(B, K, h, w) feature maps → (B, K, 2) expected (x, y) ∈ [-1, 1] per map."""

    def __init__(self, h: int, w: int):
        super().__init__()
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1), persistent=False)
        # A learnable temperature lets the softmax sharpen around a single object.
        self.log_temp = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, k, h, w = x.shape
        att = torch.softmax(x.reshape(b, k, h * w) / self.log_temp.exp(), dim=-1)
        return att @ self.grid


class KeypointEncoder(nn.Module):
    """Spatial-softmax keypoint CNN shared by the three views.

    Input images (B, V, H, W, 3) uint8 RGB. Output tokens (B, V·tokens_per_view, D)
    with a per-view embedding added; `keypoints(images)` gives (B, V, K, 2) in [-1, 1].
    """

    def __init__(self, cfg: ModelConfig, num_views: int = 3):
        super().__init__()
        c, k = cfg.conv_channels, cfg.num_keypoints
        self.tokens_per_view = cfg.tokens_per_view
        self.out_dim = cfg.vl_dim
        self.num_views = num_views
        self.cnn = nn.Sequential(
            nn.Conv2d(3, c, 5, stride=2, padding=2), nn.GroupNorm(4 if c % 4 == 0 else 1, c), nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1), nn.ReLU(),
        )
        self.to_maps = nn.Conv2d(c, k, 1)
        half = cfg.image_size // 2
        self.softmax = SpatialSoftmax(half, half)
        self.proj = nn.Linear(2 * k + c, cfg.tokens_per_view * cfg.vl_dim)
        self.view_embed = nn.Parameter(torch.zeros(num_views, 1, cfg.vl_dim))
        nn.init.normal_(self.view_embed, std=0.02)

    def _features(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, v = images.shape[:2]
        x = images.reshape(b * v, *images.shape[2:]).permute(0, 3, 1, 2).float() / 255.0 - 0.5
        f = self.cnn(x)
        kp = self.softmax(self.to_maps(f))  # (B·V, K, 2)
        return kp, f.mean(dim=(2, 3))

    def keypoints(self, images: torch.Tensor) -> torch.Tensor:
        """(B, V, H, W, 3) uint8 → (B, V, K, 2) keypoint positions in [-1, 1]."""
        kp, _ = self._features(images)
        return kp.reshape(images.shape[0], images.shape[1], -1, 2)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, v = images.shape[:2]
        kp, pooled = self._features(images)
        tok = self.proj(torch.cat([kp.flatten(1), pooled], dim=-1))
        tok = tok.reshape(b, v, self.tokens_per_view, self.out_dim) + self.view_embed
        return tok.reshape(b, v * self.tokens_per_view, self.out_dim)


class VLBackbone(nn.Module):
    """Transformer over visual + language tokens → E_VL (B, N, D) and valid (B, N) bool."""

    def __init__(self, cfg: ModelConfig, vocab_size: int, num_visual_tokens: int):
        super().__init__()
        d = cfg.vl_dim
        self.num_visual_tokens = num_visual_tokens
        self.text_embed = nn.Embedding(vocab_size, d, padding_idx=0)
        self.text_pos = nn.Parameter(torch.zeros(1, cfg.max_text_tokens, d))
        self.vis_pos = nn.Parameter(torch.zeros(1, num_visual_tokens, d))
        self.mask_token = nn.Parameter(torch.zeros(1, 1, d))
        for p in (self.text_pos, self.vis_pos, self.mask_token):
            nn.init.normal_(p, std=0.02)
        layer = nn.TransformerEncoderLayer(d, cfg.vl_heads, dim_feedforward=2 * d, dropout=0.0,
                                           batch_first=True, norm_first=True, activation="gelu")
        self.layers = nn.TransformerEncoder(layer, cfg.vl_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)

    def forward(self, vis: torch.Tensor, vis_valid: torch.Tensor, text_ids: torch.Tensor,
                text_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """vis (B, Nv, D); vis_valid (B, Nv) bool (False = masked view token);
        text_ids (B, L) int64; text_mask (B, L) bool → (E_VL (B, Nv+L, D), valid (B, Nv+L))."""
        vis = torch.where(vis_valid[..., None], vis, self.mask_token.expand_as(vis)) + self.vis_pos
        txt = self.text_embed(text_ids) + self.text_pos[:, : text_ids.shape[1]]
        x = torch.cat([vis, txt], dim=1)
        valid = torch.cat([vis_valid, text_mask], dim=1)
        x = self.layers(x, src_key_padding_mask=~valid)
        return self.norm(x), valid


def view_valid_for_route(route: torch.Tensor, tokens_per_view: int) -> torch.Tensor:
    """Mask(V, r) of the paper as token validity: route (B, 2) {0,1} → (B, 3·tokens_per_view) bool.

    The ego view is always kept; the left / right wrist view is kept iff r_L / r_R = 1.
    route None-equivalent (all views) is `torch.ones(B, 2)`.
    """
    b = route.shape[0]
    views = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=route.device), route > 0.5], dim=1)
    return views.repeat_interleave(tokens_per_view, dim=1)


class VisionLanguageEncoder(nn.Module):
    """Visual tokenizer (shared by the 3 views) + VL backbone: the frozen E_VL producer."""

    def __init__(self, cfg: ModelConfig, vocab_size: int, visual: nn.Module | None = None):
        super().__init__()
        self.visual = visual if visual is not None else KeypointEncoder(cfg)
        self.tokens_per_view = int(self.visual.tokens_per_view)
        self.backbone = VLBackbone(cfg, vocab_size, 3 * self.tokens_per_view)

    def visual_tokens(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W, 3) uint8 → V (B, 3·tokens_per_view, D)."""
        return self.visual(images)

    def fuse(self, vis: torch.Tensor, text_ids: torch.Tensor, text_mask: torch.Tensor,
             route: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Ẽ_VL(r) = VLM(Mask(V, r), E_lang); route None → the unmasked E_VL."""
        if route is None:
            valid = torch.ones(vis.shape[:2], dtype=torch.bool, device=vis.device)
        else:
            valid = view_valid_for_route(route, self.tokens_per_view)
        return self.backbone(vis, valid, text_ids, text_mask)

    def forward(self, images: torch.Tensor, text_ids: torch.Tensor, text_mask: torch.Tensor,
                route: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        return self.fuse(self.visual_tokens(images), text_ids, text_mask, route)


def pretrain_encoder(
    encoder: VisionLanguageEncoder,
    frames: np.ndarray,
    text_ids: np.ndarray,
    text_mask: np.ndarray,
    targets: np.ndarray | None,
    task_ids: np.ndarray | None,
    num_tasks: int,
    steps: int,
    batch_size: int,
    lr: float,
    seed: int,
    weight_decay: float = 1e-4,
    on_step: Callable[[int, float], None] | None = None,
    from_vl: bool = False,
    lr_schedule: str = "constant",
    shift: int = 0,
) -> list[float]:
    """Pretrain `encoder` on rendered frames, then freeze it (requires_grad False, eval).

    frames: (N, 3, 64, 64, 3) uint8, the three views of N steps; text_ids / text_mask:
    (N, L) tokenized instructions; targets: (N, K) float32 simulator targets (e.g.
    object / end-effector positions in the camera frame [m]), regressed from the
    visual tokens after per-dimension standardisation (MSE); task_ids: (N,) int64 task
    ids classified from mean-pooled E_VL (cross-entropy). At least one of targets /
    task_ids is required. from_vl: regress the targets from E_VL's visual tokens instead of V,
    so that the fused features the DAE reads are the ones trained to localise. lr_schedule
    "cosine" decays the rate to 5% of lr at the last step; shift > 0 moves each view by a random
    whole number of pixels in [-shift, shift] per axis (edge-padded), a different shift per view
    and frame. Returns the per-step total loss.
    """
    if targets is None and task_ids is None:
        raise ValueError("pretrain_encoder needs targets or task_ids")
    n = frames.shape[0]
    g = torch.Generator().manual_seed(seed)
    d = encoder.backbone.norm.normalized_shape[0]
    nv = encoder.backbone.num_visual_tokens
    heads = nn.ModuleDict()
    if targets is not None:
        t = torch.as_tensor(targets, dtype=torch.float32)
        t_mean, t_std = t.mean(0), t.std(0).clamp_min(1e-6)
        t = (t - t_mean) / t_std
        heads["target"] = nn.Sequential(nn.Linear(nv * d, 128), nn.GELU(), nn.Linear(128, t.shape[1]))
    if task_ids is not None:
        tid = torch.as_tensor(task_ids, dtype=torch.int64)
        heads["task"] = nn.Linear(d, num_tasks)
    for m in heads.values():
        for p in m.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p, generator=g)
            else:
                nn.init.zeros_(p)
    params = list(encoder.parameters()) + list(heads.parameters())
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    encoder.train()
    frames_t = torch.as_tensor(frames)
    ids_t, mask_t = torch.as_tensor(text_ids), torch.as_tensor(text_mask)
    losses: list[float] = []
    for step in range(steps):
        for group in opt.param_groups:
            group["lr"] = scheduled_lr(lr_schedule, lr, step, steps)
        idx = torch.randint(0, n, (min(batch_size, n),), generator=g)
        batch = frames_t[idx]
        if shift:
            batch = shift_views(batch, shift, g)
        vis = encoder.visual_tokens(batch)
        loss = torch.zeros(())
        e, valid = encoder.fuse(vis, ids_t[idx], mask_t[idx]) if (from_vl or "task" in heads) else (None, None)
        if "target" in heads:
            src = e[:, :nv] if from_vl else vis
            loss = loss + nn.functional.mse_loss(heads["target"](src.flatten(1)), t[idx])
        if "task" in heads:
            pooled = (e * valid[..., None]).sum(1) / valid.sum(1, keepdim=True)
            loss = loss + nn.functional.cross_entropy(heads["task"](pooled), tid[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
        if on_step is not None:
            on_step(step, losses[-1])
    freeze(encoder)
    return losses


def shift_views(frames: torch.Tensor, shift: int, generator: torch.Generator) -> torch.Tensor:
    """(B, V, H, W, C) uint8 views, each moved by its own random (dy, dx) in [-shift, shift] pixels,
    the border repeated (the random-shift augmentation of DrQ and Diffusion Policy)."""
    b, v, h, w, c = frames.shape
    padded = torch.nn.functional.pad(frames.permute(0, 1, 4, 2, 3).reshape(b * v, c, h, w).float(),
                                     (shift, shift, shift, shift), mode="replicate")
    off = torch.randint(0, 2 * shift + 1, (b * v, 2), generator=generator)
    rows = off[:, :1] + torch.arange(h)[None]  # (B·V, H)
    cols = off[:, 1:] + torch.arange(w)[None]  # (B·V, W)
    k = torch.arange(b * v)[:, None, None]
    out = padded.permute(0, 2, 3, 1)[k, rows[:, :, None], cols[:, None, :]]  # (B·V, H, W, C)
    return out.reshape(b, v, h, w, c).to(frames.dtype)


def freeze(module: nn.Module) -> None:
    """Freeze a module in place: no gradients, eval mode (as the paper's frozen VLM)."""
    module.requires_grad_(False)
    module.eval()
