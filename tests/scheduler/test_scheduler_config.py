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
    assert _err(d) == "node[eat]: set exactly one of 'task' (robot task) or 'wait_s' (party activity)"


def test_robot_type_without_capabilities():
    d = default_service_dict()
    d["robots"].append({"id": "x_0", "type": "drone", "home": "dock_0"})
    assert _err(d) == "robots[x_0].type: no capabilities for type 'drone'; known types ['arm', 'courier', 'g1']"


def test_bad_fault_rule():
    d = small_service()
    d["faults"] = {"max_retries": -1}
    assert _err(d) == "faults.max_retries: must be >= 0, got -1"
