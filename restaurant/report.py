"""Trial results and their aggregate report: success with a Wilson interval, blame, timing.

A :class:`TrialResult` is what one full-service trial produced; a :class:`Report` aggregates
many of them. The JSON a report writes is a pure function of its trials (sorted keys, no
wall-clock content), so the same scenario and seed give the same bytes, and ``--resume`` can
read it back to skip the trials already done.

The paper's full-process result (93 of 101 trials, 92.08 %) is printed beside ours.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import secrets
import statistics
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from restaurant.errors import RestaurantError

PAPER_SUCCESSES, PAPER_TRIALS = 93, 101  # TAO-DA paper, full-process trials
Z95 = 1.959963984540054  # standard normal quantile of 0.975
REPORT_VERSION = 1  # bump when the JSON layout changes


class ReportError(RestaurantError):
    """A report file that cannot be read or resumed; the message says why in one line."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default).

    Returns (lo, hi) in [0, 1]; (0, 1) when ``n == 0`` (nothing is known).
    """
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n], got {successes} of {n}")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class TaskRecord:
    """The terminal result of one robot task in one trial."""

    task: str  # task id within the trial ("p3.cook")
    name: str  # task-library name ("cook_dumplings")
    robot: str  # robot that did (or last tried) it; "" if never assigned
    success: bool  # ground truth of the scorer, not the robot's claim
    reason: str = ""  # why it failed; "" on success


@dataclass(frozen=True)
class Interval:
    """A span of one robot's activity, for the Gantt chart and busy time."""

    robot: str  # robot id
    start: float  # [s sim]
    end: float  # [s sim], >= start
    task: str  # task-library name the robot worked on

    def __post_init__(self) -> None:
        if not self.end >= self.start:
            raise ValueError(f"interval of {self.robot}: end {self.end} before start {self.start}")


@dataclass(frozen=True)
class TrialResult:
    """One full-service trial."""

    index: int  # trial number within the run (0-based)
    seed: int  # the trial's own seed (derived from the scenario seed)
    success: bool  # every party served within the trial budget
    failure_stage: str = ""  # task-library name of the first task that failed; "" on success
    failure_reason: str = ""  # why; "" on success
    tasks: tuple[TaskRecord, ...] = ()  # every robot task of the trial
    makespan_s: float = 0.0  # sim time from the first arrival to the last party leaving [s]
    busy_s: Mapping[str, float] = field(default_factory=dict)  # robot -> time spent on tasks [s sim]
    handoffs: int = 0  # tasks handed from one robot's work to the next
    handoffs_progress: int = 0  # of those, triggered by published progress (tau_pre) [-]
    intervals: tuple[Interval, ...] = ()  # robot activity spans, for the Gantt chart
    # The run could not finish this trial (its worker process died or stopped answering, on
    # every attempt); failure_reason says why. It counts as a failed trial, is blamed on
    # "(lost)", and ``--resume`` runs it again.
    lost: bool = False
    # A world trial (scenario ``world: true``): the smallest gap between two robots' footprints over
    # the trial [m]; None for a staged trial (its robots never share a floor).
    min_gap_m: float | None = None
    robot_contacts: int | None = None  # ... and the control steps in which two robots' bodies touched
    guest_contacts: int | None = None  # ... and those in which a robot touched a guest

    def __post_init__(self) -> None:
        if self.index < 0:
            raise ValueError(f"index must be >= 0, got {self.index}")
        if self.success and self.failure_stage:
            raise ValueError(f"trial {self.index}: a successful trial has no failure stage, got {self.failure_stage!r}")
        if not 0 <= self.handoffs_progress <= self.handoffs:
            raise ValueError(f"trial {self.index}: handoffs_progress must be in [0, handoffs], "
                             f"got {self.handoffs_progress} of {self.handoffs}")
        if not self.makespan_s >= 0:  # also refuses NaN
            raise ValueError(f"trial {self.index}: makespan_s must be >= 0, got {self.makespan_s}")
        if self.lost and (self.success or not self.failure_reason):
            raise ValueError(f"trial {self.index}: a lost trial is a failure with a reason")

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "seed": self.seed, "success": self.success,
            "failure_stage": self.failure_stage, "failure_reason": self.failure_reason,
            "tasks": [dataclasses.asdict(t) for t in self.tasks],
            "makespan_s": self.makespan_s, "busy_s": dict(sorted(self.busy_s.items())),
            "handoffs": self.handoffs, "handoffs_progress": self.handoffs_progress,
            "intervals": [[i.robot, i.start, i.end, i.task] for i in self.intervals],
            "lost": self.lost,
            **({} if self.min_gap_m is None else {"min_gap_m": self.min_gap_m}),
            **({} if self.robot_contacts is None else {"robot_contacts": self.robot_contacts}),
            **({} if self.guest_contacts is None else {"guest_contacts": self.guest_contacts}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrialResult:
        return cls(
            index=int(d["index"]), seed=int(d["seed"]), success=bool(d["success"]),
            failure_stage=str(d["failure_stage"]), failure_reason=str(d["failure_reason"]),
            tasks=tuple(TaskRecord(**t) for t in d["tasks"]), makespan_s=float(d["makespan_s"]),
            busy_s=MappingProxyType({str(k): float(v) for k, v in d["busy_s"].items()}),
            handoffs=int(d["handoffs"]), handoffs_progress=int(d["handoffs_progress"]),
            intervals=tuple(Interval(str(r), float(a), float(b), str(t)) for r, a, b, t in d["intervals"]),
            lost=bool(d.get("lost", False)),  # reports written before lost trials existed have none
            min_gap_m=None if d.get("min_gap_m") is None else float(d["min_gap_m"]),
            robot_contacts=None if d.get("robot_contacts") is None else int(d["robot_contacts"]),
            guest_contacts=None if d.get("guest_contacts") is None else int(d["guest_contacts"]),
        )

    @classmethod
    def lost_trial(cls, index: int, seed: int, reason: str) -> TrialResult:
        """A trial the run could not finish (see ``lost``)."""
        return cls(index=index, seed=seed, success=False, failure_reason=reason, lost=True)


def intervals_from_events(events: Iterable[Any], names: Mapping[str, str], end_time: float) -> tuple[Interval, ...]:
    """Robot activity spans from scheduler events (``scheduler.events.Event``).

    A span opens when a robot is told to go (``started``) and closes at the task's
    ``done``/``timed_out``/``requeued``/``failed``/``robot_lost``; one still open closes at
    ``end_time``. ``names`` maps task id -> task-library name.
    """
    from scheduler.events import EventKind

    closing = {EventKind.DONE, EventKind.TIMED_OUT, EventKind.REQUEUED, EventKind.FAILED, EventKind.ROBOT_LOST}
    open_: dict[tuple[str, str], float] = {}
    out: list[Interval] = []
    for e in events:
        if e.kind is EventKind.STARTED and e.robot:
            open_.setdefault((e.robot, e.task), e.time)
        elif e.kind in closing:
            keys = [k for k in open_ if k[1] == e.task and (not e.robot or k[0] == e.robot)] if e.task else \
                   [k for k in open_ if k[0] == e.robot]
            for k in keys:
                out.append(Interval(k[0], open_.pop(k), e.time, names.get(k[1], k[1])))
    for (robot, task), t0 in open_.items():
        out.append(Interval(robot, t0, max(t0, end_time), names.get(task, task)))
    return tuple(sorted(out, key=lambda i: (i.robot, i.start, i.end, i.task)))


def busy_from_intervals(intervals: Iterable[Interval]) -> dict[str, float]:
    """Busy time per robot [s sim]: the union of its spans (overlaps counted once)."""
    by: dict[str, list[Interval]] = {}
    for i in intervals:
        by.setdefault(i.robot, []).append(i)
    out: dict[str, float] = {}
    for robot, spans in by.items():
        total, cur_a, cur_b = 0.0, None, None
        for s in sorted(spans, key=lambda i: i.start):
            if cur_b is None or s.start > cur_b:
                total += (cur_b - cur_a) if cur_b is not None else 0.0
                cur_a, cur_b = s.start, s.end
            else:
                cur_b = max(cur_b, s.end)
        total += (cur_b - cur_a) if cur_b is not None else 0.0
        out[robot] = total
    return dict(sorted(out.items()))


def _stats(xs: Sequence[float]) -> dict[str, float | None]:
    if not xs:
        return {"mean": None, "median": None, "min": None, "max": None, "std": None}
    return {"mean": statistics.fmean(xs), "median": statistics.median(xs), "min": min(xs), "max": max(xs),
            "std": statistics.pstdev(xs)}


@dataclass(frozen=True)
class Report:
    """The aggregate of a run's trials (in trial-index order)."""

    scenario: str  # scenario name
    seed: int  # scenario seed
    trials: tuple[TrialResult, ...]  # one per trial, unique indices
    policies: Mapping[str, str] = field(default_factory=dict)  # robot id -> policy that drove it

    def __post_init__(self) -> None:
        idx = [t.index for t in self.trials]
        if len(set(idx)) != len(idx):
            raise ValueError(f"duplicate trial indices in {sorted(idx)}")

    # -- aggregates (methods: nothing derived is stored) ------------------------------
    @property
    def n(self) -> int:
        return len(self.trials)

    @property
    def successes(self) -> int:
        return sum(t.success for t in self.trials)

    def success_rate(self) -> float | None:
        return self.successes / self.n if self.n else None

    def success_interval(self) -> tuple[float, float]:
        """95 % Wilson interval of end-to-end success."""
        return wilson_interval(self.successes, self.n)

    def per_task(self) -> dict[str, dict[str, Any]]:
        """task-library name -> counts and rates over every trial.

        ``n``: tasks of that type the services created; ``attempted``: those a robot worked on
        (the rest failed before any robot could: a failed dependency, no live robot);
        ``rate``: successes / n; ``rate_attempted``: successes / attempted (None if none was),
        the task's own success rate in service.
        """
        n: Counter[str] = Counter()
        tried: Counter[str] = Counter()
        ok: Counter[str] = Counter()
        for t in self.trials:
            for r in t.tasks:
                n[r.name] += 1
                tried[r.name] += bool(r.robot)
                ok[r.name] += r.success
        return {k: {"n": n[k], "attempted": tried[k], "successes": ok[k], "rate": ok[k] / n[k],
                    "rate_attempted": ok[k] / tried[k] if tried[k] else None} for k in sorted(n)}

    def failure_stages(self) -> dict[str, int]:
        """Failed trials per blamed stage (the first task that failed)."""
        c = Counter("(lost)" if t.lost else (t.failure_stage or "(no task failed)") for t in self.trials if not t.success)
        return dict(sorted(c.items()))

    def makespan(self) -> dict[str, float | None]:
        """Makespan statistics over successful trials [s sim]."""
        return _stats([t.makespan_s for t in self.trials if t.success])

    def utilisation(self) -> dict[str, float]:
        """robot -> busy time / makespan, summed over trials [0, 1]."""
        total = sum(t.makespan_s for t in self.trials)
        busy: Counter[str] = Counter()
        for t in self.trials:
            for r, s in t.busy_s.items():
                busy[r] += s
        return {r: (busy[r] / total if total > 0 else 0.0) for r in sorted(busy)}

    def progress_handoff_fraction(self) -> float | None:
        """Fraction of hand-offs triggered by published progress (tau_pre)."""
        h = sum(t.handoffs for t in self.trials)
        return sum(t.handoffs_progress for t in self.trials) / h if h else None

    def done_indices(self) -> frozenset[int]:
        """Indices of the trials that ran to their end (a lost trial is not done: resume reruns it)."""
        return frozenset(t.index for t in self.trials if not t.lost)

    def lost_indices(self) -> tuple[int, ...]:
        """Indices of the trials the run could not finish."""
        return tuple(t.index for t in self.trials if t.lost)

    def with_trial(self, trial: TrialResult) -> Report:
        """A new report with ``trial`` added (or replacing the one with its index)."""
        rest = [t for t in self.trials if t.index != trial.index]
        return Report(self.scenario, self.seed, tuple(sorted([*rest, trial], key=lambda t: t.index)), self.policies)

    # -- JSON ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.success_interval()
        return {
            "version": REPORT_VERSION, "scenario": self.scenario, "seed": self.seed,
            "policies": dict(sorted(self.policies.items())),
            "summary": {
                "trials": self.n, "successes": self.successes, "success_rate": self.success_rate(),
                "success_wilson95": [lo, hi], "per_task": self.per_task(), "failure_stages": self.failure_stages(),
                "makespan_s": self.makespan(), "utilisation": self.utilisation(),
                "progress_handoff_fraction": self.progress_handoff_fraction(), "lost": list(self.lost_indices()),
                "paper": {"successes": PAPER_SUCCESSES, "trials": PAPER_TRIALS,
                          "success_rate": PAPER_SUCCESSES / PAPER_TRIALS},
            },
            "trials": [t.to_dict() for t in sorted(self.trials, key=lambda t: t.index)],
        }

    def to_json(self) -> str:
        # allow_nan=False: a NaN would make the file unreadable by strict JSON parsers.
        return json.dumps(self.to_dict(), sort_keys=True, indent=2, allow_nan=False) + "\n"

    def write_json(self, path: str | Path) -> Path:
        """Write atomically and durably: a temp file in the same folder, fsynced, then ``os.replace``.

        The file gets the user's normal permissions (0666 less the umask, like ``open``), not
        the 0600 of ``tempfile.mkstemp``; the folder is fsynced too, so after a crash the
        name holds either the previous report or this one, whole.
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        data = self.to_json().encode("utf-8")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
        try:
            try:
                view = memoryview(data)
                while view:
                    view = view[os.write(fd, view):]
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, p)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        try:
            dfd = os.open(p.parent, os.O_RDONLY)
        except OSError:
            return p  # a folder that cannot be opened (some file systems): the file itself is synced
        try:
            os.fsync(dfd)
        except OSError:
            pass
        finally:
            os.close(dfd)
        return p

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Report:
        return cls(str(d["scenario"]), int(d["seed"]), tuple(TrialResult.from_dict(t) for t in d["trials"]),
                   MappingProxyType({str(k): str(v) for k, v in d.get("policies", {}).items()}))

    @classmethod
    def load(cls, path: str | Path) -> Report:
        """Read a report written by :meth:`write_json`; a bad file raises :class:`ReportError`."""
        p = Path(path)
        def no_nan(word: str):
            raise ValueError(f"{word} is not a number JSON allows")

        def finite(text: str) -> float:
            x = float(text)
            if not math.isfinite(x):
                raise ValueError(f"{text[:40]} is not a finite number")
            return x

        try:
            d = json.loads(p.read_text(encoding="utf-8"), parse_constant=no_nan, parse_float=finite)
        except ValueError as err:
            if isinstance(err, (json.JSONDecodeError, UnicodeDecodeError)):
                raise ReportError(f"report {str(p)!r} is not JSON ({err})") from None
            raise ReportError(f"report {str(p)!r} is malformed ({err})") from None
        except OSError as err:
            raise ReportError(f"cannot read report {str(p)!r}: {err.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ReportError(f"report {str(p)!r} is not JSON ({err})") from None
        if not isinstance(d, dict) or d.get("version") != REPORT_VERSION:
            raise ReportError(f"report {str(p)!r} is not a version-{REPORT_VERSION} trial report")
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ReportError(f"report {str(p)!r} is malformed ({type(err).__name__}: {_short(err)})") from None

    # -- presentation -----------------------------------------------------------------
    def world_separation(self) -> dict[str, Any] | None:
        """One-world trials: the smallest gap between two robots' footprints over the run and its trial, the
        control steps with two robots' bodies touching (and with a robot touching a guest), in how many trials;
        None for a staged run."""
        world = [t for t in self.trials if t.min_gap_m is not None]
        if not world:
            return None
        low = min(world, key=lambda t: (t.min_gap_m, t.index))
        touching = [t for t in world if t.robot_contacts]
        guests = [t for t in world if t.guest_contacts]
        return {"min_gap_m": low.min_gap_m, "trial": low.index, "trials": len(world),
                "contacts": sum(t.robot_contacts or 0 for t in world), "trials_touching": len(touching),
                "guest_contacts": sum(t.guest_contacts or 0 for t in world), "trials_touching_guests": len(guests)}

    def summary_table(self):  # -> rich.table.Table
        """A rich table of the headline numbers, ours beside the paper's."""
        from rich.table import Table

        lo, hi = self.success_interval()
        rate = self.success_rate()
        t = Table(title=f"{self.scenario} (seed {self.seed})")
        t.add_column("metric")
        t.add_column("ours", justify="right")
        t.add_column("paper", justify="right")
        by: dict[str, list[str]] = {}
        for robot, policy in sorted(self.policies.items()):
            by.setdefault(policy, []).append(robot)
        if by:
            t.add_row("policies", "; ".join(f"{', '.join(r)}: {p}" for p, r in sorted(by.items())), "")
        t.add_row("end-to-end success", f"{self.successes}/{self.n}" + (f" = {100 * rate:.2f}%" if rate is not None else ""),
                  f"{PAPER_SUCCESSES}/{PAPER_TRIALS} = {100 * PAPER_SUCCESSES / PAPER_TRIALS:.2f}%")
        pl, ph = wilson_interval(PAPER_SUCCESSES, PAPER_TRIALS)
        t.add_row("95% Wilson interval", f"[{100 * lo:.1f}%, {100 * hi:.1f}%]", f"[{100 * pl:.1f}%, {100 * ph:.1f}%]")
        m = self.makespan()
        if m["mean"] is not None:
            t.add_row("makespan (successes)", f"{m['mean']:.1f} s (median {m['median']:.1f} s)", "")
        frac = self.progress_handoff_fraction()
        t.add_row("hand-offs triggered by progress", f"{100 * frac:.1f}%" if frac is not None else "-", "")
        world = self.world_separation()
        if world is not None:
            t.add_row("smallest gap between robots (one world)", f"{world['min_gap_m']:.3f} m (trial {world['trial']})", "")
            t.add_row("control steps with robots touching", f"{world['contacts']} in {world['trials_touching']} "
                      f"of {world['trials']} trials", "")
            t.add_row("control steps with a robot touching a guest", f"{world['guest_contacts']} in "
                      f"{world['trials_touching_guests']} of {world['trials']} trials", "")
        if self.lost_indices():
            t.add_row("lost trials (rerun with --resume)", ", ".join(map(str, self.lost_indices())), "")
        for stage, c in self.failure_stages().items():
            t.add_row(f"failed at {stage}", str(c), "")
        for name, s in self.per_task().items():
            t.add_row(f"task {name}", f"{s['successes']}/{s['attempted']} attempted ({s['n']} created)", "")
        for robot, u in self.utilisation().items():
            t.add_row(f"utilisation {robot}", f"{100 * u:.1f}%", "")
        return t

    def plot_task_success(self, path: str | Path) -> Path:
        """PNG bar chart of per-task success rates."""
        plt = _pyplot()
        pt = self.per_task()
        fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(pt) + 2), 4.0))
        names = list(pt)
        rates = [pt[k]["rate_attempted"] or 0.0 for k in names]
        bars = ax.bar(range(len(names)), rates, color="#4c72b0", label="of attempted")
        ax.bar(range(len(names)), [pt[k]["rate"] for k in names], color="#c44e52", width=0.35,
               label="of created (failed dependencies count)")
        for b, k in zip(bars, names):
            ax.text(b.get_x() + b.get_width() / 2, min(1.0, b.get_height()) + 0.01,
                    f"{pt[k]['successes']}/{pt[k]['attempted']}", ha="center", va="bottom", fontsize=6)
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=8)
        ax.set_ylim(0, 1.12)
        ax.set_ylabel("success rate")
        ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
        ax.set_title(f"per-task success — {self.scenario}, {self.n} trials", pad=18)
        fig.tight_layout()
        return _save(fig, path)

    def gantt_trial(self, trial_index: int | None = None) -> TrialResult:
        """The trial a Gantt chart shows (default: the first); :class:`ReportError` if there is none."""
        if not self.trials:
            raise ReportError("no trials to plot")
        trial = self.trials[0] if trial_index is None else next((t for t in self.trials if t.index == trial_index), None)
        if trial is None:
            raise ReportError(f"no trial {trial_index} in the report (have {sorted(t.index for t in self.trials)})")
        return trial

    def plot_gantt(self, path: str | Path, trial_index: int | None = None) -> Path:
        """PNG Gantt chart of robot activity in one trial (default: the first)."""
        trial = self.gantt_trial(trial_index)
        plt = _pyplot()
        robots = sorted({i.robot for i in trial.intervals} | set(trial.busy_s))
        names = sorted({i.task for i in trial.intervals})
        # tab20 then tab20b: 40 distinct colours (the default menu has 23 task types)
        palette = [plt.get_cmap("tab20")(i) for i in range(20)] + [plt.get_cmap("tab20b")(i) for i in range(20)]
        colour = {n: palette[k % len(palette)] for k, n in enumerate(names)}
        fig, ax = plt.subplots(figsize=(10.0, 0.5 * len(robots) + 1.5))
        for i in trial.intervals:
            ax.barh(robots.index(i.robot), i.end - i.start, left=i.start, color=colour[i.task], edgecolor="black", linewidth=0.3)
        ax.set_yticks(range(len(robots)), robots)
        ax.set_xlabel("sim time [s]")
        ax.set_title(f"robot activity — trial {trial.index} ({'success' if trial.success else 'failed'})")
        handles = [plt.Rectangle((0, 0), 1, 1, color=colour[n]) for n in names]
        if handles:
            ax.legend(handles, names, fontsize=6, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        fig.tight_layout()
        return _save(fig, path)


def _short(err: BaseException, limit: int = 200) -> str:
    """An exception's message on one line, at most ``limit`` characters."""
    msg = " ".join(str(err).split())
    return msg if len(msg) <= limit else msg[: limit - 3] + "..."


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # headless: never a display
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    _pyplot().close(fig)
    os.replace(tmp, p)  # never a half-written picture under the final name
    return p


def resume(path: str | Path, scenario: str, seed: int, policies: Mapping[str, str] | None = None) -> Report:
    """The report at ``path`` to continue, or an empty one if there is none.

    A report from a different scenario, seed or fleet of policies is refused: its trials are
    not this run's.
    """
    p = Path(path)
    pol = MappingProxyType(dict(policies or {}))
    if not p.exists():
        return Report(scenario, seed, (), pol)
    rep = Report.load(p)
    if (rep.scenario, rep.seed) != (scenario, seed):
        raise ReportError(f"cannot resume {str(p)!r}: it is a report of scenario {rep.scenario!r} seed {rep.seed}, "
                          f"this run is scenario {scenario!r} seed {seed}")
    if policies is not None and dict(rep.policies) != dict(pol):
        diff = sorted(r for r in set(rep.policies) | set(pol) if rep.policies.get(r) != pol.get(r))
        raise ReportError(f"cannot resume {str(p)!r}: its robots ran other policies ({', '.join(f'{r}: {rep.policies.get(r)} vs {pol.get(r)}' for r in diff)})")
    return rep


def done_trials(path: str | Path, scenario: str, seed: int) -> frozenset[int]:
    """Trial indices already in the report at ``path`` (``--resume``); empty if none.

    Raises :class:`ReportError` for a report of another scenario or seed.
    """
    return resume(path, scenario, seed).done_indices()
