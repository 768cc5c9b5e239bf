"""Courier and station-arm experts: each succeeds on seeds 0, 1, 2; the cook-time monitor counts honestly."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from restaurant.episode import run_episode
from restaurant.experts import arm as arm_expert
from restaurant.experts import courier as courier_expert
from restaurant.tasks import library as task_library
from restaurant.tasks.base import TaskState
from restaurant.tasks.registry import load
from worlds import constants as world_consts

COURIER_TASKS = sorted(courier_expert.EXPERTS)
ARM_TASKS = sorted(arm_expert.EXPERTS)



@pytest.mark.slow  # every courier and arm expert, one full episode each
@pytest.mark.parametrize("name", COURIER_TASKS + ARM_TASKS)
def test_expert_succeeds(env, name):
    cls = {**courier_expert.EXPERTS, **arm_expert.EXPERTS}[name]
    for seed in (0, 1, 2):
        r = run_episode(env, name, seed, cls)
        assert r.success, (name, seed, r.reason)


def _cook_expert(env, seed=0):
    t = load("cook_dumplings")
    p = t.resolve()
    env.reset(seed=seed)
    ex = arm_expert.CookDumplings(env, p["arm"], t, p, np.random.default_rng(seed))
    ex.setup()
    return t, p, ex


def test_the_cook_counter_counts_only_time_on_the_spot(env):
    t, p, ex = _cook_expert(env)
    counter = t.counter(env, p, p["arm"])  # the task's (the scorer's), not the expert's
    s = TaskState()
    for _ in range(20):  # the steamer starts off the spot: no cooking
        counter.update(env.data, s, 0.05)
    assert s.cook_seconds == 0.0
    ex.place(ex._target, ex.spot())
    for _ in range(20):
        counter.update(env.data, s, 0.05)
    assert s.cook_seconds == pytest.approx(1.0)
    assert not t.is_success(env.model, env.data, env.view, p, s)  # 1 s of 10 is not cooked
    ex.place(ex._target, ex.spot() + np.array([0.3, 0.0, 0.0]) * -1)  # moved off: the count stops
    counter.update(env.data, s, 0.05)
    assert s.cook_seconds == pytest.approx(1.0)
