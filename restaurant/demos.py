"""Demonstration recording: scripted-expert rollouts of the G1 tasks written as TAO-DA datasets.

Every control step of a kept episode stores the three policy views (rendered without shadows
at policy resolution, every ``IMAGE_EVERY``-th step and repeated in between: the policy reads
its views once per chunk, and rendering is most of a step's cost), both arms' states (7 joints
+ gripper opening) and TCP poses, both arms' actions as joint targets (7 + gripper command) and
as task-space targets (the TCP pose the joint targets put the hand at, + gripper), the
normalised progress t/T, and ground-truth targets (:data:`TARGET_DIM` numbers, see
:func:`ground_truth`). TCP poses are in the torso frame (position [m] + 6-D rotation; see
``agents.g1.controller.TcpKinematics``). Per episode: the episode's instruction, the route
label r = [r_L, r_R] and the task name. Episodes the expert failed are not written but
counted. ``meta/demos_attempts.jsonl`` records every attempted (task, seed) so an interrupted
run resumes where it stopped; attempts go round the tasks (episode 0 of every task, then 1, ...)
so a partial dataset is balanced, and ``shard=(i, n)`` splits them between n processes, each
writing its own dataset.

Two recorders put the policy's own states in the data: :func:`record_relabelled` (DAgger: a policy's
rollout labelled by the expert's schedule while the props are where the expert's own episode has them) and
:func:`record_takeovers` (the policy drives until near its grasp, the expert replans the rest from there and is
recorded). README: "DAgger".
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.g1 import constants as g1_consts
from agents.g1 import model as g1_model
from agents.g1.controller import TcpKinematics, world_to_base
from restaurant.env import EnvConfig, RestaurantEnv
from restaurant.episode import EpisodeResult, run_episode
from restaurant.errors import RestaurantError
from restaurant.experts.registry import EXPERTS
from restaurant.tasks.registry import load as load_task
from taoda_policy.constants import TASK_NAMES, TRANSFER_TASKS
from taoda_policy.data import DatasetWriter
from worlds import liquid

OBJECT_SLOTS = 3  # handled props in the ground truth (fewer: the last one repeats; none: the base)
TARGET_DIM = 5 * OBJECT_SLOTS + 7  # per prop xyz [m] + cos, sin of its yaw; left, right TCP xyz [m]; torso frame;
# the poured tea's share (0 before any pour, 1 when the cups hold a whole vessel: what the drawn tea shows)
IMAGE_EVERY = 2  # views are rendered every this many control steps, and repeated in between
ATTEMPTS = "meta/demos_attempts.jsonl"


def g1_env_config() -> EnvConfig:
    """The restaurant a G1 task episode runs in: the first G1 and the couriers, as in a trial's
    G1 restaurant (``restaurant.trial.work_robots``), so demonstrations, closed-loop evaluation and
    trials render the same scenes; no cameras beyond the policy views, no guests."""
    from restaurant.env import DEFAULT_ROBOTS
    from restaurant.trial import work_robots

    g1 = next(r for r, t in DEFAULT_ROBOTS if t == "g1")
    return EnvConfig(robots=work_robots(DEFAULT_ROBOTS, g1), cameras=False, episode_seconds=600.0, n_guests=0)


def g1_tasks() -> list[str]:
    """G1 tasks that have an expert, in the policy's task order: what ``--task all`` means (the
    transfer study's one-arm modes, ``TRANSFER_TASKS``, are named explicitly when wanted)."""
    return [t for t in TASK_NAMES if t in EXPERTS and t not in TRANSFER_TASKS]


DART_STREAM = 1  # DART demonstrations draw their episode seeds from a stream of their own
INIT_NOISE_STREAM = 2  # ... and so do demonstrations from perturbed starts (and both: stream 3)
RELABEL_STREAM = 4  # ... and relabelled policy rollouts (DAgger)
TAKEOVER_STREAM = 5  # ... and takeovers of policy rollouts by the expert
RELABEL_CUT_M = 0.015  # a relabelled rollout's labels hold while every handled prop is this close to where the
#   expert's own episode on the same seed has it at the same step [m]
RELABEL_MIN_STEPS = 16  # shorter relabelled prefixes are not kept (one chunk's horizon)
RELABEL_FOLLOW_M = 0.04  # ... except a prop the expert has yet to grasp: pushed up to this far (in plan), the hand's
#   labels follow it (the expert's grasp is planned relative to the prop)
RELABEL_MOVED_M = 0.005  # the expert's episode has begun to move a prop once it is this far from its start [m]
RELABEL_TIPPED_M = 0.01  # a prop yet to be grasped that rose or sank this much is not followed (tipped, lifted)
RELABEL_RELEASE_M = 0.03  # a carried prop has left the expert's hand once its offset from it moved this much [m]


def episode_seed(seed: int, task: str, i: int, stream: int = 0) -> int:
    """Seed of episode ``i`` of ``task``: independent streams per task (and per ``stream``) from one run seed."""
    key = [seed, TASK_NAMES.index(task), i] + ([stream] if stream else [])
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def ground_truth(env: RestaurantEnv, rid: str, objects: list[str]) -> np.ndarray:
    """(TARGET_DIM,) float32: the task's handled props and both TCPs in the torso frame of ``rid``.

    Per prop slot: position [m] and (cos, sin) of its yaw relative to the base; then the left and
    right TCP positions [m]. Frame: the base frame raised by the waist lift (the arms' IK frame). Last,
    the tea poured so far as a share of a vessel (``RestaurantEnv.tea`` over ``FULL_DRAWN_DROPS``, at
    most 1): the fill the cameras see drawn, which positions alone cannot tell (a pour's start and its
    end hold the pot at the same place).
    """
    robot: g1_model.G1Robot = env.robots[rid]
    d = env.data
    base, lift = robot.base_pose(d), robot.torso_lift(d)
    out = []
    names = objects[:OBJECT_SLOTS] or [None]
    for j in range(OBJECT_SLOTS):
        name = names[min(j, len(names) - 1)]
        if name is None:
            pos, rot = d.xpos[robot.root_body], np.eye(3)
        else:
            body = env.view.props[name].body
            pos, rot = d.xpos[body], d.xmat[body].reshape(3, 3)
        p, r = world_to_base(base, pos, rot, lift)
        yaw = float(np.arctan2(r[1, 0], r[0, 0]))
        out.append(np.r_[p, np.cos(yaw), np.sin(yaw)])
    for s in g1_consts.SIDES:
        out.append(world_to_base(base, d.site_xpos[robot.grippers[s].tcp_site_id], None, lift)[0])
    out.append([min(1.0, sum(env.tea.values()) / liquid.FULL_DRAWN_DROPS)])
    return np.concatenate(out).astype(np.float32)


@dataclass
class _Recorder:
    """Collects one episode's per-step arrays in the on_step callback."""

    steps: dict[str, list]
    kin: TcpKinematics
    objects: list[str] | None = None  # the task's handled props, looked up once per episode
    relabel: bool = False  # label each step with the expert's action, not the executed one (DAgger)

    @classmethod
    def new(cls, kin: TcpKinematics, relabel: bool = False) -> "_Recorder":
        keys = ("ego", "left_wrist", "right_wrist", "left_state", "right_state", "left_action", "right_action",
                "left_tcp_state", "right_tcp_state", "left_tcp_action", "right_tcp_action", "targets")
        return cls({k: [] for k in keys}, kin, relabel=relabel)

    def __call__(self, env: RestaurantEnv, rid: str, action: np.ndarray, expert, k: int) -> None:
        robot: g1_model.G1Robot = env.robots[rid]
        d = env.data
        if self.relabel:  # a policy drives: the label is what the expert's schedule does at this step
            action = expert.expert_action
        if k % IMAGE_EVERY == 0 or not self.steps["ego"]:
            views = env.render_views(rid)
        else:
            views = {v: self.steps[v][-1] for v in ("ego", "left_wrist", "right_wrist")}
        for view, img in views.items():
            self.steps[view].append(img)
        for side in g1_consts.SIDES:
            state = robot.arm_state(d, side)
            target = np.r_[action[g1_model.ACTION_ARM[side]], action[g1_model.ACTION_GRIPPER[side]]].astype(np.float32)
            self.steps[f"{side}_state"].append(state)
            self.steps[f"{side}_action"].append(target)
            self.steps[f"{side}_tcp_state"].append(self.kin.pose(side, state[:7]))
            self.steps[f"{side}_tcp_action"].append(np.r_[self.kin.pose(side, target[:7]), target[7]].astype(np.float32))
        if self.objects is None:
            self.objects = expert.task.handled_objects(env.view, expert.params)
        self.steps["targets"].append(ground_truth(env, rid, self.objects))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.steps.items()}


class DartNoise:
    """DART: the executed arm joint targets get a smooth random offset while the label stays the expert's.

    Per arm, an Ornstein-Uhlenbeck process n_{k+1} = a·n_k + sqrt(1 − a²)·std·ε (stationary std
    ``std`` [rad], correlation time ``1 / (1 − a)`` steps): the arm drifts off the demonstrated path
    the way a policy's errors make it, and the recorded labels say how the expert's plan pulls it
    back. Grippers, base and waist are not perturbed.
    """

    def __init__(self, std: float, seed: int, a: float = 0.9) -> None:
        self.std, self.a = std, a
        self.rng = np.random.default_rng([seed, 11])
        self.n = {side: np.zeros(g1_consts.ARM_DOF) for side in g1_consts.SIDES}

    def __call__(self, action: np.ndarray, k: int) -> np.ndarray:
        for side in g1_consts.SIDES:
            self.n[side] = (self.a * self.n[side]
                            + np.sqrt(1 - self.a ** 2) * self.std * self.rng.normal(size=g1_consts.ARM_DOF))
            action[g1_model.ACTION_ARM[side]] += self.n[side]
        return action


def prop_track(env: RestaurantEnv, objects: list[str]) -> np.ndarray:
    """(len(objects), 3): the handled props' world positions now."""
    return np.array([env.data.xpos[env.view.props[n].body] for n in objects]).reshape(len(objects), 3)


def hand_track(env: RestaurantEnv, rid: str) -> np.ndarray:
    """(2, 3): the G1 ``rid``'s left and right TCP world positions now."""
    g = env.robots[rid].grippers
    return np.array([env.data.site_xpos[g[s].tcp_site_id] for s in g1_consts.SIDES])


def relabel_shifts(policy_props: np.ndarray, expert_props: np.ndarray, expert_tcps: np.ndarray,
                   cut_m: float = RELABEL_CUT_M, follow_m: float = RELABEL_FOLLOW_M,
                   policy_tcps: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """How far the expert's labels hold on a policy rollout, and how to shift them there: (n, (n, 2, 3)).

    policy_props: (K, P, 3) the handled props per step of the policy's rollout; expert_props: (T, P, 3) and
    expert_tcps: (T, 2, 3) (left, right) of the expert's own episode on the same seed; world frame.

    The expert plans each grasp from its prop's starting pose. Each prop the expert moves has a grasping
    hand (the one nearest it when it starts to move, at step t_j). Before t_j the prop is waiting for that hand:
    the policy may have pushed it, up to ``follow_m`` in plan and less than ``RELABEL_TIPPED_M`` in height,
    and that hand's labels move with it (shift = where the policy has it − where the expert has it), as a
    grasp replanned on the prop would. From t_j on (the expert carries it), and for a prop the expert never
    moves, the labels hold while the policy has the prop within ``cut_m`` of the expert's; with ``policy_tcps``
    ((K, 2, 3), the policy's hands), while the expert carries it (from t_j until the prop leaves its hand: the
    prop's offset from the hand moves ``RELABEL_RELEASE_M`` from what it was at t_j) they hold while the policy
    holds it as the expert does (the prop's offset from the grasping hand within ``cut_m`` of the expert's), where
    its hand may be late or early on the expert's path: the labels then say where the path goes from there.
    ``follow_m`` 0: no following, every prop held to ``cut_m``. n: the first step where the labels no longer
    hold (at most the shorter episode).
    """
    n = min(len(policy_props), len(expert_props))
    shifts = np.zeros((n, 2, 3))
    if n == 0 or policy_props.shape[1] == 0:
        return n, shifts
    moved = np.linalg.norm(expert_props - expert_props[:1], axis=-1) > RELABEL_MOVED_M  # (T, P)
    grasps = []  # (t_j, hand, j) of every prop the expert moves, soonest first
    for j in range(moved.shape[1]):
        starts = np.flatnonzero(moved[:, j])
        if starts.size:
            t_j = int(starts[0])
            grasps.append((t_j, int(np.argmin(np.linalg.norm(expert_tcps[t_j] - expert_props[t_j, j], axis=-1))), j))
    grasps.sort()
    carried = {}  # j -> (hand, t_j, release step) of a prop the expert carries, with the policy's hands known
    if policy_tcps is not None:
        for t_j, hand, j in grasps:
            rel = expert_props[:, j] - expert_tcps[:, hand]
            off = np.flatnonzero(np.linalg.norm(rel[t_j:] - rel[t_j], axis=-1) > RELABEL_RELEASE_M)
            carried[j] = (hand, t_j, t_j + int(off[0]) if off.size else len(rel))
    for k in range(n):
        d = policy_props[k] - expert_props[k]  # (P, 3)
        waiting = {j: hand for t_j, hand, j in grasps if follow_m > 0 and k < t_j}
        for j in range(d.shape[0]):
            if j in waiting:
                if np.linalg.norm(d[j, :2]) >= follow_m or abs(d[j, 2]) >= RELABEL_TIPPED_M:
                    return k, shifts[:k]
            elif j in carried and carried[j][1] <= k < carried[j][2]:
                h = carried[j][0]
                held = (policy_props[k, j] - policy_tcps[k, h]) - (expert_props[k, j] - expert_tcps[k, h])
                if np.linalg.norm(held) >= cut_m:
                    return k, shifts[:k]
            elif np.linalg.norm(d[j]) >= cut_m:
                return k, shifts[:k]
        for hand in (0, 1):  # a hand's labels follow the prop it grasps next
            nxt = [j for t_j, h, j in grasps if h == hand and j in waiting]
            if nxt:
                shifts[k, hand] = d[nxt[0]]
    return n, shifts


def shift_labels(arrays: dict[str, np.ndarray], shifts: np.ndarray, yaws: np.ndarray, kin: TcpKinematics) -> None:
    """Moves each step's arm labels by ``shifts`` ((n, 2, 3) world [m], left then right; zero: unchanged) in place:
    the TCP label's position in the torso frame (base yaw ``yaws``), its joints from the G1's IK warm-started
    at the expert's, and the TCP label then the pose those joints reach (as a demonstration's)."""
    for k, (shift, yaw) in enumerate(zip(shifts, yaws)):
        c, s_ = np.cos(yaw), np.sin(yaw)
        for h, side in enumerate(g1_consts.SIDES):
            if not np.any(shift[h]):
                continue
            dx, dy, dz = shift[h]
            tcp = arrays[f"{side}_tcp_action"][k]
            pose = tcp[:9].astype(float)
            pose[:3] += (c * dx + s_ * dy, -s_ * dx + c * dy, dz)  # world → torso: Rz(−yaw)
            q = kin.joints(side, pose, arrays[f"{side}_action"][k, :7])
            arrays[f"{side}_action"][k, :7] = q
            tcp[:9] = kin.pose(side, q)


def read_attempts(root: Path) -> list[dict]:
    """The attempt log of the dataset at ``root`` (one dict per recorded attempt; empty if there is none yet)."""
    path = root / ATTEMPTS
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _check_request(tasks: list[str], episodes: int, shard: tuple[int, int]) -> None:
    """A recording's request, checked before anything is written: G1 tasks with experts, episodes, the shard."""
    unknown = [t for t in tasks if t not in EXPERTS or "g1" not in load_task(t).robot_types]
    if unknown:
        raise RestaurantError(f"no G1 expert for task(s) {unknown}; G1 tasks with experts: {g1_tasks()}")
    if episodes < 1:
        raise RestaurantError(f"--episodes must be >= 1, got {episodes}")
    index, count = shard
    if not (isinstance(count, int) and isinstance(index, int) and count >= 1 and 0 <= index < count):
        raise RestaurantError(f"--shard must be I/N with 0 <= I < N, got {index}/{count}")


def _pending(root: Path, tasks: list[str], episodes: int, seed: int, shard: tuple[int, int]) -> list[tuple[str, int]]:
    """This shard's (task, i) attempts of the round robin (episode 0 of every task, then 1, ...) not yet in the
    dataset's attempt log for ``seed``."""
    index, count = shard
    done = {(a["task"], a["i"]) for a in read_attempts(root) if a.get("seed") == seed}
    return [(t, i) for t, i in [(t, i) for i in range(episodes) for t in tasks][index::count] if (t, i) not in done]


def _summary(root: Path, frames: int, elapsed: float, kept) -> dict:
    """A recorder's summary: per task {"kept", "failed", "frames"} over the dataset's whole attempt log (``kept``:
    which attempts wrote an episode), and "frames_per_s", this call's recording throughput."""
    summary: dict = {}
    for a in read_attempts(root):
        s = summary.setdefault(a["task"], {"kept": 0, "failed": 0, "frames": 0})
        if kept(a):
            s["kept"] += 1
            s["frames"] += a["steps"]
        else:
            s["failed"] += 1
    summary["frames_per_s"] = frames / elapsed if elapsed > 0 and frames else 0.0
    return summary


def record(tasks: list[str], episodes: int, seed: int, out: str | Path, show_progress: bool = True,
           shard: tuple[int, int] = (0, 1), dart_std: float = 0.0, init_noise: float = 0.0) -> dict:
    """Records ``episodes`` attempts per task into the dataset at ``out`` (resumable); returns a summary.

    The summary maps each task to {"kept", "failed", "frames"} and carries "frames_per_s" of
    this call's recording throughput (control steps per wall second). ``shard=(i, n)``: this
    process records attempts i, i + n, ... of the round (others record the rest elsewhere).
    ``dart_std`` > 0 records DART demonstrations (:class:`DartNoise`, std in rad) from episode seeds of
    their own stream, so they never repeat the plain demonstrations' episodes. ``init_noise`` > 0 [rad]
    starts every episode with both arms' joints moved by up to that much (the closed loop's ``random_init``
    start; ``restaurant.episode.perturb_arms``), also from episode seeds of their own stream.
    """
    _check_request(tasks, episodes, shard)
    if not (0.0 <= dart_std <= 0.2):
        raise RestaurantError(f"--dart-std must be in [0, 0.2] rad, got {dart_std}")
    if not (0.0 <= init_noise <= 0.5):
        raise RestaurantError(f"--init-noise must be in [0, 0.5] rad, got {init_noise}")

    def attempt(env, writer, kin, task, ep_seed) -> tuple[dict, int]:
        rec = _Recorder.new(kin)
        res: EpisodeResult = run_episode(env, task, ep_seed, EXPERTS[task], on_step=rec,
                                         perturb=DartNoise(dart_std, ep_seed) if dart_std else None,
                                         init_noise=init_noise)
        entry = {"success": res.success, "reason": res.reason, "steps": res.steps, "dart_std": dart_std}
        if init_noise:
            entry["init_noise"] = init_noise
        if not (res.success and res.steps >= 2):
            return entry, 0
        entry["episode_index"] = writer.add_episode(rec.arrays(), res.instruction, res.route, task)
        return entry, res.steps

    stream = (DART_STREAM if dart_std else 0) + (INIT_NOISE_STREAM if init_noise else 0)
    return _record_loop("demos", tasks, episodes, seed, out, show_progress, shard, stream, attempt,
                        lambda a: a["success"])


def _load_policy(checkpoint: str | Path, flag: str):
    from taoda_policy.policy import TaoDaPolicy

    try:
        return TaoDaPolicy.from_checkpoint(checkpoint)
    except (OSError, ValueError) as err:
        raise RestaurantError(f"{flag}: cannot load a TAO-DA checkpoint from {checkpoint}: {err}") from None


def _record_loop(label: str, tasks: list[str], episodes: int, seed: int, out: str | Path, show_progress: bool,
                 shard: tuple[int, int], stream: int, attempt, kept) -> dict:
    """The loop every recorder shares (resumable, round-robin, sharded: see :func:`record`): for each pending
    (task, i), ``attempt(env, writer, kin, task, episode seed of stream) -> (log entry, frames kept)`` records one
    attempt, whose entry the attempt log gets with its task, i and run seed (fsynced: a killed run resumes
    after it). Returns :func:`_summary` (``kept``: which logged attempts wrote an episode)."""
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    root = Path(out)
    writer = DatasetWriter(root, target_dim=TARGET_DIM, tcp=True)
    env = RestaurantEnv(g1_env_config())
    todo = _pending(root, tasks, episodes, seed, shard)
    kin = TcpKinematics()
    frames, t0 = 0, time.perf_counter()
    log = (root / ATTEMPTS).open("a")
    columns = [TextColumn(f"[bold]{label}[/] {{task.description}}"), BarColumn(), MofNCompleteColumn(),
               TimeRemainingColumn()]
    with Progress(*columns, disable=not show_progress) as bar:
        job = bar.add_task("", total=len(todo))
        for task, i in todo:
            bar.update(job, description=task)
            entry, n = attempt(env, writer, kin, task, episode_seed(seed, task, i, stream=stream))
            frames += n
            log.write(json.dumps({"task": task, "i": i, "seed": seed, **entry}, sort_keys=True) + "\n")
            log.flush()
            os.fsync(log.fileno())
            bar.advance(job)
    log.close()
    env.close()
    return _summary(root, frames, time.perf_counter() - t0, kept)


def takeover_step(ep_seed: int, grasp_step: int) -> int:
    """The control step at which the expert takes over an attempt whose expert, alone, starts to move the task's
    prop at ``grasp_step``: drawn uniformly from the second half of the approach to a quarter second after it
    (the policy's reach, its contact, its close), from the attempt's own stream."""
    lo = max(8, grasp_step // 2)
    return int(np.random.default_rng([int(ep_seed), TAKEOVER_STREAM]).integers(lo, max(lo, grasp_step + 5) + 1))


def record_relabelled(tasks: list[str], episodes: int, seed: int, out: str | Path, checkpoint: str | Path,
                      show_progress: bool = True, shard: tuple[int, int] = (0, 1),
                      cut_m: float = RELABEL_CUT_M, follow_m: float = RELABEL_FOLLOW_M) -> dict:
    """DAgger: rollouts of the policy at ``checkpoint``, each step labelled with the expert's action, into the
    dataset at ``out`` (resumable, round-robin and sharded as :func:`record`); returns its summary.

    Per attempt (episode seeds of their own stream, ``RELABEL_STREAM``): the expert's own episode on the
    seed (physics only, not rendered: where it has the handled props at each step, and how long it takes,
    T), then the policy's closed-loop episode on the same seed (``restaurant.closed_loop.policy_driven``:
    the base and waist keep the expert's schedule), recorded like a demonstration (the policy's views and
    states) but with the expert's arm action at each step as the label. The expert plans from the props'
    starting poses, so its labels hold only while the policy's world matches its own (a prop that waits for
    its grasp followed by its hand's labels, a carried one held in the hand as the expert holds it:
    :func:`relabel_shifts`, ``cut_m``, ``follow_m``; the shifted TCP label's joints from the G1's IK), and
    until the policy claims it is done; that prefix is kept (at
    least ``RELABEL_MIN_STEPS`` steps) with progress labels t / (T − 1) of the expert's timeline. Attempts
    whose expert fails are counted, not kept.
    """
    from restaurant.closed_loop import PolicyRunConfig, policy_driven

    _check_request(tasks, episodes, shard)
    if not (0.001 <= cut_m <= 0.2):
        raise RestaurantError(f"the relabelling cut must be in [0.001, 0.2] m, got {cut_m}")
    if not (0.0 <= follow_m <= 0.2):
        raise RestaurantError(f"--relabel-follow must be in [0, 0.2] m, got {follow_m}")
    run_cfg = PolicyRunConfig()
    policy = _load_policy(checkpoint, "--relabel")

    def attempt(env, writer, kin, task, ep_seed) -> tuple[dict, int]:
        track: list[np.ndarray] = []
        hands: list[np.ndarray] = []
        names: list[str] = []  # the task's handled props, looked up once

        def follow(env, rid, action, expert, k):
            if not track:
                names.extend(expert.task.handled_objects(env.view, expert.params))
            track.append(prop_track(env, names))
            hands.append(hand_track(env, rid))

        ref: EpisodeResult = run_episode(env, task, ep_seed, EXPERTS[task], on_step=follow)
        entry = {"relabel": str(checkpoint), "expert_success": ref.success, "expert_steps": ref.steps}
        if not (ref.success and ref.steps >= 2):
            return entry, 0
        rec = _Recorder.new(kin, relabel=True)
        mine: list[np.ndarray] = []
        my_hands: list[np.ndarray] = []
        yaws: list[float] = []

        def on_step(env, rid, action, expert, k):
            if expert.done or len(mine) < k:  # claimed: the robot holds, nothing more is the policy's
                return
            rec(env, rid, action, expert, k)
            mine.append(prop_track(env, rec.objects))  # the recorder looked them up at its first step
            my_hands.append(hand_track(env, rid))
            yaws.append(float(env.robots[rid].base_pose(env.data)[2]))

        res = run_episode(env, task, ep_seed, policy_driven(EXPERTS[task], policy, run_cfg), on_step=on_step)
        n, shifts = relabel_shifts(np.array(mine), np.array(track), np.array(hands), cut_m, follow_m,
                                   np.array(my_hands))
        entry.update(success=res.success, reason=res.reason, steps=n, policy_steps=res.steps,
                     followed=int(np.count_nonzero(np.abs(shifts).max(axis=(1, 2)) > 1e-3)))
        if n < RELABEL_MIN_STEPS:
            return entry, 0
        arrays = {k: v[:n] for k, v in rec.arrays().items()}
        shift_labels(arrays, shifts, np.array(yaws[:n]), kin)
        arrays["progress"] = np.arange(n, dtype=np.float32) / np.float32(ref.steps - 1)
        entry["episode_index"] = writer.add_episode(arrays, res.instruction, res.route, task)
        return entry, n

    return _record_loop("relabel", tasks, episodes, seed, out, show_progress, shard, RELABEL_STREAM, attempt,
                        lambda a: "episode_index" in a)


def record_takeovers(tasks: list[str], episodes: int, seed: int, out: str | Path, checkpoint: str | Path,
                     show_progress: bool = True, shard: tuple[int, int] = (0, 1)) -> dict:
    """Recovery demonstrations from the policy's own states: the policy at ``checkpoint`` drives each attempt
    closed loop until a drawn step (:func:`takeover_step`, about where it reaches, touches and closes on the
    task's prop), then the expert plans the rest of the task afresh from the state reached
    (``StagedG1Expert.replan``: the pick from the hand's and the prop's poses then) and performs it. What the
    expert did from the takeover on is recorded as a demonstration (``frame_offset`` = the takeover step, so the
    policy's clock counts from the episode's start; progress labels t / (T − 1) of the whole episode) and kept
    if the task succeeded. Resumable, round-robin and sharded as :func:`record`; episode seeds of their own
    stream (``TAKEOVER_STREAM``). An attempt whose prop cannot be picked from where it is (tipped, off its
    surface, the policy claimed done first) is counted, not kept."""
    from restaurant.closed_loop import PolicyRunConfig, policy_driven

    _check_request(tasks, episodes, shard)
    policy = _load_policy(checkpoint, "--takeover")

    def attempt(env, writer, kin, task, ep_seed) -> tuple[dict, int]:
        track: list[np.ndarray] = []
        names: list[str] = []  # the task's prop (the moved one first), looked up once

        def follow(env, rid, action, expert, k):
            if not track:
                names.extend(expert.task.handled_objects(env.view, expert.params)[:1])
            track.append(prop_track(env, names))

        ref: EpisodeResult = run_episode(env, task, ep_seed, EXPERTS[task], on_step=follow)
        moved = np.flatnonzero(np.linalg.norm(np.array(track) - track[0], axis=-1).max(axis=-1) > RELABEL_MOVED_M)
        entry = {"takeover": str(checkpoint), "expert_success": ref.success}
        if not (ref.success and moved.size):
            return entry, 0
        k0 = takeover_step(ep_seed, int(moved[0]))
        base = policy_driven(EXPERTS[task], policy, PolicyRunConfig())

        class Takeover(base):  # type: ignore[misc, valid-type]
            taken = False

            def act(self) -> np.ndarray:
                if not self.taken and self._k >= k0:
                    self.taken = True
                    why = self.replan()
                    if why:
                        self.failure = f"takeover: {why}"
                        return self.robot.hold_action(self.env.data)
                return super(base, self).act() if self.taken else super().act()

            @property
            def done(self) -> bool:
                return super(base, self).done if self.taken else self._claimed

        rec = _Recorder.new(kin)

        def on_step(env, rid, action, expert, k):
            if expert.taken:
                rec(env, rid, action, expert, k)

        res = run_episode(env, task, ep_seed, Takeover, on_step=on_step)
        n = len(rec.steps["ego"])
        entry.update(success=res.success, reason=res.reason, takeover_step=k0, steps=n,
                     expert_grasp_step=int(moved[0]), total_steps=res.steps)
        if not (res.success and n >= RELABEL_MIN_STEPS):
            return entry, 0
        arrays = rec.arrays()
        start = res.steps - n
        arrays["progress"] = np.arange(start, res.steps, dtype=np.float32) / np.float32(res.steps - 1)
        entry["episode_index"] = writer.add_episode(arrays, res.instruction, res.route, task, frame_offset=start)
        return entry, n

    return _record_loop("takeover", tasks, episodes, seed, out, show_progress, shard, TAKEOVER_STREAM, attempt,
                        lambda a: "episode_index" in a)
