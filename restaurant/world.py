"""The restaurant at opening: one world for a whole trial (issue 11, under way).

A staged task episode builds its own scene around its robot; the one-world trial instead opens
the restaurant once and every task starts from the world as the previous ones left it. The
scene's reset draws every prop's pose on its surface at random (``worlds.scene.sample_placements``):
good clutter for staged episodes, but a station's props may then stand where its robot cannot
work on them (a pass-counter steamer at the kitchen-side edge, beyond a G1's reach). Opening the
restaurant is the staff's mise en place after that reset: :func:`open_restaurant` lays out the
props of the stations whose tasks work from the world (so far the pass counter and the tables'
serving ends) where those tasks take them. Nothing of it touches the staged episodes (their reset and draws are unchanged).
"""

from __future__ import annotations

import mujoco
import numpy as np

from restaurant.env import RestaurantEnv
from restaurant.experts.g1_common import clear_work_area, place_prop, prop_work_pose
from restaurant.experts.g1_paper import SERVING_CLEAR
from restaurant.experts.g1_service import HandToCourierExpert
from restaurant.tasks.base import started_on
from worlds import constants as world_consts
from worlds import props

OPENING_STREAM = 11  # the opening's layout is drawn from default_rng([seed, OPENING_STREAM])
PASS_DEPTH = (0.52, 0.56)  # a pass steamer's centre ahead of the counter's approach line [m] (a G1 takes it at 0.5-0.58)
PASS_ALONG = 0.42  # ... and this far either side of the approach point along the counter [m]
PASS_JITTER = 0.04  # ... give or take this much [m]


def open_restaurant(env: RestaurantEnv, seed: int) -> None:
    """Resets ``env`` with ``seed`` and lays out the stations for service (see the module docstring)."""
    env.reset(seed=seed)
    rng = np.random.default_rng([int(seed), OPENING_STREAM])
    _lay_out_pass(env, rng)
    _lay_out_tables(env)


def _lay_out_tables(env: RestaurantEnv) -> None:
    """Every table's props at its guests' end: the serving end, where a G1 or a courier serves, is clear."""
    for i, table in enumerate(env.config.layout.tables):
        clear_work_area(env, world_consts.table_body(i), np.array(table.service_pose()), keep=set(), reach=SERVING_CLEAR)


def _lay_out_pass(env: RestaurantEnv, rng: np.random.Generator) -> None:
    """The pass counter's steamers at its dining-side edge, one each side of its approach point, where a
    G1 standing on the approach line takes them; the counter's tray stays on the kitchen side."""
    c = env.config.layout.counter(world_consts.PASS_COUNTER)
    x, y, yaw = c.approach_point()
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    top = c.height
    steamers = started_on(env.view, world_consts.STEAMER, world_consts.PASS_COUNTER)
    for k, name in enumerate(steamers):
        along = PASS_ALONG * (1 if k % 2 == 0 else -1) + float(rng.uniform(-PASS_JITTER, PASS_JITTER))
        xy = np.array([x, y]) + float(rng.uniform(*PASS_DEPTH)) * fwd + along * left
        place_prop(env, name, np.r_[xy, top], float(rng.uniform(-np.pi, np.pi)))
    depth = 2 * (abs(np.cos(c.approach_yaw)) * c.half_x + abs(np.sin(c.approach_yaw)) * c.half_y)
    for name in started_on(env.view, world_consts.TRAY, world_consts.PASS_COUNTER):
        r = props.SPECS[world_consts.TRAY].radius
        xy = np.array([x, y]) + (c.approach_distance + depth - r - 0.02) * fwd
        place_prop(env, name, np.r_[xy, top], float(rng.uniform(-0.2, 0.2)) + yaw)
    mujoco.mj_forward(env.model, env.data)


def pass_handoff_poses(env: RestaurantEnv, steamer: str, side: str, turn: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(G1 work pose, courier waiting pose) for handing ``steamer`` from the pass counter to a courier
    with the ``side`` hand, the G1 turning by ``turn`` (+-1) to the courier: where the trial sends
    the two robots before the hand-off binds (``HandToCourierExpert.bind`` checks them)."""
    g1 = prop_work_pose(env, world_consts.PASS_COUNTER, steamer, side)
    return g1, HandToCourierExpert.courier_pose(g1, turn)
