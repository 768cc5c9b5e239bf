"""One full-service trial: the scheduler on Zenoh, six robots working in MuJoCo, ground-truth scoring.

A trial is a whole service (DESIGN.md, "One control tick of a full-process trial"): parties
arrive and are guided to a table, their orders become task graphs, the SimPy scheduler hands
each task to a robot over a real Zenoh session, the robots act, publish progress and claim
completion, and the scorer judges every task from simulator state. One tick ``k`` at
``t_k = k * tick_s``::

    scheduler.advance_to(t_k)  -> bus.begin_tick(k, t_k) -> robot.step(k, t_k) (each robot)
                               -> bus.sync(k)            -> recorder

How a robot works (:class:`SimRobot`, the robot side of the protocol): it drives to the
commanded station at its speed (travel between stations is timed from the floor plan, not
simulated), waits for ``go``, then performs the task as a physics episode in its own
:class:`~restaurant.env.RestaurantEnv` (the restaurant with the robots the task involves:
see :func:`work_robots`),
staged from the task's initial state (objects where the task expects them) with a seed
derived from the trial seed and the attempt id. Each tick it runs ``tick_s / control_dt``
control steps of that episode, driven by its policy (TAO-DA for a G1 unless the scenario
says ``expert``; the scripted expert for couriers and station arms), publishes its progress
estimate (TAO-DA's progress head, or what the expert measures of its own work: see
:meth:`ExpertDriver.progress`) and, when its
motion is done, claims completion with that estimate. When it knows its attempt failed (its
expert gave up, its episode's time ran out before it was done, the task could not be staged)
it reports the failure with the reason instead, and the scheduler retries or re-assigns the
task while the robot takes its next job. It never learns the ground truth: the scorer alone
reads the episode's success and failure predicates.

What is and is not carried from task to task: the scheduler's task graph carries the
service (the steamer the arm cooked is the one the courier brings); the physical state is
not carried: each task episode starts from its own staged scene. Robots therefore never meet
physically in a trial (each works in its own copy of the restaurant); hand-offs meet in time.

Faults inside a trial end it with a recorded reason while the run goes on: a physics failure
(MuJoCo warning or NaN state), an exception in a robot's code, an exhausted time budget.
Lost messages, stalled and lost robots are the scheduler's to handle (timeouts, retries,
re-assignment); their effect shows up in the tasks' outcomes.
"""

from __future__ import annotations

import math
import re
import time
import zlib
from collections import defaultdict
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from restaurant.errors import RestaurantError
from restaurant.report import Interval, TaskRecord, TrialResult, busy_from_intervals, intervals_from_events
from restaurant.scenario import EXPERT, RobotEntry, Scenario
from scheduler.bus import BusConfig, FaultInjector, RobotClient, ZenohSchedulerBus
from scheduler.core import ServiceScheduler
from scheduler.events import EventKind, Outcome
from scheduler.lockstep import run_lockstep
from scheduler.protocol import Command
from scheduler.robots import move_towards

SCENE_PERIOD_S = 0.2  # a working robot's restaurant is logged at most this often [s sim]
TABLE_RE = re.compile(r"^table_(\d+)$")
DOCK_RE = re.compile(r"^dock_(\d+)$")


class TrialError(RestaurantError):
    """A trial cannot be set up (an unloadable policy, a robot the world cannot build)."""


# -- timing (benchmarks only: nothing here feeds a decision or the report) -----------------
@dataclass
class Timers:
    """Wall time per part of a trial [s]; read by ``benchmarks/trial.py``, never by the report."""

    totals: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    @contextmanager
    def part(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[name] += time.perf_counter() - t0


class _TimedPolicy:
    """A policy whose ``act`` is timed under "policy" (everything else passes through)."""

    def __init__(self, policy, timers: Timers) -> None:
        self._policy, self._timers = policy, timers

    def act(self, observation, instruction):
        with self._timers.part("policy"):
            return self._policy.act(observation, instruction)

    def __getattr__(self, name: str):  # reads pass through (reset, exec_steps, model, ...)
        return getattr(self._policy, name)


# -- per-process caches: building a restaurant or loading a checkpoint once per worker ------
_ENVS: dict[tuple, Any] = {}
_POLICIES: dict[str, Any] = {}


def _env_for(scenario: Scenario, robot_id: str, timers: Timers):
    """This process's restaurant for ``robot_id`` (built once, reset for every episode), its
    rendering timed by the running trial's ``timers``."""
    from restaurant.env import RestaurantEnv

    cfg = replace(scenario.env_config(), cameras=False)
    cfg = replace(cfg, robots=work_robots(cfg.robots, robot_id))
    key = (cfg.robots, cfg.control_dt, cfg.n_guests, cfg.layout, robot_id)
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = RestaurantEnv(cfg)
    env.profile = timers.part
    return env


def work_robots(fleet: tuple[tuple[str, str], ...], robot_id: str) -> tuple[tuple[str, str], ...]:
    """The robots in the restaurant ``robot_id`` works in: its own type's robots and its partners.

    A G1's restaurant holds itself and the couriers (it takes from and hands to their trays);
    a courier's holds the couriers, a station arm's the station arms (each type keeps its
    mounts and docks, which are assigned in fleet order). The others would only stand still
    in it, and simulating them costs: cook_dumplings (seed 5) ran 2.40 ms per control step
    with arm_0 alone against 4.76 ms in the six-robot restaurant, with the same result; a
    G1 with the couriers only, 4.24 against 6.12 ms (hand_to_courier).
    """
    rtype = dict(fleet)[robot_id]
    keep = {"g1": ("courier",), "courier": ("courier",), "arm": ("arm",)}.get(rtype, ())
    return tuple((r, t) for r, t in fleet if r == robot_id or t in keep)


def checkpoint_path(policy: str, base: str | None = None):
    """The checkpoint folder a scenario's G1 policy name stands for."""
    from pathlib import Path

    from taoda_policy.checkpoint import SHIPPED_CHECKPOINT

    shipped = SHIPPED_CHECKPOINT.parent / policy
    if "/" not in policy and not policy.endswith((".safetensors", ".json")):
        if not shipped.is_dir():
            raise TrialError(f"policy {policy!r}: no shipped checkpoint at {shipped} (train one with "
                             f"`taoda train --config {policy}` and name its folder in the scenario)")
        return shipped
    p = Path(policy)
    if not p.is_absolute() and base:
        p = Path(base).parent / p
    return p.parent if p.suffix in (".safetensors", ".json") else p


def load_policy(policy: str, source: str | None = None):
    """A TAO-DA policy by scenario name, or an outside policy's class (cached per process); a bad
    checkpoint or class raises one clear error."""
    from restaurant.scenario import OUTSIDE_PREFIX, ZENOH_PREFIX

    if policy.startswith(OUTSIDE_PREFIX):
        return _outside_policy_class(policy, source)
    if policy.startswith(ZENOH_PREFIX):
        return _served_policy(policy)
    import torch

    from taoda_policy.policy import TaoDaPolicy

    path = str(checkpoint_path(policy, source))
    if path not in _POLICIES:
        torch.set_num_threads(1)  # the same arithmetic in every worker: results must not depend on --workers
        try:
            _POLICIES[path] = TaoDaPolicy.from_checkpoint(path)
        except RestaurantError:
            raise
        except Exception as err:  # taoda_policy raises its own errors; any of them is "cannot load"
            raise TrialError(f"policy {policy!r}: cannot load checkpoint {path}: {err}") from None
    return _POLICIES[path]


@dataclass
class ServedPolicy:
    """A policy served over Zenoh (``zenoh:[NAME@]ENDPOINT``): one session per process, one client per robot."""

    spec: str
    name: str
    endpoint: str
    session: Any

    def client(self, client: str):
        from taoda_policy.serving import RemotePolicy

        return RemotePolicy(self.endpoint, name=self.name, client=client, session=self.session)


def _served_policy(policy: str) -> ServedPolicy:
    """The served policy a ``zenoh:`` spec names, once its server has answered (cached per process)."""
    from restaurant.scenario import split_zenoh_policy
    from taoda_policy.errors import PolicyError
    from taoda_policy.serving import RemotePolicy, open_session

    if policy in _POLICIES:
        return _POLICIES[policy]
    session = None
    try:
        name, endpoint = split_zenoh_policy(f"policy {policy!r}", policy)
        session = open_session(connect=(endpoint,))
        RemotePolicy(endpoint, name=name, client="probe", session=session, timeout_s=5.0)  # raises unless it answers
    except (RestaurantError, PolicyError) as err:
        if session is not None:
            session.close()
        raise TrialError(str(err)) from None
    _POLICIES[policy] = ServedPolicy(policy, name, endpoint, session)
    return _POLICIES[policy]


def _outside_policy_class(policy: str, source: str | None):
    """The class an outside-policy spec names (``py:MODULE:CLASS`` / ``py:FILE.py:CLASS``), imported once
    by :func:`taoda_policy.client.load_policy_class` (a file relative to the scenario's folder)."""
    from pathlib import Path

    from restaurant.scenario import OUTSIDE_PREFIX, split_outside_policy
    from taoda_policy.client import load_policy_class
    from taoda_policy.errors import PolicyError

    if policy in _POLICIES:
        return _POLICIES[policy]
    base = Path(source).parent if source and Path(source).is_file() else None
    try:
        split_outside_policy(f"policy {policy!r}", policy, base)  # the scenario's own messages first
        cls = load_policy_class(policy[len(OUTSIDE_PREFIX):], base)
    except RestaurantError as err:
        raise TrialError(str(err)) from None
    except PolicyError as err:
        raise TrialError(f"policy {err}") from None
    _POLICIES[policy] = cls
    return cls


def check_policies(scenario: Scenario) -> None:
    """Load every G1 policy of the scenario once, before anything runs (a bad one fails the run early)."""
    for r in scenario.robots:
        if r.type == "g1" and r.policy != EXPERT:
            load_policy(r.policy, scenario.source)


def episode_seed(trial_seed: int, attempt: str) -> int:
    """Seed of the physics episode of ``attempt`` in a trial (stable across processes: crc32, not hash)."""
    return int(np.random.SeedSequence([trial_seed, zlib.crc32(attempt.encode())]).generate_state(1)[0])


# -- drivers: who produces a robot's actions in an episode ---------------------------------
class ExpertDriver:
    """The scripted expert (couriers, arms; the oracle baseline for a G1)."""

    uses_policy = False

    def expert_cls(self, task: str):
        from restaurant.experts.registry import load

        return load(task)

    def progress(self, ep) -> float:
        """What the expert measures of its own work (``Expert.progress``): skills or stages finished
        plus the running one's share (path driven, planned move time, time cooked), never the
        episode's time against the task's budget (a robot past its budget knows only that its time
        ran out: :func:`known_failure`)."""
        if ep.expert.done:
            return 1.0
        return min(max(float(getattr(ep.expert, "progress", 0.0) or 0.0), 0.0), 1.0)

    def claim(self, ep) -> float:
        return 1.0 if ep.expert.done and not ep.expert.failure else self.progress(ep)


def known_failure(ep, progress: float) -> str | None:
    """Why a robot knows its finished episode failed, or None (it claims).

    From the robot's own knowledge only: its expert gave up, or its episode's time ran out before
    its expert (or its policy, by its progress estimate reaching ``tau_done``) was done. Whether a
    finished attempt did the task (a tipped cup) is the scorer's ground truth, never the robot's:
    such an attempt is claimed, and the scheduler accepts or rejects the claim.
    """
    if ep.fatal:
        return None  # a physics failure ends the trial; nothing to report
    if ep.reason.startswith("expert: "):
        return ep.reason
    if not ep.expert.done:
        return f"episode time ran out at progress {progress:.2f}"
    return None


def policy_exec_steps(policy) -> int:
    """A policy's receding horizon (:func:`taoda_policy.client.policy_exec_steps`), a bad one a TrialError."""
    from taoda_policy.client import policy_exec_steps as exec_steps
    from taoda_policy.errors import PolicyError

    try:
        return exec_steps(policy)
    except PolicyError as err:
        raise TrialError(str(err)) from None


class PolicyDriver:
    """TAO-DA drives both arms; base and waist follow the task's own schedule (closed_loop.py)."""

    uses_policy = True

    def __init__(self, policy, latency_s: float, timers: Timers, tau_done: float) -> None:
        self._raw = policy
        self.policy = _TimedPolicy(policy, timers)
        self.latency_s = latency_s
        self.tau_done = tau_done  # the policy's episode ends when its progress reaches the scheduler's tau_done

    def expert_cls(self, task: str):
        from restaurant.closed_loop import PolicyRunConfig, policy_driven
        from restaurant.experts.registry import load

        cfg = PolicyRunConfig(exec_steps=policy_exec_steps(self.policy), latency_s=self.latency_s,
                              tau_done=self.tau_done)
        return policy_driven(load(task), self.policy, cfg)

    def seed_episode(self, seed: int) -> None:
        """The episode's seed, for the policy's own randomness: the reset() that begins the episode
        restarts TAO-DA's flow noise from it (a served policy sends it with its reset)."""
        self._raw.seed = seed

    @staticmethod
    def progress(ep) -> float:
        """TAO-DA's progress head on the newest chunk (0 before the first)."""
        routes = getattr(ep.expert, "routes", None)
        return float(routes[-1][2]) if routes else 0.0

    def claim(self, ep) -> float:
        return self.progress(ep)


# -- the robot side of the protocol, working in MuJoCo --------------------------------------
@dataclass
class AttemptRecord:
    """Ground truth of one attempt's episode (the scorer's, never sent to the scheduler)."""

    attempt: str
    task: str  # task-library name
    robot: str
    seed: int
    success: bool
    reason: str
    t_start: float
    t_end: float
    bodies: tuple[tuple[str, str], ...] = ()  # a world trial: (role, body) the attempt was bound to


class SimRobot:
    """A robot of the trial: protocol like ``scheduler.robots.TimedRobot``, work done in physics."""

    def __init__(self, entry: RobotEntry, link: RobotClient, *, xy: tuple[float, float], speed_mps: float,
                 scenario: Scenario, trial_seed: int, driver, stations: Mapping[tuple[float, float], str],
                 timers: Timers, recorder=None) -> None:
        self.id, self.type = entry.id, entry.type
        self.link, self.xy, self.speed = link, (float(xy[0]), float(xy[1])), speed_mps
        self.scenario, self.trial_seed, self.driver = scenario, trial_seed, driver
        self.stations, self.timers, self.recorder = stations, timers, recorder
        self.steps_per_tick = int(round(scenario.tick_s / scenario.control_dt))
        self.job: Command | None = None
        self.mode = "idle"
        self._applied = 0
        self._t_last: float | None = None
        self.episode = None
        self._t_work = 0.0
        self._n_routes = 0
        self.records: list[AttemptRecord] = []
        self.fatal: str | None = None  # a physics failure or an error in robot code: the trial must end
        self.fatal_task = ""  # the task it struck in

    # protocol ----------------------------------------------------------------------------
    def _apply(self, cmd: Command) -> None:
        if cmd.seq <= self._applied:
            return
        self._applied = cmd.seq
        if cmd.attempt is None:
            self._abandon()
            self.job, self.mode = None, "idle"
            return
        if self.job is not None and self.job.attempt == cmd.attempt:
            self.job = cmd
            return
        self._abandon()
        self.job, self.mode = cmd, "travel"

    def _abandon(self) -> None:
        """The job was taken back mid-work: the episode stops where it is, judged as it stands."""
        if self.episode is not None and self.mode == "work":
            self._record(self.episode, self._t_last or 0.0, revoked=True)
        self.episode = None

    def step(self, k: int, t: float) -> None:
        with self.timers.part("scheduler+bus"):
            for c in self.link.poll(k):
                self._apply(c)
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        self._t_last = t
        job = self.job
        if job is not None:
            if self.mode == "travel":
                self.xy = move_towards(self.xy, job.xy, self.speed, dt)
                if self.xy == (float(job.xy[0]), float(job.xy[1])):
                    self.mode = "wait"
            try:
                if self.mode == "wait" and job.go:
                    self._start(job, t)
                if self.mode == "work":
                    self._work(t)
            except Exception as err:  # noqa: BLE001 - a fault in robot code ends the trial with its reason
                self.fatal = f"error: {type(err).__name__}: {' '.join(str(err).split())} ({self.id}, {job.task})"
                self.fatal_task = job.task
                return
            if self.mode == "done" and self.episode is not None:
                with self.timers.part("scheduler+bus"):
                    self.link.publish_claim(k, job.attempt or "", self._claim_p)
            elif self.mode == "failed":
                with self.timers.part("scheduler+bus"):
                    self.link.publish_failure(k, job.attempt or "", self._failure)
            elif self.mode == "work":
                with self.timers.part("scheduler+bus"):
                    self.link.publish_progress(k, job.attempt or "", self._progress)
        with self.timers.part("scheduler+bus"):
            self.link.publish_state(k, self.mode, None if job is None else job.attempt, self.xy)

    # work ----------------------------------------------------------------------------------
    def _params(self, job: Command, seed: int) -> dict[str, Any]:
        """Task parameters the command names: the table, the destination dock, the courier itself."""
        station = self.stations.get((float(job.xy[0]), float(job.xy[1])), "")
        dest = self.stations.get((float(job.dest[0]), float(job.dest[1])), "")
        out: dict[str, Any] = {}
        for name in (station, dest):
            m = TABLE_RE.match(name)
            if m and "table" not in out:
                out["table"] = int(m.group(1))
        m = DOCK_RE.match(dest)
        if m:
            out["dock"] = int(m.group(1))
        if self.type == "courier":
            out["courier"] = self.id
        if station:
            out["source"] = station
        if self.scenario.n_guests > 0:  # the guest a courier guides must exist in this scenario's scene
            out["guest"] = seed % self.scenario.n_guests
        from restaurant.tasks.registry import load as load_task

        spec = load_task(job.task, self.scenario.layout, self.scenario.n_guests)
        # Only values the task offers: a table the task is not staged for keeps a drawn one.
        choices = {p.name: p.choices for p in spec.params}
        return {k: v for k, v in out.items() if k in choices and v in choices[k]}

    def _start(self, job: Command, t: float) -> None:
        from restaurant.episode import EpisodeStepper

        env = _env_for(self.scenario, self.id, self.timers)
        seed = episode_seed(self.trial_seed, job.attempt or "")
        if self.driver.uses_policy:
            self.driver.seed_episode(seed)
        self.mode = "work"
        self._t_work = t
        self._n_routes = 0
        self._progress = 0.0
        self._claim_p = 0.0
        self._failure = ""
        with self.timers.part("physics"):
            try:
                self.episode = EpisodeStepper(env, job.task, seed, self.driver.expert_cls(job.task),
                                              params=self._params(job, seed), robot_id=self.id, stop_on_failure=False)
            except RestaurantError as err:  # the task could not be staged: that attempt fails, the trial goes on
                self.episode = None
                self.records.append(AttemptRecord(job.attempt or "", job.task, self.id, seed, False,
                                                  f"setup: {err}", t, t))
                self.mode, self._failure = "failed", f"setup: {' '.join(str(err).split())}"
                return
        if self.recorder is not None:
            task_id, _, n = (job.attempt or "").partition("#")
            self.recorder.log_task_state(t, task_id, f"attempt {n} working (episode seed {seed})", self.id)

    def _work(self, t: float) -> None:
        ep = self.episode
        rec = self.recorder
        dt = self.scenario.control_dt
        for i in range(self.steps_per_tick):
            with self.timers.part("physics"):
                ended = ep.step()
            ts = self._t_work + ep.k * dt
            if rec is not None:
                with self.timers.part("recording"):
                    rec.log_scene(ts, ep.env.model, ep.env.data, prefix=f"world/{self.id}", tea=ep.env.tea)
                    self._log_policy(ts, ep)
            if ended:
                break
        self._progress = self.driver.progress(ep)
        if rec is not None:
            with self.timers.part("recording"):
                rec.log_progress(t, self.id, self._progress)
        if ep.fatal:
            self.fatal = f"{ep.reason} ({self.id}, {ep.task_name})"  # ep.reason: "physics: ..."
            self.fatal_task = ep.task_name
        if ep.finished:
            self._record(ep, self._t_work + ep.k * dt)
            self.xy = (float(self.job.dest[0]), float(self.job.dest[1]))  # a carry task ends at its destination
            known = known_failure(ep, self._progress)
            if known is None:
                self._claim_p = self.driver.claim(ep)
                self.mode = "done"
            else:  # the robot knows it did not finish: it says so, and is free for its next job
                self._failure = known
                self.mode = "failed"

    def _log_policy(self, t: float, ep) -> None:
        routes = getattr(ep.expert, "routes", None)
        if not routes or len(routes) == self._n_routes:
            return
        for route, source, progress in routes[self._n_routes:]:
            name = {(1, 0): "left", (0, 1): "right", (1, 1): "dual"}.get(tuple(route), "none")
            self.recorder.log_route(t, self.id, name, source, progress)
        self._n_routes = len(routes)
        self.recorder.log_images(t, self.id, ep.env.render_views(self.id))

    def _record(self, ep, t_end: float, revoked: bool = False) -> None:
        if ep.finished:
            ok, reason = ep.success, ep.reason
        else:  # taken back before the robot finished: judged by the first failure, else not done
            ok, reason = False, ep.failed_predicate or "revoked before done"
        if revoked and not ep.finished:
            reason = f"{reason} (revoked)"
        self.records.append(AttemptRecord(self.job.attempt or "" if self.job else "", ep.task_name, self.id, ep.seed,
                                          ok, reason, self._t_work, t_end))

    def close(self) -> None:
        self.link.close()


# -- one trial ----------------------------------------------------------------------------
def driver_for(scenario: Scenario, entry: RobotEntry, timers: Timers, client: str = ""):
    if entry.type == "g1" and entry.policy != EXPERT:
        loaded = load_policy(entry.policy, scenario.source)
        if isinstance(loaded, ServedPolicy):  # its own instance on the server, named by trial and robot
            policy = loaded.client(f"{client}/{entry.id}")
        elif isinstance(loaded, type):  # an outside policy: one instance per robot
            try:
                policy = loaded()
            except Exception as err:  # noqa: BLE001 - the user's constructor
                raise TrialError(f"policy {entry.policy!r}: {loaded.__name__}() failed: "
                                 f"{type(err).__name__}: {err}") from None
        else:  # one TAO-DA per robot (its own held route, progress and noise), the weights shared
            policy = loaded.spawn()
        return PolicyDriver(policy, scenario.latency(entry.id), timers, scenario.service.handoff.tau_done)
    return ExpertDriver()


def run_trial(scenario: Scenario, index: int, *, rrd: str | None = None, timers: Timers | None = None) -> TrialResult:
    """Runs trial ``index`` of ``scenario`` and scores it; faults inside end it with a reason.

    A ``world: true`` scenario runs in one shared world (:func:`restaurant.world_trial.run_world_trial`);
    any other as staged episodes, each robot in its own copy of the restaurant (this module).

    Args:
        scenario: the validated scenario.
        index: trial number (its seed is ``scenario.trial_seed(index)``).
        rrd: write a Rerun recording of the trial here.
        timers: collects wall time per part (benchmarks).
    """
    if scenario.world:
        from restaurant.world_trial import run_world_trial

        return run_world_trial(scenario, index, rrd=rrd, timers=timers)
    timers = timers or Timers()
    svc = scenario.service
    stations = {(float(x), float(y)): name for name, (x, y) in sorted(svc.stations.items(), reverse=True)}

    def build(links, seed: int, run: str, recorder) -> Crew:
        robots = []
        for entry in scenario.robots:
            spec = svc.robot(entry.id)
            robots.append(SimRobot(entry, links[entry.id], xy=svc.point(spec.home), speed_mps=spec.speed_mps,
                                   scenario=scenario, trial_seed=seed, driver=driver_for(scenario, entry, timers, run),
                                   stations=stations, timers=timers, recorder=recorder))
        if recorder is not None:  # the furniture, once, from the first robot's restaurant
            env = _env_for(scenario, robots[0].id, timers)
            env.reset(seed=seed)
            recorder.log_scene(0.0, env.model, env.data, prefix="world/service")
        return Crew(robots, robots)

    return serve(scenario, index, build, rrd=rrd, timers=timers)


@dataclass
class Crew:
    """What a trial's ``build`` gives :func:`serve`: the robots (scored from their ``records``, each may be
    ``fatal``), what the lockstep loop steps each tick (the robots themselves, or one shared world's fleet),
    a fault beyond any robot (``fatal()``), ``finish(result)``, the scored result amended, and
    ``follow(parties, t)``, told every tick what the scheduler's parties do (``ServiceScheduler.parties``:
    a world's guests come in, sit and leave by it)."""

    robots: list
    steppables: list
    fatal: Any = lambda: None
    finish: Any = lambda result: result
    follow: Any = lambda parties, t: None


def serve(scenario: Scenario, index: int, build, *, rrd: str | None, timers: Timers) -> TrialResult:
    """The service both kinds of trial share: the Zenoh bus and the robots' links, the scheduler, the
    robots ``build(links, seed, run, recorder) -> Crew`` makes, the lockstep loop to the end of the
    service (or a fault, or the time budget), the score and the recording's outcome."""
    seed = scenario.trial_seed(index)
    run = f"{re.sub(r'[^A-Za-z0-9_-]', '_', scenario.name)}-{scenario.seed}-{index}"
    bus_cfg = BusConfig(run=run, listen=(), barrier_timeout_s=scenario.bus.barrier_timeout_s,
                        config_file=scenario.bus.zenoh_config)
    recorder = None
    if rrd is not None:
        from restaurant.recorder import Recorder, recording_id, trial_blueprint

        recorder = Recorder(rrd, recording_id(scenario.name, scenario.seed, index), scene_period_s=SCENE_PERIOD_S,
                            blueprint=trial_blueprint(r.id for r in scenario.robots if r.type == "g1"))
    crew = Crew([], [])
    bus = None
    failure = ""  # a fault that ended the trial
    try:
        with timers.part("scheduler+bus"):
            # Message faults (scenario bus.faults) hit what the scheduler consumes, seeded per trial.
            injector = FaultInjector(scenario.bus.faults, seed + 1) if scenario.bus.faults is not None else None
            bus = ZenohSchedulerBus(bus_cfg, injector=injector)
            links = {r.id: RobotClient(bus_cfg, r.id, session=bus.session) for r in scenario.robots}
            bus.wait_for_robots([r.id for r in scenario.robots], timeout_s=10.0)
            sched = ServiceScheduler(scenario.service, bus, scenario.dispatcher, seed=seed)
        try:
            crew = build(links, seed, run, recorder)
        except BaseException:
            for link in links.values():
                link.close()
            raise
        robots = crew.robots
        logged = 0

        class _Timed:  # the bus's barrier and clock, timed as scheduler+bus
            def begin_tick(self, k, t):
                with timers.part("scheduler+bus"):
                    bus.begin_tick(k, t)

            def sync(self, k):
                with timers.part("scheduler+bus"):
                    bus.sync(k)

        class _TimedScheduler:
            finished = property(lambda self: sched.finished)

            def advance_to(self, t):
                with timers.part("scheduler+bus"):
                    sched.advance_to(t)

        def on_tick(k: int, t: float) -> bool:
            nonlocal logged, failure
            crew.follow(sched.parties(), t)
            if recorder is not None:
                with timers.part("recording"):
                    logged += _log_new_events(recorder, sched.events[logged:])
                    recorder.log_fleet(t, {r.id: r.xy for r in robots}, {r.id: r.mode for r in robots})
            fatal = crew.fatal() or next((r.fatal for r in robots if r.fatal), None)
            if fatal:
                failure = fatal
                return True
            return False

        tick = scenario.tick_s
        max_ticks = int(math.ceil(scenario.trial_time_budget_s / tick)) + 1
        try:
            run_lockstep(_TimedScheduler(), _Timed(), crew.steppables, dt=tick, max_ticks=max_ticks, on_tick=on_tick)
        except RestaurantError:
            raise
        except Exception as err:  # noqa: BLE001 - a fault in robot code ends this trial, not the run
            failure = f"error: {type(err).__name__}: {' '.join(str(err).split())}"
        end_t = sched.now
        if not sched.finished and not failure:
            failure = f"time budget: service not finished within {scenario.trial_time_budget_s:g} s"
        sched.end_service(failure or "service ended")
        if recorder is not None:
            _log_new_events(recorder, sched.events[logged:])
        result = crew.finish(score_trial(scenario, index, seed, sched, robots, failure, end_t))
        if recorder is not None:
            recorder.log_outcome(end_t, result)
            recorder.close()
            recorder = None
        return result
    finally:
        for r in crew.robots:
            r.close()
        if bus is not None:
            bus.close()
        if recorder is not None:
            recorder.abort()


def _log_new_events(recorder, events) -> int:
    n = recorder.log_events(events)
    for e in events:
        if e.task and e.kind in (EventKind.TASK_CREATED, EventKind.STARTED, EventKind.DONE, EventKind.FAILED,
                                 EventKind.REQUEUED):
            recorder.log_task_state(e.time, e.task, e.kind.value, e.robot)
    return n


def score_trial(scenario: Scenario, index: int, seed: int, sched: ServiceScheduler, robots: list[SimRobot],
                failure: str, end_t: float) -> TrialResult:
    """Ground truth against the scheduler's outcomes: what happened, not what robots claimed."""
    gt: dict[str, AttemptRecord] = {}
    for r in robots:
        for a in r.records:
            gt[a.attempt] = a
    # The accepted attempt of a done task: its robot's last attempt at it.
    last: dict[tuple[str, str], AttemptRecord] = {}
    for a in sorted(gt.values(), key=lambda a: (a.t_end, a.attempt)):
        last[(a.attempt.split("#")[0], a.robot)] = a
    records: list[tuple[float, TaskRecord]] = []
    for o in sched.outcomes():
        if o.outcome is Outcome.DONE:
            a = last.get((o.task, o.robot))
            if a is None:
                ok, why = False, "claimed done without an episode"
            else:
                ok, why = a.success, ("" if a.success else f"claimed done, but {a.reason}")
            records.append((o.time, TaskRecord(o.task, o.name, o.robot, ok, why)))
        else:
            tried = [a for a in gt.values() if a.attempt.split("#")[0] == o.task]
            robot = max(tried, key=lambda a: a.t_end).robot if tried else ""
            seen = "; ".join(f"{a.robot}: {a.reason}" for a in sorted(tried, key=lambda a: a.t_end))
            records.append((o.time, TaskRecord(o.task, o.name, robot, False, o.reason + (f" [{seen}]" if seen else ""))))
    # In the order the tasks ended (the scheduler's order: a cause before the failures it cascades into).
    first = next((r for _, r in records if not r.success), None)
    success = not failure and first is None and sched.finished
    stage, reason = "", ""
    if not success:
        struck = next((r for r in robots if r.fatal), None)
        if struck is not None:
            stage, reason = struck.fatal_task, failure
        elif first is not None:
            stage, reason = first.name, first.reason
        else:
            reason = failure
    events = sched.events
    names = {t.id: t.task for t in sched.task_graph() if t.task is not None}
    left = [e.time for e in events if e.kind is EventKind.PARTY_LEFT]
    makespan = max(left) if left and sched.finished else end_t
    intervals: tuple[Interval, ...] = intervals_from_events(events, names, end_t)
    pre = {e.task for e in events if e.kind is EventKind.PRE_DISPATCHED}
    robot_tasks = {o.task for o in sched.outcomes()}
    handoffs = handoffs_progress = 0
    for t in sched.task_graph():
        if t.id in robot_tasks and any(d in robot_tasks for d in t.depends_on):
            handoffs += 1
            handoffs_progress += t.id in pre
    return TrialResult(index=index, seed=seed, success=success, failure_stage=stage, failure_reason=reason,
                       tasks=tuple(sorted((r for _, r in records), key=lambda r: r.task)), makespan_s=float(makespan),
                       busy_s=busy_from_intervals(intervals), handoffs=handoffs, handoffs_progress=handoffs_progress,
                       intervals=intervals)
