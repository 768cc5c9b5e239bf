"""RestaurantEnv against PettingZoo's own checkers, determinism and failure reporting."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from restaurant.env import DEFAULT_ROBOTS, EnvConfig, RestaurantEnv
from restaurant.errors import ScenarioError


def _env(seconds=3.0, cameras=True):
    return RestaurantEnv(EnvConfig(episode_seconds=seconds, cameras=cameras))


def test_default_agents_and_spaces():
    env = _env()
    assert env.possible_agents == [r for r, _ in DEFAULT_ROBOTS]
    obs_space = env.observation_space("g1_0")
    for view in ("ego", "left_wrist", "right_wrist"):
        assert obs_space[view].shape == (64, 64, 3)
    assert obs_space["left_state"].shape == (8,) and obs_space["right_state"].shape == (8,)
    assert env.action_space("g1_0").shape == (20,)
    assert env.action_space("courier_0").shape == (2,)
    assert env.action_space("arm_0").shape == (7,)
    env.close()


def test_parallel_api_over_a_full_episode():
    env = _env(seconds=2.0)
    parallel_api_test(env, num_cycles=10_000)  # runs until the episode truncates (40 steps)
    env.close()


def test_parallel_seed_test():
    parallel_seed_test(lambda: _env(seconds=1.0), num_cycles=30)


def test_same_seed_same_observations_and_different_seeds_move_props():
    a, b = _env(cameras=True), _env(cameras=True)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for _ in range(5):
        acts = {ag: a.robots[ag].hold_action(a.data) if ag.startswith("g1") else a.action_space(ag).sample() * 0
                for ag in a.agents}
        oa, *_ = a.step(acts)
        ob, *_ = b.step(acts)
    for ag in oa:
        for k in oa[ag]:
            np.testing.assert_array_equal(oa[ag][k], ob[ag][k], err_msg=f"{ag}.{k}")
    p7 = a.view.prop_positions(a.data)
    b.reset(seed=8)
    p8 = b.view.prop_positions(b.data)
    moved = np.linalg.norm(p7[:, :2] - p8[:, :2], axis=1)
    assert np.mean(moved > 0.01) > 0.8, "different seeds must place props differently"
    a.close()
    b.close()


def test_observations_do_not_share_memory():
    env = _env()
    o1, _ = env.reset(seed=0)
    o2, *_ = env.step({})
    for ag in o1:
        for k in o1[ag]:
            assert not np.shares_memory(o1[ag][k], o2[ag][k]), f"{ag}.{k}"
    env.close()


def test_physics_blowup_ends_episode_with_reason():
    env = _env(cameras=False)
    env.reset(seed=0)
    cup = env.view.props_of("cup")[0]
    env.data.qvel[cup.dof:cup.dof + 3] = np.nan  # a corrupted state, as a blow-up leaves it
    obs, rew, term, trunc, info = env.step({})
    assert all(term.values())
    reason = info["g1_0"]["failure"]
    assert reason.startswith("physics: ") and "mjWARN_BADQVEL" in reason, reason
    assert env.agents == []
    with pytest.raises(ScenarioError, match="finished episode"):
        env.step({})
    env.close()


@pytest.mark.parametrize("kwargs, message", [
    (dict(robots=()), "robots: at least one robot is needed"),
    (dict(robots=(("a", "g1"), ("a", "g1"))), "robots: duplicate robot ids in ['a', 'a']"),
    (dict(robots=(("x", "g2"),)), "unknown robot type 'g2': expected one of ['arm', 'courier', 'g1']; did you mean 'g1'?"),
    (dict(control_dt=0.051), "control_dt must be a multiple of the 0.002 s physics step, got 0.051"),
])
def test_bad_config_is_rejected(kwargs, message):
    with pytest.raises(ScenarioError) as err:
        EnvConfig(**kwargs)
    assert str(err.value) == message


def test_random_control_two_seconds_zero_warnings():
    env = _env(seconds=2.0, cameras=False)
    env.reset(seed=3)
    for ag in env.agents:
        env.action_space(ag).seed(3)
    while env.agents:
        *_, info = env.step({ag: env.action_space(ag).sample() for ag in env.agents})
    assert env.failure is None
    assert all(env.data.warning[i].number == 0 for i in range(len(env.data.warning)))
    env.close()


def test_guests_without_a_plan_wait_outside():
    env = _env(cameras=False)
    env.reset(seed=4)
    env.set_guest_plans([])
    env.step({})
    x = env.data.mocap_pos[env.view.guests][:, 0]
    assert np.all(x < -env.config.layout.half_length), x
    env.close()


def test_policy_views_draw_the_floor_as_a_box_with_the_planes_pixels():
    """The policy renderer draws the floor plane as a box whose top face is the plane (software EGL draws a plane
    as a fine grid of quads: ~40% of a view). The pictures are the plane's: along an expert's episode, at most a
    pixel in a view differs, by one level of 255 (rounding); the box is what the scene holds."""
    import mujoco

    from restaurant.demos import g1_env_config
    from restaurant.episode import EpisodeStepper
    from restaurant.experts.registry import EXPERTS

    env = RestaurantEnv(g1_env_config())
    ep = EpisodeStepper(env, "fruit_grasping", 11, EXPERTS["fruit_grasping"])
    worst, levels, views = 0, 0, 0
    for k in range(181):
        if ep.step():
            break
        if k % 60 == 0:
            plane = env._render_views(ep.robot_id, floor_as_box=False)
            box = env.render_views(ep.robot_id)
            for v in plane:
                diff = np.abs(plane[v].astype(int) - box[v].astype(int))
                worst, levels, views = max(worst, int(diff.any(axis=2).sum())), max(levels, int(diff.max())), views + 1
    scene = env._policy_renderer.scene
    floor = scene.geoms[env._floor_scene_idx]
    env.close()
    assert views == 12 and worst <= 2 and levels <= 1, (worst, levels)
    assert floor.type == mujoco.mjtGeom.mjGEOM_BOX and abs(floor.pos[2] + floor.size[2]) < 1e-9
