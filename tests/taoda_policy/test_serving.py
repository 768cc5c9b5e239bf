"""A policy served over Zenoh gives what the same policy gives in process; its failures arrive as one clear error.

Real Zenoh sessions on loopback TCP; the trial test runs `taoda serve` in its own process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from taoda_policy.checkpoint import SHIPPED_CHECKPOINT
from taoda_policy.client import BasePolicy, random_observation
from taoda_policy.policy import TaoDaPolicy
from scheduler.bus import free_tcp_port
from taoda_policy.serving import PolicyServer, PolicyServerError, RemotePolicy

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "outside_policy.py"
TCP_CHECKPOINT = SHIPPED_CHECKPOINT.parent / "dual_tower_tcp"


class Counter(BasePolicy):
    """Its progress counts its own calls since reset; the seed it was reset with is its route."""

    exec_steps = 5

    def __init__(self):
        self.seed, self.calls = 0, 0

    def reset(self):
        self.calls = 0

    def act(self, observation, instruction):
        from taoda_policy.client import ActionChunk

        self.calls += 1
        if instruction == "explode":
            raise RuntimeError("the policy is on fire")
        hold = np.repeat(np.asarray(observation["left_state"], np.float32)[None], 16, 0)
        return ActionChunk(left=hold, right=hold + self.seed, route=(1, 1), route_source="rule",
                           progress=self.calls / 10)


@pytest.fixture
def served():
    port = free_tcp_port()
    with PolicyServer(Counter, name="counter", listen=(f"tcp/127.0.0.1:{port}",)) as server:
        yield server, f"tcp/127.0.0.1:{port}"


def test_each_client_has_its_own_instance_and_its_seed(served):
    server, endpoint = served
    a = RemotePolicy(endpoint, name="counter", client="trial/g1_0", timeout_s=5)
    b = RemotePolicy(endpoint, name="counter", client="trial/g1_1", timeout_s=5)
    assert a.exec_steps == 5 and a.info.space == "joint"
    a.seed, b.seed = 3, 7
    a.reset()
    b.reset()
    obs = random_observation(0)
    chunks = [a.act(obs, "pick it up"), a.act(obs, "pick it up"), b.act(obs, "pick it up")]
    assert [c.progress for c in chunks] == [0.1, 0.2, 0.1]  # b's count is its own
    np.testing.assert_array_equal(chunks[0].left, np.repeat(obs["left_state"][None], 16, 0))
    np.testing.assert_array_equal(chunks[2].right - chunks[2].left, np.full((16, 8), 7, np.float32))
    assert chunks[0].route == (1, 1) and chunks[0].route_source == "rule" and server.served == 3
    a.reset()
    assert a.act(obs, "pick it up").progress == 0.1


def test_a_policy_error_is_raised_at_the_client_with_the_servers_message(served):
    _, endpoint = served
    remote = RemotePolicy(endpoint, name="counter", client="c", timeout_s=5)
    with pytest.raises(PolicyServerError, match="RuntimeError: the policy is on fire"):
        remote.act(random_observation(0), "explode")


def test_no_server_is_one_clear_error():
    with pytest.raises(PolicyServerError, match=r"no policy server 'g1' answers at tcp/127.0.0.1:\d+ .* within 0.5 s"):
        RemotePolicy(f"tcp/127.0.0.1:{free_tcp_port()}", timeout_s=0.5)


def test_served_tao_da_gives_the_in_process_chunks_bit_for_bit():
    torch.set_num_threads(1)
    local = TaoDaPolicy.from_checkpoint(TCP_CHECKPOINT)
    port = free_tcp_port()
    with PolicyServer(local.spawn, listen=(f"tcp/127.0.0.1:{port}",)):
        remote = RemotePolicy(f"tcp/127.0.0.1:{port}", client="g1_0", timeout_s=30)
        assert remote.exec_steps == local.model.cfg.exec_steps and remote.info.space == "tcp"
        for policy in (local, remote):
            policy.seed = 1234
            policy.reset()
        instr = "Pick up the steamer with the left hand and put it on the pass."
        for t in range(3):
            obs = random_observation(t)
            want, got = local.act(obs, instr), remote.act(obs, instr)
            np.testing.assert_array_equal(got.left, want.left)
            np.testing.assert_array_equal(got.right, want.right)
            assert (got.route, got.route_source, got.progress, got.space) == (
                want.route, want.route_source, want.progress, want.space)


def test_requests_that_arrive_together_share_one_forward_pass():
    """Four robots ask at once: a server with --max-batch 4 answers them in one forward pass, each with
    the chunk its own in-process instance gives (its route, progress and noise stream), up to float
    rounding; at the default (1) every request is a pass of its own."""
    import threading

    torch.set_num_threads(1)
    base = TaoDaPolicy.from_checkpoint(TCP_CHECKPOINT)
    instr = ["Pick up the steamer with the left hand and put it on the pass.",
             "Pick up the bottle with your right hand.", "Carry the steamer with both hands.",
             "Pick up the bottle with your right hand."]
    for max_batch, window in ((4, 1.0), (1, 0.0)):
        port = free_tcp_port()
        with PolicyServer(base.spawn, listen=(f"tcp/127.0.0.1:{port}",), max_batch=max_batch,
                          batch_window_s=window) as server:
            remotes = [RemotePolicy(f"tcp/127.0.0.1:{port}", client=f"g1_{k}", timeout_s=30) for k in range(4)]
            locals_ = [base.spawn() for _ in range(4)]
            for k, policy in enumerate([*remotes, *locals_]):
                policy.seed = 100 + k % 4
                policy.reset()
            for t in range(2):
                got: dict[int, object] = {}
                threads = [threading.Thread(target=lambda k=k: got.__setitem__(k, remotes[k].act(random_observation(10 * t + k),
                                                                                                     instr[k])))
                           for k in range(4)]
                for th in threads:
                    th.start()
                for th in threads:
                    th.join()
                for k in range(4):
                    want = locals_[k].act(random_observation(10 * t + k), instr[k])
                    np.testing.assert_allclose(got[k].left, want.left, atol=1e-5)
                    np.testing.assert_allclose(got[k].right, want.right, atol=1e-5)
                    assert got[k].route == want.route and got[k].progress == pytest.approx(want.progress, abs=1e-5)
            assert server.served == 8
            assert server.batches == ({4: 2} if max_batch == 4 else {1: 8})
    with pytest.raises(PolicyServerError, match="max_batch must be an int in"):
        PolicyServer(base.spawn, listen=(f"tcp/127.0.0.1:{free_tcp_port()}",), max_batch=0)


@pytest.mark.slow  # two smoke trials and a server process
def test_a_trial_with_a_served_policy_equals_the_in_process_one(tmp_path):
    from restaurant.run import run_trials
    from restaurant.scenario import scenario_path

    port = free_tcp_port()
    server = subprocess.Popen([sys.executable, "-m", "taoda_policy.cli", "serve", "--py", f"{EXAMPLE}:HoldAndClaim",
                               "--listen", f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert "serving policy 'g1'" in server.stdout.readline()
        run_trials(scenario_path("smoke"), trials=1, report_path=tmp_path / "served.json",
                   policies={"g1": f"zenoh:tcp/127.0.0.1:{port}"})
    finally:
        server.terminate()
        server.wait(timeout=30)
    run_trials(scenario_path("smoke"), trials=1, report_path=tmp_path / "local.json",
               policies={"g1": f"py:{EXAMPLE}:HoldAndClaim"})
    served, local = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("served", "local"))
    assert served["policies"]["g1_0"] == f"zenoh:tcp/127.0.0.1:{port}"
    assert served["trials"] == local["trials"]
    assert served["trials"][0]["failure_reason"] == "claimed done, but not done"


def test_a_run_whose_policy_server_is_down_fails_before_any_trial(tmp_path, capsys):
    from restaurant.cli import main

    out = tmp_path / "run"
    code = main(["run", "smoke", "--trials", "1", "--policy", f"g1=zenoh:tcp/127.0.0.1:{free_tcp_port()}", "--out", str(out),
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("restaurant: error: ") and "no policy server 'g1' answers" in err
    assert not out.exists()


@pytest.mark.parametrize("spec", ["zenoh:", "zenoh:localhost:7450", "zenoh:a/b@tcp/127.0.0.1:7450"])
def test_a_malformed_served_policy_spec_is_refused(spec, tmp_path, capsys):
    from restaurant.cli import main

    code = main(["run", "smoke", "--trials", "1", "--policy", f"g1={spec}", "--out", str(tmp_path / "r"),
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "expected zenoh:ENDPOINT or zenoh:NAME@ENDPOINT" in err and err.count("\n") == 1


DIES = '''
import os
import numpy as np
from taoda_policy.client import ActionChunk, BasePolicy


class DiesOnThirdChunk(BasePolicy):
    calls = 0  # across instances: the server process dies on its third chunk

    def reset(self):
        pass

    def act(self, observation, instruction):
        DiesOnThirdChunk.calls += 1
        if DiesOnThirdChunk.calls == 3:
            os._exit(1)
        hold = np.repeat(np.asarray(observation["left_state"], np.float32)[None], 16, 0)
        return ActionChunk(left=hold, right=hold, route=(1, 1), route_source="rule", progress=0.1)
'''


@pytest.mark.slow  # a smoke trial and a server process
def test_a_server_that_dies_mid_trial_ends_that_trial_with_the_reason(tmp_path):
    from restaurant.run import run_trials
    from restaurant.scenario import scenario_path

    (tmp_path / "dies.py").write_text(DIES)
    port = free_tcp_port()
    server = subprocess.Popen([sys.executable, "-m", "taoda_policy.cli", "serve", "--py",
                               f"{tmp_path / 'dies.py'}:DiesOnThirdChunk", "--listen", f"tcp/127.0.0.1:{port}"],
                              stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert "serving policy 'g1'" in server.stdout.readline()
        rep = run_trials(scenario_path("smoke"), trials=1, report_path=tmp_path / "report.json",
                         policies={"g1": f"zenoh:tcp/127.0.0.1:{port}"})
    finally:
        server.kill()
        server.wait(timeout=30)
    (t,) = rep.trials
    assert not t.success and not t.lost
    assert t.failure_reason.startswith("error: PolicyServerError: policy server 'g1' at tcp/127.0.0.1:")
    assert "did not answer act" in t.failure_reason and t.failure_reason.endswith(", hand_to_courier)")


@pytest.mark.parametrize("args, says", [
    (["--py", "nowhere/missing.py:Policy"], "no file 'nowhere/missing.py'"),
    (["--py", "json:JSONDecoder"], "JSONDecoder is not a policy class"),
    (["--py", "examples/outside_policy.py"], "expected MODULE:CLASS or FILE.py:CLASS"),
    (["--py", f"{EXAMPLE}:HoldAndClaim", "--listen", "nonsense"], "cannot open a Zenoh session"),
])
def test_taoda_serve_refuses_bad_input_with_one_line(args, says, capsys, monkeypatch):
    from taoda_policy.cli import main

    monkeypatch.chdir(ROOT)
    assert main(["serve", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("taoda: error: ") and says in err and err.count("\n") == 1
