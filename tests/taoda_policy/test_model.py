"""Model contracts over every DAE variant: shapes, mask isolation, zero gradient."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from taoda_policy.client import ActionChunk, BasePolicy
from taoda_policy.config import REGISTRY, load
from taoda_policy.dae import arm_mode_mask
from taoda_policy.errors import ObservationError
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy

VARIANTS = ["single_tower", "dual_mask", "dual_tower"]


def tiny(variant: str, action_patch: int = 1):
    cfg = load("tiny_test")
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, variant=variant, action_patch=action_patch))


def build(variant: str, seed: int = 0, action_patch: int = 1) -> TaoDaModel:
    torch.manual_seed(seed)
    return TaoDaModel(tiny(variant, action_patch).model).eval()


@pytest.mark.parametrize("action_patch", [1, 4])
@pytest.mark.parametrize("variant", VARIANTS)
def test_policy_shapes_from_fake_observation(variant, action_patch, fake_observation):
    cfg = tiny(variant, action_patch)
    policy = TaoDaPolicy(build(variant, action_patch=action_patch), cfg, seed=0)
    assert isinstance(policy, BasePolicy)
    obs = fake_observation()
    chunk = policy.act(obs, "pick up the bottle with your left hand")
    assert isinstance(chunk, ActionChunk)
    assert chunk.left.shape == (16, 8) and chunk.right.shape == (16, 8) and chunk.left.dtype == np.float32
    assert chunk.route == (1, 0) and chunk.route_source == "rule"
    # progress is the head's estimate from this observation, not a constant
    other = policy.act(fake_observation(1), "pick up the bottle with your left hand")
    assert isinstance(chunk.progress, float) and chunk.progress != other.progress
    policy.reset()
    # inactive arm holds its current state
    np.testing.assert_array_equal(chunk.right, np.repeat(obs["right_state"][None], 16, axis=0))
    assert np.all((chunk.left[:, 7] >= 0) & (chunk.left[:, 7] <= 1))
    policy.reset()
    chunk = policy.act(obs, "serve the tea")  # no arm expression → stage 2
    assert chunk.route_source == "model" and chunk.route in {(1, 0), (0, 1), (1, 1)}


def test_observation_errors(fake_observation):
    policy = TaoDaPolicy(build("dual_tower"), tiny("dual_tower"))
    obs = fake_observation()
    del obs["left_wrist"]
    with pytest.raises(ObservationError) as exc:
        policy.act(obs, "go")
    assert str(exc.value) == "observation is missing image 'left_wrist'"
    obs = fake_observation()
    obs["ego"] = obs["ego"].astype(np.float32)
    with pytest.raises(ObservationError) as exc:
        policy.act(obs, "go")
    assert str(exc.value) == "observation['ego'] must be (64, 64, 3) uint8; got (64, 64, 3) float32"


def _dae_inputs(model: TaoDaModel, b: int = 4, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    h, d, n = model.cfg.horizon, model.cfg.vl_dim, 10
    return dict(x_l=torch.randn(b, h, 8, generator=g), x_r=torch.randn(b, h, 8, generator=g),
                tau=torch.rand(b, generator=g), s_l=torch.randn(b, 8, generator=g), s_r=torch.randn(b, 8, generator=g),
                ctx=torch.randn(b, n, d, generator=g), ctx_valid=torch.ones(b, n, dtype=torch.bool))


def test_arm_mode_mask_structure():
    m = arm_mode_mask(torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]), horizon=2)  # tokens sL sR aL aL aR aR
    left_groups = [0, 2, 3]
    right_groups = [1, 4, 5]
    blocked_left = m[0]
    for i in left_groups:
        for j in range(6):
            assert bool(blocked_left[i, j]) == (j not in left_groups)
    for i in right_groups:  # inactive tokens: only themselves
        assert [not bool(x) for x in blocked_left[i]] == [j == i for j in range(6)]
    assert not m[2].any()  # dual: all groups attend to each other
    assert all(bool(m[1][i, j]) == (j not in right_groups) for i in right_groups for j in range(6))


def test_patch_round_trip():
    from taoda_policy.dae import patch, unpatch

    x = torch.arange(2 * 16 * 8, dtype=torch.float32).reshape(2, 16, 8)
    p = patch(x, 4)
    assert p.shape == (2, 4, 32)
    torch.testing.assert_close(p[0, 1], x[0, 4:8].reshape(-1))  # a token holds 4 consecutive steps
    torch.testing.assert_close(unpatch(p, 4), x)


@pytest.mark.parametrize("action_patch", [1, 4])
@pytest.mark.parametrize("route,active", [((1.0, 0.0), 0), ((0.0, 1.0), 1)])
def test_dual_mask_blocks_cross_arm_attention(route, active, action_patch):
    model = build("dual_mask", action_patch=action_patch)
    # adaLN-Zero starts as identity; randomise it so attention paths actually matter
    with torch.no_grad():
        for p in model.dae.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    inp = _dae_inputs(model)
    r = torch.tensor([route] * 4)
    base = model.dae.velocity(**inp, route=r)
    pert = dict(inp)
    inactive = "r" if active == 0 else "l"
    pert[f"s_{inactive}"] = inp[f"s_{inactive}"] + 5.0
    pert[f"x_{inactive}"] = inp[f"x_{inactive}"] + 5.0
    out = model.dae.velocity(**pert, route=r)
    torch.testing.assert_close(out[active], base[active], rtol=0, atol=1e-6)
    torch.testing.assert_close(out[2], base[2], rtol=0, atol=1e-6)  # progress features too
    # in dual mode the same perturbation does reach the other arm (the mask is what isolates)
    both = torch.ones(4, 2)
    assert not torch.allclose(model.dae.velocity(**pert, route=both)[active],
                              model.dae.velocity(**inp, route=both)[active], atol=1e-4)


def test_single_tower_is_not_isolated():
    model = build("single_tower")
    with torch.no_grad():
        for p in model.dae.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    inp = _dae_inputs(model)
    r = torch.tensor([[1.0, 0.0]] * 4)
    pert = dict(inp, s_r=inp["s_r"] + 5.0)
    assert not torch.allclose(model.dae.velocity(**pert, route=r)[0], model.dae.velocity(**inp, route=r)[0], atol=1e-4)


@pytest.mark.parametrize("action_patch", [1, 4])
@pytest.mark.parametrize("active,inactive,route", [("left", "right", (1.0, 0.0)), ("right", "left", (0.0, 1.0))])
def test_dual_tower_inactive_tower_gets_zero_gradient(active, inactive, route, action_patch):
    model = build("dual_tower", action_patch=action_patch).train()
    b = 6
    g = torch.Generator().manual_seed(0)
    h = model.cfg.horizon
    l_act, fm = model.dae.loss(torch.randn(b, h, 8, generator=g), torch.randn(b, h, 8, generator=g),
                               torch.randn(b, 8, generator=g), torch.randn(b, 8, generator=g),
                               torch.randn(b, 10, model.cfg.vl_dim, generator=g), torch.ones(b, 10, dtype=torch.bool),
                               torch.tensor([route] * b), g)
    l_act.backward()
    for p in model.dae.towers[inactive].parameters():
        assert p.grad is None or torch.count_nonzero(p.grad) == 0
    grads = [p.grad for p in model.dae.towers[active].parameters() if p.grad is not None]
    assert grads and any(torch.count_nonzero(x) > 0 for x in grads)


def test_dual_tower_mixed_batch_zero_gradient_from_inactive_samples():
    """A right-only sample contributes nothing to the left tower, even in a mixed batch."""
    model = build("dual_tower").train()
    g = torch.Generator().manual_seed(1)
    h, d = model.cfg.horizon, model.cfg.vl_dim
    args = [torch.randn(2, h, 8, generator=g), torch.randn(2, h, 8, generator=g), torch.randn(2, 8, generator=g),
            torch.randn(2, 8, generator=g), torch.randn(2, 10, d, generator=g), torch.ones(2, 10, dtype=torch.bool)]
    route = torch.tensor([[1.0, 0.0], [0.0, 1.0]])

    def left_grads(a_r_scale: float):
        model.zero_grad()
        a = list(args)
        a[1] = a[1] * a_r_scale
        model.dae.loss(*a, route, torch.Generator().manual_seed(5))[0].backward()
        return [p.grad.clone() for p in model.dae.towers["left"].parameters()]

    for x, y in zip(left_grads(1.0), left_grads(3.0)):
        torch.testing.assert_close(x, y)


def test_parameter_counts_of_registered_configs():
    counts = {name: sum(p.numel() for p in TaoDaModel(REGISTRY[name]().model).parameters()) for name in REGISTRY}
    assert counts["dual_tower_default"] > counts["dual_mask_default"]  # the towers duplicate the arm-level parts
    # A shipped checkpoint stays under 30 MB of float32 safetensors.
    assert all(c * 4 < 30e6 for c in counts.values())
