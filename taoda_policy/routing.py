"""DAIR: Dual-Arm Intent Routing (paper, Sec. "DAIR").

Stage 1 (`parse_arm_intent`): a rule parser maps *explicit arm expressions* ("left
arm", "right hand", "both arms", ...) to r̂_rule; expressions naming both arms take
precedence and give [1, 1]; no explicit expression gives the internal no-match code
[0, 0]. Spatial words alone ("the cup on the left", "left-hand side") never route:
they say where an object is, not which arm moves.

Stage 2 (`RouteHead`): E_norm = LayerNorm(E_VL); f = MHA(q, E_norm, E_norm) with a
learnable query q; an MLP gives 3 logits trained with L_route = −log p_c.

`hold_rule` is the paper's four-case equation that combines them with the progress
estimate p̂_t and the threshold τ_hold.
"""

from __future__ import annotations

import re
from typing import Literal

import torch
from torch import nn

from taoda_policy.constants import NO_MATCH

_ARM = r"(?:arm|hand|gripper|manipulator|effector)s?"
# "left-hand side", "right hand corner" are spatial descriptions, not arms.
_NOT_SPATIAL = r"(?![\s-]*(?:side|corner|edge|end|part|half|column|row|drawer|shelf|seat|door))"

_DUAL_PATTERNS = [
    re.compile(p)
    for p in (
        rf"\b(?:both|two|2)\s+(?:of\s+(?:your|the|its)\s+)?(?:{_ARM})\b",
        rf"\bboth\s+(?:the\s+|your\s+)?left\s+and\s+right\s+{_ARM}\b",
        rf"\b(?:the\s+|your\s+)?left\s+and\s+(?:the\s+|your\s+)?right\s+{_ARM}\b",
        rf"\b(?:the\s+|your\s+)?right\s+and\s+(?:the\s+|your\s+)?left\s+{_ARM}\b",
        r"\bdual[\s-]?(?:arms?|armed|hands?|handed)\b",
        r"\btwo[\s-](?:armed|handed)\b",
        r"\bbimanual(?:ly)?\b",
        rf"\beach\s+{_ARM}\b",
    )
]
_LEFT = re.compile(rf"\bleft[\s-]+{_ARM}\b{_NOT_SPATIAL}")
_RIGHT = re.compile(rf"\bright[\s-]+{_ARM}\b{_NOT_SPATIAL}")


def parse_arm_intent(instruction: str) -> tuple[int, int]:
    """Stage 1 of DAIR: r̂_rule from explicit arm expressions in `instruction`.

    Returns (1, 0) for a left-arm expression only, (0, 1) for a right-arm one only,
    (1, 1) when the instruction names both arms (a dual expression, or a left and a
    right expression together: dual takes precedence), and (0, 0) — the internal
    no-match code, meaning "ask stage 2" — when no explicit arm expression is present.
    """
    text = " ".join(instruction.lower().split())
    if any(p.search(text) for p in _DUAL_PATTERNS):
        return (1, 1)
    left = _LEFT.search(text) is not None
    right = _RIGHT.search(text) is not None
    if left and right:
        return (1, 1)
    if left:
        return (1, 0)
    if right:
        return (0, 1)
    return NO_MATCH


RouteDecisionSource = Literal["rule", "model", "held"]


def hold_rule(
    rule: tuple[int, int],
    model: tuple[int, int],
    previous: tuple[int, int] | None,
    progress: float,
    tau_hold: float,
) -> tuple[tuple[int, int], RouteDecisionSource]:
    """DAIR's routing rule with the progress-based hold (paper's four cases).

    rule: r̂_rule from `parse_arm_intent`; model: r̂_model = φ(argmax p);
    previous: r̂_{t-1}, or None when unavailable (first chunk of an episode);
    progress: p̂_t ∈ [0, 1]; tau_hold: τ_hold ∈ [0, 1].
    Returns (r̂_t, source) with source "rule", "model" or "held".
    """
    if tuple(rule) != NO_MATCH:
        return (int(rule[0]), int(rule[1])), "rule"
    if previous is None:
        return (int(model[0]), int(model[1])), "model"
    if progress <= tau_hold:
        return (int(model[0]), int(model[1])), "model"
    return (int(previous[0]), int(previous[1])), "held"


class RouteHead(nn.Module):
    """Stage 2 of DAIR: LayerNorm → MHA with a learnable query → MLP → 3 logits.

    Input E_VL (B, N, D) — the *unmasked* multimodal features — and a validity mask
    (B, N) bool (True = real token). Output logits (B, 3) over classes
    (left, right, dual); train with `route_loss` (L_route).
    """

    def __init__(self, dim: int, heads: int, hidden: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.query = nn.Parameter(torch.zeros(1, 1, dim))
        nn.init.normal_(self.query, std=0.02)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, 3))

    def forward(self, e_vl: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        e_norm = self.norm(e_vl)
        q = self.query.expand(e_vl.shape[0], -1, -1)
        f, _ = self.attn(q, e_norm, e_norm, key_padding_mask=~valid, need_weights=False)
        return self.mlp(f[:, 0])


def route_loss(logits: torch.Tensor, target_class: torch.Tensor) -> torch.Tensor:
    """L_route = −log p_c, averaged over the batch. logits (B, 3), target (B,) int64."""
    return nn.functional.cross_entropy(logits, target_class)
