"""G1 service experts: each runs through the actuators to its task's success on a few seeds."""

from __future__ import annotations

import numpy as np
import pytest

from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.experts import g1_service as S
from restaurant.experts.base import pick_robot, run_episode
from restaurant.tasks import library as L
from restaurant.tasks.registry import load


@pytest.fixture(scope="module")
def env():
    e = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=200), render_mode=None)
    yield e
    e.close()


@pytest.mark.parametrize("task", sorted(S.EXPERTS))
def test_expert_succeeds_on_three_seeds(env, task):
    for seed in range(3):
        r = run_episode(env, task, seed, S.EXPERTS[task])
        assert r.success, (task, seed, r.reason, r.params)
        assert r.robot.startswith("g1")


def test_a_courier_parameter_does_not_make_the_courier_the_performer(env):
    task = load("hand_to_courier")
    assert pick_robot(env, task, task.default_params()) == "g1_0"


def test_wipe_coverage_counts_only_a_closed_low_gripper_inside_the_strip(env):
    env.reset(seed=0)
    p = {"table": 1, "side": "left"}
    cov = L.WipeCoverage(env.view, p)
    lo, hi = L.wipe_area(env.view, p)
    top = env.view.layout.tables[1].height
    mid = (lo + hi) / 2
    assert cov.update(np.r_[mid, top + 0.02], closed=False) == 0.0  # open gripper: no wipe
    assert cov.update(np.r_[mid, top + 0.05], closed=True) == 0.0  # too high above the top
    assert cov.update(np.r_[hi + 0.2, top + 0.02], closed=True) == 0.0  # outside the strip
    one = cov.update(np.r_[mid, top + 0.02], closed=True)
    area = (hi - lo).prod()
    assert one == pytest.approx(np.pi * L.WIPE_RADIUS**2 / area, rel=0.1)
    # Sweeping lanes 6 cm apart over the whole strip covers all of it.
    for x in np.arange(lo[0], hi[0] + 0.03, 0.06):
        for y in np.linspace(lo[1], hi[1], 60):
            cov.update(np.array([x, y, top + 0.02]), closed=True)
    assert cov.fraction == 1.0
    # The left arm's strip is on the robot's left: world -y of a table served from its +x end.
    assert hi[1] < env.view.layout.tables[1].y
