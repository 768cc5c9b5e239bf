"""One world's speed: the dumplings order end to end in one six-robot restaurant, beside bare physics.

    MUJOCO_GL=egl python benchmarks/world.py [--seed 1]

Opens the restaurant (``restaurant.world.open_restaurant``) and runs the order as the tests do
(arm_0 cooks a kitchen steamer; g1_0 drives to it and courier_0 up beside it; g1_0 hands the
steamer over; courier_0 delivers it to table 2), every robot's action from its drive or bound
episode, the others holding, one ``env.advance`` per control step for the whole world. Wall time
is split into physics (``env.advance``) and the robots (drives, experts, their planning and IK,
the tasks' counters and predicates); then the same model replays bare ``mj_step`` from the same
opening with the very actuator targets (and mocap poses) each step had, side by side in this run. Prints the real-time factor of
both, the ratio, and a 10 M-iteration Python loop as this machine's speed index (machines of
this kind differ 3-5x). No cameras, no recording, no scheduler yet: this is the floor of a
one-world trial's cost.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402


def speed_index() -> float:
    """Seconds for a 10 M-iteration Python loop (the README's machine-speed index)."""
    t0 = time.perf_counter()
    x = 0
    for i in range(10_000_000):
        x += i
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1, help="the opening's seed")
    args = ap.parse_args(argv)

    from restaurant.env import EnvConfig, RestaurantEnv
    from restaurant.episode import EpisodeStepper
    from restaurant.experts.registry import load
    from restaurant.tasks.base import started_on
    from restaurant.traffic import Drive
    from restaurant.world import handoff_poses, open_restaurant
    from worlds import constants as world_consts

    env = RestaurantEnv(EnvConfig(cameras=False, n_guests=0, episode_seconds=900), render_mode=None)
    parts = {"physics": 0.0, "robots": 0.0}
    steps = 0
    controls = []  # every step's actuator targets and mocap poses: the bare replay's inputs

    def run(eps=(), drives=()) -> None:
        nonlocal steps
        while not (all(e.finished for e in eps) and all(d.done or d.failure for d in drives)):
            t0 = time.perf_counter()
            actions = {a: env.robots[a].hold_action(env.data) for a in env.agents}
            for e in eps:
                a = e.act()
                if a is not None:
                    actions[e.robot_id] = a
            actions.update({d.id: d.act() for d in drives})
            t1 = time.perf_counter()
            env.advance(actions)
            t2 = time.perf_counter()
            controls.append((env.data.ctrl.copy(), env.data.mocap_pos.copy(), env.data.mocap_quat.copy()))
            for e in eps:
                e.observe()
            parts["robots"] += (t1 - t0) + (time.perf_counter() - t2)
            parts["physics"] += t2 - t1
            steps += 1

    open_restaurant(env, args.seed)
    opening = env.data.qpos.copy()
    steamer = started_on(env.view, world_consts.STEAMER, world_consts.KITCHEN_0)[0]
    bodies = {"steamer": steamer}
    t_all = time.perf_counter()
    cook = EpisodeStepper(env, "cook_dumplings", 81, load("cook_dumplings"), robot_id="arm_0",
                          params={"arm": "arm_0"}, world=True, stop_on_failure=False, bodies=bodies)
    run([cook])  # (a G1 that drove up while the arm still worked knocked the steamer off: it waits)
    g1_pose, courier_pose = handoff_poses(env, world_consts.KITCHEN_0, steamer, "right")
    run([], [Drive(env, "g1_0", g1_pose)])
    run([], [Drive(env, "courier_0", courier_pose, partner="g1_0")])
    hand = EpisodeStepper(env, "hand_to_courier", 91, load("hand_to_courier"), robot_id="g1_0",
                          params={"side": "right", "courier": "courier_0", "level": 1}, world=True,
                          stop_on_failure=False, bodies=bodies)
    run([hand])
    deliver = EpisodeStepper(env, "deliver_dishes", 96, load("deliver_dishes"), robot_id="courier_0",
                             params={"courier": "courier_0", "level": 1, "table": 2}, world=True,
                             stop_on_failure=False, bodies=bodies)
    run([deliver])
    wall = time.perf_counter() - t_all
    sim = steps * env.config.control_dt
    outcome = {e.task_name: e.reason for e in (cook, hand, deliver)}

    # Bare physics: the same world from its opening, driven by the very controls the robots gave, step by step.
    d = mujoco.MjData(env.model)
    d.qpos[:] = opening
    mujoco.mj_forward(env.model, d)
    t0 = time.perf_counter()
    for ctrl, mpos, mquat in controls:
        d.ctrl[:], d.mocap_pos[:], d.mocap_quat[:] = ctrl, mpos, mquat
        mujoco.mj_step(env.model, d, nstep=env.n_substeps)
    bare = time.perf_counter() - t0

    print(f"dumplings order in one world (seed {args.seed}): {outcome}")
    print(f"  {sim:.1f} s of sim in {wall:.1f} s wall: real-time factor {sim / wall:.1f} "
          f"(physics {parts['physics']:.1f} s = {100 * parts['physics'] / wall:.0f}%, "
          f"robots {parts['robots']:.1f} s = {100 * parts['robots'] / wall:.0f}%)")
    print(f"  bare mj_step replaying the same controls: {bare:.1f} s, real-time factor {sim / bare:.1f}; "
          f"world wall / bare physics = {wall / bare:.2f}")
    print(f"  speed index (10 M-iteration Python loop): {speed_index():.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
