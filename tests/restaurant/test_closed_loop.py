"""Closed-loop wiring: a real (untrained, tiny) TAO-DA policy drives a G1 in the restaurant."""

import numpy as np
import pytest
import torch

from restaurant.closed_loop import PolicyRunConfig, evaluate_task, policy_driven
from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.episode import EpisodeStepper, run_episode
from restaurant.experts.registry import EXPERTS
from restaurant.tasks.registry import load as load_task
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
    assert r.episodes == 1 and sum(r.reasons.values()) == 1
    # An untrained policy neither grasps nor claims: the episode runs out its budget.
    assert r.successes == 0 and r.reasons == {"timeout": 1}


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


def test_random_init_moves_both_arms_start_within_the_bound(env, policy):
    """random_init: the policy's episode starts with both arms' joints moved from the nominal start by up to
    ``init_noise`` each (``restaurant.episode.perturb_arms``); nominal starts where the expert's setup put them."""
    starts = {}

    def on_step(env, rid, action, expert, k):
        if k == 0:
            starts[cond] = np.concatenate([env.robots[rid].arm_qpos(env.data, s) for s in ("left", "right")])
        raise StopIteration  # the start is all this test reads

    for cond in ("nominal", "random_init"):
        cls = policy_driven(EXPERTS["bottle_grasping"], policy, PolicyRunConfig(condition=cond))
        with pytest.raises(StopIteration):
            run_episode(env, "bottle_grasping", 3, cls, on_step=on_step)
    offset = np.abs(starts["random_init"] - starts["nominal"])
    assert 0.02 < offset.max() <= PolicyRunConfig().init_noise + 1e-9 and (offset > 1e-6).all()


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
    from agents.g1 import model as g1_model

    right = [t["ctrl"][g1_model.ACTION_ARM["right"]] for t in truth[1:n]]
    for a in right[1:]:
        np.testing.assert_allclose(a, right[0], atol=1e-6)


class Scripted:
    """A BasePolicy with a fixed answer: hold both arms, route left, a given progress (and a log)."""

    def __init__(self, progress: float, space: str = "joint", shift=(0.0, 0.0, 0.0)):
        self.progress, self.space, self.shift = progress, space, np.array(shift)
        self.instructions, self.calls = [], 0

    def reset(self):
        pass

    def act(self, observation, instruction):
        from taoda_policy.client import ActionChunk

        self.instructions.append(instruction)
        self.calls += 1
        rows = {}
        for side in ("left", "right"):
            if self.space == "tcp":
                pose = np.array(observation[f"{side}_tcp"], np.float32)
                pose[:3] += self.shift
                rows[side] = np.tile(np.r_[pose, 1.0].astype(np.float32), (16, 1))
            else:
                rows[side] = np.tile(observation[f"{side}_state"], (16, 1)).astype(np.float32)
        return ActionChunk(rows["left"], rows["right"], (1, 0), "rule", self.progress, space=self.space)


def test_the_episode_ends_when_the_policy_claims_it_done(env):
    from restaurant.episode import SETTLE_S

    pol = Scripted(progress=0.95)
    res = run_episode(env, "green_tea", 5, policy_driven(EXPERTS["green_tea"], pol, PolicyRunConfig(tau_done=0.9)))
    # Claimed with the first chunk, at step 0: the settle follows at once (the expert's script lasts ~6 s).
    assert res.steps == round(SETTLE_S / env.config.control_dt) and pol.calls == 1
    assert res.reason == "not done" and not res.success
    assert pol.instructions == [res.instruction]  # the policy is given the instruction the episode records


def test_a_policy_that_never_claims_runs_to_the_budget(env):
    pol = Scripted(progress=0.5)
    res = run_episode(env, "green_tea", 5, policy_driven(EXPERTS["green_tea"], pol, PolicyRunConfig()))
    assert res.reason == "timeout" and res.sim_time == pytest.approx(load_task("green_tea").time_budget)


def test_latency_delays_route_and_progress_too(env):
    seen = {}

    def on_step(env, rid, action, expert, k):
        seen[k] = len(expert.routes)

    pol = Scripted(progress=0.95)
    res = run_episode(env, "green_tea", 5, policy_driven(EXPERTS["green_tea"], pol, PolicyRunConfig(latency_s=0.3)),
                      on_step=on_step)
    # Requested at step 0, it arrives at step 6: its progress (the claim) counts from then.
    assert [seen[k] for k in range(7)] == [0] * 6 + [1]
    assert res.steps == 6 + round(0.5 / env.config.control_dt)


def test_a_task_space_chunk_goes_through_the_ik(env):
    from agents.g1 import model as g1_model
    from agents.g1.controller import TcpKinematics

    kin, got = TcpKinematics(), {}

    def on_step(env, rid, action, expert, k):
        if k == 0:
            got["start"] = kin.pose("left", env.robots[rid].arm_qpos(env.data, "left"))
        if k == 3:
            got["target"] = kin.pose("left", action[g1_model.ACTION_ARM["left"]])

    pol = Scripted(progress=0.0, space="tcp", shift=(0.03, 0.0, -0.02))
    cls = policy_driven(EXPERTS["green_tea"], pol, PolicyRunConfig(exec_steps=8))
    stepper = EpisodeStepper(env, "green_tea", 5, cls, on_step=on_step)
    for _ in range(4):
        stepper.step()
    # The joint targets the IK found put the TCP where the chunk said, to within 2 mm and 0.02 rad.
    np.testing.assert_allclose(got["target"][:3] - got["start"][:3], [0.03, 0.0, -0.02], atol=2e-3)
    np.testing.assert_allclose(got["target"][3:], got["start"][3:], atol=0.02)


@pytest.mark.slow  # worker processes
def test_closed_loop_results_do_not_depend_on_the_number_of_workers(tmp_path, policy):
    from restaurant.closed_loop import Cell, run_cells
    from taoda_policy.checkpoint import save_checkpoint

    save_checkpoint(policy.model, policy.config, tmp_path / "ckpt")
    cells = [Cell(str(tmp_path / "ckpt"), "bottle_grasping", PolicyRunConfig(exec_steps=8, tau_done=0.55))]
    one = run_cells(cells, [3, 4], workers=1, policy_seed=0)
    two = run_cells(cells, [3, 4], workers=2, policy_seed=0)
    assert one == two and [o.seed for o in one[0].outcomes] == [3, 4]
    assert one[0].episodes == 2 and sum(one[0].reasons.values()) == 2


def test_the_run_tells_the_policy_its_call_period(env, policy):
    """The progress cap counts control steps per call: a run executing 4 steps of each chunk says so."""
    try:
        EpisodeStepper(env, "green_tea", 5, policy_driven(EXPERTS["green_tea"], policy, PolicyRunConfig(exec_steps=4)))
        assert policy.exec_steps == 4
    finally:
        policy.exec_steps = policy.model.cfg.exec_steps


def test_as_evaluated_runs_the_evaluations_own_episode(tmp_path, policy):
    # A trace script (scripts/handoff-end) runs a seed's episode through as_evaluated: it must be the very episode
    # run_cells scored (the policy's noise seeded by the evaluation's first seed), to the last joint.
    from restaurant.closed_loop import _WORKER, Cell, as_evaluated, run_cells
    from restaurant.demos import g1_env_config
    from taoda_policy.checkpoint import save_checkpoint

    ckpt = str(tmp_path / "ckpt")
    save_checkpoint(policy.model, policy.config, tmp_path / "ckpt")
    (scored,) = run_cells([Cell(ckpt, "bottle_grasping", PolicyRunConfig())], [3], workers=1, policy_seed=7)
    evaluated = _WORKER["env"].data.qpos.copy()
    env, threads = RestaurantEnv(g1_env_config()), torch.get_num_threads()
    try:
        res = run_episode(env, "bottle_grasping", 3, as_evaluated("bottle_grasping", ckpt, 7))
        assert (res.reason, res.sim_time) == (scored.outcomes[0].reason, scored.outcomes[0].sim_time)
        np.testing.assert_array_equal(env.data.qpos, evaluated)
        run_episode(env, "bottle_grasping", 3, as_evaluated("bottle_grasping", ckpt, 8))  # another first seed
        assert not np.array_equal(env.data.qpos, evaluated)
    finally:
        env.close()
        torch.set_num_threads(threads)  # as_evaluated sets the process's torch threads (one, as each worker)
    assert as_evaluated("bottle_grasping", "expert", 7) is EXPERTS["bottle_grasping"]


def test_seed_list_reads_a_range_or_a_list():
    from restaurant.closed_loop import seed_list

    assert seed_list("1000-1002") == [1000, 1001, 1002] and seed_list("3,5") == [3, 5] and seed_list("7") == [7]


class _SweepAndClose:
    """A policy for the grasp reflex's test: the right arm's first joint sweeps 0.01 rad per step from where it
    stands, its gripper open for the first 10 steps, then closed."""

    exec_steps = 8

    def reset(self) -> None:
        self._k, self._q0 = 0, None

    def act(self, observation, instruction):
        from taoda_policy.client import ActionChunk

        if self._q0 is None:
            self._q0 = observation["right_state"][:7].copy()
        k = self._k + np.arange(16)
        right = np.repeat(np.r_[self._q0, 1.0][None], 16, axis=0).astype(np.float32)
        right[:, 0] += 0.01 * (k + 1)
        right[:, 7] = np.where(k < 10, 1.0, 0.0)
        left = np.repeat(observation["left_state"][None], 16, axis=0).astype(np.float32)
        self._k += self.exec_steps
        return ActionChunk(left=left, right=right, route=(0, 1), route_source="model", progress=0.0, space="joint")


@pytest.mark.parametrize("hold_s", [0.0, 0.5])
def test_the_grasp_reflex_holds_the_arm_while_the_jaw_closes(env, hold_s):
    """close_hold_s: from the step the gripper's command falls below 0.5 (step 10 here) the arm keeps the joint
    targets it had for close_hold_s (10 steps), then follows the chunk's rows again, which have run on meanwhile;
    off (0), it follows them throughout."""
    seen = {}

    def on_step(env, rid, action, expert, k):
        seen[k] = (float(action[12]), float(action[19]))  # the right arm's first joint target, its gripper

    cls = policy_driven(EXPERTS["bottle_grasping"], _SweepAndClose(), PolicyRunConfig(exec_steps=8, close_hold_s=hold_s))
    run_episode(env, "bottle_grasping", 3, cls, on_step=on_step)
    q = np.array([seen[k][0] for k in range(30)])
    step = np.diff(q)
    assert seen[9][1] == 1.0 and seen[10][1] == 0.0  # the close's onset
    np.testing.assert_allclose(step[:9], 0.01, atol=1e-5)
    if hold_s:
        np.testing.assert_allclose(q[10:20], q[9], atol=1e-6)  # held at the onset's targets for 10 steps
        np.testing.assert_allclose(q[20], q[9] + 0.11, atol=1e-5)  # then the chunk's row of that step
    else:
        np.testing.assert_allclose(step[9:20], 0.01, atol=1e-5)
    with pytest.raises(ValueError, match="close_hold_s must be >= 0"):
        PolicyRunConfig(close_hold_s=-0.1)
