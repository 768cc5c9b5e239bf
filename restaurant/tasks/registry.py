"""The explicit task registry: ``TASKS`` maps every task name to its factory.

Nothing registers itself on import: this dict is the whole list, so the set of tasks does not
depend on which modules happen to be imported (STYLE: explicit registries).
"""

from __future__ import annotations

import difflib
from typing import Any, Callable

from restaurant.errors import RestaurantError
from restaurant.tasks import library as task_library
from restaurant.tasks.base import TaskSpec
from worlds.layout import Layout


class UnknownTaskError(RestaurantError):
    """A task name that is not in :data:`TASKS`; the message lists the valid names."""


TASKS: dict[str, Callable[[], TaskSpec]] = {
    # G1 (TAO-DA)
    "steamer_delivery_left": task_library.steamer_delivery_left,
    "steamer_delivery_right": task_library.steamer_delivery_right,
    "bottle_grasping": task_library.bottle_grasping,
    "fruit_grasping": task_library.fruit_grasping,
    "tea_pouring": task_library.tea_pouring,
    "green_tea": task_library.green_tea,
    "black_tea": task_library.black_tea,
    "collaborative_tea": task_library.collaborative_tea,
    "desktop_organization": task_library.desktop_organization,
    "desktop_organization_left": task_library.desktop_organization_left,  # one-arm modes: the transfer study
    "desktop_organization_right": task_library.desktop_organization_right,
    "take_from_courier": task_library.take_from_courier,
    "hand_to_courier": task_library.hand_to_courier,
    "wipe_table": task_library.wipe_table,
    "restock_cups": task_library.restock_cups,
    # couriers
    "guide_party": task_library.guide_party,
    "deliver_dishes": task_library.deliver_dishes,
    "deliver_drinks": task_library.deliver_drinks,
    "return_dishes": task_library.return_dishes,
    "dock_to_charge": task_library.dock_to_charge,
    # station arms
    "cook_dumplings": task_library.cook_dumplings,
    "brew_tea": task_library.brew_tea,
    "plate_fruit": task_library.plate_fruit,
    "dispense_drink": task_library.dispense_drink,
    "load_dish_rack": task_library.load_dish_rack,
}


def load(name: str, layout: Layout | None = None, n_guests: int | None = None) -> TaskSpec:
    """The task called ``name``, on floor plan ``layout`` in a world of ``n_guests`` guest bodies (default:
    the default plan, the staged scene's guests; see :meth:`TaskSpec.for_layout`); an unknown name raises
    :class:`UnknownTaskError` with a close match."""
    try:
        factory = TASKS[name]
    except KeyError:
        close = difflib.get_close_matches(name, TASKS, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownTaskError(f"unknown task {name!r}: expected one of {sorted(TASKS)}{hint}") from None
    spec = factory()
    if spec.name != name:  # a factory filed under the wrong key would score the wrong task
        raise RestaurantError(f"task registry: {name!r} builds a task named {spec.name!r}")
    if layout is None and n_guests is None:
        return spec
    from worlds.layout import default_layout

    return spec.for_layout(default_layout() if layout is None else layout, n_guests)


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
