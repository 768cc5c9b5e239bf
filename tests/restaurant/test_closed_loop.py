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
