"""Helpers of the scheduler tests: a small service over the project's task names."""

from __future__ import annotations

import copy
from typing import Any

from scheduler import default_service_dict

DT = 0.1  # control period of the tests [s sim]

# Durations of the stand-ins [s sim]: short so that a test is a few hundred ticks.
DURATIONS = {
    "cook_dumplings": (1.5, 2.0), "hand_to_courier": (0.8, 1.0), "deliver_dishes": (1.5, 2.0),
    "take_from_courier": (0.5, 0.8), "guide_party": (0.8, 1.0), "return_dishes": (1.0, 1.2),
}


def small_service(**overrides: Any) -> dict[str, Any]:
    """A small service over the project's task names: 2 tables, 4-5 robots, one chain.

    cook (arm, kitchen_0) -> hand (g1, pass_counter) -> deliver (courier, -> table)
    -> take (g1, table). Robots start close to where they work; times in sim seconds.
    """
    d = default_service_dict()
    d["tables"] = ["table_0", "table_1"]
    d["robots"] = [
        {"id": "arm_0", "type": "arm", "home": "kitchen_0", "speed_mps": 0.0},
        {"id": "g1_0", "type": "g1", "home": "pass_counter", "speed_mps": 2.0},
        {"id": "courier_0", "type": "courier", "home": "pass_counter", "speed_mps": 3.0},
        {"id": "courier_1", "type": "courier", "home": "dock_1", "speed_mps": 3.0},
    ]
    d["menu"] = [{"name": "dumplings", "nodes": [
        {"id": "cook", "task": "cook_dumplings", "station": "kitchen_0", "budget_s": 3.0},
        {"id": "hand", "task": "hand_to_courier", "station": "pass_counter", "depends_on": ["cook"], "budget_s": 2.0},
        {"id": "deliver", "task": "deliver_dishes", "station": "pass_counter", "dest": "{table}",
         "depends_on": ["hand"], "budget_s": 3.0},
        {"id": "take", "task": "take_from_courier", "station": "{table}", "depends_on": ["deliver"], "budget_s": 2.0},
    ]}]
    d["arrivals"] = {"parties": 2, "mean_interarrival_s": 4.0}
    d["handoff"] = {"tau_pre": 0.6, "tau_done": 0.95}
    d["faults"] = {"timeout_factor": 3.0, "max_retries": 2, "heartbeat_timeout_s": 1.0, "stall_s": 1.0, "progress_epsilon": 0.05,
                   "resend_s": 0.3, "watchdog_s": 0.1, "max_queue": 0}
    for k, v in overrides.items():
        d[k] = v
    return copy.deepcopy(d)



def kinds(events, kind) -> list:
    return [e for e in events if e.kind.value == kind]
