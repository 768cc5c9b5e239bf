"""A run: many full-service trials of one scenario, in this process, in worker processes or on Ray.

Every trial is a pure function of (scenario, trial index): its seed derives from the
scenario seed, each physics episode's seed from the trial seed and the attempt id, every
worker computes with one torch thread, and the report lists trials by index. So the report
is the same, byte for byte, whatever ``workers`` is and in whatever order trials finish.

The report is rewritten atomically after every finished trial: an interrupted run leaves
the trials it finished, and ``resume=True`` runs only the missing ones.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from restaurant.errors import RestaurantError
from restaurant.report import Report, TrialResult, resume as resume_report
from restaurant.scenario import Scenario, load_scenario


def rrd_path(rrd: str | Path | None, index: int, n_trials: int) -> str | None:
    """Recording of trial ``index``: ``rrd`` itself for a one-trial run, else ``<stem>-<index><suffix>``."""
    if rrd is None:
        return None
    p = Path(rrd)
    if n_trials == 1:
        return str(p)
    return str(p.with_name(f"{p.stem}-{index}{p.suffix or '.rrd'}"))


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
    resolved = {t: (str(Path(p).resolve()) if "/" in p or p.endswith((".safetensors", ".json")) else p)
                for t, p in policies.items()}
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


def _iter_local(source: str, seed: int, todo: list[int], rrds: dict[int, str | None], workers: int,
                policies: Mapping[str, str] | None) -> Iterable[dict]:
    if workers <= 1:
        _worker_init()
        for i in todo:
            yield trial_job(source, seed, i, rrds[i], policies)
        return
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # fresh interpreters: no forked EGL or Zenoh state
    with ctx.Pool(min(workers, len(todo)), initializer=_worker_init, maxtasksperchild=None) as pool:
        jobs = [pool.apply_async(trial_job, (source, seed, i, rrds[i], dict(policies or {}))) for i in todo]
        pending = list(jobs)
        while pending:
            for j in list(pending):
                if j.ready():
                    pending.remove(j)
                    yield j.get()
            if pending:
                pending[0].wait(0.2)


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


def run_trials(source: str | Path, *, trials: int | None = None, seed: int | None = None, report_path: str | Path,
               workers: int = 1, ray_address: str | None = None, use_ray: bool = False, resume: bool = False,
               rrd: str | Path | None = None, policies: Mapping[str, str] | None = None,
               on_trial: Callable[[TrialResult, Report], None] | None = None) -> Report:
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
    """
    from restaurant.trial import check_policies

    source = str(source)
    scenario = with_policies(load_scenario(source), policies)
    if seed is not None:
        scenario = replace(scenario, seed=seed)
    n = scenario.trials if trials is None else trials
    if n < 1:
        raise RestaurantError(f"--trials must be >= 1, got {n}")
    if workers < 1:
        raise RestaurantError(f"--workers must be >= 1, got {workers}")
    check_policies(scenario)  # a corrupt checkpoint fails the run before any trial
    fleet = {r.id: r.policy for r in scenario.robots}
    report = (resume_report(report_path, scenario.name, scenario.seed, fleet) if resume
              else Report(scenario.name, scenario.seed, (), fleet))
    extra = sorted(i for i in report.done_indices() if i >= n)
    if extra:
        raise RestaurantError(f"cannot resume {str(report_path)!r}: it holds trials {extra}, beyond --trials {n}")
    todo = [i for i in range(n) if i not in report.done_indices()]
    rrds = {i: rrd_path(rrd, i, n) for i in todo}
    it = (_iter_ray(source, scenario.seed, todo, rrds, ray_address, policies) if use_ray
          else _iter_local(source, scenario.seed, todo, rrds, workers, policies))
    for d in it:
        trial = TrialResult.from_dict(d)
        report = report.with_trial(trial)
        report.write_json(report_path)
        if on_trial is not None:
            on_trial(trial, report)
    if not todo:
        report.write_json(report_path)
    return report
