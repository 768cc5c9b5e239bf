"""The station arm's pouring experts (brew_tea, dispense_drink): leaf and drink counts, tip frames,
and the predicates' hand-made failures beyond the registry-wide ones."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.experts import arm as arm_expert
from restaurant.tasks import library as task_library
from restaurant.tasks.base import TaskState, prop_pose, tilt
from restaurant.tasks.registry import load
from worlds import props
from worlds import liquid
from worlds.liquid import rim_centre


@pytest.fixture
def fresh(env):
    env.reset(seed=4)
    return env


def _tip_quat(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])  # about world x


def hold_mouth_at(env, name: str, angle: float, target: np.ndarray) -> None:
    """Teleports vessel ``name`` tipped by ``angle`` [rad] with its mouth (liquid.MOUTH) at ``target`` [m]."""
    h = env.view.props[name]
    d = env.data
    d.qpos[h.qpos:h.qpos + 7] = [*target, *_tip_quat(angle)]
    d.qvel[h.dof:h.dof + 6] = 0.0
    mujoco.mj_forward(env.model, d)
    mouth = liquid.mouth_point(d, h.body, *liquid.MOUTH[h.kind])
    d.qpos[h.qpos:h.qpos + 3] += np.asarray(target) - mouth
    mujoco.mj_forward(env.model, d)


def _leaves(env):
    p = load("brew_tea").resolve()
    can, pot = task_library._canister(env.view, p), task_library._teapot(env.view, p)
    return can, pot, liquid.LeafModel(env.view.props[can].body, env.view.props[pot].body)


def _pot_top(env, pot: str) -> np.ndarray:
    pos, _ = prop_pose(env.data, env.view, pot)
    return pos + [0.0, 0.0, props.TEAPOT_SPEC.height]


def test_leaves_fall_only_when_tipped_past_the_pour_angle(fresh):
    can, pot, leaves = _leaves(fresh)
    for _ in range(20):  # upright on the bar
        leaves.update(fresh.data, 0.05)
    assert (leaves.in_pot, leaves.spilled) == (0, 0)
    hold_mouth_at(fresh, can, liquid.LEAF_TILT - math.radians(10), _pot_top(fresh, pot) + [0, 0, 0.05])
    leaves.update(fresh.data, 0.05)
    assert (leaves.in_pot, leaves.spilled) == (0, 0)


def test_leaves_over_the_pot_land_in_it_one_portion_per_period(fresh):
    can, pot, leaves = _leaves(fresh)
    hold_mouth_at(fresh, can, arm_expert.CANISTER_TIP, _pot_top(fresh, pot) + [0.01, 0.0, 0.05])
    leaves.update(fresh.data, 0.05)  # the first portion falls as soon as it is tipped
    assert (leaves.in_pot, leaves.spilled) == (1, 0)
    for _ in range(round(liquid.LEAF_PERIOD / 0.05)):
        leaves.update(fresh.data, 0.05)
    assert (leaves.in_pot, leaves.spilled) == (2, 0)
    for _ in range(100):  # the canister holds LEAF_PORTIONS
        leaves.update(fresh.data, 0.05)
    assert leaves.in_pot == liquid.LEAF_PORTIONS


def test_leaves_beside_the_pot_or_below_its_top_are_spilled(fresh):
    can, pot, leaves = _leaves(fresh)
    hold_mouth_at(fresh, can, arm_expert.CANISTER_TIP, _pot_top(fresh, pot) + [liquid.POT_OPENING + 0.01, 0.0, 0.05])
    leaves.update(fresh.data, 0.05)
    assert (leaves.in_pot, leaves.spilled) == (0, 1)
    _, _, leaves = _leaves(fresh)
    hold_mouth_at(fresh, can, arm_expert.CANISTER_TIP, _pot_top(fresh, pot) + [0.0, 0.0, -0.01])
    leaves.update(fresh.data, 0.05)
    assert (leaves.in_pot, leaves.spilled) == (0, 1)


def _stream(env):
    p = load("dispense_drink").resolve()
    cup, bottle = task_library._bar_cup(env.view, p), task_library._bar_bottle(env.view, p)
    return cup, bottle, liquid.BottleStream(env.model, env.view.props[bottle].body, env.view.props[cup].body)


def test_bottle_pours_into_the_cup_only_past_its_shoulder_line(fresh):
    cup, bottle, stream = _stream(fresh)
    rim = rim_centre(fresh.data, fresh.view.props[cup].body)
    hold_mouth_at(fresh, bottle, math.radians(70), rim + [0, 0, arm_expert.POUR_HEIGHT])
    for _ in range(20):
        stream.update(fresh.data, 0.05)
    assert (stream.in_cup, stream.spilled) == (0, 0)
    hold_mouth_at(fresh, bottle, arm_expert.BOTTLE_TIP, rim + [0, 0, arm_expert.POUR_HEIGHT])
    for _ in range(60):
        stream.update(fresh.data, 0.05)
    assert stream.in_cup >= task_library.FILL_COUNT and stream.spilled == 0


def test_bottle_poured_beside_the_cup_spills(fresh):
    cup, bottle, stream = _stream(fresh)
    rim = rim_centre(fresh.data, fresh.view.props[cup].body)
    hold_mouth_at(fresh, bottle, arm_expert.BOTTLE_TIP, rim + [props.CUP_SPEC.radius, 0.0, arm_expert.POUR_HEIGHT])
    for _ in range(10):
        stream.update(fresh.data, 0.05)
    assert stream.in_cup == 0 and stream.spilled > 0


@pytest.mark.parametrize("tip", [0.0, 0.6, arm_expert.BOTTLE_TIP, -arm_expert.CANISTER_TIP])
def test_side_grasp_frame(tip):
    mat = arm_expert._quat_mat(arm_expert.side_grasp_quat(np.array([0.3, -0.4]), tip))
    assert np.allclose(mat.T @ mat, np.eye(3), atol=1e-9) and np.linalg.det(mat) == pytest.approx(1.0)
    r = np.array([0.6, -0.8, 0.0])
    if tip == 0.0:
        assert mat[2, 1] == pytest.approx(0.0, abs=1e-9)  # fingers close horizontally
        assert mat[:, 2] @ r == pytest.approx(math.cos(arm_expert.SIDE_PITCH))  # approach pitched down along r
    # A held upright axis (world z, fixed in the hand) turns by ``tip`` about r, toward -y of the
    # untipped TCP for a positive tip.
    held = arm_expert._quat_mat(arm_expert.side_grasp_quat(r[:2])).T @ np.array([0.0, 0.0, 1.0])
    u = mat @ held
    assert math.acos(np.clip(u[2], -1, 1)) == pytest.approx(abs(tip), abs=1e-6)
    y0 = arm_expert._quat_mat(arm_expert.side_grasp_quat(r[:2]))[:, 1]
    if tip:
        assert np.sign(u @ y0) == -np.sign(tip)


def _vessel_aloft(env, name: str) -> None:
    h = env.view.props[name]
    env.data.qpos[h.qpos + 2] += 0.15
    mujoco.mj_forward(env.model, env.data)


def test_brew_tea_rejects_leaves_in_with_the_canister_still_held(fresh):
    t = load("brew_tea")
    p, s = t.resolve(), TaskState(leaves_in_pot=1)
    assert t.is_success(fresh.model, fresh.data, fresh.view, p, s)
    _vessel_aloft(fresh, task_library._canister(fresh.view, p))
    assert not t.is_success(fresh.model, fresh.data, fresh.view, p, s)


def test_brew_tea_rejects_no_leaves(fresh):
    t = load("brew_tea")
    assert not t.is_success(fresh.model, fresh.data, fresh.view, t.resolve(), TaskState())


def test_dispense_drink_rejects_a_short_pour_and_a_bottle_still_held(fresh):
    t = load("dispense_drink")
    p = t.resolve()
    assert not t.is_success(fresh.model, fresh.data, fresh.view, p, TaskState(liquid_in_cup=task_library.FILL_COUNT - 1))
    full = TaskState(liquid_in_cup=task_library.FILL_COUNT)
    assert t.is_success(fresh.model, fresh.data, fresh.view, p, full)
    _vessel_aloft(fresh, task_library._bar_bottle(fresh.view, p))
    assert not t.is_success(fresh.model, fresh.data, fresh.view, p, full)


def test_a_held_tipped_bottle_is_not_tipped_over(fresh):
    # Tipped to pour, well above the bar, the bottle has not fallen: no "tipped" failure.
    t = load("dispense_drink")
    p = t.resolve()
    bottle = task_library._bar_bottle(fresh.view, p)
    hold_mouth_at(fresh, bottle, arm_expert.BOTTLE_TIP, prop_pose(fresh.data, fresh.view, bottle)[0] + [0, 0, 0.3])
    assert tilt(prop_pose(fresh.data, fresh.view, bottle)[1]) > math.radians(90)
    assert t.failure(fresh.model, fresh.data, fresh.view, p, TaskState()) is None



def test_the_poured_tea_is_drawn_and_only_then():
    """The scoring stream keeps the scene's cup fills; the renderers draw a filled cup's tea (its
    pixels turn tea-coloured) and nothing else: the picture of an empty cup, the model and the
    physics are untouched, and a reset empties every cup."""
    from worlds import constants as world_consts

    env = RestaurantEnv(EnvConfig(cameras=False, render_width=320, render_height=240))
    env.reset(seed=4)
    t = load("dispense_drink")
    p = t.resolve()
    cup = env.view.props[task_library._bar_cup(env.view, p)].body
    counter = t.counter(env, p, p["arm"])
    model_before = (env.model.geom_rgba.copy(), env.model.geom_size.copy(), env.model.ngeom)
    at_reset = env.render(world_consts.TOPDOWN_CAMERA)
    stream = counter.stream
    bottle = task_library._bar_bottle(env.view, p)
    rim = rim_centre(env.data, cup)
    hold_mouth_at(env, bottle, arm_expert.BOTTLE_TIP, rim + [0, 0, arm_expert.POUR_HEIGHT])
    empty = env.render(world_consts.TOPDOWN_CAMERA)
    empty_ego = env.render_views("g1_0")["ego"]  # g1_0 starts at the tea bar, facing it
    qpos = env.data.qpos.copy()
    state = TaskState()
    for _ in range(200):  # the whole bottle: the drawn tea is full
        counter.update(env.data, state, 0.05)
    assert env.tea == {cup: state.liquid_in_cup} and state.liquid_in_cup == liquid.FULL_DRAWN_DROPS
    assert stream.in_cup == state.liquid_in_cup
    filled = env.render(world_consts.TOPDOWN_CAMERA)
    changed = np.any(filled != empty, axis=-1)
    assert 0 < changed.sum() < 200  # the cup's opening, a few pixels from 13 m up, nothing else
    ego = env.render_views("g1_0")["ego"]  # a policy's camera sees it too
    seen = np.any(ego != empty_ego, axis=-1)
    tea = ego[seen].astype(float).mean(axis=0)
    assert seen.any() and tea[0] > tea[1] > tea[2]  # brown: red over green over blue
    np.testing.assert_array_equal(env.data.qpos, qpos)  # counting and drawing move nothing
    assert (env.model.geom_rgba == model_before[0]).all() and (env.model.geom_size == model_before[1]).all()
    env.reset(seed=4)
    assert env.tea == {}
    np.testing.assert_array_equal(env.render(world_consts.TOPDOWN_CAMERA), at_reset)
    env.close()
