"""Demonstrations: recorded through the real env and renderer, written in the TAO-DA format, loaded back."""

import json

import numpy as np
import pytest

from agents.g1.controller import TcpKinematics
from restaurant.demos import ATTEMPTS, TARGET_DIM, episode_seed, g1_tasks, record
from restaurant.errors import RestaurantError
from taoda_policy.data import DemoDataset


def test_record_resume_and_load_back(tmp_path):
    tasks = ["bottle_grasping", "green_tea"]
    summary = record(tasks, 1, seed=3, out=tmp_path, show_progress=False)
    assert summary["bottle_grasping"]["kept"] == 1 and summary["green_tea"]["kept"] == 1
    assert summary["frames_per_s"] > 0
    # Resuming the same command records nothing new.
    again = record(tasks, 1, seed=3, out=tmp_path, show_progress=False)
    assert again["frames_per_s"] == 0.0
    attempts = [json.loads(line) for line in (tmp_path / ATTEMPTS).read_text().splitlines()]
    assert len(attempts) == 2
    ds = DemoDataset(tmp_path)
    assert len(ds) == 2
    for i in range(len(ds)):
        ep = ds.episode(i)
        meta = ep.meta
        assert meta.task in tasks and meta.instruction
        if meta.task == "green_tea":
            assert tuple(meta.route) == (1, 0)  # the task's arm mode is left
        t = meta.length
        assert ep.images["ego"].shape == (t, 64, 64, 3) and ep.images["ego"].dtype == np.uint8
        assert ep.left_state.shape == (t, 8) and ep.right_action.shape == (t, 8)
        assert ep.targets.shape == (t, TARGET_DIM)
        np.testing.assert_allclose(ep.progress[[0, -1]], [0.0, 1.0])
        assert ep.images["ego"].std() > 5, "policy views must show the scene"
        # Views are rendered every IMAGE_EVERY steps and repeated between; the scene moves across renders.
        np.testing.assert_array_equal(ep.images["ego"][1], ep.images["ego"][0])
        # Task space: the TCP state is the forward kinematics of the joints, the TCP action that of the
        # joint targets, and the ground truth's TCP slots are the hands' positions.
        kin = TcpKinematics()
        for side, st, act in (("left", ep.left_state, ep.left_action), ("right", ep.right_state, ep.right_action)):
            k = t // 2
            np.testing.assert_allclose(ep.tcp_state[side][k], kin.pose(side, st[k, :7]), atol=1e-5)
            np.testing.assert_allclose(ep.tcp_action[side][k, :9], kin.pose(side, act[k, :7]), atol=1e-5)
            assert ep.tcp_action[side][k, 9] == act[k, 7]
        np.testing.assert_allclose(ep.targets[:, 15:18], ep.tcp_state["left"][:, :3], atol=2e-3)
        np.testing.assert_allclose(ep.targets[:, 18:21], ep.tcp_state["right"][:, :3], atol=2e-3)
        assert not ep.targets[:, -1].any(), "no tea is poured in these tasks"


@pytest.mark.slow
def test_a_pour_demonstration_says_how_full_the_cup_is(tmp_path):
    from restaurant.tasks.library import FILL_COUNT
    from worlds.liquid import FULL_DRAWN_DROPS

    record(["tea_pouring"], 1, seed=3, out=tmp_path, show_progress=False)
    tea = DemoDataset(tmp_path).episode(0).targets[:, -1]
    assert tea[0] == 0.0 and tea[-1] >= FILL_COUNT / FULL_DRAWN_DROPS
    assert np.all(np.diff(tea) >= 0), "poured tea only grows"
    first, full = int(np.argmax(tea > 0)), int(np.argmax(tea >= tea[-1]))
    assert first > 0 and full - first > 10, "the cup fills over the pour (tens of steps), not at once"


def test_every_g1_task_with_an_expert_is_recordable():
    assert {"steamer_delivery_left", "tea_pouring", "wipe_table"} <= set(g1_tasks())
    # 'all' is the recipe's 13 tasks: the one-arm transfer modes have experts but are only named explicitly
    assert len(g1_tasks()) == 13 and not set(g1_tasks()) & {"desktop_organization_left", "desktop_organization_right"}


def test_bad_requests_are_refused(tmp_path):
    with pytest.raises(RestaurantError, match="no G1 expert for task"):
        record(["guide_party"], 1, 0, tmp_path, show_progress=False)
    with pytest.raises(RestaurantError, match="--episodes must be >= 1, got 0"):
        record(["bottle_grasping"], 0, 0, tmp_path, show_progress=False)


def test_no_g1_instruction_is_cut_by_the_tokenizer():
    import itertools

    from restaurant.tasks.registry import TASKS, load as load_task
    from taoda_policy.tokenizer import Tokenizer

    from taoda_policy.config import load

    cfg = load("dual_tower_tcp").model
    tok = Tokenizer(cfg.max_text_tokens, cfg.hash_buckets)
    longest = 0
    for name in TASKS:
        spec = load_task(name)
        if "g1" not in spec.robot_types:
            continue
        for values in itertools.product(*[p.choices for p in spec.params]):
            for text in spec.instruction_pool({p.name: v for p, v in zip(spec.params, values)}):
                longest = max(longest, len(tok.words(text)))
                _, mask = tok.encode(text)
                assert int(mask.sum()) == len(tok.words(text)) + 1, text  # BOS + every word
    assert longest == 18  # the longest G1 instruction; max_text_tokens 20 keeps a spare token


def test_shards_split_the_round_robin_of_attempts(tmp_path):
    record(["bottle_grasping", "green_tea"], 2, seed=3, out=tmp_path / "a", show_progress=False, shard=(0, 2))
    got = [(json.loads(x)["task"], json.loads(x)["i"]) for x in (tmp_path / "a" / ATTEMPTS).read_text().splitlines()]
    assert got == [("bottle_grasping", 0), ("bottle_grasping", 1)]  # attempts 0 and 2 of b0 g0 b1 g1
    with pytest.raises(RestaurantError, match="--shard must be I/N"):
        record(["bottle_grasping"], 1, seed=3, out=tmp_path / "b", show_progress=False, shard=(2, 2))


def test_demonstration_seeds_never_meet_the_evaluation_seeds():
    # Closed-loop evaluation uses seeds 1000.. (taoda eval --first-seed), tuning runs 2000..; demos draw
    # 32-bit seeds.
    seeds = {episode_seed(0, t, i) for t in g1_tasks() for i in range(1000)}
    assert len(seeds) == 1000 * len(g1_tasks()) and not seeds & set(range(1000, 3000))


def test_dart_executes_the_noised_action_and_records_the_experts(tmp_path):
    from agents.g1 import model as g1_model
    from restaurant.demos import DartNoise, g1_env_config
    from restaurant.env import RestaurantEnv
    from restaurant.episode import run_episode
    from restaurant.experts.registry import EXPERTS

    env = RestaurantEnv(g1_env_config())
    labels, executed = {}, {}
    noise = DartNoise(0.03, seed=1)

    def on_step(env, rid, action, expert, k):
        labels[k] = np.array(action[g1_model.ACTION_ARM["left"]])
        if k > 0:
            executed[k - 1] = np.array(env.data.ctrl[env.robots[rid].arms["left"].ctrl])

    run_episode(env, "green_tea", 4, EXPERTS["green_tea"], on_step=on_step, perturb=noise)
    env.close()
    diff = np.array([executed[k] - labels[k] for k in sorted(executed)])
    assert 0.01 < diff.std() < 0.06  # the executed targets carry the noise (std 0.03 rad) ...
    assert np.abs(np.diff(diff, axis=0)).mean() < diff.std()  # ... smooth in time, not white
    # ... and a DART run's episode seeds are its own stream, never the plain demonstrations'.
    assert episode_seed(0, "green_tea", 0, stream=1) != episode_seed(0, "green_tea", 0)
    with pytest.raises(RestaurantError, match="--dart-std must be in"):
        record(["green_tea"], 1, seed=0, out=tmp_path, show_progress=False, dart_std=1.0)


def test_demonstrations_from_perturbed_starts_begin_where_random_init_would(tmp_path):
    """``init_noise``: the episode's arms start moved by up to the bound (joints and their targets), the expert
    carries on from there (its IK solves each segment from where the arm is) and succeeds; the draw is the
    episode's own, so two episodes of one seed start alike and the expert's stream is untouched. A run of such
    demonstrations draws its episode seeds from a stream of its own; an out-of-range bound is refused."""
    from agents.g1 import constants as g1_consts
    from restaurant.demos import INIT_NOISE_STREAM, g1_env_config
    from restaurant.env import RestaurantEnv
    from restaurant.episode import run_episode
    from restaurant.experts.registry import EXPERTS

    env = RestaurantEnv(g1_env_config())
    starts = {}

    def on_step(env, rid, action, expert, k):
        if k == 0:
            starts.setdefault(len(starts), np.array(env.robots[rid].arm_qpos(env.data, "right")))

    plain = run_episode(env, "steamer_delivery_right", 5, EXPERTS["steamer_delivery_right"], on_step=on_step)
    moved = run_episode(env, "steamer_delivery_right", 5, EXPERTS["steamer_delivery_right"], on_step=on_step,
                        init_noise=0.15)
    again = run_episode(env, "steamer_delivery_right", 5, EXPERTS["steamer_delivery_right"], on_step=on_step,
                        init_noise=0.15)
    env.close()
    offset = starts[1] - starts[0]
    assert 0.03 < np.abs(offset).max() <= 0.15 + 1e-9 and np.abs(offset).min() < 0.15
    np.testing.assert_array_equal(starts[1], starts[2])
    assert plain.success and moved.success and again.success, (plain.reason, moved.reason)
    assert g1_consts.ARM_DOF == len(offset)
    assert episode_seed(0, "bottle_grasping", 0, stream=INIT_NOISE_STREAM) != episode_seed(0, "bottle_grasping", 0)
    with pytest.raises(RestaurantError, match=r"--init-noise must be in \[0, 0.5\] rad, got 0.9"):
        record(["bottle_grasping"], 1, seed=0, out=tmp_path, show_progress=False, init_noise=0.9)


def test_relabelled_labels_hold_while_the_props_are_the_experts_and_follow_a_prop_awaiting_its_grasp():
    from restaurant.demos import RELABEL_CUT_M, RELABEL_FOLLOW_M, relabel_shifts

    expert = np.zeros((10, 2, 3))
    tcps = np.zeros((10, 2, 3))
    policy = np.zeros((12, 2, 3))
    n, shifts = relabel_shifts(policy, expert, tcps)
    assert n == 10 and not shifts.any()  # never parts: as long as the expert's episode
    policy[6:, 1, 0] = RELABEL_CUT_M  # the second prop, never moved by the expert, pushed at step 6
    assert relabel_shifts(policy, expert, tcps)[0] == 6
    policy[3, 0, 2] = RELABEL_CUT_M * 0.99  # just inside the cut
    assert relabel_shifts(policy, expert, tcps)[0] == 6
    assert relabel_shifts(policy[:4], expert, tcps)[0] == 4  # the policy claimed at step 4
    assert relabel_shifts(np.zeros((5, 0, 3)), np.zeros((9, 0, 3)), tcps)[0] == 5  # no props: the shorter episode
    # The expert's right hand (nearest) lifts prop 0 from step 5; the policy pushed it 2 cm at step 2.
    expert = np.zeros((10, 2, 3))
    expert[:, 1] = [1.0, 0.0, 0.0]
    expert[5:, 0, 2] = np.linspace(0.01, 0.05, 5)
    tcps = np.tile([[0.5, 0.5, 0.0], [0.0, 0.0, 0.0]], (10, 1, 1))
    policy = expert.copy()
    policy[2:, 0] = [0.02, 0.0, 0.0]  # pushed, and left on the counter
    n, shifts = relabel_shifts(policy, expert, tcps)
    assert n == 5  # from step 5 the expert carries it; the policy's is 2 cm away: its labels end
    np.testing.assert_allclose(shifts[2:5, 1], [[0.02, 0, 0]] * 3)  # the right hand's labels follow the push
    assert not shifts[:2].any() and not shifts[:, 0].any()
    assert relabel_shifts(policy, expert, tcps, follow_m=0.0)[0] == 2  # no following: cut at the push
    policy[3, 0, 0] = RELABEL_FOLLOW_M  # pushed too far to follow
    assert relabel_shifts(policy, expert, tcps)[0] == 3
    policy[3, 0, 0], policy[3, 0, 2] = 0.02, 0.011  # tipped: not followed either
    assert relabel_shifts(policy, expert, tcps)[0] == 3
    # Carried: the expert's right hand lifts prop 0 from step 5 and lets it go at step 8 (the hand rises 5 cm off
    # it). The policy's hand, 2 cm behind on the path, holds it the same way: the labels hold until the release.
    tcps = np.tile([[0.5, 0.5, 0.0], [0.0, 0.0, 0.05]], (10, 1, 1))
    tcps[5:, 1, 2] = expert[5:, 0, 2] + 0.05
    tcps[8:, 1, 2] += 0.05
    policy = expert.copy()
    mine = tcps.copy()
    policy[5:, 0, 0] = mine[5:, 1, 0] = 0.02
    assert relabel_shifts(policy, expert, tcps)[0] == 5  # by where the props are alone: cut as the lift starts
    assert relabel_shifts(policy, expert, tcps, policy_tcps=mine)[0] == 8  # held as the expert holds it, till it lets go
    mine[6, 1, 0] = 0.02 + RELABEL_CUT_M  # ... until it sits in the hand otherwise (slipped)
    assert relabel_shifts(policy, expert, tcps, policy_tcps=mine)[0] == 6


def test_dagger_records_the_policys_own_rollout_labelled_by_the_expert(tmp_path):
    """``record_relabelled`` with the shipped checkpoint: the states are the policy's, the labels the expert's
    (on its first arm segment, planned from the same start, exactly the expert's own actions), the prefix
    ends where the props part from the expert's episode, and its progress counts the expert's timeline."""
    from agents.g1 import model as g1_model
    from restaurant.demos import RELABEL_STREAM, g1_env_config, prop_track, read_attempts, record_relabelled
    from restaurant.env import RestaurantEnv
    from restaurant.episode import run_episode
    from restaurant.experts.registry import EXPERTS
    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT

    ckpt = SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"
    summary = record_relabelled(["bottle_grasping"], 1, seed=9, out=tmp_path, checkpoint=ckpt, show_progress=False)
    (a,) = read_attempts(tmp_path)
    assert a["expert_success"] and summary["bottle_grasping"]["kept"] == 1 and "episode_index" in a
    ep = DemoDataset(tmp_path).episode(0)
    n, big_t = ep.meta.length, a["expert_steps"]
    assert n == a["steps"] and 16 <= n <= big_t and ep.meta.timeline_length == big_t
    np.testing.assert_allclose(ep.progress, np.arange(n) / (big_t - 1), atol=1e-6)
    # The expert's own episode on the same seed, beside it.
    env = RestaurantEnv(g1_env_config())
    ref = {"action": [], "state": [], "props": []}
    side = "left" if ep.meta.route[0] else "right"  # the arm that grasps

    def on_step(env, rid, action, expert, k):
        ref["action"].append(np.r_[action[g1_model.ACTION_ARM[side]], action[g1_model.ACTION_GRIPPER[side]]])
        ref["state"].append(env.robots[rid].arm_state(env.data, side))
        ref["props"].append(prop_track(env, expert.task.handled_objects(env.view, expert.params)))

    run_episode(env, "bottle_grasping", episode_seed(9, "bottle_grasping", 0, stream=RELABEL_STREAM),
                EXPERTS["bottle_grasping"], on_step=on_step)
    env.close()
    assert len(ref["action"]) == big_t
    state, label = getattr(ep, f"{side}_state"), getattr(ep, f"{side}_action")
    np.testing.assert_allclose(state[0], ref["state"][0], atol=1e-5)  # the same start
    np.testing.assert_allclose(label[:8], np.array(ref["action"])[:8], atol=1e-5)  # the expert's labels ...
    assert np.abs(state[n - 1, :7] - np.array(ref["state"])[n - 1, :7]).max() > 1e-3  # ... on the policy's states


@pytest.mark.parametrize("task", ["steamer_delivery_right", "bottle_grasping", "desktop_organization"])
def test_an_expert_replans_its_task_from_the_state_its_own_episode_reached(task):
    """``replan`` mid-episode (the expert itself drove so far: its plan from then on starts where the arms are)
    finishes the task: what a takeover of a policy's rollout asks of it."""
    from restaurant.demos import g1_env_config
    from restaurant.env import RestaurantEnv
    from restaurant.episode import run_episode
    from restaurant.experts.registry import EXPERTS

    base = EXPERTS[task]

    class Replanning(base):
        def act(self):
            self._k = getattr(self, "_k", 0) + 1
            if self._k == 25:
                assert self.replan() is None
            return super().act()

    env = RestaurantEnv(g1_env_config())
    res = run_episode(env, task, 1000, Replanning)
    env.close()
    assert res.success, res.reason


def test_takeovers_record_what_the_expert_did_from_the_policys_state(tmp_path):
    """``record_takeovers`` with the shipped checkpoint: the policy drives until the drawn step, the expert
    finishes from there; the kept part starts at that step (its frame offset: the policy's clock counts from
    the episode's start), its labels are the expert's, and its progress counts the whole episode."""
    from restaurant.demos import TAKEOVER_STREAM, read_attempts, record_takeovers, takeover_step
    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT
    from taoda_policy.config import load
    from taoda_policy.features import build_feature_cache
    from taoda_policy.model import TaoDaModel

    ckpt = SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"
    record_takeovers(["bottle_grasping"], 1, seed=10, out=tmp_path, checkpoint=ckpt, show_progress=False)
    (a,) = read_attempts(tmp_path)
    assert a["success"] and "episode_index" in a, a
    k0, big_t = a["takeover_step"], a["total_steps"]
    assert k0 == takeover_step(episode_seed(10, "bottle_grasping", 0, stream=TAKEOVER_STREAM), a["expert_grasp_step"])
    assert a["expert_grasp_step"] // 2 <= k0 <= a["expert_grasp_step"] + 5
    ds = DemoDataset(tmp_path)
    ep = ds.episode(0)
    assert ep.meta.frame_offset == k0 and ep.meta.length == big_t - k0 == a["steps"]
    assert ep.meta.timeline_length == big_t
    np.testing.assert_allclose(ep.progress, np.arange(k0, big_t) / (big_t - 1), atol=1e-6)
    side = "left" if ep.meta.route[0] else "right"
    assert np.abs(np.diff(getattr(ep, f"{side}_action")[:, :7], axis=0)).max() > 1e-3  # the expert moves the arm
    # The cache's clock (the elapsed-steps input) counts from the episode's start, not the kept part's.
    cfg = load("dual_tower_tcp")
    cache = build_feature_cache(TaoDaModel(cfg.model), ds, [0], frame_stride=1)
    np.testing.assert_array_equal(cache["frame"].numpy(), np.arange(k0, big_t))
