"""The explicit task registry: ``TASKS`` maps every task name to its factory.

Nothing registers itself on import: this dict is the whole list, so the set of tasks does not
depend on which modules happen to be imported (STYLE: explicit registries).
"""

from __future__ import annotations

import difflib
from typing import Any, Callable

from restaurant.errors import RestaurantError
from restaurant.tasks import library as L
from restaurant.tasks.base import TaskSpec


class UnknownTaskError(RestaurantError):
    """A task name that is not in :data:`TASKS`; the message lists the valid names."""


TASKS: dict[str, Callable[[], TaskSpec]] = {
    # G1 (TAO-DA)
    "steamer_delivery_left": L.steamer_delivery_left,
    "steamer_delivery_right": L.steamer_delivery_right,
    "bottle_grasping": L.bottle_grasping,
    "fruit_grasping": L.fruit_grasping,
    "tea_pouring": L.tea_pouring,
    "green_tea": L.green_tea,
    "black_tea": L.black_tea,
    "collaborative_tea": L.collaborative_tea,
    "desktop_organization": L.desktop_organization,
    "take_from_courier": L.take_from_courier,
    "hand_to_courier": L.hand_to_courier,
    "wipe_table": L.wipe_table,
    "restock_cups": L.restock_cups,
    # couriers
    "guide_party": L.guide_party,
    "deliver_dishes": L.deliver_dishes,
    "deliver_drinks": L.deliver_drinks,
    "return_dishes": L.return_dishes,
    "dock_to_charge": L.dock_to_charge,
    # station arms
    "cook_dumplings": L.cook_dumplings,
    "brew_tea": L.brew_tea,
    "plate_fruit": L.plate_fruit,
    "dispense_drink": L.dispense_drink,
    "load_dish_rack": L.load_dish_rack,
}


def load(name: str) -> TaskSpec:
    """The task called ``name``; an unknown name raises :class:`UnknownTaskError` with a close match."""
    try:
        factory = TASKS[name]
    except KeyError:
        close = difflib.get_close_matches(name, TASKS, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownTaskError(f"unknown task {name!r}: expected one of {sorted(TASKS)}{hint}") from None
    spec = factory()
    if spec.name != name:  # a factory filed under the wrong key would score the wrong task
        raise RestaurantError(f"task registry: {name!r} builds a task named {spec.name!r}")
    return spec


def task_table() -> list[dict[str, Any]]:
    """One row per task, in registry order: what ``restaurant tasks`` prints.

    Keys: ``name``, ``robot_types`` (tuple), ``arm_mode`` (str or None), ``instructions``
    (count), ``time_budget`` [s].
    """
    rows = []
    for name in TASKS:
        t = load(name)
        rows.append({"name": t.name, "robot_types": t.robot_types, "arm_mode": t.arm_mode,
                     "instructions": len(t.instructions), "time_budget": t.time_budget})
    return rows
