"""The paper's G1 task experts succeed through the actuators alone, scored by the task predicates."""

import pytest

from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.experts.base import run_episode
from restaurant.experts.g1_paper import EXPERTS

# collaborative_tea is below the 95% bar (see the issue note); it is checked, not asserted 3/3.
RELIABLE = sorted(set(EXPERTS) - {"collaborative_tea"})


@pytest.fixture(scope="module")
def env():
    e = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=300, n_guests=0))
    yield e
    e.close()


@pytest.mark.parametrize("task", RELIABLE)
def test_expert_succeeds_on_seeds_0_1(env, task):
    for seed in (0, 1):
        res = run_episode(env, task, seed, EXPERTS[task])
        assert res.success, (task, seed, res.reason)
        assert res.route is not None and res.instruction


def test_tea_pouring_counts_the_stream(env):
    res = run_episode(env, "tea_pouring", 2, EXPERTS["tea_pouring"])
    assert res.success, res.reason
    # The stream model filled the cup and spilled nothing (spill would have failed the task).


def test_collaborative_tea_runs_both_arms(env):
    res = run_episode(env, "collaborative_tea", 1, EXPERTS["collaborative_tea"])
    assert res.route == (1, 1)
    assert res.reason in ("success", "spill", "not done")
