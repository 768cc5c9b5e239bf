"""Service config: built from plain dicts, validated with messages that name the field."""

from __future__ import annotations

import pytest
from scheduler_testkit import small_service

from scheduler import SchedulerConfigError, ServiceConfig, default_service_config, default_service_dict
from scheduler.config import TABLE_PLACEHOLDER


pytestmark = pytest.mark.timeout(10)


def test_default_service_loads_with_the_default_fleet():
    cfg = default_service_config()
    assert [r.id for r in cfg.robots] == ["g1_0", "g1_1", "courier_0", "courier_1", "arm_0", "arm_1"]
    assert {r.type for r in cfg.robots} == {"g1", "courier", "arm"}
    assert cfg.tables == ("table_0", "table_1", "table_2", "table_3")
    assert any(n.station == TABLE_PLACEHOLDER for o in cfg.menu for n in o.nodes)


def test_config_is_frozen():
    cfg = default_service_config()
    with pytest.raises(AttributeError):
        cfg.handoff.tau_pre = 0.1  # type: ignore[misc]


def _err(d) -> str:
    with pytest.raises(SchedulerConfigError) as e:
        ServiceConfig.from_dict(d)
    assert isinstance(e.value, ValueError)
    return str(e.value)


def test_bad_threshold_names_the_field():
    assert _err(small_service(handoff={"tau_pre": 1.5})) == "handoff.tau_pre: must be in [0, 1], got 1.5"


def test_unknown_key_is_refused_not_ignored():
    msg = _err(small_service(handoff={"tau_pre": 0.5, "tau_dne": 0.9}))
    assert msg == "handoff: unknown key(s) ['tau_dne']; valid keys are ['tau_done', 'tau_pre']"


def test_cycle_in_task_graph():
    d = small_service()
    d["menu"][0]["nodes"][0]["depends_on"] = ["take"]
    assert _err(d) == "menu[dumplings].nodes: depends_on has a cycle"


def test_unknown_dependency():
    d = small_service()
    d["menu"][0]["nodes"][1]["depends_on"] = ["cok"]
    assert _err(d) == "menu[dumplings].node[hand].depends_on: unknown node 'cok'"


def test_task_no_robot_can_do():
    d = small_service()
    d["robots"] = [r for r in d["robots"] if r["type"] != "courier"]
    assert _err(d) == "menu[dumplings].node[deliver].task: no robot in the fleet can do 'deliver_dishes' at 'pass_counter'"


def test_fixed_arm_only_works_at_home():
    d = small_service()
    d["menu"][0]["nodes"][0]["station"] = "kitchen_1"
    assert _err(d) == "menu[dumplings].node[cook].task: no robot in the fleet can do 'cook_dumplings' at 'kitchen_1'"


def test_unknown_station():
    d = small_service()
    d["menu"][0]["nodes"][2]["dest"] = "table_9"
    assert _err(d) == "menu[dumplings].node[deliver].dest: unknown station 'table_9'"


def test_node_needs_task_or_wait():
    d = small_service()
    d["menu"][0]["nodes"].append({"id": "eat"})
    assert _err(d) == "menu[0].nodes[4]: set exactly one of 'task' (robot task) or 'wait_s' (party activity)"


def test_robot_type_without_capabilities():
    d = default_service_dict()
    d["robots"].append({"id": "x_0", "type": "drone", "home": "dock_0"})
    assert _err(d) == "robots[x_0].type: no capabilities for type 'drone'; known types ['arm', 'courier', 'g1']"


def test_bad_fault_rule():
    d = small_service()
    d["faults"] = {"max_retries": -1}
    assert _err(d) == "faults.max_retries: must be >= 0, got -1"


# -- the service section's shape, checked by pydantic at the boundary (issue 14) ---------------
def _node(**changes):
    d = small_service()
    d["menu"][0]["nodes"][1].update(changes)
    return d


SHAPE: list[tuple[str, dict, str]] = [
    ("string for a number", small_service(handoff={"tau_pre": "0.5", "tau_done": 0.9}),
     "handoff.tau_pre: input should be a valid number, got '0.5'"),
    ("boolean for a number", small_service(handoff={"tau_pre": 0.5, "tau_done": True}),
     "handoff.tau_done: input should be a valid number, got True"),
    ("NaN", small_service(arrivals={"parties": 2, "first_arrival_s": float("nan")}),
     "arrivals.first_arrival_s: input should be a finite number, got nan"),
    ("infinity", small_service(faults={"timeout_factor": float("inf")}),
     "faults.timeout_factor: input should be a finite number, got inf"),
    ("float count", small_service(faults={"max_retries": 2.0}), "faults.max_retries: input should be a valid integer, got 2.0"),
    ("boolean count", small_service(arrivals={"parties": True}), "arrivals.parties: input should be a valid integer, got True"),
    ("float party size", small_service(arrivals={"party_size": [1.0, 2]}),
     "arrivals.party_size: expected [lo, hi], two whole numbers, got [1.0, 2]"),
    ("string list", _node(depends_on="cook"), "menu[0].nodes[1].depends_on: input should be a valid list, got 'cook'"),
    ("list for a name", _node(task=["hand_to_courier"]),
     "menu[0].nodes[1].task: input should be a valid string, got ['hand_to_courier']"),
    ("empty name", _node(id=""), "menu[0].nodes[1].id: string should have at least 1 character, got ''"),
    ("station point of text", small_service(stations={"entrance": ["a", 0]}),
     "stations.entrance[0]: input should be a valid number, got 'a'"),
    ("station point of three", {**small_service(), "stations": {**small_service()["stations"], "entrance": [0, 0, 0]}},
     "stations.entrance: expected a finite (x, y) point within 1000 m of the origin, got (0.0, 0.0, 0.0)"),
    ("tau_pre not below tau_done", small_service(handoff={"tau_pre": 0.95, "tau_done": 0.9}),
     "handoff.tau_pre: must be below tau_done (0.9), got 0.95"),
    ("progress epsilon past the bound", small_service(faults={"progress_epsilon": 0.9}),
     "faults.progress_epsilon: must be >= 0 and <= 0.5, got 0.9"),
    ("parties past the bound", small_service(arrivals={"parties": 5000}), "arrivals.parties: must be <= 1000, got 5000"),
    ("max_queue past the bound", small_service(faults={"max_queue": 99}), "faults.max_queue: must be <= 16, got 99"),
    ("node budget as a node's own check", _node(budget_s=0),
     "menu[0].nodes[1].budget_s: must be > 0, got 0.0"),
    ("not a mapping", small_service(handoff=[0.5, 0.9]), "handoff: expected a mapping, got list"),
    ("two unknown keys", small_service(faults={"retries": 1, "stall": 2}),
     "faults: unknown key(s) ['retries', 'stall']; valid keys are ['heartbeat_timeout_s', 'max_queue', 'max_retries', "
     "'progress_epsilon', 'resend_s', 'stall_s', 'timeout_factor', 'watchdog_s']"),
    ("unknown top-level key", small_service(colour="red"),
     "service: unknown key(s) ['colour']; valid keys are ['arrivals', 'capabilities', 'faults', 'handoff', 'menu', "
     "'robots', 'stations', 'tables']"),
    ("missing stations", {k: v for k, v in small_service().items() if k != "stations"}, "stations: required"),
]


@pytest.mark.parametrize("label,data,message", SHAPE, ids=[s[0] for s in SHAPE])
def test_service_shape(label, data, message):
    assert _err(data) == message


def test_python_callers_may_pass_tuples():
    """Tuples where YAML writes lists are fine; only the item types are strict."""
    d = small_service()
    d["tables"] = ("table_0", "table_1")
    d["menu"][0]["nodes"][1]["depends_on"] = ("cook",)
    d["stations"] = {k: tuple(v) for k, v in d["stations"].items()}
    cfg = ServiceConfig.from_dict(d)
    assert cfg.tables == ("table_0", "table_1") and cfg.menu[0].nodes[1].depends_on == ("cook",)
    assert ServiceConfig.from_dict(small_service()) == cfg


def test_dataclasses_check_cross_field_rules_on_their_own():
    from scheduler.config import HandoffRules

    with pytest.raises(SchedulerConfigError, match=r"^handoff.tau_pre: must be below tau_done \(0.8\), got 0.8$"):
        HandoffRules(tau_pre=0.8, tau_done=0.8)
