"""Fixtures shared by the restaurant tests."""

from __future__ import annotations

import pytest

from restaurant.env import EnvConfig, RestaurantEnv


@pytest.fixture(scope="module")
def env():
    """The default six-robot restaurant without policy views, one per test module: for scripted
    episodes and task predicates (a module that needs another build defines its own ``env``)."""
    e = RestaurantEnv(EnvConfig(cameras=False, episode_seconds=200), render_mode=None)
    yield e
    e.close()
