"""Closed-loop wiring: a real (untrained, tiny) TAO-DA policy drives a G1 in the restaurant."""

import numpy as np
import pytest
import torch

from restaurant.closed_loop import PolicyRunConfig, evaluate_task, policy_driven
from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.experts.base import run_episode
from restaurant.experts.registry import EXPERTS
from taoda_policy.config import load
from taoda_policy.model import TaoDaModel
from taoda_policy.policy import TaoDaPolicy


@pytest.fixture(scope="module")
def env():
    e = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=300, n_guests=0))
    yield e
    e.close()


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    cfg = load("tiny_test")
    return TaoDaPolicy(TaoDaModel(cfg.model), cfg, seed=0)


def test_policy_drives_the_arms_and_is_scored(env, policy):
    r = evaluate_task(env, policy, "green_tea", [5], PolicyRunConfig(exec_steps=8))
    assert r.episodes == 1 and 0.0 <= r.route_accuracy <= 1.0
    # The rule parser routes explicit instructions; green tea's explicit phrasings name the left hand.
    assert sum(r.reasons.values()) == 1


def test_latency_delays_the_first_chunk(env, policy):
    seen = {}

    def on_step(env, rid, action, expert, k):
        seen[k] = expert._chunk is not None

    cls = policy_driven(EXPERTS["bottle_grasping"], policy, PolicyRunConfig(exec_steps=8, latency_s=0.3))
    run_episode(env, "bottle_grasping", 3, cls, on_step=on_step)
    # 0.3 s at 20 Hz: the chunk requested at step 0 arrives at step 6; the arms hold until then.
    assert not any(seen[k] for k in range(6)) and seen[6]


def test_bad_run_config_is_refused():
    with pytest.raises(ValueError, match="condition must be one of"):
        PolicyRunConfig(condition="windy")
    with pytest.raises(ValueError, match="latency_s must be >= 0"):
        PolicyRunConfig(latency_s=-1.0)


def test_inactive_disturbance_noises_only_the_inactive_arms_state_input(env, policy):
    seen = []

    class Recording:
        def reset(self):
            policy.reset()

        def act(self, observation, instruction):
            seen.append({k: np.array(v) for k, v in observation.items() if k.endswith("_state")})
            return policy.act(observation, "with your left hand, bring the green tea to the teapot")

    truth = []

    def on_step(env, rid, action, expert, k):
        if k % 8 == 0:
            r = env.robots[rid]
            truth.append({s: r.arm_state(env.data, s) for s in ("left", "right")} | {"ctrl": action.copy()})

    cfg = PolicyRunConfig(exec_steps=8, condition="inactive_disturbance", disturbance_std=0.1)
    run_episode(env, "green_tea", 5, policy_driven(EXPERTS["green_tea"], Recording(), cfg), on_step=on_step)
    n = min(len(seen), len(truth), 5)
    assert n >= 2
    for obs, t in zip(seen[:n], truth[:n]):
        np.testing.assert_array_equal(obs["left_state"], t["left"])  # green tea is left-arm: its state is clean
        assert np.abs(obs["right_state"][:7] - t["right"][:7]).max() > 1e-3  # the right arm's input is noised
    # the routed-out right arm keeps its joint targets (a noised observation must not walk it away)
    from agents.g1 import model as GM

    right = [t["ctrl"][GM.ACTION_ARM["right"]] for t in truth[1:n]]
    for a in right[1:]:
        np.testing.assert_allclose(a, right[0], atol=1e-6)
