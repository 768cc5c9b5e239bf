"""G1 service experts: each runs through the actuators to its task's success on a few seeds; the task
changes the experts rely on (trays a G1 reaches, what one jaw clears, one cup per hand)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.g1 import model as g1_model
from restaurant.episode import pick_robot, run_episode
from restaurant.experts import g1_service
from restaurant.tasks import library as task_library
from restaurant.tasks.registry import load


@pytest.mark.slow  # every G1 service expert, three full episodes each
@pytest.mark.parametrize("task", sorted(g1_service.EXPERTS))
def test_expert_succeeds_on_three_seeds(env, task):
    for seed in range(3):
        r = run_episode(env, task, seed, g1_service.EXPERTS[task])
        assert r.success, (task, seed, r.reason, r.params)
        assert r.robot.startswith("g1")


def test_a_courier_parameter_does_not_make_the_courier_the_performer(env):
    task = load("hand_to_courier")
    assert pick_robot(env, task, task.default_params()) == "g1_0"


def test_wipe_coverage_counts_only_a_closed_low_gripper_inside_the_strip(env):
    env.reset(seed=0)
    p = {"table": 1, "side": "left"}
    cov = task_library.WipeCoverage(env.view, p)
    lo, hi = task_library.wipe_area(env.view, p)
    top = env.view.layout.tables[1].height
    mid = (lo + hi) / 2
    assert cov.update(np.r_[mid, top + 0.02], closed=False) == 0.0  # open gripper: no wipe
    assert cov.update(np.r_[mid, top + 0.05], closed=True) == 0.0  # too high above the top
    assert cov.update(np.r_[hi + 0.2, top + 0.02], closed=True) == 0.0  # outside the strip
    one = cov.update(np.r_[mid, top + 0.02], closed=True)
    area = (hi - lo).prod()
    assert one == pytest.approx(np.pi * task_library.WIPE_RADIUS**2 / area, rel=0.1)
    # Sweeping lanes 6 cm apart over the whole strip covers all of it.
    for x in np.arange(lo[0], hi[0] + 0.03, 0.06):
        for y in np.linspace(lo[1], hi[1], 60):
            cov.update(np.array([x, y, top + 0.02]), closed=True)
    assert cov.fraction == 1.0
    # The left arm's strip is on the robot's left: world -y of a table served from its +x end.
    assert hi[1] < env.view.layout.tables[1].y


def test_g1_courier_tasks_use_the_trays_a_g1_reaches():
    for name in ("hand_to_courier", "take_from_courier"):
        level = next(p for p in load(name).params if p.name == "level")
        assert level.choices == (1, 2), name


def test_desktop_organization_clears_an_item_per_arm_and_no_plates(env):
    task = load("desktop_organization")
    table = next(p for p in task.params if p.name == "table")
    for t in table.choices:
        items = task_library._table_items(env.view, {"table": t})
        assert len(items) >= 2, t
        assert all(env.view.props[n].kind != "plate" for n in items), t


@pytest.mark.parametrize("side", ("left", "right"))
def test_one_arm_desktop_organization_is_done_by_that_arm_alone(env, side):
    """The transfer study's one-arm mode: both items on the working arm's side, the other arm never moves."""
    task = f"desktop_organization_{side}"
    assert load(task).arm_mode == side
    other = "right" if side == "left" else "left"
    idle, working = [], []

    def on_step(e, robot_id, action, expert, k):
        idle.append(np.array(action[g1_model.ACTION_ARM[other]]))
        working.append(np.array(action[g1_model.ACTION_ARM[side]]))

    r = run_episode(env, task, 0, g1_service.EXPERTS[task], on_step=on_step)
    assert r.success, (r.reason, r.params)
    assert len(task_library._table_items(env.view, r.params)) == 2
    assert np.ptp(np.array(idle), axis=0).max() == 0.0  # the other arm's targets never change
    assert np.ptp(np.array(working), axis=0).max() > 0.5  # while the working arm reaches both items


def test_take_from_courier_takes_one_cup_per_hand(env):
    cups = task_library._courier_cups(env.view, {})
    assert len(cups) == 2 and all(env.view.props[n].kind == "cup" for n in cups)


def test_hand_to_courier_is_staged_at_kitchen_0_as_the_one_world_hands_over_there(env):
    """About half the staged hand-offs start from kitchen 0's hot spot, the G1 and the courier where a world trial
    sends them (``restaurant.world.handoff_poses``), so that demonstrations show the hand-off the one world asks
    for; the expert succeeds from there with either hand (seeds 0 and 1: right and left)."""
    import math

    from restaurant.experts.g1_service import HandToCourierExpert
    from restaurant.tasks.base import on_surface, prop_pose
    from restaurant.world import handoff_poses
    from worlds import constants as world_consts

    start = {}

    def on_step(e, robot_id, action, expert, k):
        if k == 0:
            steamer = expert.task.target(e.view, expert.params)
            start.update(steamer=steamer, on=on_surface(e.data, e.view, steamer, world_consts.KITCHEN_0),
                         xy=prop_pose(e.data, e.view, steamer)[0][:2].copy(),
                         g1=e.robots[robot_id].base_pose(e.data).copy(),
                         courier=e.robots[expert.params["courier"]].pose(e.data).copy(), side=expert.params["side"])
            if start["on"]:  # where a trial would send the G1 and the courier for this steamer
                start["want"] = handoff_poses(e, world_consts.KITCHEN_0, steamer, expert.params["side"])

    sides = set()
    for seed in (0, 1):
        r = run_episode(env, "hand_to_courier", seed, g1_service.EXPERTS["hand_to_courier"], on_step=on_step)
        assert r.success, (seed, r.reason)
        assert start["on"], seed
        hot = task_library.cook_spot(env.data, env.view)[:2]
        assert np.abs(start["xy"] - hot).max() <= HandToCourierExpert.HOT_SPOT_JITTER + 1e-6
        g1, cp = start["want"]
        assert math.dist(start["g1"][:2], g1[:2]) <= 0.02 * math.sqrt(2) + 1e-6
        assert math.dist(start["courier"][:2], cp[:2]) <= 0.1
        sides.add(start["side"])
    assert sides == {"left", "right"}
    # ... and the rest at the pass counter, as before.
    stations = []
    for seed in range(2, 12):
        run_episode(env, "hand_to_courier", seed, g1_service.EXPERTS["hand_to_courier"], on_step=on_step)
        stations.append(start["on"])
    assert 0 < sum(stations) < len(stations)


def test_a_staged_drive_with_no_way_to_its_goal_ends_the_episode_with_why(env):
    """A G1 expert's drive stage whose goal the floor plan gives no way to (here the middle of the pass counter)
    ends its episode as the expert's failure, with the planner's reason, instead of raising out of the episode."""
    from restaurant.episode import EpisodeStepper
    from restaurant.experts.g1_common import DriveStage
    from worlds import constants as world_consts

    ep = EpisodeStepper(env, "hand_to_courier", 2, g1_service.EXPERTS["hand_to_courier"])
    c = env.config.layout.counter(world_consts.PASS_COUNTER)
    ep.expert.stages = [DriveStage((c.x, c.y, 0.0))]
    steps = 0
    while not ep.step():
        steps += 1
        assert steps < 5
    r = ep.result()
    assert not r.success and r.reason.startswith("expert: no base path: ") and "blocked" in r.reason
