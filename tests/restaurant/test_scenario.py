"""Scenario files: the shipped ones validate; each bad one fails with one exact line, exit 2."""

from __future__ import annotations

import copy
import os
import time
from pathlib import Path

import pytest
import yaml

from restaurant.cli import main
from taoda_policy.config import REGISTRY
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
    assert sc.latency("g1_0") == 0.037 and sc.latency("courier_0") == 0.0
    assert {r.policy for r in sc.robots if r.type != "g1"} == {EXPERT}
    assert {r.policy for r in sc.robots if r.type == "g1"} == {"dual_tower_tcp"}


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
     "colour: unknown key (valid keys: bus, control_dt, dispatcher, layout, n_guests, name, policies, "
     "policy_latency_s, record, robots, seed, service, tick_s, trial_time_budget_s, trials, world)"),
    ("unknown layout", _set("layout", "north_kitchn"),
     "layout: unknown layout 'north_kitchn' (shipped: default, north_kitchen); did you mean 'north_kitchen'?"),
    ("layout not a name or mapping", _set("layout", 3),
     "layout: expected a shipped layout's name (default, north_kitchen) or a mapping of floor-plan parts, got 3"),
    ("unknown layout key", _set("layout", {"tabels": []}),
     "layout.tabels: unknown key (valid keys: arm_mounts, base, counters, dining_area, docks, entrance_half_width, "
     "half_length, half_width, parks, partitions, tables, wall_height)"),
    ("unknown layout base", _set("layout", {"base": "attic"}),
     "layout.base: unknown layout 'attic' (shipped: default, north_kitchen)"),
    ("short dock", _set("layout", {"docks": [[0.0, 0.0]]}),
     "layout.docks[0]: list should have at least 3 items after validation, not 2, got [0.0, 0.0]"),
    ("bad table part", _set("layout", {"tables": [{"x": -3.2, "y": 1.7}, {"x": -0.3, "y": 1.7, "seats": 3},
                                                  {"x": -3.2, "y": -1.7}]}),
     "layout.tables[1]: table seats must be 2 or 4, got 3"),
    ("too few tables", _set("layout", {"tables": [{"x": -3.2, "y": 1.7}, {"x": -0.3, "y": 1.7}]}),
     "layout: layout needs 3 to 16 dining tables (the scene's table props stand on tables 0-2), got 2"),
    ("layout part in the way", _set("layout", {"partitions": [[-3.2, 1.7, 0.1, 0.1]]}),
     "layout: table_0 overlaps partition 0"),
    ("NaN in a layout", _set("layout", {"half_width": float("nan")}),
     "layout.half_width: input should be a finite number, got nan"),
    ("a station the layout lacks", _set("layout", {"docks": [[-5.0, -3.3, 1.5708]]}),
     "service.stations[8]: a station that does not exist in the floor plan: 'dock_1'"),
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
     f"robots[0].policy: unknown policy 'dual_towr_default' (expected 'expert', one of {', '.join(sorted(REGISTRY))}, "
     "a checkpoint path, py:MODULE:CLASS / py:FILE.py:CLASS, or zenoh:ENDPOINT); did you mean 'dual_tower_default'?"),
    ("learned policy on a courier", _set("policies.courier", "dual_tower_default"),
     "policies.courier: a courier robot runs the 'expert' policy only, got 'dual_tower_default'"),
    ("missing checkpoint", _set("robots.0.policy", "ckpt/none.safetensors"),
     "robots[0].policy: checkpoint 'ckpt/none.safetensors' does not exist"),
    ("negative latency", _set("policy_latency_s", {"expert": -0.1}), "policy_latency_s.expert: must be >= 0, got -0.1"),
    ("latency of an unused policy", _set("policy_latency_s", {"dual_mask_default": 0.048}),
     "policy_latency_s.dual_mask_default: no robot runs policy 'dual_mask_default' (policies in use: "
     "dual_tower_tcp, expert)"),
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
    # -- issue 14: each class of mistake that used to pass, or to end in a traceback ------------
    # a list where a name is expected (was: unhashable type: 'list')
    ("task name is a list", _set(f"{SVC_NODE}.task", ["cook_dumplings"]),
     "service.menu[0].nodes[2].task: input should be a valid string, got ['cook_dumplings']"),
    ("station name is a list", _set(f"{SVC_NODE}.station", ["kitchen_0"]),
     "service.menu[0].nodes[2].station: input should be a valid string, got ['kitchen_0']"),
    ("capability name is a list", _set("service.capabilities.arm", [["cook_dumplings"]]),
     "service.capabilities.arm[0]: input should be a valid string, got ['cook_dumplings']"),
    # cross-field rule of the hand-off thresholds
    ("tau_pre above tau_done", _set("service.handoff", {"tau_pre": 0.9, "tau_done": 0.8}),
     "service.handoff.tau_pre: must be below tau_done (0.8), got 0.9"),
    ("tau_pre equal to tau_done", _set("service.handoff", {"tau_pre": 0.8, "tau_done": 0.8}),
     "service.handoff.tau_pre: must be below tau_done (0.8), got 0.8"),
    # NaN and infinity
    ("NaN first arrival", _set("service.arrivals.first_arrival_s", float("nan")),
     "service.arrivals.first_arrival_s: input should be a finite number, got nan"),
    ("infinite timeout factor", _set("service.faults.timeout_factor", float("inf")),
     "service.faults.timeout_factor: input should be a finite number, got inf"),
    ("NaN progress epsilon", _set("service.faults.progress_epsilon", float("nan")),
     "service.faults.progress_epsilon: input should be a finite number, got nan"),
    ("NaN control_dt", _set("control_dt", float("nan")), "control_dt: input should be a finite number, got nan"),
    ("infinite trial budget", _set("trial_time_budget_s", float("inf")),
     "trial_time_budget_s: input should be a finite number, got inf"),
    ("NaN latency", _set("policy_latency_s.dual_tower_default", float("nan")),
     "policy_latency_s.dual_tower_default: input should be a finite number, got nan"),
    # floats where counts belong (were silently truncated)
    ("float max_retries", _set("service.faults.max_retries", 1.5),
     "service.faults.max_retries: input should be a valid integer, got 1.5"),
    ("float party size", _set("service.arrivals.party_size", [1, 2.5]),
     "service.arrivals.party_size: expected [lo, hi], two whole numbers, got [1, 2.5]"),
    ("float parties", _set("service.arrivals.parties", 2.5),
     "service.arrivals.parties: input should be a valid integer, got 2.5"),
    ("float trials", _set("trials", 1e30), "trials: input should be a valid integer, got 1e+30"),
    # booleans where numbers belong
    ("boolean budget_s", _set(f"{SVC_NODE}.budget_s", True),
     "service.menu[0].nodes[2].budget_s: input should be a valid number, got True"),
    ("boolean tau_done", _set("service.handoff.tau_done", True),
     "service.handoff.tau_done: input should be a valid number, got True"),
    ("boolean seed", _set("seed", True), "seed: input should be a valid integer, got True"),
    ("boolean wait_s", _set("service.menu.0.nodes.1.wait_s", [True, 3]),
     "service.menu[0].nodes[1].wait_s: expected [lo, hi], two numbers, got [True, 3]"),
    ("integer as predispatch", _set(f"{SVC_NODE}.predispatch", 1),
     "service.menu[0].nodes[2].predispatch: input should be a valid boolean, got 1"),
    # robot speeds by type
    ("courier speed 0", _set("service.robots.2.speed_mps", 0),
     "service.robots[2].speed_mps: a courier drives between stations: must be > 0, got 0"),
    ("arm that drives", _set("service.robots.4.speed_mps", 0.5),
     "service.robots[4].speed_mps: an arm is fixed at its home station: must be 0, got 0.5"),
    ("speed past the bound", _set("service.robots.2.speed_mps", 1000),
     "service.robots[courier_0].speed_mps: must be <= 10, got 1000.0"),
    # misleading messages before: letters of a string, "(none)", another node blamed
    ("string depends_on", _set("service.menu.0.nodes.3.depends_on", "cook"),
     "service.menu[0].nodes[3].depends_on: input should be a valid list, got 'cook'"),
    ("string robot_types", _set(f"{SVC_NODE}.robot_types", "arm"),
     "service.menu[0].nodes[2].robot_types: input should be a valid list, got 'arm'"),
    ("integer node id", _set(f"{SVC_NODE}.id", 5), "service.menu[0].nodes[2].id: input should be a valid string, got 5"),
    ("node not a mapping", _set(SVC_NODE, ["x"]), "service.menu[0].nodes[2]: expected a mapping, got list"),
    ("capabilities not a mapping", _set("service.capabilities", ["g1"]),
     "service.capabilities: expected a mapping, got list"),
    ("unknown node key", _set(f"{SVC_NODE}.colour", "red"),
     "service.menu[0].nodes[2]: unknown key(s) ['colour']; valid keys are ['budget_s', 'depends_on', 'dest', 'id', 'meet', "
     "'predispatch', 'robot_types', 'same_robot_as', 'station', 'task', 'wait_s']"),
    ("a table twice", _set("service.tables", ["table_0", "table_0"]), "service.tables: a table listed twice: ['table_0']"),
    # upper bounds of every count and size
    ("n_guests past the bound", _set("n_guests", 10_000_000), "n_guests: must be <= 32, got 10000000"),
    ("trials past the bound", _set("trials", 10_001), "trials: must be <= 10000, got 10001"),
    ("parties past the bound", _set("service.arrivals.parties", 1001),
     "service.arrivals.parties: must be <= 1000, got 1001"),
    ("party size past the bound", _set("service.arrivals.party_size", [1, 17]),
     "service.arrivals.party_size: expected finite 1 <= lo <= hi <= 16, got [1, 17]"),
    ("max_retries past the bound", _set("service.faults.max_retries", 11),
     "service.faults.max_retries: must be <= 10, got 11"),
    ("node budget past the bound", _set(f"{SVC_NODE}.budget_s", 1e9),
     "service.menu[0].nodes[2].budget_s: must be <= 86400, got 1000000000.0"),
    ("trial budget past the bound", _set("trial_time_budget_s", 1e6),
     "trial_time_budget_s: must be <= 86400 (a day of sim time), got 1000000.0"),
    ("seed past the bound", _set("seed", 2**64),
     "seed: must be <= 9223372036854775807 (a signed 64-bit integer), got 18446744073709551616"),
    ("barrier past the bound", _set("bus", {"barrier_timeout_s": 1e9}),
     "bus.barrier_timeout_s: must be <= 600, got 1000000000.0"),
    ("delay ticks past the bound", _set("bus", {"faults": {"max_delay_ticks": 1000}}),
     "bus.faults.max_delay_ticks: must be <= 100, got 1000"),
    ("name past the bound", _set("name", "x" * 100_000),
     "name: string should have at most 200 characters, got 'xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx...xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx'"),
    # a bus config that Zenoh cannot read is found at validation, not in every trial
    ("zenoh config not a zenoh file", _set("bus", {"zenoh_config": str(Path(__file__).resolve().parents[2] / "README.md")}),
     f"bus.zenoh_config: '{Path(__file__).resolve().parents[2] / 'README.md'}' is not a Zenoh config file "
     "(Unsupported file type '.md' (.json, .json5 and .yaml are supported))"),
    # a file that is not a checkpoint's (the loader would have blamed the folder it lies in)
    ("policy names a stray file", _set("robots.0.policy", str(Path(__file__).resolve())),
     f"robots[0].policy: '{Path(__file__).resolve()}' is not a checkpoint: name a checkpoint folder or its "
     "config.json or model.safetensors"),
]

def _laughs(levels: int) -> str:
    """A "billion laughs" YAML document: 9 ** levels strings from a few hundred bytes."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, levels):
        lines.append(f"l{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * 9) + "]")
    return "\n".join(lines) + f"\nname: *l{levels - 1}\n"


BAD_TEXT: list[tuple[str, str, str]] = [
    ("malformed YAML", "name: [smoke\nseed: 1\n", "(file): malformed YAML at line 2, column 5: expected ',' or ']', but got ':'"),
    ("empty file", "", "(top level): the scenario is empty"),
    ("non-mapping top level", "- a\n- b\n", "(top level): expected a mapping of scenario keys, got list"),
    ("duplicate key", "name: a\nseed: 1\nname: b\n", "(file): duplicate key 'name' at line 3 (first at line 1)"),
    ("duplicate nested key", "service:\n  handoff: {tau_pre: 0.5, tau_pre: 0.6}\n",
     "(file): duplicate key 'tau_pre' at line 2 (first at line 2)"),
    ("alias bomb", _laughs(9),
     "(file): the document expands to more than 100000 values (YAML aliases?); a scenario is far smaller"),
    ("recursive alias", "name: &a [*a]\n", "(file): a YAML alias refers to a value that contains it (a recursive document)"),
    ("nested too deep", "name: " + "[" * 40 + "]" * 40 + "\n", "(file): nested deeper than 32 levels"),
    ("a list as a key", "? [a, b]\n: 1\n", "(file): a key at line 1 is not a name, got ['a', 'b']"),
    ("file too big", "# " + "x" * (1 << 20) + "\n", f"(file): {(1 << 20) + 3} characters; a scenario file is at most 1048576"),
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


def test_merge_keys_may_override_without_being_duplicates() -> None:
    from restaurant.scenario import parse_yaml

    assert parse_yaml("base: &b {x: 1, y: 2}\nother: {<<: *b, x: 3}\n")["other"] == {"x": 3, "y": 2}


def test_alias_bomb_is_refused_fast_with_a_short_message(tmp_path, capsys) -> None:
    """9 ** 9 strings once expanded: refused in well under a second, the message one short line."""
    f = tmp_path / "bomb.yaml"
    f.write_text(_laughs(9))
    t0 = time.perf_counter()
    assert main(["validate", str(f)]) == 2
    assert time.perf_counter() - t0 < 2.0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 200


def test_quoted_values_are_capped() -> None:
    """An error quotes at most QUOTE_LIMIT characters of a value, however big the value."""
    from scheduler.config import QUOTE_LIMIT

    big = [["x" * 1000] * 1000] * 50  # what a smaller alias bomb would hand to a message
    d = _set(SVC_NODE + ".task", big)(copy.deepcopy(_smoke()))
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    msg = str(ei.value)
    assert msg.startswith("service.menu[0].nodes[2].task: input should be a valid string, got [")
    assert len(msg) <= len("service.menu[0].nodes[2].task: input should be a valid string, got ") + QUOTE_LIMIT


def test_a_zenoh_config_file_is_read_at_validation_and_resolved(tmp_path) -> None:
    """A real Zenoh config next to the scenario: accepted, and every trial gets its absolute path."""
    (tmp_path / "zenoh.json5").write_text('{mode: "peer", scouting: {multicast: {enabled: false}}}\n')
    d = _smoke()
    d["bus"] = {"zenoh_config": "zenoh.json5"}
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(d))
    assert load_scenario(f).bus.zenoh_config == str(tmp_path / "zenoh.json5")
    (tmp_path / "zenoh.json5").write_text("{mode: \n")  # a JSON5 file Zenoh cannot parse
    with pytest.raises(ScenarioError, match=r"^bus.zenoh_config: 'zenoh.json5' is not a Zenoh config file \("):
        load_scenario(f)


def test_checkpoint_file_names_match_the_policy_package() -> None:
    from taoda_policy.checkpoint import CONFIG_FILE, WEIGHTS_FILE

    from restaurant.scenario import CHECKPOINT_FILES

    assert CHECKPOINT_FILES == (CONFIG_FILE, WEIGHTS_FILE)


def test_a_scenario_that_validates_builds_its_service_and_env() -> None:
    """What validate accepts is what a trial runs: the shipped files build every part a trial needs."""
    for name in SCENARIOS:
        sc = load_scenario(scenario_path(name))
        assert isinstance(sc.service.arrivals.parties, int) and isinstance(sc.service.faults.max_retries, int)
        assert all(isinstance(v, int) for v in sc.service.arrivals.party_size)
        assert sc.service.handoff.tau_pre < sc.service.handoff.tau_done


def test_the_layout_key_builds_the_restaurant_and_its_stations() -> None:
    """``layout`` picks the floor plan: station points, the env's plan and the tasks' index parameters
    follow it; a mapping replaces parts of a base plan."""
    from restaurant.tasks.registry import load as load_task
    from worlds.layout import default_layout, north_kitchen_layout

    sc = load_scenario(scenario_path("north_kitchen"))
    lay = north_kitchen_layout()
    assert sc.layout == lay and sc.env_config().layout == lay
    assert sc.service.stations["pass_counter"] == pytest.approx(lay.counter("pass_counter").approach_point()[:2])
    assert sc.service.stations["table_2"] == pytest.approx(lay.tables[2].service_pose()[:2])
    assert "table_3" not in sc.service.stations
    guide = load_task("guide_party", sc.layout)
    assert dict((p.name, p.choices) for p in guide.params)["table"] == (0, 1, 2)
    assert dict((p.name, p.choices) for p in guide.params)["seat"] == (0, 1)  # table 2 seats two
    for name in ("guide_party", "dock_to_charge", "wipe_table"):  # the default plan: the library's own params
        assert load_task(name, default_scenario().layout).params == load_task(name).params
    d = _smoke()
    d["layout"] = {"base": "default", "docks": [[-5.0, -3.3, 1.5708], [-4.0, -3.3, 1.5708]]}
    custom = scenario_from_dict(d)
    assert custom.layout.docks == ((-5.0, -3.3, 1.5708), (-4.0, -3.3, 1.5708))
    assert custom.layout.tables == default_layout().tables  # the parts the file did not write: the base's
    assert dict((p.name, p.choices) for p in load_task("dock_to_charge", custom.layout).params)["dock"] == (0, 1)
    assert dict((p.name, p.default) for p in load_task("dock_to_charge", custom.layout).params)["dock"] == 1
    counters = [{"name": c.name, "x": c.x, "y": c.y, "half_x": c.half_x, "half_y": c.half_y,
                 "approach_yaw": c.approach_yaw} for c in default_layout().counters]
    counters[-1].update(x=4.4, height=0.8)  # the dish return 0.8 m east and lower; the rest as written
    d["layout"] = {"base": "default", "counters": counters}
    moved = scenario_from_dict(d).layout.counter("dish_return")
    assert (moved.x, moved.height, moved.approach_distance) == (4.4, 0.8, 0.42)
