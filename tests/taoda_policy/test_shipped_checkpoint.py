"""The shipped checkpoints load through the checked loader and act sensibly on rendered frames.

The scenario's G1 policy (`dual_tower_tcp`) is fed the frames of a recorded expert episode of
steamer_delivery_left (a seed stream the training demonstrations never used): its route follows
the instruction, its progress estimate is low at the start and high at the end, and its first
chunk moves the left hand from where it is, not across the room.
"""

import numpy as np
import pytest
import torch

from taoda_policy.checkpoint import SHIPPED_CHECKPOINT
from taoda_policy.data import DemoDataset
from taoda_policy.policy import TaoDaPolicy

TCP_CHECKPOINT = SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"


@pytest.fixture(scope="module")
def steamer_episode(tmp_path_factory):
    from restaurant.demos import record

    out = tmp_path_factory.mktemp("demo")
    record(["steamer_delivery_left"], 1, seed=12345, out=out, show_progress=False)
    ds = DemoDataset(out)
    assert len(ds) == 1, "the expert failed its episode"
    return ds.episode(0)


def _observation(ep, t: int) -> dict[str, np.ndarray]:
    obs = {k: ep.images[k][t] for k in ("ego", "left_wrist", "right_wrist")}
    obs["left_state"], obs["right_state"] = ep.left_state[t], ep.right_state[t]
    obs["left_tcp"], obs["right_tcp"] = ep.tcp_state["left"][t], ep.tcp_state["right"][t]
    return obs


def test_task_space_checkpoint_on_a_rendered_episode(steamer_episode):
    torch.set_num_threads(1)
    policy = TaoDaPolicy.from_checkpoint(TCP_CHECKPOINT)
    assert policy.model.cfg.action_space == "tcp"
    ep = steamer_episode
    first, last = 0, ep.meta.length - 1
    chunk = policy.act(_observation(ep, first), ep.meta.instruction)
    assert chunk.space == "tcp" and chunk.left.shape == (16, 10)
    assert tuple(chunk.route) == (1, 0) and chunk.route_source == "rule"
    assert chunk.progress < 0.3
    # the first chunk starts near the left hand (TCP position, torso frame [m]); the right arm holds
    assert np.linalg.norm(chunk.left[0, :3] - ep.tcp_state["left"][first][:3]) < 0.05
    np.testing.assert_allclose(chunk.right[:, :9], np.repeat(ep.tcp_state["right"][first][None], 16, 0), atol=1e-5)
    # Replayed at its call period to the last frame (a policy with its own clock, model.time_input, has then
    # counted the steps it executed), the head reads the end as (nearly) done. What the policy publishes is
    # that estimate capped by its own history: it rises at most progress_rate per executed step. The capped
    # and the uncapped policy draw the same noise, so their chunks and raw estimates are the same.
    raw = TaoDaPolicy.from_checkpoint(TCP_CHECKPOINT, progress_cap=False)
    policy.reset()
    step = policy.progress_rate * policy.exec_steps
    published = 0.0
    for t in [*range(0, last, raw.exec_steps), last]:
        estimate = raw.act(_observation(ep, t), ep.meta.instruction).progress
        capped = policy.act(_observation(ep, t), ep.meta.instruction).progress
        assert capped == pytest.approx(min(estimate, published + step), abs=1e-6), t
        published = capped
    assert estimate > 0.7  # (the cap itself binds where a head jumps ahead: test_model_tcp.py)
    assert 0.005 < policy.progress_rate < 0.05  # 1 / (T_min - 1): the shortest demonstrations run 20-200 steps


def test_joint_space_checkpoint_acts():
    torch.set_num_threads(1)
    policy = TaoDaPolicy.from_checkpoint(SHIPPED_CHECKPOINT)
    assert policy.model.cfg.variant == "dual_tower"
    rng = np.random.default_rng(0)
    obs = {k: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for k in ("ego", "left_wrist", "right_wrist")}
    obs["left_state"] = np.zeros(8, np.float32)
    obs["right_state"] = np.zeros(8, np.float32)
    chunk = policy.act(obs, "with your left hand, put the steamer on the table")
    assert chunk.left.shape == (16, 8) and chunk.right.shape == (16, 8)
    assert tuple(chunk.route) == (1, 0) and chunk.route_source == "rule"
    # The inactive (right) arm holds its state.
    np.testing.assert_allclose(chunk.right[:, :7], 0.0, atol=1e-6)


def test_fewer_flow_steps_run_the_same_weights_on_a_coarser_integration(steamer_episode):
    """``flow_steps`` at load: the same weights integrate the flow in fewer Euler steps. The shipped checkpoint,
    trained with 10, runs 4 (README: closed loop 165/260 against 155 on 10, latency within 0.1 of a chunk). The
    chunks of 4 steps differ from those of 10 but stay close (the velocity field is trained at every time on the
    path), those of 1 step are farther off; a bad count is refused."""
    torch.set_num_threads(1)
    obs = _observation(steamer_episode, 0)
    chunks = {}
    for steps in (None, 10, 1):
        policy = TaoDaPolicy.from_checkpoint(TCP_CHECKPOINT, flow_steps=steps)
        assert policy.config.model.flow_steps == (steps or 4) == policy.model.cfg.flow_steps
        chunks[steps] = policy.act(obs, steamer_episode.meta.instruction).left
    gap4 = float(np.abs(chunks[None] - chunks[10])[:, :3].max())
    gap1 = float(np.abs(chunks[1] - chunks[10])[:, :3].max())
    assert 0.0 < gap4 < 0.05, gap4  # TCP positions [m]
    assert gap1 > gap4
    with pytest.raises(ValueError, match="flow_steps must be an int >= 1, got 0"):
        TaoDaPolicy.from_checkpoint(TCP_CHECKPOINT, flow_steps=0)
