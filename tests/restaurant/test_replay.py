"""Replay: a demonstration's own labels run through the closed-loop harness as a policy succeed by the task's
ground truth, and the same harness fails them once the labels are wrong."""

import dataclasses
import json

import numpy as np
import pytest

from restaurant.demos import record
from restaurant.errors import RestaurantError
from restaurant.replay import ReplayPolicy, replay_demos
from taoda_policy.data import DemoDataset


@pytest.fixture(scope="module")
def bottle_demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay")
    record(["bottle_grasping"], 1, seed=3, out=root, show_progress=False)
    return root


def test_replayed_labels_succeed_in_both_action_spaces(bottle_demo):
    for space in ("tcp", "joint"):
        res = replay_demos(bottle_demo, ["bottle_grasping"], 0, space, show_progress=False)
        r = res["bottle_grasping"]
        assert (r.episodes, r.successes) == (1, 1), (space, r.reasons)


def test_a_replay_with_the_gripper_never_closing_fails(bottle_demo):
    """The harness judges the replayed episode: the same labels with the gripper held open do not lift the bottle."""
    from restaurant.closed_loop import PolicyRunConfig, evaluate_episode
    from restaurant.demos import episode_seed, g1_env_config
    from restaurant.env import RestaurantEnv

    ep = DemoDataset(bottle_demo).episode(0, images=False)
    tcp = {side: a.copy() for side, a in ep.tcp_action.items()}
    for a in tcp.values():
        a[:, 9] = 1.0
    opened = dataclasses.replace(ep, tcp_action=tcp)
    env = RestaurantEnv(g1_env_config())
    try:
        seed = episode_seed(3, "bottle_grasping", 0)
        assert evaluate_episode(env, ReplayPolicy(ep), "bottle_grasping", seed, PolicyRunConfig()).success
        assert not evaluate_episode(env, ReplayPolicy(opened), "bottle_grasping", seed, PolicyRunConfig()).success
    finally:
        env.close()


def test_replay_chunks_are_the_labels_from_the_step_called(bottle_demo):
    ep = DemoDataset(bottle_demo).episode(0, images=False)
    p = ReplayPolicy(ep, exec_steps=8)
    p.act({}, "")
    c = p.act({}, "")
    np.testing.assert_array_equal(c.right, ep.tcp_action["right"][8:24])
    assert c.progress == pytest.approx(float(ep.progress[8])) and c.route == tuple(ep.meta.route)
    p._k = ep.meta.length - 3  # near the end: padded with the last label
    np.testing.assert_array_equal(p.act({}, "").left[5:], np.repeat(ep.tcp_action["left"][-1:], 11, axis=0))


def test_replay_rejects_bad_input(bottle_demo, tmp_path):
    with pytest.raises(RestaurantError, match="no demonstrations of \\['wipe_table'\\]"):
        replay_demos(bottle_demo, ["wipe_table"], show_progress=False)
    with pytest.raises(RestaurantError, match="attempt log"):
        replay_demos(tmp_path, show_progress=False)
    with pytest.raises(RestaurantError, match="--episodes must be >= 0"):
        replay_demos(bottle_demo, episodes=-1, show_progress=False)


def test_taoda_replay_cli_writes_its_table(bottle_demo, tmp_path, capsys):
    from restaurant.taoda_cli import main

    assert main(["replay", "--data", str(bottle_demo), "--out", str(tmp_path), "--no-progress"]) == 0
    doc = json.loads((tmp_path / "replay.json").read_text())
    assert doc["tasks"][0]["successes"] == 1 and "1/1" in capsys.readouterr().out
    assert main(["replay", "--data", str(tmp_path / "missing"), "--no-progress"]) == 2
