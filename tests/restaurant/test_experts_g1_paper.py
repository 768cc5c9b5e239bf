"""The paper's G1 task experts succeed through the actuators alone, scored by the task predicates."""

import pytest

from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.episode import run_episode
from restaurant.experts.g1_paper import EXPERTS
from restaurant.tasks.library import FILL_COUNT


@pytest.fixture(scope="module")
def env():
    e = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=300, n_guests=0))
    yield e
    e.close()


@pytest.mark.slow  # every paper-task expert, two full episodes each
@pytest.mark.parametrize("task", sorted(EXPERTS))
def test_expert_succeeds_on_seeds_0_1(env, task):
    for seed in (0, 1):
        res = run_episode(env, task, seed, EXPERTS[task])
        assert res.success, (task, seed, res.reason)
        assert res.route is not None and res.instruction


def _run_keeping_state(env, task, seed):
    """The episode's result and the task's own counts (TaskState, from the task's counter)."""
    from restaurant.episode import EpisodeStepper

    ep = EpisodeStepper(env, task, seed, EXPERTS[task])
    while not ep.step():
        pass
    return ep.result(), ep.state, ep.counter


def test_tea_pouring_counts_the_stream(env):
    res, state, counter = _run_keeping_state(env, "tea_pouring", 2)
    assert res.success, res.reason
    assert state.liquid_in_cup >= FILL_COUNT and state.spill_count == 0
    assert counter.stream.remaining < counter.stream.cfg.capacity - FILL_COUNT + 1


def test_collaborative_tea_pours_with_both_arms(env):
    res, state, _ = _run_keeping_state(env, "collaborative_tea", 1)
    assert res.route == (1, 1)
    assert res.success, res.reason
    assert state.liquid_in_cup >= FILL_COUNT
