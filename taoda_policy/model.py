"""`TaoDaModel`: encoder + DAIR stage 2 + DAE + task-progress head, and normalisation.

Data flow for one observation (B = batch):

    images (B, 3, 64, 64, 3) uint8 ─► visual tokens V (B, 3·tpv, D) ─┬─► VLM(V, E_lang)        = E_VL   (unmasked)
    instruction ─► tokens (B, L)  ───────────────────────────────────┴─► VLM(Mask(V, r), E_lang) = Ẽ_VL(r)
    E_VL  ─► RouteHead ─► 3 logits (L_route)
    Ẽ_VL(r), states ─► DAE (flow matching, L_act) ─► chunks (B, 2, H, 8) + DiT features H
    H, E_VL ─► ProgressHead (GRU, MHA) ─► p̂ ∈ [0, 1]

Action representation inside the DAE: joints as offsets from the current joint state
(a_t[:7] − s[:7]) [rad], the gripper as its absolute command, each dimension
standardised with dataset statistics held in buffers (saved in checkpoints). Outputs
are mapped back to absolute joint targets [rad] and clipped grippers in [0, 1].
In task space (`action_space = "tcp"`) the state per arm is [7 joints, gripper, TCP pose (9)]
and an action [TCP pose (9), gripper]; the TCP position is an offset from the current TCP
position [m], the 6-D rotation and the gripper absolute.
"""

from __future__ import annotations

import torch
from torch import nn

from taoda_policy.config import ModelConfig
from taoda_policy.dae import make_dae
from taoda_policy.encoder import VisionLanguageEncoder, freeze
from taoda_policy.routing import RouteHead, route_loss
from taoda_policy.tokenizer import Tokenizer


class ProgressHead(nn.Module):
    """Task-progress head: S = GRU(H); Z = MHA(S, E_VL, E_VL); p̂ = σ(MLP(Z_last)).

    feats (B, H, d) DiT temporal features; e_vl (B, N, D); valid (B, N) → p̂ (B,) ∈ [0, 1],
    regressed on normalised trajectory time t / (T − 1).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        p = cfg.progress_hidden
        self.gru = nn.GRU(cfg.dit_dim, p, batch_first=True)
        self.attn = nn.MultiheadAttention(p, cfg.vl_heads, kdim=cfg.vl_dim, vdim=cfg.vl_dim, batch_first=True)
        self.norm = nn.LayerNorm(p)
        self.out = nn.Sequential(nn.Linear(p, p), nn.GELU(), nn.Linear(p, 1))

    def forward(self, feats: torch.Tensor, e_vl: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        s, _ = self.gru(feats)
        z, _ = self.attn(s, e_vl, e_vl, key_padding_mask=~valid, need_weights=False)
        return torch.sigmoid(self.out(self.norm(s + z)[:, -1]))[:, 0]


TIME_SCALE_STEPS = 200.0
"""With `ModelConfig.time_input`, the elapsed control steps are read as steps / this (10 s at 20 Hz → 1)."""


class TaoDaModel(nn.Module):
    """The whole TAO-DA model for one `ModelConfig` (see the module docstring)."""

    def __init__(self, cfg: ModelConfig, visual: nn.Module | None = None):
        super().__init__()
        self.cfg = cfg
        self.tokenizer = Tokenizer(cfg.max_text_tokens, cfg.hash_buckets)
        self.encoder = VisionLanguageEncoder(cfg, self.tokenizer.vocab_size, visual)
        self.router = RouteHead(cfg.vl_dim, cfg.vl_heads, cfg.router_hidden)
        self.dae = make_dae(cfg)
        self.progress = ProgressHead(cfg)
        # Normalisation statistics, per arm (L, R) × 8 dims; set by `set_normalization`.
        sd, ad = cfg.arm_state_dim, cfg.arm_action_dim
        self.register_buffer("state_mean", torch.zeros(2, sd))
        self.register_buffer("state_std", torch.ones(2, sd))
        self.register_buffer("delta_mean", torch.zeros(2, ad))
        self.register_buffer("delta_std", torch.ones(2, ad))
        if cfg.state_input != "full":  # the arm-state dims the DAE reads (1) and hides (0); not saved: from the config
            keep = torch.zeros(cfg.arm_state_dim)
            keep[7] = 1.0  # the gripper
            if cfg.state_input == "no_position":
                keep[11:17] = 1.0  # the TCP's 6-D rotation
            self.register_buffer("state_keep", keep, persistent=False)
        if cfg.gt_context_dim:
            self.register_buffer("gt_mean", torch.zeros(cfg.gt_context_dim))
            self.register_buffer("gt_std", torch.ones(cfg.gt_context_dim))

    # --- normalisation -------------------------------------------------------------
    def set_normalization(self, states: torch.Tensor, chunks: torch.Tensor,
                          targets: torch.Tensor | None = None) -> None:
        """Fit the statistics: states (N, 2, S) raw, chunks (N, 2, H, A) raw targets."""
        # A floor on the spread keeps a nearly constant dimension from being amplified into noise;
        # task-space rotations and grippers live on [-1, 1], so their floor is higher.
        floor = 1e-2 if self.cfg.action_space == "tcp" else 1e-3
        self.state_mean.copy_(states.mean(0))
        self.state_std.copy_(states.std(0).clamp_min(floor))
        delta = self._delta(chunks, states)
        self.delta_mean.copy_(delta.mean(dim=(0, 2)))
        self.delta_std.copy_(delta.std(dim=(0, 2)).clamp_min(floor))
        if self.cfg.gt_context_dim:
            if targets is None:
                raise ValueError("a ground-truth-context model needs the ground-truth targets to normalise")
            if targets.shape[-1] != self.cfg.gt_context_dim:
                raise ValueError(f"model.gt_context_dim is {self.cfg.gt_context_dim} but the data's ground-truth targets "
                                 f"have {targets.shape[-1]} numbers")
            self.gt_mean.copy_(targets.mean(0))
            self.gt_std.copy_(targets.std(0).clamp_min(1e-3))

    def dae_context(self, e_route: torch.Tensor, valid_route: torch.Tensor,
                    targets: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """What the DAE is conditioned on: Ẽ_VL(r), or in the ceiling study the standardised ground truth
        (with ``gt_with_vision``: Ẽ_VL(r) and one more token, the ground truth zero-padded to vl_dim)."""
        if not self.cfg.gt_context_dim:
            return e_route, valid_route
        if targets is None:
            raise ValueError("this ceiling-study model is conditioned on ground truth; none was given")
        g = ((targets - self.gt_mean) / self.gt_std)[:, None]
        if self.cfg.gt_with_vision:
            g = nn.functional.pad(g, (0, e_route.shape[-1] - g.shape[-1]))
            return (torch.cat([e_route, g], dim=1),
                    torch.cat([valid_route, torch.ones(g.shape[:2], dtype=torch.bool)], dim=1))
        return g, torch.ones(g.shape[:2], dtype=torch.bool)

    def _offset_slices(self) -> tuple[slice, slice]:
        """(action dims taken as offsets, the state dims they are offsets from)."""
        if self.cfg.action_space == "tcp":
            return slice(0, 3), slice(8, 11)  # TCP position from the current TCP position
        return slice(0, 7), slice(0, 7)  # joint targets from the current joints

    def _delta(self, chunks: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        a, s = self._offset_slices()
        d = chunks.clone()
        d[..., a] = chunks[..., a] - states[:, :, None, s]
        return d

    def norm_state(self, states: torch.Tensor) -> torch.Tensor:
        """(B, 2, S) raw → standardised."""
        return (states - self.state_mean) / self.state_std

    def dae_state(self, states: torch.Tensor, steps: torch.Tensor | None) -> torch.Tensor:
        """What the DAE reads of the robot, per arm: (B, 2, S) raw states → (B, 2, S) standardised (the dims
        `state_input` hides zeroed), or with `time_input` (B, 2, S + 1), the elapsed control steps `steps` (B,)
        appended as steps / TIME_SCALE_STEPS."""
        s = self.norm_state(states)
        if self.cfg.state_input != "full":
            s = s * self.state_keep
        if not self.cfg.time_input:
            return s
        if steps is None:
            raise ValueError("this model reads the episode's elapsed steps (time_input); none were given")
        t = (steps.to(s.dtype) / TIME_SCALE_STEPS)[:, None, None].expand(-1, 2, 1)
        return torch.cat([s, t], dim=-1)

    def norm_chunk(self, chunks: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """Absolute chunks (B, 2, H, A) → standardised offsets (B, 2, H, A)."""
        return (self._delta(chunks, states) - self.delta_mean[:, None]) / self.delta_std[:, None]

    def denorm_chunk(self, x: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """Inverse of `norm_chunk`: → absolute targets (joints [rad] or TCP pose), gripper clipped to [0, 1]."""
        a, s = self._offset_slices()
        d = x * self.delta_std[:, None] + self.delta_mean[:, None]
        out = d.clone()
        out[..., a] = d[..., a] + states[:, :, None, s]
        g = self.cfg.gripper_index
        out[..., g] = d[..., g].clamp(0.0, 1.0)
        return out

    def hold_rows(self, state: torch.Tensor) -> torch.Tensor:
        """(B, 2, S) states → (B, 2, A) the action that holds each arm where it is."""
        if self.cfg.action_space == "tcp":
            return torch.cat([state[..., 8:17], state[..., 7:8]], dim=-1)
        return state[..., :8]

    # --- pieces --------------------------------------------------------------------
    def freeze_encoder(self) -> None:
        """Freeze the vision encoder and VL backbone (as the paper's frozen VLM)."""
        freeze(self.encoder)

    def head_parameters(self) -> list[nn.Parameter]:
        """Parameters trained on cached features: router, DAE, progress head."""
        return [*self.router.parameters(), *self.dae.parameters(), *self.progress.parameters()]

    def head_loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator,
                  route_weight: float = 1.0, progress_weight: float = 1.0,
                  aux_samples: int = 0) -> tuple[torch.Tensor, dict[str, float]]:
        """Loss of the heads on one batch of cached features.

        batch: e_full (B, N, D) unmasked E_VL; valid_full (B, N); e_route (B, N, D)
        Ẽ_VL(r) for the annotated route; valid_route (B, N); state (B, 2, 8);
        chunk (B, 2, H, 8) absolute targets; route (B, 2) float; route_class (B,)
        int64; progress (B,) in [0, 1]. Returns (total, parts) with parts L_route,
        L_act, L_FM^L, L_FM^R (mean over samples where active), L_progress.
        aux_samples > 0: the router and the progress head see only the batch's first
        aux_samples samples (they are small and learn fast; the DAE is what needs the samples).
        """
        k = aux_samples if 0 < aux_samples < batch["state"].shape[0] else batch["state"].shape[0]
        logits = self.router(batch["e_full"][:k], batch["valid_full"][:k])
        l_route = route_loss(logits, batch["route_class"][:k])
        s = self.dae_state(batch["state"], batch.get("frame"))
        a = self.norm_chunk(batch["chunk"], batch["state"])
        route = batch["route"]
        ctx, ctx_valid = self.dae_context(batch["e_route"], batch["valid_route"], batch.get("targets"))
        l_act, fm = self.dae.loss(a[:, 0], a[:, 1], s[:, 0], s[:, 1], ctx, ctx_valid, route, generator)
        total = l_act + route_weight * l_route
        parts = {"L_route": l_route.item(), "L_act": l_act.item(),
                 "L_FM^L": ((fm[:, 0] * route[:, 0]).sum() / route[:, 0].sum().clamp_min(1)).item(),
                 "L_FM^R": ((fm[:, 1] * route[:, 1]).sum() / route[:, 1].sum().clamp_min(1)).item()}
        if self.cfg.use_progress:
            # The progress head reads DiT features of the clean chunk without back-
            # propagating into the DAE: progress must not supervise an inactive tower.
            with torch.no_grad():
                feats = self.dae.features_at(a[:k, 0], a[:k, 1], s[:k, 0], s[:k, 1], ctx[:k], ctx_valid[:k],
                                             route[:k])
            p_hat = self.progress(feats, batch["e_full"][:k], batch["valid_full"][:k])
            l_prog = nn.functional.mse_loss(p_hat, batch["progress"][:k])
            total = total + progress_weight * l_prog
            parts["L_progress"] = l_prog.item()
        return total, parts

    @torch.no_grad()
    def encode(self, images: torch.Tensor, text_ids: torch.Tensor, text_mask: torch.Tensor,
               route: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ (E_VL, valid, Ẽ_VL(r), valid_r); route None gives Ẽ = E (no masking)."""
        vis = self.encoder.visual_tokens(images)
        e, v = self.encoder.fuse(vis, text_ids, text_mask, None)
        if route is None or bool((route > 0.5).all()):  # dual: no view is masked, Ẽ_VL(r) is E_VL itself
            return e, v, e, v
        er, vr = self.encoder.fuse(vis, text_ids, text_mask, route)
        return e, v, er, vr

    @torch.no_grad()
    def generate(self, e_route: torch.Tensor, valid_route: torch.Tensor, e_full: torch.Tensor,
                 valid_full: torch.Tensor, state: torch.Tensor, route: torch.Tensor,
                 generator: torch.Generator, targets: torch.Tensor | None = None,
                 noise_scale: float = 1.0, steps: torch.Tensor | None = None,
                 noise: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample chunks: → (chunks (B, 2, H, 8) absolute, p̂ (B,)).

        noise: the flow's initial (x_L, x_R), each (B, H, A), already scaled (then `generator` and
        `noise_scale` are not used); None draws it from `generator`.
        An inactive arm's rows repeat its current state (hold position).
        """
        s = self.dae_state(state, steps)
        ctx, ctx_valid = self.dae_context(e_route, valid_route, targets)
        x_l, x_r, feats = self.dae.sample(s[:, 0], s[:, 1], ctx, ctx_valid, route, self.cfg.flow_steps, generator,
                                          noise_scale, noise)
        chunks = self.denorm_chunk(torch.stack([x_l, x_r], dim=1), state)
        hold = self.hold_rows(state)[:, :, None, :].expand_as(chunks)
        chunks = torch.where(route[:, :, None, None] > 0.5, chunks, hold)
        if self.cfg.use_progress:
            p_hat = self.progress(feats, e_full, valid_full)
        else:
            p_hat = torch.zeros(state.shape[0])
        return chunks, p_hat
