"""DAE: the Dual-Arm Expert action heads (paper, Sec. "DAE"), flow matching on chunks.

Three variants behind one interface (`DAE.velocity`, `DAE.loss`, `DAE.sample`):

- `SingleTowerDAE`: one DiT over a unified state/action space: one state token of
  [s_L ⊕ s_R] (16-D) and H action tokens of [a_L,t ⊕ a_R,t] (16-D).
- `DualMaskDAE`: one shared DiT over the four groups
  X_in = [X_state^L, X_state^R, X_action^L, X_action^R] with the arm-mode attention
  mask M^(m) on self-attention (left mode: only left groups attend to each other;
  right symmetric; dual: all). Inactive-arm tokens attend only to themselves, which
  keeps every softmax row defined; their outputs are discarded (hold position).
- `DualTowerDAE`: two parameter-independent towers T_L, T_R, each with its own state
  encoder, action tokenizer, DiT and decoder. A tower runs only on the samples whose
  route selects it, so an inactive tower gets no supervision and exactly zero gradient.

Conditioning (our choice; the paper leaves it open): flow time τ through adaLN-Zero
(shift, scale, gate per block, as in DiT), and the routed multimodal context Ẽ_VL(r)
through cross-attention in every block (keys of masked view tokens are ignored).

Flow matching (π0 convention): x_τ = τ·a + (1 − τ)·ε, ε ~ N(0, I), target velocity
u = a − ε; inference integrates dx/dτ = v from τ = 0 (noise) to 1 with Euler steps.
Actions here are normalised chunks (B, H, 8) per arm (see `TaoDaModel`).
L_act = r_L·L_FM^L + r_R·L_FM^R, averaged over the batch.

Action tokens: each token of a tower carries `action_patch` consecutive steps of one arm
(8·patch numbers), so a tower attends over 1 + H / patch tokens instead of 1 + H. On this
CPU that is what lets the head see the data often enough (FACTS: "keep tokens few").
"""

from __future__ import annotations

import math

import torch
from torch import nn

from taoda_policy.config import ModelConfig

ARM_DIM = 8


def patch(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, H, 8) per-step actions → (B, H / p, 8·p) action tokens (p consecutive steps each)."""
    return x.reshape(x.shape[0], x.shape[1] // p, p * x.shape[2])


def unpatch(x: torch.Tensor, p: int) -> torch.Tensor:
    """Inverse of `patch`: (B, H / p, 8·p) → (B, H, 8)."""
    return x.reshape(x.shape[0], x.shape[1] * p, x.shape[2] // p)


_FREQS: dict[tuple[int, str], torch.Tensor] = {}


def _freqs(half: int, device: torch.device) -> torch.Tensor:
    """The embedding's frequencies (a constant per size: computed once, the same numbers every call)."""
    key = (half, str(device))
    f = _FREQS.get(key)
    if f is None:
        with torch.no_grad():
            f = _FREQS[key] = torch.exp(-math.log(1000.0) * torch.arange(half, dtype=torch.float32, device=device) / half)
    return f


def timestep_embedding(tau: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of flow time τ ∈ [0, 1]: (B,) → (B, dim)."""
    half = dim // 2
    ang = tau[:, None] * 1000.0 * _freqs(half, tau.device)[None]
    return torch.cat([ang.sin(), ang.cos()], dim=-1)


class DiTBlock(nn.Module):
    """adaLN-Zero DiT block with masked self-attention and cross-attention to context.

    x (B, N, d); cond (B, d); ctx (B, M, d); ctx_valid (B, M) bool;
    self_mask: None or (B·heads, N, N) bool, True = attention *blocked* (log 0 in M^(m)).
    """

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False)
        self.self_attn = nn.MultiheadAttention(d, heads, batch_first=True)
        self.norm_x = nn.LayerNorm(d)
        self.cross_attn = nn.MultiheadAttention(d, heads, batch_first=True)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False)
        self.mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.GELU(), nn.Linear(4 * d, d))
        self.ada = nn.Linear(d, 6 * d)
        nn.init.zeros_(self.ada.weight)  # adaLN-Zero: every block starts as the identity
        nn.init.zeros_(self.ada.bias)

    def forward(self, x, cond, ctx, ctx_valid, self_mask=None):
        sh1, sc1, g1, sh2, sc2, g2 = self.ada(nn.functional.silu(cond))[:, None].chunk(6, dim=-1)
        h = self.norm1(x) * (1 + sc1) + sh1
        h, _ = self.self_attn(h, h, h, attn_mask=self_mask, need_weights=False)
        x = x + g1 * h
        h, _ = self.cross_attn(self.norm_x(x), ctx, ctx, key_padding_mask=~ctx_valid, need_weights=False)
        x = x + h
        h = self.norm2(x) * (1 + sc2) + sh2
        return x + g2 * self.mlp(h)


class Tower(nn.Module):
    """One DiT tower: state encoder, action tokenizer, DiT blocks, action decoder.

    state (B, S, sd) normalised states (S state tokens), x (B, A, ad) noisy normalised
    action tokens, tau (B,), ctx (B, M, D_vl), ctx_valid (B, M), optional self-attention
    mask → (velocity (B, A, ad), action-token features (B, A, d)).
    `token_embed` (optional, (S + A, d)) is added after tokenization (e.g. arm ids).
    """

    def __init__(self, cfg: ModelConfig, state_dim: int, action_dim: int, num_state: int, num_action: int):
        super().__init__()
        d = cfg.dit_dim
        self.num_state = num_state
        self.state_enc = nn.Sequential(nn.Linear(state_dim, d), nn.GELU(), nn.Linear(d, d))
        self.action_tok = nn.Linear(action_dim, d)
        self.pos = nn.Parameter(torch.zeros(1, num_state + num_action, d))
        nn.init.normal_(self.pos, std=0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.ctx_proj = nn.Linear(cfg.vl_dim, d)
        self.blocks = nn.ModuleList(DiTBlock(d, cfg.dit_heads) for _ in range(cfg.dit_layers))
        self.norm_out = nn.LayerNorm(d, elementwise_affine=False)
        self.ada_out = nn.Linear(d, 2 * d)
        nn.init.zeros_(self.ada_out.weight)
        nn.init.zeros_(self.ada_out.bias)
        self.decoder = nn.Linear(d, action_dim)

    def forward(self, state, x, tau, ctx, ctx_valid, self_mask=None):
        d = self.pos.shape[-1]
        tokens = torch.cat([self.state_enc(state), self.action_tok(x)], dim=1) + self.pos
        cond = self.time_mlp(timestep_embedding(tau, d))
        c = self.ctx_proj(ctx)
        for blk in self.blocks:
            tokens = blk(tokens, cond, c, ctx_valid, self_mask)
        shift, scale = self.ada_out(nn.functional.silu(cond))[:, None].chunk(2, dim=-1)
        feats = self.norm_out(tokens[:, self.num_state:]) * (1 + scale) + shift
        return self.decoder(feats), feats


def arm_mode_mask(route: torch.Tensor, horizon: int) -> torch.Tensor:
    """M^(m) as a *blocked* mask: route (B, 2) → (B, N_tok, N_tok) bool, True = blocked.

    horizon: action tokens per arm (H / action_patch). Token order [state_L (1),
    state_R (1), action_L (horizon), action_R (horizon)]. Dual mode
    (r = [1,1]) blocks nothing; single-arm modes allow attention only within the active
    arm's groups; the inactive arm's tokens may attend only to themselves (diagonal),
    so softmax rows stay defined, and nobody attends to them.
    """
    arm = torch.tensor([0, 1] + [0] * horizon + [1] * horizon, device=route.device)  # 0 = L, 1 = R
    n = arm.numel()
    same_arm = arm[:, None] == arm[None, :]
    eye = torch.eye(n, dtype=torch.bool, device=route.device)
    act = route > 0.5  # (B, 2)
    tok_active = act[:, arm]  # (B, N)
    dual = act.all(dim=1)  # (B,)
    allowed_single = (same_arm[None] & tok_active[:, :, None] & tok_active[:, None, :]) | eye[None]
    allowed = torch.where(dual[:, None, None], torch.ones_like(allowed_single), allowed_single)
    return ~allowed


class DAE(nn.Module):
    """Common interface of the three DAE variants (normalised per-arm tensors).

    velocity(x_L, x_R (B, H, 8), tau (B,), s_L, s_R (B, 8), ctx (B, M, D), ctx_valid
    (B, M), route (B, 2) float) → (v_L, v_R (B, H, 8), feats (B, H / patch, d)); feats
    are the DiT temporal features H = [h_1..h_{H/patch}] (one per action token),
    averaged over the active arms.
    """

    horizon: int
    action_dim: int = ARM_DIM  # per-arm action width (8 joint, 10 task space)

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        raise NotImplementedError

    def loss(self, a_l, a_r, s_l, s_r, ctx, ctx_valid, route, generator: torch.Generator):
        """Flow-matching loss on normalised chunks a_L, a_R (B, H, 8).

        Returns (L_act scalar, per-arm per-sample L_FM (B, 2)); L_act =
        mean_b(r_L·L_FM^L + r_R·L_FM^R).
        """
        b = a_l.shape[0]
        eps_l = torch.randn(a_l.shape, generator=generator)
        eps_r = torch.randn(a_r.shape, generator=generator)
        tau = torch.rand(b, generator=generator)
        t = tau[:, None, None]
        v_l, v_r, _ = self.velocity(t * a_l + (1 - t) * eps_l, t * a_r + (1 - t) * eps_r, tau,
                                    s_l, s_r, ctx, ctx_valid, route)
        fm = torch.stack([((v_l - (a_l - eps_l)) ** 2).mean(dim=(1, 2)),
                          ((v_r - (a_r - eps_r)) ** 2).mean(dim=(1, 2))], dim=1)
        # Multiplying by r (not masking afterwards) keeps inactive terms out of the
        # gradient: their weight is exactly 0.
        l_act = (route * fm).sum(dim=1).mean()
        return l_act, fm

    @torch.no_grad()
    def sample(self, s_l, s_r, ctx, ctx_valid, route, steps: int, generator: torch.Generator, noise_scale: float = 1.0,
               noise: tuple[torch.Tensor, torch.Tensor] | None = None):
        """Integrate the flow from noise: → (a_L, a_R (B, H, 8) normalised, feats (B, H / patch, d)).

        feats are taken from one extra evaluation at τ = 1 on the final chunk, the
        same point at which the progress head is trained (`features_at`). noise_scale scales the
        initial noise (1: the trained prior; 0: the deterministic flow from 0). noise: the initial
        (x_L, x_R) itself, already scaled (each robot's own draw in a batch), instead of drawing it.
        """
        b = s_l.shape[0]
        if noise is not None:
            x_l, x_r = noise
        else:
            x_l = noise_scale * torch.randn((b, self.horizon, self.action_dim), generator=generator)
            x_r = noise_scale * torch.randn((b, self.horizon, self.action_dim), generator=generator)
        ctx = self.prepared(ctx, ctx_valid)  # what every flow step reads of the context, once per chunk
        for i in range(steps):
            tau = torch.full((b,), i / steps)
            v_l, v_r, _ = self.velocity(x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route)
            x_l, x_r = x_l + v_l / steps, x_r + v_r / steps
        return x_l, x_r, self.features_at(x_l, x_r, s_l, s_r, ctx, ctx_valid, route)

    def prepared(self, ctx: torch.Tensor, ctx_valid: torch.Tensor):
        """The context as :meth:`velocity` reads it, for a run of calls on the same context (sampling): the
        same values ``velocity`` would derive from it each call. The DiT towers read it as it is."""
        return ctx

    def features_at(self, a_l, a_r, s_l, s_r, ctx, ctx_valid, route):
        """DiT temporal features of a clean chunk (τ = 1): (B, H / patch, d)."""
        tau = torch.ones(a_l.shape[0])
        return self.velocity(a_l, a_r, tau, s_l, s_r, ctx, ctx_valid, route)[2]


def _mix(route: torch.Tensor, f_l: torch.Tensor, f_r: torch.Tensor) -> torch.Tensor:
    w = route / route.sum(dim=1, keepdim=True).clamp_min(1.0)
    return w[:, 0, None, None] * f_l + w[:, 1, None, None] * f_r


class SingleTowerDAE(DAE):
    """Single-Tower: both arms in one unified 16-D state/action space, one DiT."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.horizon = cfg.horizon
        self.patch = cfg.action_patch
        self.action_dim = cfg.arm_action_dim
        n = self.patch * self.action_dim
        self.tower = Tower(cfg, 2 * cfg.arm_state_dim, 2 * n, 1, cfg.horizon // self.patch)

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        p, n = self.patch, self.patch * self.action_dim
        x = torch.cat([patch(x_l, p), patch(x_r, p)], -1)  # one token: both arms' p steps
        v, feats = self.tower(torch.cat([s_l, s_r], -1)[:, None], x, tau, ctx, ctx_valid)
        return unpatch(v[..., :n], p), unpatch(v[..., n:], p), feats


class DualMaskDAE(DAE):
    """Dual-Mask: a shared DiT over [state_L, state_R, action_L, action_R] with M^(m)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.horizon = cfg.horizon
        self.patch = cfg.action_patch
        self.heads = cfg.dit_heads
        self.action_dim = cfg.arm_action_dim
        self.tower = Tower(cfg, cfg.arm_state_dim, self.patch * self.action_dim, 2, 2 * (cfg.horizon // self.patch))
        # Arm identity of each token group: the shared weights must know which arm a
        # token belongs to (the positional table alone would also do; this is explicit).
        self.arm_embed = nn.Parameter(torch.zeros(2, cfg.dit_dim))
        nn.init.normal_(self.arm_embed, std=0.02)

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        p = self.patch
        h = self.horizon // p  # action tokens per arm
        state = torch.stack([s_l, s_r], dim=1)  # (B, 2, S)
        x = torch.cat([patch(x_l, p), patch(x_r, p)], dim=1)  # (B, 2H/p, 8p)
        mask = arm_mode_mask(route, h).repeat_interleave(self.heads, dim=0)
        t = self.tower
        d = t.pos.shape[-1]
        arm = torch.tensor([0, 1] + [0] * h + [1] * h)
        tokens = torch.cat([t.state_enc(state), t.action_tok(x)], dim=1) + t.pos + self.arm_embed[arm]
        cond = t.time_mlp(timestep_embedding(tau, d))
        c = t.ctx_proj(ctx)
        for blk in t.blocks:
            tokens = blk(tokens, cond, c, ctx_valid, mask)
        shift, scale = t.ada_out(nn.functional.silu(cond))[:, None].chunk(2, dim=-1)
        feats = t.norm_out(tokens[:, 2:]) * (1 + scale) + shift
        v = t.decoder(feats)
        return unpatch(v[:, :h], p), unpatch(v[:, h:], p), _mix(route, feats[:, :h], feats[:, h:])


class DualTowerDAE(DAE):
    """Dual-Tower: parameter-independent towers T_L and T_R (strong decoupling)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.horizon = cfg.horizon
        self.patch = p = cfg.action_patch
        self.action_dim = cfg.arm_action_dim
        self.towers = nn.ModuleDict({side: Tower(cfg, cfg.arm_state_dim, p * self.action_dim, 1, cfg.horizon // p)
                                     for side in ("left", "right")})

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        outs, feats = [], []
        for k, (name, x, s) in enumerate((("left", x_l, s_l), ("right", x_r, s_r))):
            v = torch.zeros_like(x)
            f = x.new_zeros(x.shape[0], self.horizon // self.patch, self.towers[name].pos.shape[-1])
            sel = route[:, k] > 0.5
            if bool(sel.any()):
                # Only the selected samples enter the tower: an inactive tower is not
                # run at all, so its parameters get no supervision and zero gradient.
                vk, fk = self.towers[name](s[sel][:, None], patch(x[sel], self.patch), tau[sel], ctx[sel],
                                           ctx_valid[sel])
                v = v.index_put((sel,), unpatch(vk, self.patch))
                f = f.index_put((sel,), fk)
            outs.append(v)
            feats.append(f)
        return outs[0], outs[1], _mix(route, feats[0], feats[1])


# === MLP towers ==================================================================================
# The same three variants over residual MLPs instead of DiTs (`ModelConfig.dae_backbone = "mlp"`).
# On this 2-core CPU an MLP flow head trained on cached frozen features sees the data ~10x as
# often per second as a DiT head and reached far better closed-loop precision (FACTS: 78% vs 23%
# within 2 cm on a reach); the variants keep their defining property: Single-Tower mixes both
# arms in one network, Dual-Mask shares one network whose inactive-arm inputs are masked out
# (the arm-mode mask M^(m) on an MLP: nothing of the inactive arm reaches the active arm's
# output), Dual-Tower runs two parameter-independent networks.


def flat_context(ctx: torch.Tensor, ctx_valid: torch.Tensor, num_visual: int) -> torch.Tensor:
    """Ẽ_VL(r) (B, N, D) → (B, num_visual·D + D): the visual tokens flattened (masked ones zeroed),
    then the mean of the valid language tokens."""
    vis = (ctx[:, :num_visual] * ctx_valid[:, :num_visual, None]).flatten(1)
    txt, tv = ctx[:, num_visual:], ctx_valid[:, num_visual:, None].float()
    return torch.cat([vis, (txt * tv).sum(1) / tv.sum(1).clamp_min(1.0)], dim=1)


class ResBlock(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, d))

    def forward(self, x):
        return x + self.net(x)


class MlpTower(nn.Module):
    """Flow velocity of one group of arms: [state, noisy chunk, τ embedding, context] → velocity.

    state (B, sd), x (B, xd) flattened noisy chunk, tau (B,), ctx (B, cd) → (velocity (B, xd),
    features (B, hidden / d, d): the last hidden layer read as tokens for the progress head).
    """

    def __init__(self, cfg: ModelConfig, state_dim: int, x_dim: int, ctx_dim: int):
        super().__init__()
        h, self.d = cfg.mlp_hidden, cfg.dit_dim
        self.inp = nn.Linear(state_dim + x_dim + self.d + ctx_dim, h)
        self.blocks = nn.Sequential(*(ResBlock(h) for _ in range(cfg.mlp_layers)))
        self.norm = nn.LayerNorm(h)
        self.out = nn.Linear(h, x_dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, state, x, tau, ctx):
        # The modules' own operations called directly: the same numbers, without a module call per layer
        # (at batch 1 a flow step's cost is mostly that overhead; benchmarks/policy_latency.py).
        F = nn.functional
        z = F.gelu(F.linear(torch.cat([state, x, timestep_embedding(tau, self.d), ctx], dim=-1),
                            self.inp.weight, self.inp.bias))
        for block in self.blocks:
            norm, lin1, act, lin2 = block.net
            h = F.layer_norm(z, norm.normalized_shape, norm.weight, norm.bias, norm.eps)
            z = z + F.linear(F.gelu(F.linear(h, lin1.weight, lin1.bias), approximate=act.approximate),
                             lin2.weight, lin2.bias)
        z = F.layer_norm(z, self.norm.normalized_shape, self.norm.weight, self.norm.bias, self.norm.eps)
        return F.linear(z, self.out.weight, self.out.bias), z.reshape(z.shape[0], -1, self.d)


class _Flat:
    """A context already flattened (``flat_context``) for a run of velocity calls on it."""

    __slots__ = ("value",)

    def __init__(self, value: torch.Tensor) -> None:
        self.value = value


class _MlpDAE(DAE):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.horizon = cfg.horizon
        self.action_dim = cfg.arm_action_dim
        self.state_dim = cfg.dae_state_dim
        self.num_visual = 3 * cfg.tokens_per_view
        self.gt = cfg.gt_context_dim
        self.with_vision = cfg.gt_with_vision
        vision_dim = (self.num_visual + 1) * cfg.vl_dim
        self.ctx_dim = vision_dim + self.gt if self.with_vision else self.gt or vision_dim
        self.x_dim = cfg.horizon * self.action_dim

    def _ctx(self, ctx, ctx_valid):
        if isinstance(ctx, _Flat):  # already flattened for this run of calls (``prepared``)
            return ctx.value
        if self.gt and self.with_vision:  # Ẽ_VL(r), then the ground truth as its last (padded) token
            return torch.cat([flat_context(ctx[:, :-1], ctx_valid[:, :-1], self.num_visual),
                              ctx[:, -1, :self.gt]], dim=1)
        if self.gt:  # the ceiling study: ctx is (B, 1, gt) standardised ground truth
            return ctx[:, 0]
        return flat_context(ctx, ctx_valid, self.num_visual)

    def prepared(self, ctx, ctx_valid):
        return _Flat(self._ctx(ctx, ctx_valid))


class MlpSingleTowerDAE(_MlpDAE):
    """Single-Tower (MLP): one network over both arms' states and chunks."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.tower = MlpTower(cfg, 2 * self.state_dim, 2 * self.x_dim, self.ctx_dim)

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        b = x_l.shape[0]
        v, f = self.tower(torch.cat([s_l, s_r], -1), torch.cat([x_l.flatten(1), x_r.flatten(1)], -1), tau,
                          self._ctx(ctx, ctx_valid))
        return v[:, :self.x_dim].reshape(x_l.shape), v[:, self.x_dim:].reshape(b, *x_r.shape[1:]), f


class MlpDualMaskDAE(_MlpDAE):
    """Dual-Mask (MLP): one shared network; in a single-arm mode the inactive arm's state and chunk
    inputs are masked to zero and the mode is an input, so the active arm's output does not depend
    on the inactive arm (M^(m)); in dual mode both arms' inputs are seen."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.tower = MlpTower(cfg, 2 * self.state_dim + 2, 2 * self.x_dim, self.ctx_dim)

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        m_l, m_r = route[:, :1], route[:, 1:]
        state = torch.cat([s_l * m_l, s_r * m_r, route], -1)
        x = torch.cat([x_l.flatten(1) * m_l, x_r.flatten(1) * m_r], -1)
        v, f = self.tower(state, x, tau, self._ctx(ctx, ctx_valid))
        return v[:, :self.x_dim].reshape(x_l.shape), v[:, self.x_dim:].reshape(x_r.shape), f


class MlpDualTowerDAE(_MlpDAE):
    """Dual-Tower (MLP): parameter-independent networks T_L, T_R, each on its own arm."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.towers = nn.ModuleDict({side: MlpTower(cfg, self.state_dim, self.x_dim, self.ctx_dim)
                                     for side in ("left", "right")})
        self.feat_tokens = cfg.mlp_hidden // cfg.dit_dim
        self.d = cfg.dit_dim

    def velocity(self, x_l, x_r, tau, s_l, s_r, ctx, ctx_valid, route):
        c = self._ctx(ctx, ctx_valid)
        outs, feats = [], []
        for k, (name, x, s) in enumerate((("left", x_l, s_l), ("right", x_r, s_r))):
            v = torch.zeros_like(x)
            f = x.new_zeros(x.shape[0], self.feat_tokens, self.d)
            sel = route[:, k] > 0.5
            if bool(sel.all()):  # every row's tower runs (a robot's own chunk): no rows to pick
                vk, fk = self.towers[name](s, x.flatten(1), tau, c)
                v, f = vk.reshape(x.shape), fk
            elif bool(sel.any()):  # an inactive tower is not run: zero gradient, as with the DiT towers
                vk, fk = self.towers[name](s[sel], x[sel].flatten(1), tau[sel], c[sel])
                v = v.index_put((sel,), vk.reshape(-1, *x.shape[1:]))
                f = f.index_put((sel,), fk)
            outs.append(v)
            feats.append(f)
        return outs[0], outs[1], _mix(route, feats[0], feats[1])


def make_dae(cfg: ModelConfig) -> DAE:
    """The DAE variant named by `cfg.variant`, on the backbone named by `cfg.dae_backbone`."""
    if cfg.dae_backbone == "mlp":
        return {"single_tower": MlpSingleTowerDAE, "dual_mask": MlpDualMaskDAE,
                "dual_tower": MlpDualTowerDAE}[cfg.variant](cfg)
    return {"single_tower": SingleTowerDAE, "dual_mask": DualMaskDAE, "dual_tower": DualTowerDAE}[cfg.variant](cfg)
