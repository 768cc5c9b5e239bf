"""Payload codecs, key expressions and the seeded fault injector."""

from __future__ import annotations

import pytest

from scheduler import FaultInjector, FaultSpec, Keys, SchedulerConfigError
from scheduler.protocol import Claim, Clock, Command, Failure, Gone, Progress, ProtocolError, State, decode_uplink


pytestmark = pytest.mark.timeout(10)


def test_keys_of_a_run():
    k = Keys("trial7")
    assert k.task("g1_0") == "restaurant/trial7/robot/g1_0/task"
    assert k.progress("g1_0") == "restaurant/trial7/robot/g1_0/progress"
    assert k.state("g1_0") == "restaurant/trial7/robot/g1_0/state"
    assert k.claim("g1_0") == "restaurant/trial7/robot/g1_0/claim"
    assert k.alive("g1_0") == "restaurant/trial7/alive/g1_0"
    assert k.clock == "restaurant/trial7/clock"
    assert k.parse_uplink("restaurant/trial7/robot/g1_0/claim") == ("g1_0", "claim")
    with pytest.raises(ProtocolError):
        Keys("a/b")


def test_payloads_round_trip_and_stay_small():
    c = Command(3, "p0.cook#1", "cook_dumplings", (9.5, 1.0), (9.5, 1.0), 40.0, True)
    assert Command.decode(c.encode()) == c
    assert Command.decode(Command(4, None).encode()) == Command(4, None)
    # A meeting's Command names the robot met there ("w"); others carry no such field.
    met = Command(5, "p0.deliver#1", "deliver_dishes", (4.7, 1.4), (0.75, 1.7), 40.0, False, "g1_0")
    assert Command.decode(met.encode()) == met and b'"w":"g1_0"' in met.encode()
    assert b'"w"' not in c.encode() and Command.decode(c.encode()).partner == ""
    assert Clock.decode(Clock(12, 0.6).encode()) == Clock(12, 0.6)
    for m in (Progress("g1_0", 12, 40, "p0.cook#1", 0.42), Claim("g1_0", 12, 42, "p0.cook#1", 1.0),
              State("g1_0", 12, 41, "work", "p0.cook#1", (9.5, 1.0)), State("g1_0", 1, 2, "idle", None, (0.0, 0.0))):
        assert decode_uplink("g1_0", m.kind, m.encode()) == m
    assert Progress("g1_0", 12, 40, "p0.cook#1", 0.42).encode() == b'{"k":12,"s":40,"a":"p0.cook#1","p":0.42}'
    assert len(State("g1_0", 12, 41, "work", "p0.cook#1", (9.5, 1.0)).encode()) < 64
    # A Failure says "h":1 only when the robot still holds the task's load; without it, the bytes are as before.
    plain, held = Failure("g1_0", 12, 43, "p0.cook#1", "expert: no grasp"), Failure("g1_0", 12, 43, "p0.cup#1", "drive", True)
    assert plain.encode() == b'{"k":12,"s":43,"a":"p0.cook#1","r":"expert: no grasp"}'
    assert held.encode() == b'{"k":12,"s":43,"a":"p0.cup#1","r":"drive","h":1}'
    assert decode_uplink("g1_0", "failure", plain.encode()) == plain and decode_uplink("g1_0", "failure", held.encode()) == held


@pytest.mark.parametrize("kind,data", [("progress", b"{"), ("state", b'{"k":1,"s":1,"m":"flying","a":null,"xy":[0,0]}'),
                                       ("claim", b'{"k":1}'), ("weird", b"{}"),
                                       ("failure", b'{"k":1,"s":1,"a":"a#1","r":"x","h":2}')])
def test_bad_payloads_raise_protocol_error(kind, data):
    with pytest.raises(ProtocolError):
        decode_uplink("g1_0", kind, data)


def _msgs(k):
    return [Progress("r", k, i, "a#1", 0.1) for i in range(50)] + [Gone("r", k)]


def test_fault_injector_is_seeded():
    spec = FaultSpec(drop=0.2, delay=0.2, duplicate=0.2, reorder=0.5)
    runs = []
    for seed in (1, 1, 2):
        inj = FaultInjector(spec, seed)
        runs.append([inj.apply(k, _msgs(k)) for k in range(20)])
    assert runs[0] == runs[1] and runs[0] != runs[2]


def test_fault_injector_rates_and_liveliness_untouched():
    inj = FaultInjector(FaultSpec(drop=0.2), 0)
    out = [m for k in range(40) for m in inj.apply(k, _msgs(k))]
    gone = [m for m in out if isinstance(m, Gone)]
    assert len(gone) == 40  # liveliness changes are never dropped
    assert 0.15 < inj.stats["dropped"] / 2000 < 0.25


def test_delayed_messages_arrive_later():
    inj = FaultInjector(FaultSpec(delay=1.0, max_delay_ticks=2), 0)
    assert inj.apply(0, _msgs(0)[:5]) == []
    later = inj.apply(1, []) + inj.apply(2, [])
    assert sorted(m.seq for m in later) == [0, 1, 2, 3, 4]


def test_fault_spec_validated():
    with pytest.raises(SchedulerConfigError, match=r"^faults.drop: must be in \[0, 1\], got 1.5$"):
        FaultSpec(drop=1.5)


def test_scheduler_imports_nothing_of_the_simulator_and_decides_without_wall_clock():
    import ast
    import pathlib

    import scheduler

    root = pathlib.Path(scheduler.__file__).parent
    for f in root.glob("*.py"):
        tree = ast.parse(f.read_text())
        mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not mods & {"restaurant", "agents", "worlds", "taoda_policy", "mujoco"}, f.name
        if f.name in ("core.py", "dispatch.py", "config.py", "events.py", "robots.py"):
            assert "time" not in mods, f"{f.name} must not read the wall clock"
