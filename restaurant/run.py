"""A run: many full-service trials of one scenario, in this process, in worker processes or on Ray.

Every trial is a pure function of (scenario, trial index): its seed derives from the
scenario seed, each physics episode's seed from the trial seed and the attempt id, every
worker computes with one torch thread, and the report lists trials by index. So the report
is the same, byte for byte, whatever ``workers`` is and in whatever order trials finish.

The report is rewritten atomically after every finished trial: an interrupted run leaves
the trials it finished, and ``resume=True`` runs only the missing ones.

Worker processes are watched (see ``_iter_workers``): a worker that dies or stops answering is
replaced and its trial run again, with the same seed and so the same result; a trial lost on
every attempt is recorded as lost with the reason (``TrialResult.lost``), and the run ends.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from restaurant.errors import RestaurantError
from restaurant.report import Report, TrialResult, resume as resume_report
from restaurant.scenario import MAX_SEED, MAX_TRIALS, Scenario, load_scenario


def rrd_path(rrd: str | Path | None, index: int, n_trials: int) -> str | None:
    """Recording of trial ``index``: ``rrd`` itself for a one-trial run, else ``<stem>-<index><suffix>``."""
    if rrd is None:
        return None
    p = Path(rrd)
    if n_trials == 1:
        return str(p)
    return str(p.with_name(f"{p.stem}-{index}{p.suffix or '.rrd'}"))


def _resolve_policy_path(policy: str) -> str:
    """A --policy value with its checkpoint or outside-policy file made absolute (from the working directory)."""
    from restaurant.scenario import OUTSIDE_PREFIX, ZENOH_PREFIX

    if policy.startswith(ZENOH_PREFIX):
        return policy
    if policy.startswith(OUTSIDE_PREFIX):
        target, _, cls = policy[len(OUTSIDE_PREFIX):].rpartition(":")
        return f"{OUTSIDE_PREFIX}{Path(target).resolve()}:{cls}" if target.endswith(".py") else policy
    if "/" in policy or policy.endswith((".safetensors", ".json")):
        return str(Path(policy).resolve())
    return policy


def with_policies(scenario: Scenario, policies: Mapping[str, str] | None) -> Scenario:
    """The scenario with every robot of a type in ``policies`` (type -> policy name) switched to it."""
    if not policies:
        return scenario
    from restaurant.scenario import ROBOT_TYPES, RobotEntry, check_policy

    for rtype, policy in policies.items():
        if rtype not in ROBOT_TYPES:
            raise RestaurantError(f"--policy {rtype}={policy}: unknown robot type {rtype!r} "
                                  f"(expected one of {', '.join(ROBOT_TYPES)})")
        check_policy(f"--policy {rtype}", policy, rtype, None)
    # A checkpoint path given here is relative to the working directory, not to the scenario file.
    resolved = {t: _resolve_policy_path(p) for t, p in policies.items()}
    robots = tuple(RobotEntry(r.id, r.type, resolved.get(r.type, r.policy)) for r in scenario.robots)
    return replace(scenario, robots=robots)


def _load(source: str, seed: int, policies: Mapping[str, str] | None = None) -> Scenario:
    sc = with_policies(load_scenario(source), policies)
    return sc if sc.seed == seed else replace(sc, seed=seed)


def trial_job(source: str, seed: int, index: int, rrd: str | None,
              policies: Mapping[str, str] | None = None) -> dict[str, Any]:
    """One trial in whatever process runs it; returns the trial as plain data (picklable).

    A fault the trial did not catch ends this trial only, with the error as its reason.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    from restaurant.trial import run_trial

    scenario = _load(source, seed, policies)
    try:
        return run_trial(scenario, index, rrd=rrd).to_dict()
    except RestaurantError:
        raise  # a setup error (bad checkpoint, bad scenario) is the run's, not the trial's
    except Exception as err:  # noqa: BLE001 - the run goes on
        return TrialResult(index=index, seed=scenario.trial_seed(index), success=False, failure_stage="",
                           failure_reason=f"error: {type(err).__name__}: {' '.join(str(err).split())}").to_dict()


def _worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)


# -- local worker processes ------------------------------------------------------------------
# A worker process runs one trial at a time, sent over its own pipe. The run watches every
# worker: one that dies (kill -9, a crash in native code) or stops answering (SIGSTOP, a
# frozen interpreter: its heartbeat stops) is killed and replaced, and its trial runs again
# in a fresh worker. A trial is a pure function of (scenario, index), so the rerun gives the
# result the lost attempt would have; a trial whose every attempt is lost is recorded as lost,
# with the reason, and the run ends.
HEARTBEAT_S = 1.0  # period of a worker's heartbeat [s wall clock]
WORKER_TIMEOUT_S = 120.0  # default: a worker without a heartbeat this long is taken as hung [s wall clock]
MAX_ATTEMPTS = 2  # default: attempts of a trial whose worker was lost before it is recorded as lost
MAX_WORKERS = 64  # upper bound of --workers (--trials and --seed: the scenario's MAX_TRIALS, MAX_SEED)


def _worker_main(conn, beat, parent_pid: int) -> None:
    """Body of a worker process: trials from ``conn`` until it sends None or closes."""
    import signal
    import threading
    import time

    # Ctrl-C reaches the whole process group; the parent handles it and ends its workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def heartbeat() -> None:
        while True:
            beat.value += 1
            if os.getppid() != parent_pid:  # the run is gone: an orphan must not go on computing
                os._exit(3)
            time.sleep(HEARTBEAT_S)

    threading.Thread(target=heartbeat, name="heartbeat", daemon=True).start()
    _worker_init()
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        index = job[2]
        conn.send(("start", index, None))  # the per-trial wall-clock limit runs from here, not from the spawn
        try:
            out = ("ok", index, trial_job(*job))
        except RestaurantError as err:  # a setup error: the parent raises it and ends the run
            out = ("setup", index, err)
        except BaseException as err:  # noqa: BLE001 - trial_job keeps Exception; this is SystemExit & co
            out = ("setup", index, RestaurantError(f"trial {index}: {type(err).__name__}: {err}"))
        try:
            conn.send(out)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: send its message
            conn.send(("setup", index, RestaurantError(str(out[2]))))


def _exit_reason(proc) -> str:
    """Why a worker process ended, in words that do not depend on the run (no pid, no time)."""
    import signal

    proc.join(5.0)
    code = proc.exitcode
    if code is None:
        return "its worker process stopped answering"
    if code < 0:
        try:
            return f"its worker process was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"its worker process was killed by signal {-code}"
    return f"its worker process exited with code {code}"


class _Worker:
    """One worker process, its pipe, its heartbeat counter and the trial it holds."""

    def __init__(self, ctx) -> None:
        import time

        parent, child = ctx.Pipe()
        self.beat = ctx.Value("Q", 0, lock=False)
        self.proc = ctx.Process(target=_worker_main, args=(child, self.beat, os.getpid()), daemon=True,
                                name="restaurant-trial-worker")
        self.proc.start()
        child.close()
        self.conn = parent
        self.job: int | None = None  # trial index it holds
        self.seen = 0  # heartbeat count last seen (the clock runs from the start)
        self.alive_at = time.monotonic()  # wall time the heartbeat last moved [s]
        self.started_at = self.alive_at  # wall time its trial started (sent, then the worker's "start") [s]

    def send(self, job: tuple, index: int) -> None:
        import time

        self.job = index
        self.started_at = time.monotonic()
        try:
            self.conn.send(job)
        except OSError:
            pass  # the process is gone: its sentinel says so on the next wait, and the trial runs again

    def silent_for(self, now: float) -> float:
        """Seconds since the heartbeat last moved (it moves every HEARTBEAT_S while the process runs)."""
        b = self.beat.value
        if b != self.seen:
            self.seen, self.alive_at = b, now
        return now - self.alive_at

    def end(self, graceful: bool = False) -> None:
        if graceful and self.proc.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                pass
            self.proc.join(2.0)
        if self.proc.is_alive():
            self.proc.kill()  # SIGKILL also ends a stopped (SIGSTOP) process
        self.proc.join(5.0)
        self.conn.close()


def _iter_workers(source: str, seed: int, todo: list[int], rrds: dict[int, str | None], workers: int,
                  policies: Mapping[str, str] | None, trial_seed: Callable[[int], int], *,
                  worker_timeout_s: float, trial_timeout_s: float | None, max_attempts: int,
                  on_notice: Callable[[str], None]) -> Iterable[dict]:
    import multiprocessing as mp
    import time
    from collections import Counter, deque
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")  # fresh interpreters: no forked EGL or Zenoh state
    queue = deque(todo)
    attempts: Counter[int] = Counter()
    pool: list[_Worker] = []
    pol = dict(policies or {})

    def give(w: _Worker) -> None:
        i = queue.popleft()
        attempts[i] += 1
        w.send((source, seed, i, rrds[i], pol), i)

    try:
        for _ in range(min(workers, len(queue))):
            pool.append(_Worker(ctx))
            give(pool[-1])
        while any(w.job is not None for w in pool):
            busy = [w for w in pool if w.job is not None]
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.5))
            now = time.monotonic()
            for w in busy:
                i = w.job
                fault = None
                if w.conn in ready:
                    try:
                        kind, index, payload = w.conn.recv()
                    except (EOFError, OSError):
                        fault = _exit_reason(w.proc)
                    else:
                        if kind == "start":
                            w.started_at = now
                            continue
                        if kind == "setup":
                            raise payload
                        w.job = None
                        yield payload
                        if queue:
                            give(w)
                        continue
                elif w.proc.sentinel in ready:
                    fault = _exit_reason(w.proc)
                elif w.silent_for(now) > worker_timeout_s:
                    fault = f"its worker process stopped answering (no heartbeat for {worker_timeout_s:g} s)"
                elif trial_timeout_s is not None and now - w.started_at > trial_timeout_s:
                    fault = f"it ran past the wall-clock limit of {trial_timeout_s:g} s per trial"
                if fault is None:
                    continue
                w.job = None
                w.end()
                pool.remove(w)
                if attempts[i] < max_attempts:
                    on_notice(f"trial {i}: {fault}; running it again (attempt {attempts[i] + 1} of {max_attempts})")
                    queue.appendleft(i)
                else:
                    n = attempts[i]
                    on_notice(f"trial {i}: {fault}; recorded as lost after {n} attempt{'s' if n > 1 else ''}")
                    tries = f"each of its {n} attempts" if n > 1 else "its only attempt"
                    yield TrialResult.lost_trial(i, trial_seed(i), f"lost: {fault}, on {tries}").to_dict()
                if queue:
                    pool.append(_Worker(ctx))
                    give(pool[-1])
            for w in [w for w in pool if w.job is None]:  # nothing left for it
                w.end(graceful=True)
                pool.remove(w)
    finally:
        for w in pool:
            w.end()


def _iter_local(source: str, seed: int, todo: list[int], rrds: dict[int, str | None], workers: int,
                policies: Mapping[str, str] | None, trial_seed: Callable[[int], int], **watch: Any) -> Iterable[dict]:
    if workers <= 1 or not todo:
        if todo:
            _worker_init()
        for i in todo:
            yield trial_job(source, seed, i, rrds[i], policies)
        return
    yield from _iter_workers(source, seed, todo, rrds, workers, policies, trial_seed, **watch)


def _iter_ray(source: str, seed: int, todo: list[int], rrds: dict[int, str | None], address: str | None,
              policies: Mapping[str, str] | None) -> Iterable[dict]:
    try:
        import ray
    except ImportError:
        raise RestaurantError("--ray needs the optional extra: pip install 'tao-da-restaurant[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    try:
        remote = ray.remote(num_cpus=1)(lambda s, sd, i, r, p: (_worker_init(), trial_job(s, sd, i, r, p))[1])
        refs = [remote.remote(source, seed, i, rrds[i], dict(policies or {})) for i in todo]
        while refs:
            done, refs = ray.wait(refs, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()


def check_run_args(*, trials: int, workers: int, seed: int, worker_timeout_s: float = WORKER_TIMEOUT_S,
                   trial_timeout_s: float | None = None, max_attempts: int = MAX_ATTEMPTS) -> None:
    """Raises :class:`RestaurantError` (one line naming the option) for a value a run cannot use."""
    import math

    def whole(name: str, v: Any, lo: int, hi: int) -> None:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise RestaurantError(f"--{name} must be a whole number in [{lo}, {hi}], got {v!r}")

    whole("trials", trials, 1, MAX_TRIALS)
    whole("workers", workers, 1, MAX_WORKERS)
    whole("seed", seed, 0, MAX_SEED)
    whole("attempts", max_attempts, 1, 10)
    if isinstance(worker_timeout_s, bool) or not (isinstance(worker_timeout_s, (int, float))
                                                  and math.isfinite(worker_timeout_s) and worker_timeout_s > 2 * HEARTBEAT_S):
        raise RestaurantError(f"--worker-timeout must be a finite number of seconds above {2 * HEARTBEAT_S:g}, "
                              f"got {worker_timeout_s!r}")
    if trial_timeout_s is not None and (isinstance(trial_timeout_s, bool) or not (
            isinstance(trial_timeout_s, (int, float)) and math.isfinite(trial_timeout_s) and trial_timeout_s > 0)):
        raise RestaurantError(f"--trial-timeout must be a finite number of seconds above 0, got {trial_timeout_s!r}")


def check_output_path(option: str, path: str | Path, *, folder: bool) -> None:
    """Raises :class:`RestaurantError` unless ``path`` can be written: a folder (``folder``) or a file.

    Nothing is created: the first parent that exists must be a writable folder, and the path
    itself, if it exists, must be of the right kind.
    """
    p = Path(path)
    if p.exists():
        if folder and not p.is_dir():
            raise RestaurantError(f"{option} {str(p)!r}: exists and is not a folder")
        if not folder and p.is_dir():
            raise RestaurantError(f"{option} {str(p)!r}: is a folder, expected a file name")
    parent = p if folder else p.parent
    parent = parent.absolute()
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise RestaurantError(f"{option} {str(p)!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RestaurantError(f"{option} {str(p)!r}: cannot write in {str(parent)!r} (permission denied)")


def check_bus(scenario: Scenario) -> None:
    """Opens (and closes) a Zenoh session as a trial would: a bus that cannot work fails the run, not each trial."""
    from scheduler.bus import BusConfig, open_session
    from scheduler.errors import SchedulerError

    try:
        session = open_session(BusConfig(run="preflight", listen=(), barrier_timeout_s=scenario.bus.barrier_timeout_s,
                                         config_file=scenario.bus.zenoh_config))
    except SchedulerError as err:
        import re

        msg = re.sub(r" at /\S+?\.rs:\d+", "", " ".join(str(err).split()))  # zenoh's Rust source locations
        raise RestaurantError(f"bus: {msg if len(msg) <= 300 else msg[:297] + '...'}") from None
    session.close()


def run_trials(source: str | Path, *, trials: int | None = None, seed: int | None = None, report_path: str | Path,
               workers: int = 1, ray_address: str | None = None, use_ray: bool = False, resume: bool = False,
               rrd: str | Path | None = None, policies: Mapping[str, str] | None = None,
               on_trial: Callable[[TrialResult, Report], None] | None = None,
               worker_timeout_s: float = WORKER_TIMEOUT_S, trial_timeout_s: float | None = None,
               max_attempts: int = MAX_ATTEMPTS, on_notice: Callable[[str], None] | None = None) -> Report:
    """Runs the scenario's trials and writes the report after each; returns the final report.

    Args:
        source: scenario file.
        trials: number of trials (default: the scenario's ``trials``).
        seed: scenario seed override.
        report_path: the JSON report (rewritten atomically after every trial).
        workers: local worker processes (1 = this process).
        use_ray / ray_address: run trials as Ray tasks (``None`` address = a local Ray).
        resume: keep the trials already in ``report_path`` and run only the others.
        rrd: Rerun recording path (see :func:`rrd_path`).
        policies: robot type -> policy, overriding the scenario's (e.g. ``{"g1": "expert"}``).
        on_trial: called after each finished trial with it and the report so far.
        worker_timeout_s: a worker process whose heartbeat stops this long [s wall clock] is killed
            and its trial run again (``workers`` > 1).
        trial_timeout_s: wall-clock limit of one trial in a worker process [s]; None = none.
        max_attempts: attempts of a trial whose worker process was lost; then it is recorded as lost.
        on_notice: called with one line when a worker is lost (default: nothing).
    """
    from restaurant.trial import check_policies

    source = str(source)
    scenario = with_policies(load_scenario(source), policies)
    if seed is not None:
        scenario = replace(scenario, seed=seed)
    n = scenario.trials if trials is None else trials
    check_run_args(trials=n, workers=workers, seed=scenario.seed, worker_timeout_s=worker_timeout_s,
                   trial_timeout_s=trial_timeout_s, max_attempts=max_attempts)
    check_output_path("report", report_path, folder=False)
    if rrd is not None:
        check_output_path("--rrd", rrd, folder=False)
    check_policies(scenario)  # a corrupt checkpoint fails the run before any trial
    if not use_ray:  # on Ray the trials may run on other hosts, with their own network
        check_bus(scenario)
    fleet = {r.id: r.policy for r in scenario.robots}
    report = (resume_report(report_path, scenario.name, scenario.seed, fleet) if resume
              else Report(scenario.name, scenario.seed, (), fleet))
    extra = sorted(i for i in report.done_indices() if i >= n)
    if extra:
        raise RestaurantError(f"cannot resume {str(report_path)!r}: it holds trials {extra}, beyond --trials {n}")
    todo = [i for i in range(n) if i not in report.done_indices()]
    rrds = {i: rrd_path(rrd, i, n) for i in todo}
    it = (_iter_ray(source, scenario.seed, todo, rrds, ray_address, policies) if use_ray
          else _iter_local(source, scenario.seed, todo, rrds, workers, policies, scenario.trial_seed,
                           worker_timeout_s=worker_timeout_s, trial_timeout_s=trial_timeout_s,
                           max_attempts=max_attempts, on_notice=on_notice or (lambda line: None)))
    try:
        for d in it:
            trial = TrialResult.from_dict(d)
            report = report.with_trial(trial)
            report.write_json(report_path)
            if on_trial is not None:
                on_trial(trial, report)
    finally:
        it.close()  # ends the worker processes now, also on Ctrl-C
    if not todo:
        report.write_json(report_path)
    return report
