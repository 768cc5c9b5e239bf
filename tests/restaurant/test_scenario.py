"""Scenario files: the shipped ones validate; each bad one fails with one exact line, exit 2."""

from __future__ import annotations

import copy
import os

import pytest
import yaml

from restaurant.cli import main
from restaurant.errors import ScenarioError
from restaurant.scenario import (
    EXPERT,
    SCENARIOS,
    default_scenario,
    floor_plan_stations,
    load_scenario,
    scenario_from_dict,
    scenario_path,
)


def _smoke() -> dict:
    return yaml.safe_load(scenario_path("smoke").read_text())


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenarios_validate(name: str) -> None:
    sc = load_scenario(scenario_path(name))
    assert sc.name == name
    assert [r.id for r in sc.robots] == ["g1_0", "g1_1", "courier_0", "courier_1", "arm_0", "arm_1"]
    assert {r.id for r in sc.service.robots} == {r.id for r in sc.robots}
    assert sc.env_config().control_dt == sc.control_dt


def test_default_scenario_covers_task_types_and_floor_plan() -> None:
    sc = default_scenario()
    assert len(sc.task_types()) >= 20
    # Omitted stations come from the floor plan itself, so a moved counter cannot drift.
    assert dict(sc.service.stations) == floor_plan_stations()
    assert sc.latency("g1_0") == 0.048 and sc.latency("courier_0") == 0.0
    assert {r.policy for r in sc.robots if r.type != "g1"} == {EXPERT}
    assert {r.policy for r in sc.robots if r.type == "g1"} == {"dual_tower_default"}


def test_trial_seeds_are_fixed_and_distinct() -> None:
    sc = load_scenario(scenario_path("smoke"))
    seeds = [sc.trial_seed(i) for i in range(50)]
    assert len(set(seeds)) == 50 and seeds == [load_scenario(scenario_path("smoke")).trial_seed(i) for i in range(50)]


def test_station_forms() -> None:
    plan = floor_plan_stations()
    listed = scenario_from_dict(_smoke())  # a list of names: floor-plan points
    assert set(listed.service.stations) == {"entrance", "table_0", "table_1", "pass_counter", "kitchen_0", "tea_bar",
                                            "dish_return", "dock_0", "dock_1"}
    assert all(listed.service.stations[k] == plan[k] for k in listed.service.stations)
    d = _smoke()
    d["service"]["stations"] = {k: [0.5, 0.5] for k in d["service"]["stations"]}  # pinned points win
    assert set(scenario_from_dict(d).service.stations.values()) == {(0.5, 0.5)}


def test_per_robot_policy_overrides_type() -> None:
    d = _smoke()
    d["robots"][1]["policy"] = "dual_mask_default"
    d["robots"][0]["policy"] = EXPERT
    d["policy_latency_s"] = {"dual_mask_default": 0.3}
    sc = scenario_from_dict(d)
    assert [r.policy for r in sc.robots[:2]] == [EXPERT, "dual_mask_default"]
    assert sc.latency("g1_1") == 0.3 and sc.latency("g1_0") == 0.0


def test_checkpoint_path_relative_to_file(tmp_path) -> None:
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "model.safetensors").write_bytes(b"")
    d = _smoke()
    d["robots"][0]["policy"] = "ckpt/model.safetensors"
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(d))
    assert load_scenario(f).robots[0].policy == "ckpt/model.safetensors"


def _set(path: str, value):
    """A mutation that sets ``a.b[0].c`` in the smoke scenario (value DELETE removes it)."""
    def apply(d: dict) -> dict:
        parts = [int(p) if p.isdigit() else p for p in path.replace("[", ".").replace("]", "").split(".")]
        node = d
        for p in parts[:-1]:
            node = node[p]
        if value is DELETE:
            del node[parts[-1]]
        else:
            node[parts[-1]] = value
        return d
    return apply


DELETE = object()
SVC_NODE = "service.menu.0.nodes.2"

BAD: list[tuple[str, object, str]] = [
    ("unknown key", _set("colour", "red"),
     "colour: unknown key (valid keys: bus, control_dt, dispatcher, n_guests, name, policies, policy_latency_s, "
     "record, robots, seed, service, tick_s, trial_time_budget_s, trials)"),
    ("tick not a multiple of control_dt", _set("tick_s", 0.33),
     "tick_s: must be a multiple of control_dt (0.05 s) in [0.05, 10] s, got 0.33"),
    ("unknown dispatcher", _set("dispatcher", "earliest_finsh"),
     "dispatcher: unknown dispatcher 'earliest_finsh' (expected one of earliest_finish, least_busy, nearest_idle); "
     "did you mean 'earliest_finish'?"),
    ("unknown nested key", _set("bus", {"port": 7447}),
     "bus.port: unknown key (valid keys: barrier_timeout_s, faults, zenoh_config)"),
    ("message drop out of range", _set("bus", {"faults": {"drop": 1.5}}),
     "bus.faults.drop: must be in [0, 1], got 1.5"),
    ("unknown robot key", _set("robots.0.home", "dock_0"),
     "robots[0].home: unknown key (valid keys: id, policy, type)"),
    ("wrong type", _set("control_dt", "fast"),
     "control_dt: input should be a valid number, got 'fast'"),
    ("bad seed type", _set("seed", "abc"), "seed: input should be a valid integer, got 'abc'"),
    ("float seed", _set("seed", 1.5), "seed: input should be a valid integer, got 1.5"),
    ("bad robot type", _set("robots.2.type", "g2"),
     "robots[2].type: unknown robot type 'g2' (expected one of arm, courier, g1)"),
    ("duplicate id", _set("robots.1.id", "g1_0"), "robots[1].id: duplicate robot id 'g1_0'"),
    ("unknown policy name", _set("robots.0.policy", "dual_towr_default"),
     "robots[0].policy: unknown policy 'dual_towr_default' (expected 'expert', one of dual_mask_default, "
     "dual_tower_bimanual, "
     "dual_tower_default, single_tower_default, tiny_test, or a checkpoint path); did you mean 'dual_tower_default'?"),
    ("learned policy on a courier", _set("policies.courier", "dual_tower_default"),
     "policies.courier: a courier robot runs the 'expert' policy only, got 'dual_tower_default'"),
    ("missing checkpoint", _set("robots.0.policy", "ckpt/none.safetensors"),
     "robots[0].policy: checkpoint 'ckpt/none.safetensors' does not exist"),
    ("negative latency", _set("policy_latency_s", {"expert": -0.1}), "policy_latency_s.expert: must be >= 0, got -0.1"),
    ("latency of an unused policy", _set("policy_latency_s", {"dual_mask_default": 0.048}),
     "policy_latency_s.dual_mask_default: no robot runs policy 'dual_mask_default' (policies in use: "
     "dual_tower_default, expert)"),
    ("missing menu", _set("service.menu", DELETE), "service.menu: need at least one order template"),
    ("task with no capable robot", lambda d: (_set("robots", d["robots"][:4])(d), _set("service.robots", d["service"]["robots"][:4])(d))[-1],
     "service.menu[0].nodes[2].task: a task with no capable robot: 'cook_dumplings' needs a robot of type arm, "
     "the scenario has courier, g1"),
    ("unknown task name", _set(f"{SVC_NODE}.task", "cook_noodles"),
     "service.menu[0].nodes[2].task: unknown task 'cook_noodles' (not in service.capabilities); did you mean 'cook_dumplings'?"),
    ("unknown station", _set(f"{SVC_NODE}.station", "kitchen_9"),
     "service.menu[0].nodes[2].station: a station that does not exist in the floor plan: 'kitchen_9'"),
    ("unknown listed station", lambda d: (d["service"]["stations"].append("patio"), d)[1],
     "service.stations[9]: a station that does not exist in the floor plan: 'patio'"),
    ("unknown station point", lambda d: _set("service.stations.patio", [0.0, 0.0])(
        _set("service.stations", {"entrance": [0, 0], "table_0": [1, 1], "table_1": [1, 2], "pass_counter": [2, 0],
                                  "kitchen_0": [4, 1], "tea_bar": [1, 3], "dish_return": [3, -2], "dock_0": [-5, -3],
                                  "dock_1": [-4, -3]})(d)),
     "service.stations.patio: a station that does not exist in the floor plan (expected one of dish_return, "
     "dock_0, dock_1, dock_2, dock_3, entrance, kitchen_0, kitchen_1, pass_counter, table_0, table_1, table_2, "
     "table_3, tea_bar)"),
    ("trial budget zero", _set("trial_time_budget_s", 0), "trial_time_budget_s: must be > 0, got 0"),
    ("trial budget negative", _set("trial_time_budget_s", -5.0), "trial_time_budget_s: must be > 0, got -5.0"),
    ("missing budget", _set("trial_time_budget_s", DELETE), "trial_time_budget_s: required"),
    ("control_dt off the physics step", _set("control_dt", 0.003),
     "control_dt: must be a multiple of the 0.002 s physics step in [0.002, 1.0] s, got 0.003"),
    ("service robots differ", _set("service.robots.0.id", "g1_9"),
     "service.robots: must be the scenario's robots; only in service: g1_9:g1; only in scenario: g1_0:g1"),
    ("scheduler's own check", _set("service.handoff.tau_pre", 1.5), "service.handoff.tau_pre: must be in [0, 1], got 1.5"),
    ("unknown service key", _set("service.colour", "red"),
     "service: unknown key(s) ['colour']; valid keys are ['arrivals', 'capabilities', 'faults', 'handoff', 'menu', "
     "'robots', 'stations', 'tables']"),
    ("robots not a list", _set("robots", "g1_0"), "robots: input should be a valid list, got 'g1_0'"),
    ("too few guest bodies", _set("n_guests", 1),
     "n_guests: 1 guest bodies cannot seat a party of 2 (service.arrivals.party_size)"),
]

BAD_TEXT: list[tuple[str, str, str]] = [
    ("malformed YAML", "name: [smoke\nseed: 1\n", "(file): malformed YAML at line 2, column 5: expected ',' or ']', but got ':'"),
    ("empty file", "", "(top level): the scenario is empty"),
    ("non-mapping top level", "- a\n- b\n", "(top level): expected a mapping of scenario keys, got list"),
]


def _run_cli(tmp_path, text: str, capsys) -> tuple[int, str, str]:
    f = tmp_path / "scenario.yaml"
    f.write_text(text)
    before = sorted(os.listdir(tmp_path))
    cwd = os.getcwd()
    os.chdir(tmp_path)  # anything the command wrote by mistake would land here
    try:
        rc = main(["validate", str(f)])
    finally:
        os.chdir(cwd)
    out = capsys.readouterr()
    assert sorted(os.listdir(tmp_path)) == before, "validate must write nothing"
    return rc, out.out, out.err


@pytest.mark.parametrize("label,mutate,message", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario(label, mutate, message, tmp_path, capsys) -> None:
    d = mutate(copy.deepcopy(_smoke()))
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, source=str(tmp_path / "scenario.yaml"))
    assert str(ei.value) == message
    rc, out, err = _run_cli(tmp_path, yaml.safe_dump(d, sort_keys=False), capsys)
    assert (rc, out, err) == (2, "", f"restaurant: error: {message}\n")


@pytest.mark.parametrize("label,text,message", BAD_TEXT, ids=[b[0] for b in BAD_TEXT])
def test_bad_scenario_text(label, text, message, tmp_path, capsys) -> None:
    rc, out, err = _run_cli(tmp_path, text, capsys)
    assert (rc, out, err) == (2, "", f"restaurant: error: {message}\n")


def test_missing_file(tmp_path, capsys) -> None:
    assert main(["validate", str(tmp_path / "nope.yaml")]) == 2
    assert capsys.readouterr().err == f"restaurant: error: (file): cannot read '{tmp_path / 'nope.yaml'}': No such file or directory\n"


def test_validate_ok(capsys) -> None:
    assert main(["validate", str(scenario_path("default"))]) == 0
    assert capsys.readouterr().out == "ok: default (6 robots, 4 menu items, 23 task types)\n"
