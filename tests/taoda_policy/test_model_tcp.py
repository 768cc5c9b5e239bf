"""Task-space (TCP) actions and MLP DAE towers: shapes, the variants' isolation properties, the
ground-truth ceiling context, config overrides."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from taoda_policy.config import load, with_overrides
from taoda_policy.errors import ConfigError, ObservationError
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy

VARIANTS = ["single_tower", "dual_mask", "dual_tower"]


def tcp_cfg(variant: str, **model):
    cfg = load("tiny_tcp_test")
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, variant=variant, **model))


def randomised(variant: str, **model) -> TaoDaModel:
    torch.manual_seed(0)
    m = TaoDaModel(tcp_cfg(variant, **model).model).eval()
    with torch.no_grad():  # the output layers start at zero; give every path weight
        for p in m.dae.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    return m


def inputs(m: TaoDaModel, b: int = 4):
    g = torch.Generator().manual_seed(0)
    h, a, s, n = m.cfg.horizon, m.cfg.arm_action_dim, m.cfg.arm_state_dim, 3 * m.cfg.tokens_per_view + 4
    return dict(x_l=torch.randn(b, h, a, generator=g), x_r=torch.randn(b, h, a, generator=g),
                tau=torch.rand(b, generator=g), s_l=torch.randn(b, s, generator=g), s_r=torch.randn(b, s, generator=g),
                ctx=torch.randn(b, n, m.cfg.vl_dim, generator=g), ctx_valid=torch.ones(b, n, dtype=torch.bool))


def tcp_observation(fake_observation, seed=0):
    obs = fake_observation(seed)
    rng = np.random.default_rng(seed)
    for side in ("left", "right"):
        obs[f"{side}_tcp"] = np.r_[rng.uniform(-0.5, 0.5, 3), 1, 0, 0, 0, 1, 0].astype(np.float32)
    return obs


@pytest.mark.parametrize("variant", VARIANTS)
def test_task_space_chunk_from_a_fake_observation(variant, fake_observation):
    cfg = tcp_cfg(variant)
    policy = TaoDaPolicy(TaoDaModel(cfg.model), cfg)
    obs = tcp_observation(fake_observation)
    chunk = policy.act(obs, "pick up the bottle with your right hand")
    assert chunk.space == "tcp" and chunk.left.shape == (16, 10) and chunk.right.shape == (16, 10)
    assert chunk.route == (0, 1) and chunk.route_source == "rule"
    # The inactive left arm holds: its TCP pose and its gripper opening, every step.
    np.testing.assert_array_equal(chunk.left, np.tile(np.r_[obs["left_tcp"], obs["left_state"][7]], (16, 1)))
    # The active arm's position is an offset from its current TCP: with the untrained (zero) output
    # layers and no flow noise the offset is 0, so every row sits at the observed TCP position.
    quiet = TaoDaPolicy(TaoDaModel(cfg.model), cfg, noise_scale=0.0)
    still = quiet.act(obs, "pick up the bottle with your right hand")
    np.testing.assert_allclose(still.right[:, :3], np.tile(obs["right_tcp"][:3], (16, 1)), atol=1e-6)
    assert not np.allclose(chunk.right[:, :3], still.right[:, :3])  # with noise the flow starts elsewhere


def test_episode_noise_starts_every_chunk_of_an_episode_from_the_same_draw(fake_observation):
    """--noise episode: with the untrained (zero) output layers a chunk is its initial noise moved by
    nothing, so the same observation gives the same chunk every time; fresh noise gives new ones."""
    cfg = tcp_cfg("dual_tower")
    model = TaoDaModel(cfg.model)
    obs = tcp_observation(fake_observation)
    instr = "pick up the bottle with your right hand"
    same = TaoDaPolicy(model, cfg, seed=3, noise="episode")
    a, b = same.act(obs, instr), same.act(obs, instr)
    np.testing.assert_array_equal(a.right, b.right)
    fresh = TaoDaPolicy(model, cfg, seed=3)
    c, d = fresh.act(obs, instr), fresh.act(obs, instr)
    np.testing.assert_array_equal(a.right, c.right)  # the episode's draw is the fresh stream's first one
    assert not np.allclose(c.right, d.right)
    with pytest.raises(ValueError, match="noise must be one of"):
        TaoDaPolicy(model, cfg, noise="sometimes")


def test_a_task_space_checkpoint_needs_the_tcp_poses(fake_observation):
    cfg = tcp_cfg("dual_tower")
    policy = TaoDaPolicy(TaoDaModel(cfg.model), cfg)
    with pytest.raises(ObservationError, match="missing left_tcp: this checkpoint acts in task space"):
        policy.act(fake_observation(), "serve the tea")


@pytest.mark.parametrize("route,active", [((1.0, 0.0), 0), ((0.0, 1.0), 1)])
def test_mlp_dual_mask_output_ignores_the_inactive_arm(route, active):
    m = randomised("dual_mask")
    inp = inputs(m)
    r = torch.tensor([route] * 4)
    other = "r" if active == 0 else "l"
    pert = dict(inp, **{f"s_{other}": inp[f"s_{other}"] + 5.0, f"x_{other}": inp[f"x_{other}"] + 5.0})
    torch.testing.assert_close(m.dae.velocity(**pert, route=r)[active], m.dae.velocity(**inp, route=r)[active],
                               rtol=0, atol=1e-6)
    both = torch.ones(4, 2)  # in dual mode the other arm does reach it
    assert not torch.allclose(m.dae.velocity(**pert, route=both)[active], m.dae.velocity(**inp, route=both)[active],
                              atol=1e-4)


def test_mlp_single_tower_is_not_isolated():
    m = randomised("single_tower")
    inp = inputs(m)
    r = torch.tensor([[1.0, 0.0]] * 4)
    pert = dict(inp, s_r=inp["s_r"] + 5.0)
    assert not torch.allclose(m.dae.velocity(**pert, route=r)[0], m.dae.velocity(**inp, route=r)[0], atol=1e-4)


def test_mlp_dual_tower_inactive_tower_gets_zero_gradient():
    m = randomised("dual_tower").train()
    inp = inputs(m, b=6)
    g = torch.Generator().manual_seed(3)
    l_act, _ = m.dae.loss(inp["x_l"], inp["x_r"], inp["s_l"], inp["s_r"], inp["ctx"], inp["ctx_valid"],
                          torch.tensor([[1.0, 0.0]] * 6), g)
    l_act.backward()
    assert all(p.grad is None or torch.count_nonzero(p.grad) == 0 for p in m.dae.towers["right"].parameters())
    assert any(p.grad is not None and torch.count_nonzero(p.grad) > 0 for p in m.dae.towers["left"].parameters())


def test_task_space_offsets_round_trip():
    m = TaoDaModel(tcp_cfg("dual_tower").model)
    g = torch.Generator().manual_seed(0)
    states, chunks = torch.randn(50, 2, 17, generator=g), torch.randn(50, 2, 16, 10, generator=g)
    chunks[..., 9] = chunks[..., 9].clamp(0, 1)
    m.set_normalization(states, chunks)
    back = m.denorm_chunk(m.norm_chunk(chunks, states), states)
    torch.testing.assert_close(back, chunks, atol=1e-4, rtol=1e-4)
    # The position is an offset from the current TCP position (state dims 8:11), not from the joints.
    d = m._delta(chunks, states)
    torch.testing.assert_close(d[..., :3], chunks[..., :3] - states[:, :, None, 8:11])


def test_ground_truth_context_needs_ground_truth(fake_observation):
    cfg = tcp_cfg("dual_tower", gt_context_dim=5)
    policy = TaoDaPolicy(TaoDaModel(cfg.model), cfg)
    obs = tcp_observation(fake_observation)
    with pytest.raises(ObservationError, match="ground-truth ceiling model"):
        policy.act(obs, "serve the tea")
    obs["ground_truth"] = np.zeros(5, np.float32)
    assert policy.act(obs, "serve the tea").left.shape == (16, 10)


def test_ground_truth_beside_vision_reaches_the_towers_with_the_vision_features():
    """The perception study's head reads Ẽ_VL(r) and the ground truth: changing either changes the velocity."""
    m = randomised("dual_tower", gt_context_dim=5, gt_with_vision=True)
    x = inputs(m)
    route = torch.ones(4, 2)
    gt = torch.randn(4, 5, generator=torch.Generator().manual_seed(3))

    def velocity(ctx, targets):
        c, v = m.dae_context(ctx, x["ctx_valid"], targets)
        return m.dae.velocity(x["x_l"], x["x_r"], x["tau"], x["s_l"], x["s_r"], c, v, route)[0]

    base = velocity(x["ctx"], gt)
    assert not torch.allclose(base, velocity(x["ctx"], gt + 1.0))
    assert not torch.allclose(base, velocity(x["ctx"] + 1.0, gt))
    with pytest.raises(ValueError, match="gt_with_vision needs 0 < gt_context_dim"):
        tcp_cfg("dual_tower", gt_with_vision=True)


def test_overrides_name_the_run_and_refuse_unknown_fields():
    cfg = with_overrides(load("dual_tower_tcp"), ["train.episodes_per_task=50", "model.variant=dual_mask"])
    assert cfg.train.episodes_per_task == 50 and cfg.model.variant == "dual_mask"
    assert cfg.name == "dual_tower_tcp+train.episodes_per_task=50+model.variant=dual_mask"
    with pytest.raises(ConfigError) as exc:
        with_overrides(load("dual_tower_tcp"), ["train.episodes_per_tsk=5"])
    assert str(exc.value) == ("--set 'train.episodes_per_tsk=5': train config has no field 'episodes_per_tsk'; "
                              "did you mean 'episodes_per_task'?")
    with pytest.raises(ConfigError, match="expected model.FIELD=VALUE"):
        with_overrides(load("dual_tower_tcp"), ["episodes_per_task=5"])


def test_published_progress_rises_no_faster_than_the_demonstrations_did(fake_observation):
    """A frame that looks finished (the head says ~1) cannot end an episode that just began: the
    published progress climbs at most progress_rate per control step; without the cap it is the raw
    estimate, and a lower raw estimate passes through unchanged."""
    cfg = tcp_cfg("dual_tower")
    model = TaoDaModel(cfg.model)
    with torch.no_grad():
        model.progress.out[-1].bias.fill_(8.0)  # the head says "done" for everything: sigmoid(8) = 0.9997
    obs, instr = tcp_observation(fake_observation), "pick up the bottle with your right hand"
    raw = TaoDaPolicy(model, cfg, seed=1)
    assert raw.act(obs, instr).progress > 0.999
    rate = 1.0 / 83  # a shortest demonstration of 84 steps (the first DART checkpoint's)
    capped = TaoDaPolicy(model, cfg, seed=1, progress_rate=rate)
    per_chunk = rate * cfg.model.exec_steps
    got = [capped.act(obs, instr).progress for _ in range(12)]
    np.testing.assert_allclose(got[:10], per_chunk * np.arange(1, 11), rtol=1e-6)
    assert got[10] > 0.999 and got[11] > 0.999  # the cap has risen above the estimate: it passes as it is
    capped.reset()  # a new episode starts from nothing again
    assert capped.act(obs, instr).progress == pytest.approx(per_chunk)
    spawned = capped.spawn()  # a robot's own copy: the same weights and settings, its own state
    assert spawned.model is model and spawned.progress_rate == rate
    assert spawned.act(obs, instr).progress == pytest.approx(per_chunk)
    with torch.no_grad():
        model.progress.out[-1].bias.fill_(-8.0)  # a low estimate is published as it is
    low = TaoDaPolicy(model, cfg, seed=1, progress_rate=rate).act(obs, instr).progress
    assert low == pytest.approx(TaoDaPolicy(model, cfg, seed=1).act(obs, instr).progress) and low < per_chunk
    with pytest.raises(ValueError, match="progress_rate must be in"):
        TaoDaPolicy(model, cfg, progress_rate=-0.1)
    # a runner that calls it every 4 steps instead of the config's 8 halves the rise per call
    assert TaoDaPolicy(model, cfg, seed=1, progress_rate=rate, exec_steps=4).act(obs, instr).progress == pytest.approx(low)
    with torch.no_grad():
        model.progress.out[-1].bias.fill_(8.0)
    half = TaoDaPolicy(model, cfg, progress_rate=rate, exec_steps=4)
    assert half.act(obs, instr).progress == pytest.approx(rate * 4) and half.spawn().exec_steps == 4
    with pytest.raises(ValueError, match="exec_steps must be an int in"):
        TaoDaPolicy(model, cfg, exec_steps=0)


def test_chunk_blending_crossfades_the_rows_two_chunks_share(fake_observation):
    """blend_steps B: a chunk's first B rows are a_i new_i + (1 - a_i) prev_{exec+i}, a_i = (i+1)/(B+1),
    for the arm both chunks drive; the rest of the chunk, the first chunk of an episode and an arm
    the previous chunk did not drive are the flow's own rows."""
    cfg = tcp_cfg("dual_tower")
    model = randomised("dual_tower")
    obs = tcp_observation(fake_observation)
    instr = "pick up the bottle with your right hand"
    raw, blended = TaoDaPolicy(model, cfg, seed=5), TaoDaPolicy(model, cfg, seed=5, blend_steps=4)
    first, first_b = raw.act(obs, instr), blended.act(obs, instr)
    np.testing.assert_array_equal(first.right, first_b.right)  # nothing to blend with yet
    second, second_b = raw.act(obs, instr), blended.act(obs, instr)
    e = raw.exec_steps
    a = (np.arange(1, 5) / 5.0)[:, None]
    np.testing.assert_allclose(second_b.right[:4], a * second.right[:4] + (1 - a) * first.right[e:e + 4], atol=1e-6)
    np.testing.assert_array_equal(second_b.right[4:], second.right[4:])
    assert not np.allclose(second_b.right[:4], second.right[:4])  # the two samples differ: blending moved them
    np.testing.assert_array_equal(second_b.left, second.left)  # the inactive arm holds, unblended
    raw.reset(), blended.reset()
    np.testing.assert_array_equal(raw.act(obs, instr).right, blended.act(obs, instr).right)  # a new episode
    assert blended.spawn().blend_steps == 4
    with pytest.raises(ValueError, match="blend_steps must be an int in"):
        TaoDaPolicy(model, cfg, blend_steps=cfg.model.horizon)


class _Seen(TaoDaPolicy):
    """Keeps the K sampled chunks its consensus is taken over (the test reads what the policy chose from)."""

    def _consensus(self, samples):
        self.seen = samples.copy()
        return super()._consensus(samples)


def test_sample_consensus_takes_the_mean_or_the_medoid_of_k_draws_of_the_policys_stream(fake_observation):
    """samples K: K chunks from K consecutive draws of the policy's own noise stream, the first of them the
    chunk one draw gives; "mean" executes their row-wise mean, "medoid" the sample with the least summed
    distance to the others (columns in units of the training chunks' spread), "coherent" the one nearest
    the previous chunk's plan."""
    cfg = tcp_cfg("dual_tower")
    model = randomised("dual_tower")
    obs, instr = tcp_observation(fake_observation), "with both hands, put everything on table 0 into the bin"
    one = TaoDaPolicy(model, cfg, seed=5).act(obs, instr)
    mean, medoid = _Seen(model, cfg, seed=5, samples=4), _Seen(model, cfg, seed=5, samples=4, consensus="medoid")
    got_mean, got_medoid = mean.act(obs, instr), medoid.act(obs, instr)
    np.testing.assert_array_equal(mean.seen, medoid.seen)  # the same draws
    np.testing.assert_allclose(mean.seen[0, 1], one.right, atol=1e-5)  # the first draw is the lone chunk
    assert not np.allclose(mean.seen[0], mean.seen[1])
    np.testing.assert_allclose(got_mean.right, mean.seen[:, 1].mean(0), atol=1e-6)
    std = model.delta_std.numpy()[None, :, None, :]
    z = (mean.seen / std).reshape(4, -1)
    best = int(np.argmin([sum(np.linalg.norm(a - b) for b in z) for a in z]))
    np.testing.assert_array_equal(got_medoid.left, medoid.seen[best, 0])
    np.testing.assert_array_equal(got_medoid.right, medoid.seen[best, 1])
    assert mean.spawn().samples == 4 and medoid.spawn().consensus == "medoid"
    # "coherent": the first chunk is the medoid; the next is the draw whose first rows lie nearest the rows
    # the executed chunk planned for those steps.
    coherent = _Seen(model, cfg, seed=5, samples=4, consensus="coherent")
    first = coherent.act(obs, instr)
    np.testing.assert_array_equal(first.right, got_medoid.right)
    second = coherent.act(obs, instr)
    e, prev = coherent.exec_steps, np.stack([first.left, first.right])
    gap = [np.linalg.norm((c[:, :-e] - prev[:, e:]) / std[0]) for c in coherent.seen]
    np.testing.assert_array_equal(second.right, coherent.seen[int(np.argmin(gap)), 1])
    assert len(set(np.round(gap, 6))) == 4  # the draws differ: the choice is not a tie
    with pytest.raises(ValueError, match="samples must be an int >= 1"):
        TaoDaPolicy(model, cfg, samples=0)
    with pytest.raises(ValueError, match="consensus must be one of"):
        TaoDaPolicy(model, cfg, samples=2, consensus="mode")


def test_gripper_snap_closes_a_command_below_the_threshold_and_leaves_the_rest(fake_observation):
    """gripper_close_below g: every row's gripper command below g becomes 0 (closed); the arm's pose
    columns and commands at or above g are the flow's own."""
    cfg = tcp_cfg("dual_tower")
    model = randomised("dual_tower")
    h, a = cfg.model.horizon, cfg.model.arm_action_dim
    c = np.random.default_rng(0).uniform(-1, 1, (2, h, a)).astype(np.float32)
    c[..., -1] = np.linspace(0.0, 1.0, h, dtype=np.float32)  # commands from closed to open
    raw = TaoDaPolicy(model, cfg, seed=5)._finish(c.copy(), 0.5, (1, 1), "rule")
    snapped = TaoDaPolicy(model, cfg, seed=5, gripper_close_below=0.4)
    got = snapped._finish(c.copy(), 0.5, (1, 1), "rule")
    low = c[0, :, -1] < 0.4
    assert low.any() and (~low).any()
    for g, r in ((got.left, raw.left), (got.right, raw.right)):
        np.testing.assert_array_equal(g[:, :-1], r[:, :-1])
        np.testing.assert_array_equal(g[low, -1], 0.0)
        np.testing.assert_array_equal(g[~low, -1], r[~low, -1])
    assert not np.array_equal(got.right, raw.right)
    obs = tcp_observation(fake_observation)  # and through act: a chunk it returns holds no command in (0, g)
    chunk = TaoDaPolicy(model, cfg, seed=5, gripper_close_below=0.4).act(obs, "pick up the bottle with your right hand")
    assert not ((chunk.right[:, -1] > 0.0) & (chunk.right[:, -1] < 0.4)).any()
    assert snapped.spawn().gripper_close_below == 0.4
    with pytest.raises(ValueError, match="gripper_close_below must be in"):
        TaoDaPolicy(model, cfg, gripper_close_below=1.0)


@pytest.mark.parametrize("variant", VARIANTS)
def test_time_input_feeds_the_policys_own_count_of_executed_steps(variant, fake_observation):
    """With time_input the DAE reads the steps the policy has executed since its reset: the same
    observation and noise draw give another chunk one chunk later, and the first chunk again after a
    reset. Without it the two chunks are the same."""
    obs = tcp_observation(fake_observation)
    instr = "pick up the teapot with both hands"
    timed_model = randomised(variant, dae_backbone="mlp", time_input=True)
    timed = TaoDaPolicy(timed_model, tcp_cfg(variant, dae_backbone="mlp", time_input=True), seed=3, noise="episode")
    first, later = timed.act(obs, instr), timed.act(obs, instr)
    assert timed._steps == 2 * timed.exec_steps
    assert np.abs(first.right - later.right).max() > 1e-3 and np.abs(first.left - later.left).max() > 1e-3
    timed.reset()
    np.testing.assert_array_equal(timed.act(obs, instr).right, first.right)
    plain = TaoDaPolicy(randomised(variant, dae_backbone="mlp"), tcp_cfg(variant, dae_backbone="mlp"), seed=3,
                        noise="episode")
    np.testing.assert_array_equal(plain.act(obs, instr).right, plain.act(obs, instr).right)
    # Training reads the cache's frame index as the same count; a batch without it is refused.
    s = timed_model.dae_state(torch.zeros(2, 2, timed_model.cfg.arm_state_dim), torch.tensor([0, 200]))
    assert s.shape[-1] == timed_model.cfg.arm_state_dim + 1 and s[1, :, -1].tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="elapsed steps"):
        timed_model.dae_state(torch.zeros(2, 2, timed_model.cfg.arm_state_dim), None)


def test_time_input_needs_mlp_towers():
    with pytest.raises(ValueError, match="time_input needs dae_backbone 'mlp'"):
        tcp_cfg("dual_tower", dae_backbone="dit", time_input=True)


def test_time_input_trains_on_the_batchs_frame_index():
    """head_loss reads each sample's frame as its elapsed steps: the tower's weights on the time column get
    a gradient, and a batch without frames is refused."""
    m = randomised("dual_tower", time_input=True)
    m.train()
    g = torch.Generator().manual_seed(1)
    b, n = 8, 3 * m.cfg.tokens_per_view + m.cfg.max_text_tokens
    e = torch.randn(b, n, m.cfg.vl_dim, generator=g)
    valid = torch.ones(b, n, dtype=torch.bool)
    batch = {"e_full": e, "valid_full": valid, "e_route": e, "valid_route": valid,
             "state": torch.randn(b, 2, m.cfg.arm_state_dim, generator=g),
             "chunk": torch.randn(b, 2, m.cfg.horizon, m.cfg.arm_action_dim, generator=g),
             "route": torch.ones(b, 2), "route_class": torch.full((b,), 2, dtype=torch.int64),
             "progress": torch.rand(b, generator=g), "frame": torch.arange(b) * 40}
    loss, _ = m.head_loss(batch, torch.Generator().manual_seed(0))
    loss.backward()
    s = m.cfg.arm_state_dim
    assert float(m.dae.towers["left"].inp.weight.grad[:, s].abs().sum()) > 0  # column s: the time
    with pytest.raises(ValueError, match="elapsed steps"):
        m.head_loss({k: v for k, v in batch.items() if k != "frame"}, torch.Generator().manual_seed(0))


@pytest.mark.parametrize("state_input, seen", [("full", list(range(17))), ("no_position", [7, *range(11, 17)]),
                                                ("gripper", [7])])
def test_state_input_hides_the_arm_state_the_dae_is_not_to_read(state_input, seen):
    """What of each arm's state the DAE reads: moving a hidden dimension (the joints, the TCP position) moves
    nothing the DAE reads, a seen one (the gripper, the TCP rotation) does; the chunk stays an offset from the
    measured TCP position (denorm_chunk reads the raw state)."""
    m = randomised("dual_tower", dae_backbone="mlp", time_input=True, state_input=state_input)
    g = torch.Generator().manual_seed(4)
    states, steps = torch.randn(3, 2, m.cfg.arm_state_dim, generator=g), torch.tensor([0, 40, 80])
    base = m.dae_state(states, steps)
    for dim in range(m.cfg.arm_state_dim):
        moved = states.clone()
        moved[..., dim] += 1.0
        changed = not torch.equal(m.dae_state(moved, steps), base)
        assert changed == (dim in seen), (state_input, dim)
    chunk = torch.zeros(3, 2, m.cfg.horizon, m.cfg.arm_action_dim)
    moved = states.clone()
    moved[..., 8:11] += 1.0
    assert torch.allclose(m.denorm_chunk(chunk, moved)[..., :3] - m.denorm_chunk(chunk, states)[..., :3],
                          torch.ones(3, 2, m.cfg.horizon, 3))


def test_state_input_is_validated():
    with pytest.raises(ValueError, match="state_input must be one of"):
        tcp_cfg("dual_tower", dae_backbone="mlp", state_input="joints")
    with pytest.raises(ValueError, match="state_input 'no_position' needs action_space 'tcp'"):
        dataclasses.replace(load("dual_tower_default").model, state_input="no_position")


def test_a_ground_truth_context_of_another_width_than_the_data_is_refused_by_name():
    m = TaoDaModel(tcp_cfg("dual_tower", gt_context_dim=21).model)
    states, chunks = torch.randn(6, 2, m.cfg.arm_state_dim), torch.randn(6, 2, m.cfg.horizon, m.cfg.arm_action_dim)
    with pytest.raises(ValueError, match="gt_context_dim is 21 but the data's ground-truth targets have 22"):
        m.set_normalization(states, chunks, targets=torch.randn(6, 22))
