"""One restaurant per trial (issue 11): the whole fleet in one physical world from opening to close.

A world trial (scenario ``world: true``) runs the same scheduler over the same Zenoh protocol as a
staged trial (:mod:`restaurant.trial`), but its robots share ONE :class:`~restaurant.env.RestaurantEnv`:
the restaurant is opened once (:func:`restaurant.world.open_restaurant`), the mobile robots drive
between stations with their own controllers along planned paths (:class:`restaurant.traffic.Drive`:
wait, yield, keep the gap), and every task starts from the world as the previous ones left it
(``EpisodeStepper(world=True)``): its expert binds to the bodies where they stand and a precondition
that does not hold fails the attempt with its reason, which the robot reports to the scheduler.

One tick ``k``: every robot reads its Commands and decides (start a drive, start its task, keep
waiting); then ``tick_s / control_dt`` control steps in which each robot gives its action (a drive's,
its episode's, or its hold), the world steps ONCE with all of them, and each robot books the step;
then every robot publishes (progress, claim or failure, state). :class:`Separation` measures the
smallest gap between any two robots' footprints over the trial (``TrialResult.min_gap_m``).

What a robot knows: its Commands (task, station, destination, go, the robot it meets), what it sees of
the world (where the bodies and the other robots stand: its preconditions), and the kitchen's
tickets: which body belongs to which party's order (:class:`Tickets`: the steamer the arm put on the hot
spot for party 0 is the one the G1 hands over and the courier carries). Never the scorer's ground
truth: the scorer alone judges each attempt from its episode's predicates, as in a staged trial.

Tasks a world trial can run (:data:`WORLD_TASKS`) are those whose experts bind to the world; a world
scenario naming another fails to load. A G1 runs its policy as in a staged trial (TAO-DA's arms, the
expert's schedule for base and waist, bound to the world as the expert binds). The guests follow the
scheduler's service model (:mod:`restaurant.diners`): they come in when their party is seated (behind
the courier that guides them in, where the order has ``guide_party``), sit at its table, get up when its
meal is over and walk out, and the robots keep clear of them.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.errors import PlanningError
from restaurant.errors import RestaurantError
from restaurant.report import TrialResult
from restaurant.scenario import EXPERT, RobotEntry, Scenario
from restaurant.trial import DOCK_RE, TABLE_RE, AttemptRecord, Timers, TrialError, driver_for, episode_seed, known_failure
from scheduler.bus import RobotClient
from scheduler.protocol import Command

HAND_SIDE = "right"  # a G1 hands over with this hand
TRAY_LEVEL = 1  # the courier's tray level a hand-off loads
MEET_PATIENCE_S = 60.0  # a robot told to go waits this long for a passing precondition before it reports failure [s]
PASSING = ("is not waiting at the hand-off spot", "stands on the hot spot", "is taken by")
"""Preconditions another robot's work makes and unmakes (its courier has not arrived yet, the hot spot still
holds the last order's steamer, a dock is taken): a robot waits for them, up to ``MEET_PATIENCE_S``. The
others (the load is not on this courier's tray) fail the attempt at once, with their reason."""
STAGING_M = 0.4  # told to come but not yet to go, a G1 waits this far back from a station's work pose [m]
PUT_BACK_UP_M = 0.15  # a G1 remembers its arm's joints where the hand first stood this far above its grasp [m] ...
PUT_BACK_S = (1.2, 1.0, 0.6, 0.8)  # ... and puts a load back: up there, down to the grasp, open, up again [s]
PUT_BACK_BASE = (0.03, 0.05)  # ... if its base and waist stand where they stood at the grasp, within [m], [rad]
PUT_BACK_CLOSED = 0.05  # ... and its jaw, commanded under this far open (of its stroke), is held open by the load
#   (a jaw eased open to a prop's width after a release, a pour's, is not a grasp)
STOW_S = 1.5  # a G1 tucks its arms (ARM_HOME, grippers open, waist down) this long after each task [s]:
#                 its next task starts as its staged episodes do (and as TAO-DA's demonstrations did)
MAKE_WAY_S = 1.0  # a robot standing in the way of a guest who has waited this long for it steps aside [s]
PARK_M = 0.3  # an idle mobile robot farther than this from its park (World.parks) drives there [m]

WORLD_TASKS: Mapping[str, str] = {
    "cook_dumplings": "kitchen 0's arm puts a free kitchen steamer (the party's, from then on) on the hot spot",
    "plate_fruit": "kitchen 0's arm puts the fruits on the plate",
    "brew_tea": "the tea bar's arm tips leaves into the teapot",
    "dispense_drink": "the tea bar's arm pours a drink into a bar cup",
    "hand_to_courier": "a G1 at the steamer's station sets the party's steamer on the tray of the courier it meets",
    "deliver_dishes": "the courier that met the G1 carries the party's steamer to the party's table (meet: true)",
    "return_dishes": "the courier with the party's steamer on its tray carries it from the table to the dish return, "
                     "where it is taken in (restaurant.world.take_in_returned)",
    "dock_to_charge": "a courier drives to the destination dock and backs in",
    "guide_party": "a courier leads the party's guests from the entrance to its table: they walk in behind it and "
                   "sit (restaurant.diners); it waits at the table until the first of them is seated",
    "steamer_delivery_left": "a G1 takes a free pass steamer (the party's) to the party's table, left hand",
    "steamer_delivery_right": "a G1 takes a free pass steamer (the party's) to the party's table, right hand",
    "wipe_table": "a G1 at the party's table wipes one arm's half of its service-end strip (drawn per attempt), "
                  "which must be free of props",
    "tea_pouring": "a G1 at the tea bar pours tea from the teapot into the cup the opening set out at its spout "
                   "(restaurant.world.tea_cup), with one hand (drawn per attempt), standing where the pot sets",
    "restock_cups": "a G1 takes the bar cup the opening set out for it (restaurant.world.RESTOCK_CUP) off the tea "
                    "bar and drives it to the pass counter's north end, whose spot must be free",
    "green_tea": "a G1 at the tea bar brings the green tea canister to the teapot (left hand), from the work pose the pot "
                 "sets, and holds it there; then it puts it back where it took it (WorldRobot: put back, then stow)",
    "black_tea": "as green_tea, the black tea canister with the right hand (it stands beyond the tea cup)",
    "bottle_grasping": "a G1 at the tea bar lifts the bar's bottle (after the drink is dispensed from it) and holds it, "
                       "with the hand restaurant.world.bottle_side gives; then it puts it back where it took it",
    "desktop_organization": "a G1 at the party's table's service end clears the items the guests left there into the "
                            "bussing bin (the opening sets them and the bin out on restaurant.world.CLEAR_TABLE, where "
                            "the first party sits, as a staged clearing has them), both arms",
    "fruit_grasping": "a G1 at kitchen 1 (restaurant.experts.g1_paper.FRUIT_STATION) puts the fruit on its hand's side "
                      "on the plate the opening set out between them, with one hand (drawn per attempt)",
}
"""The tasks a world trial runs, and what each does there (their experts bind to the world)."""
CANISTER_TASKS = ("green_tea", "black_tea")  # the tasks that bring a tea canister to the pot (its hand: their arm_mode)

_PARTY_RE = re.compile(r"^p(\d+)\.")
log = logging.getLogger(__name__)  # DEBUG: every robot's pose, mode and job at 1 Hz, the trial's separation


def check_world_scenario(scenario_menu_tasks, robots: tuple[RobotEntry, ...]) -> str | None:
    """Why a scenario cannot run as a world trial, or None (called when a ``world: true`` file loads)."""
    missing = sorted(set(scenario_menu_tasks) - set(WORLD_TASKS))
    if missing:
        return (f"world: the one-world trial cannot run {', '.join(missing)} yet (their experts do not bind to a "
                f"shared world); it runs: {', '.join(sorted(WORLD_TASKS))}")
    return None


class Tickets:
    """Which body belongs to which party's order: the kitchen's tickets, shared by the fleet.

    The first task of an order that takes a body of a role (the cook takes a kitchen steamer, a
    steamer delivery a pass steamer) claims a free one; the order's later tasks are bound to it.
    """

    def __init__(self) -> None:
        self._by_party: dict[int, dict[str, str]] = {}

    def body(self, party: int, role: str) -> str | None:
        return self._by_party.get(party, {}).get(role)

    def claim(self, party: int, role: str, candidates: list[str]) -> str | None:
        """The party's body for ``role``, claiming the first free candidate if it has none; None if none is free."""
        have = self.body(party, role)
        if have is not None:
            return have
        taken = {b for roles in self._by_party.values() for b in roles.values()}
        free = next((c for c in candidates if c not in taken), None)
        if free is not None:
            self._by_party.setdefault(party, {})[role] = free
        return free


@dataclass
class World:
    """What the robots of one world trial share: the env, the stations' names, the tickets, the drives."""

    env: Any  # RestaurantEnv
    stations: Mapping[tuple[float, float], str]
    tickets: Tickets
    traffic: dict  # robot id -> its Drive under way, guest id -> its walker (robots see where the others head)
    parks: Mapping[str, np.ndarray]  # mobile robot -> where it waits when idle (restaurant.world.park_spots)
    diners: Any = None  # restaurant.diners.Diners: the guests

    def station(self, xy) -> str:
        return self.stations.get((float(xy[0]), float(xy[1])), "")


class WorldRobot:
    """A robot of a world trial: the protocol of ``SimRobot``, its travel and work in the shared world."""

    def __init__(self, entry: RobotEntry, link: RobotClient, world: World, *, scenario: Scenario, trial_seed: int,
                 timers: Timers, driver, recorder=None) -> None:
        self.id, self.type = entry.id, entry.type
        self.link, self.world, self.scenario, self.trial_seed = link, world, scenario, trial_seed
        self.timers, self.recorder = timers, recorder
        self.driver = driver
        self.mobile = self.type in ("g1", "courier")
        self.job: Command | None = None
        self.mode = "idle"
        self._applied = 0
        self.drive = None  # the Drive under way (to the station, or back to park)
        self._drive_for = ""  # "job", "park", or "aside" (out of a guest's way)
        self._staged = False  # a G1's drive ended at the staging pose short of the work pose
        self._meet_staged = False  # a courier waits short of its meeting's spot until the G1 is in place
        self.episode = None
        self._t_work = 0.0
        self._waiting_since: float | None = None
        self._why_waiting = ""
        self._progress = self._claim_p = 0.0
        self._failure = ""
        self._holding: tuple[str, str] | None = None  # (task id, hand): a failed attempt left its load in that hand
        self.records: list[AttemptRecord] = []
        self.fatal: str | None = None
        self.fatal_task = ""
        self._met: str | None = None  # the robot of its last meeting: it drives off from beside it
        self._n_routes = 0  # a policy's chunks logged so far (recording)
        self._stow: list[np.ndarray] = []  # a G1's actions tucking its arms (STOW_S), before anything else
        self._grasps: dict[str, dict[str, Any]] = {}  # per hand holding something: how it took it (``_feel_grasps``)

    @property
    def xy(self) -> tuple[float, float]:
        from restaurant.traffic import robot_pose

        if not self.mobile:
            return tuple(float(v) for v in self.world.env.robots[self.id].base_pose(self.world.env.data)[0][:2])
        x, y, _ = robot_pose(self.world.env, self.id)
        return float(x), float(y)

    # protocol --------------------------------------------------------------------------------
    def poll(self, k: int, t: float) -> None:
        with self.timers.part("scheduler+bus"):
            cmds = self.link.poll(k)
        for c in cmds:
            self._apply(c, t)

    def _apply(self, cmd: Command, t: float) -> None:
        if cmd.seq <= self._applied:
            return
        self._applied = cmd.seq
        if cmd.attempt is None:
            self._abandon(t)  # (a load in its hand stays there: "no job" also acknowledges its failure, and the
            self.job, self.mode = None, "idle"  # retry comes next; it lets go when a job of another task comes)
            return
        if self.job is not None and self.job.attempt == cmd.attempt:
            self.job = cmd  # the same job: go, or its meeting's partner, may have changed
            if cmd.partner:
                self._met = cmd.partner
            return
        if self._holding is not None and self._holding[0] != _task_id(cmd.attempt):
            self._holding = None  # the load's task went elsewhere or was given up: its hand lets go as it stows
            self._begin_stow()
        self._abandon(t)
        self.job, self.mode = cmd, "travel"
        self._staged = False
        self._meet_staged = False
        self._waiting_since = None
        if cmd.partner:
            self._met = cmd.partner

    def _abandon(self, t: float) -> None:
        """The job was taken back: a drive stops where it is, an episode is judged as it stands."""
        self._end_drive()
        if self.episode is not None and self.mode == "work":
            self._record(self.episode, t, revoked=True)
            self.world.traffic.pop(self.id, None)
            self._begin_stow()
        self.episode = None

    def _end_drive(self) -> None:
        if self.drive is not None:
            self.world.traffic.pop(self.id, None)
        self.drive = None
        self._drive_for = ""

    # deciding, once per tick --------------------------------------------------------------------
    def begin_tick(self, t: float) -> None:
        job = self.job
        if self._stow:
            return  # tucking its arms first
        if self._drive_for == "aside":
            return  # out of a guest's way: it decides again once back where it stood
        if self.mobile and self.drive is None and self.mode in ("idle", "wait"):
            self._make_way_for_guests()
            if self.drive is not None:
                return
        try:
            if job is None:
                self._maybe_park()
            elif self.mode == "travel" and self.drive is None:
                self._start_travel(job)
            elif self.mode == "wait" and self._meet_staged:
                if self._partner_in_place(job):  # the G1 stands at its hand-off pose: the courier's straight leg
                    self._meet_staged = False
                    self.mode = "travel"
                    self._start_travel(job, final=True)
            elif self.mode == "wait" and job.go:
                if self._staged:  # the last stretch to the work pose, now that it may go
                    self._staged = False
                    self.mode = "travel"
                    self._start_travel(job, final=True)
                else:
                    self._try_start(job, t)
        except _NotReady:
            pass  # what it needs is not there yet (the order's steamer still cooking): it decides again next tick
        except (RestaurantError, PlanningError) as err:  # the job cannot be carried out from the world as it stands
            self._end_drive()
            self._fail_now(job, t, " ".join(str(err).split()))
        except Exception as err:  # noqa: BLE001 - a fault in robot code ends the trial with its reason
            self.fatal = f"error: {type(err).__name__}: {' '.join(str(err).split())} ({self.id}, {job.task if job else 'idle'})"
            self.fatal_task = job.task if job else ""

    def _make_way_for_guests(self) -> None:
        """Standing (idle, or waiting to start) in the way of a guest who has waited ``MAKE_WAY_S`` for it: it
        drives to the nearest spot clear of the rest of the guest's way, and back once the guest is seated or
        out (``Drive.step_aside_for``)."""
        from restaurant.traffic import Drive, robot_pose

        diners = self.world.diners
        if diners is None:
            return
        guest = next((w for _, w in sorted(diners.walkers.items()) if w.blocked_by == self.id
                      and w.waited_s >= MAKE_WAY_S), None)
        if guest is None:
            return
        try:
            d = Drive(self.world.env, self.id, robot_pose(self.world.env, self.id).copy(), traffic=self.world.traffic)
        except PlanningError:
            return
        if d.step_aside_for(guest.id):
            self.drive, self._drive_for = d, "aside"
            log.debug("%s makes way for %s", self.id, guest.id)
        else:
            self.world.traffic.pop(self.id, None)

    def _partner_in_place(self, job: Command) -> bool:
        """Whether the G1 this courier meets stands at its hand-off pose (the courier sees it there)."""
        from restaurant.experts.g1_common import at_work_pose
        from restaurant.world import handoff_poses

        if not job.partner:
            return False
        env = self.world.env
        pose = handoff_poses(env, self.world.station(job.xy), self._steamer(job), HAND_SIDE)[0]
        return at_work_pose(env.robots[job.partner], env.data, pose)

    def _party(self, job: Command) -> int:
        m = _PARTY_RE.match(job.attempt or "")
        if m is None:
            raise TrialError(f"attempt {job.attempt!r} names no party")
        return int(m.group(1))

    def _steamer(self, job: Command, source: str | None = None) -> str:
        """The party's steamer; claimed from ``source`` (a counter) if the order has none yet."""
        from restaurant.tasks.base import on_surface
        from worlds import constants as world_consts

        party = self._party(job)
        have = self.world.tickets.body(party, "steamer")
        if have is not None or source is None:
            if have is None:
                raise _NotReady(f"party {party} has no steamer yet")
            return have
        env = self.world.env
        on = [n for n, h in env.view.props.items() if "/" not in n and h.kind == world_consts.STEAMER
              and on_surface(env.data, env.view, n, source)]
        got = self.world.tickets.claim(party, "steamer", sorted(on))
        if got is None:
            raise _NotReady(f"no free steamer on the {source}")
        return got

    def _goal(self, job: Command, final: bool) -> tuple[np.ndarray | None, str | None]:
        """Where this robot drives for ``job`` (None: its task drives itself, or it works where it stands)
        and the robot it drives up to (its meeting's partner)."""
        from restaurant.experts.g1_common import prop_work_pose
        from restaurant.world import handoff_poses
        from worlds import constants as world_consts

        env, task, station = self.world.env, job.task, self.world.station(job.xy)
        if task == "hand_to_courier":
            pose = handoff_poses(env, station, self._steamer(job), HAND_SIDE)[0]
        elif task == "deliver_dishes" and job.partner:  # meet the G1 beside its hand-off pose
            spot = handoff_poses(env, station, self._steamer(job), HAND_SIDE)[1]
            if final:
                return spot, job.partner
            # It sets off once the G1 stands at its counter: waiting anywhere near, it stood in the G1's way in
            # (the kitchen's door on the default plan is one G1 wide). It waits at its park: where its last job
            # ended may be another's work spot (a guide's table end, where the next steamer is served: one_world_guided
            # trial 14 held the G1 serving it 20 s, and the service failed).
            self._meet_staged = True
            park = self.world.parks[self.id]
            if math.hypot(self.xy[0] - park[0], self.xy[1] - park[1]) > PARK_M and not self._partner_in_place(job):
                return park, None
            return None, None
        elif task.startswith("steamer_delivery_"):
            if self._holds_for(job):
                return None, None  # the steamer is in its hand: its task drives on from where it stands
            side = task.rsplit("_", 1)[1]
            pose = prop_work_pose(env, world_consts.PASS_COUNTER,
                                  self._steamer(job, world_consts.PASS_COUNTER), side)
        elif task in ("wipe_table", "desktop_organization"):
            pose = np.asarray(env.config.layout.tables[self._table(job)].service_pose(), float)
        elif task == "tea_pouring":
            pose = self._pour_pose(job)
        elif task in CANISTER_TASKS:
            pose = self._canister_pose(task)
        elif task == "fruit_grasping":
            from restaurant.experts.g1_paper import fruit_pose

            pose = fruit_pose(env)
        elif task == "bottle_grasping":
            from restaurant.tasks.library import _bar_bottle

            pose = prop_work_pose(env, world_consts.TEA_BAR, _bar_bottle(env.view, {}), self._bottle_side())
        elif task == "restock_cups":
            from restaurant.experts.g1_service import restock_work_pose
            from restaurant.world import restock_side

            if self._holds_for(job):
                return None, None  # the cup is in its hand: its task drives on from where it stands
            cup = self._restock_cup()
            pose = restock_work_pose(env, cup, restock_side(env, cup))
        elif task == "guide_party":  # it waits for the party just inside the entrance
            from restaurant.experts.courier import entrance_pose

            pose = entrance_pose(env.config.layout)
        else:
            return None, None
        # Come, but keep off the station until told to go (off a station arm's work); at a table there is no arm's
        # work to keep off, and 0.4 m short of its service end is in the guests' way (table 0's and 2's, by table
        # 1's and 3's lanes): it waits at the work pose.
        if not (job.go or final) and not TABLE_RE.match(station) and station != world_consts.ENTRANCE:
            fwd = np.array([math.cos(pose[2]), math.sin(pose[2])])
            pose = np.r_[pose[:2] - STAGING_M * fwd, pose[2]]
            self._staged = True
        return pose, job.partner or None

    def _start_travel(self, job: Command, final: bool = False) -> None:
        try:
            goal, partner = self._goal(job, final)
        except _NotReady:
            return  # e.g. the order's steamer is not cooked yet: ask again next tick
        if goal is None:
            self.mode = "wait"
            return
        self._end_drive()
        try:
            self.drive = self._drive_to(job, goal, partner)
        except PlanningError:
            if not self._staged:
                raise
            self._staged = False  # no way to the staging pose (furniture behind it): straight to the work pose
            goal, partner = self._goal(job, final=True)
            self.drive = self._drive_to(job, goal, partner)
        self._drive_for = "job"

    def _drive_to(self, job: Command, goal, partner: str | None):
        """A courier's drive up to the G1 it meets ends with the straight approach (the G1 left out of its
        rules); every other drive keeps the floor's rules toward every robot."""
        from restaurant.traffic import Drive

        if self.type == "courier" and partner:
            return Drive(self.world.env, self.id, goal, traffic=self.world.traffic, partner=partner)
        return Drive(self.world.env, self.id, goal, traffic=self.world.traffic)

    def _maybe_park(self) -> None:
        """Idle and away from its park: it drives there; a G1 once the courier of its last meeting has left its
        side (the courier sets off first, round the G1)."""
        from restaurant.traffic import RADIUS, SAFETY_M, Drive, robot_pose

        if not self.mobile or self.drive is not None:
            return
        park = self.world.parks[self.id]
        x, y = self.xy
        if math.hypot(x - park[0], y - park[1]) <= PARK_M:
            return
        env = self.world.env
        if self._met is not None and self.type == "courier":  # it leaves first (it carries the load)
            self.drive = Drive(env, self.id, park, traffic=self.world.traffic, partner=self._met, partner_mode="leave")
            self._drive_for, self._met = "park", None
            return
        if self._met is not None:
            other = robot_pose(env, self._met)[:2]
            reach = RADIUS[self.type] + RADIUS[dict(env.config.robots)[self._met]] + SAFETY_M
            if math.hypot(other[0] - x, other[1] - y) < reach:
                return  # still beside it
            self._met = None
        self.drive = Drive(env, self.id, park, traffic=self.world.traffic)
        self._drive_for = "park"

    def _try_start(self, job: Command, t: float) -> None:
        from restaurant.episode import EpisodeStepper

        env = self.world.env
        seed = episode_seed(self.trial_seed, job.attempt or "")
        meeting = job.task == "hand_to_courier"
        if meeting and not job.partner:
            self._wait_for(t, "the courier it meets is not named yet")
            return
        try:
            params, bodies = self._episode_params(job)
        except _NotReady as why:
            self._wait_for(t, str(why))
            return
        if self.driver.uses_policy:
            self.driver.seed_episode(seed)
        ep = EpisodeStepper(env, job.task, seed, self.driver.expert_cls(job.task), params=params, robot_id=self.id,
                            stop_on_failure=False, world=True, bodies=bodies or None, traffic=self.world.traffic,
                            leaving=self._met)
        if ep.precondition and any(w in ep.precondition for w in PASSING):
            self._wait_for(t, ep.precondition)  # another robot's doing: the courier is on its way, the hot spot busy
            return
        self._waiting_since = None
        self.episode = ep
        if job.task == "guide_party" and not ep.finished:  # the party sets off behind it
            self.world.diners.guide(self._party(job), t)
        self._n_routes = 0
        self.mode, self._t_work = "work", t
        self._progress = self._claim_p = 0.0
        self._failure = ""
        if self.recorder is not None:
            task_id, _, n = (job.attempt or "").partition("#")
            self.recorder.log_task_state(t, task_id, f"attempt {n} working (episode seed {seed})", self.id)
        if ep.finished:  # a precondition that does not hold: the attempt fails with it
            self._finish_episode(ep, t)

    def _wait_for(self, t: float, why: str) -> None:
        if self._waiting_since is None:
            self._waiting_since = t
        self._why_waiting = why
        if t - self._waiting_since >= MEET_PATIENCE_S:
            self._fail_now(self.job, t, f"precondition: {why} (waited {MEET_PATIENCE_S:g} s)")

    def _drawn_side(self, job: Command) -> str:
        """The hand (or wipe_table's half) an attempt works with where its task draws one (tea_pouring, fruit_grasping,
        wipe_table): from the attempt's episode seed."""
        return ("left", "right")[episode_seed(self.trial_seed, job.attempt or "") % 2]

    def _tea_cup(self) -> str:
        from restaurant.world import tea_cup

        cup = tea_cup(self.world.env)
        if cup is None:
            raise TrialError("tea_pouring: the scene has no cup for the tea")
        return cup

    def _pour_pose(self, job: Command) -> np.ndarray:
        """Where this G1 pours for ``job``: the work pose the tea bar's pot sets for the attempt's hand."""
        from restaurant.experts.g1_paper import pour_pose, yaw_of
        from restaurant.tasks.base import prop_pose
        from restaurant.tasks.library import _teapot

        env = self.world.env
        pos, quat = prop_pose(env.data, env.view, _teapot(env.view, {}))
        return pour_pose(pos[:2], yaw_of(quat), self._drawn_side(job))

    def _bottle_side(self) -> str:
        """The hand this G1 lifts the bar's bottle with: ``restaurant.world.bottle_side`` where the bar stands now (the
        left where neither hand has a clear way: the attempt then plans with it, as the opening could not help it)."""
        from restaurant.world import bottle_side

        return bottle_side(self.world.env) or "left"

    def _canister_pose(self, task: str) -> np.ndarray:
        """Where this G1 brings ``task``'s canister to the tea bar's pot from: the work pose the pot sets for its hand."""
        from restaurant.experts.g1_paper import canister_pose, yaw_of
        from restaurant.tasks.base import prop_pose
        from restaurant.tasks.library import _teapot
        from restaurant.tasks.registry import load as load_task

        env = self.world.env
        pos, quat = prop_pose(env.data, env.view, _teapot(env.view, {}))
        return canister_pose(pos[:2], yaw_of(quat), load_task(task).arm_mode)

    def _restock_cup(self) -> str:
        """The bar cup restock_cups takes: the one the opening set out for it (``restaurant.world.restock_cup``)."""
        from restaurant.world import restock_cup

        cup = restock_cup(self.world.env)
        if cup is None:
            raise TrialError("restock_cups: the scene puts no restock cup on the tea bar")
        return cup

    def _table(self, job: Command) -> int:
        """The index of the table ``job`` works at (its station)."""
        m = TABLE_RE.match(self.world.station(job.xy))
        if m is None:
            raise TrialError(f"{job.task}: its station {self.world.station(job.xy)!r} is not a table")
        return int(m.group(1))

    def _episode_params(self, job: Command) -> tuple[dict[str, Any], dict[str, str]]:
        """The task's parameters and bound bodies, from the Command and the tickets."""
        from worlds import constants as world_consts

        task, env = job.task, self.world.env
        station, dest = self.world.station(job.xy), self.world.station(job.dest)
        table = next((int(m.group(1)) for m in (TABLE_RE.match(station), TABLE_RE.match(dest)) if m), None)
        if self.type == "arm":
            from restaurant.world import BAR_CUP

            bodies = {"steamer": self._steamer(job, world_consts.KITCHEN_0)} if task == "cook_dumplings" else {}
            extra = {"item": BAR_CUP} if task == "dispense_drink" else {}  # the cup the opening set out
            return {"arm": self.id, **extra}, bodies
        if task == "hand_to_courier":
            return {"side": HAND_SIDE, "courier": job.partner, "level": TRAY_LEVEL}, {"steamer": self._steamer(job)}
        if task == "deliver_dishes":
            return {"courier": self.id, "level": TRAY_LEVEL, "table": table}, {"steamer": self._steamer(job)}
        if task == "return_dishes":
            return {"courier": self.id, "level": TRAY_LEVEL, "table": table}, {"dish": self._steamer(job)}
        if task == "dock_to_charge":
            m = DOCK_RE.match(dest)
            if m is None:
                raise TrialError(f"{task}: its destination {dest!r} is not a dock")
            return {"courier": self.id, "dock": int(m.group(1))}, {}
        if task.startswith("steamer_delivery_"):
            return {"table": table}, {"steamer": self._steamer(job)}
        if task == "wipe_table":  # which half of the strip: drawn from the attempt's episode seed
            return {"table": self._table(job), "side": self._drawn_side(job)}, {}
        if task == "desktop_organization":  # what the guests left on the party's table, into the bin
            return {"table": self._table(job)}, {}
        if task == "restock_cups":
            from restaurant.world import restock_side

            cup = self._restock_cup()
            return {"side": self._holding[1] if self._holds_for(job) else restock_side(env, cup)}, {"cup": cup}
        if task == "tea_pouring":
            return {"side": self._drawn_side(job)}, {"cup": self._tea_cup()}
        if task in CANISTER_TASKS:  # the canister is the task's own (its tea), the pot the bar's
            return {}, {}
        if task == "bottle_grasping":
            from restaurant.tasks.library import _bar_bottle

            return ({"side": self._bottle_side(), "source": world_consts.TEA_BAR},
                    {"bottle": _bar_bottle(env.view, {})})
        if task == "fruit_grasping":  # the hand drawn from the attempt's episode seed; the fruit on its side
            from restaurant.world import fruit_props

            got = fruit_props(env)
            if got is None or len(got[1]) < 2:
                raise TrialError("fruit_grasping: the scene puts no plate and two fruits on kitchen 1")
            side = self._drawn_side(job)
            return {"side": side}, {"plate": got[0], "fruit": got[1][0 if side == "left" else 1]}
        if task == "guide_party":  # it leads the party's first guest, to chair 0 (restaurant.diners)
            diners = self.world.diners
            guests = diners.of_party.get(self._party(job), []) if diners is not None else []
            if table is None or not guests:
                raise TrialError(f"{task}: party {self._party(job)} has no guests at a table to guide")
            return {"courier": self.id, "table": table, "guest": guests[0], "seat": 0}, {}
        raise TrialError(f"{task} does not run in a world trial")

    # control steps -------------------------------------------------------------------------------
    def guarded(self, fn, *args):
        """``fn(*args)``; an error in robot code makes the robot fatal (the trial ends with its reason)."""
        try:
            return fn(*args)
        except Exception as err:  # noqa: BLE001 - a fault in robot code ends the trial with its reason
            job = self.job
            self.fatal = f"error: {type(err).__name__}: {' '.join(str(err).split())} ({self.id}, {job.task if job else 'idle'})"
            self.fatal_task = job.task if job else ""
            return None

    def act(self) -> np.ndarray | None:
        """This control step's action, or None (the robot holds)."""
        if self.fatal:
            return None
        if self._stow:
            return self._stow.pop(0)
        if self.drive is not None:
            return self.drive.act()
        if self.mode == "work" and self.episode is not None:
            return self.episode.act()
        return None

    def observe(self, t: float) -> None:
        """Books the control step just taken at sim time ``t``."""
        if self.fatal:
            return
        d = self.drive
        if d is not None:
            if d.done or d.failure:
                why, purpose = d.failure, self._drive_for
                self._end_drive()
                if purpose == "job" and self.job is not None:
                    if why:
                        self._fail_now(self.job, t, f"drive: {why}")
                    else:
                        self.mode = "wait"
            return
        ep = self.episode
        if self.mode != "work" or ep is None:
            return
        ep.observe()
        if self.type == "g1":
            self._feel_grasps()
        if self.recorder is not None:
            self._log_policy(t, ep)
        if ep.fatal:
            self.fatal = f"{ep.reason} ({self.id}, {ep.task_name})"
            self.fatal_task = ep.task_name
            return
        self._progress = self.driver.progress(ep)
        if ep.finished:
            self._finish_episode(ep, t)

    def _log_policy(self, t: float, ep) -> None:
        """A policy's new chunks: its route decisions, progress and the three views it saw (as a staged trial)."""
        routes = getattr(ep.expert, "routes", None)
        if not routes or len(routes) == self._n_routes:
            return
        with self.timers.part("recording"):
            for route, source, progress in routes[self._n_routes:]:
                name = {(1, 0): "left", (0, 1): "right", (1, 1): "dual"}.get(tuple(route), "none")
                self.recorder.log_route(t, self.id, name, source, progress)
            self._n_routes = len(routes)
            self.recorder.log_images(t, self.id, ep.env.render_views(self.id))

    def _feel_grasps(self) -> None:
        """What a G1's hands hold, by its own feel and joints (never the scene's ground truth): from the step a
        jaw is commanded closed and held open by something (``jaw_holds`` at ``PUT_BACK_CLOSED``), that arm's joints, waist and base
        there, and the arm's joints where the hand has first risen ``PUT_BACK_UP_M`` above that point; forgotten
        when the jaw holds nothing."""
        from agents.g1 import model as g1_model
        from restaurant.experts.g1_common import jaw_holds

        env = self.world.env
        robot, d = env.robots[self.id], env.data
        for side, g in robot.grippers.items():
            if not jaw_holds(robot, d, side, PUT_BACK_CLOSED):
                self._grasps.pop(side, None)
                continue
            z = float(d.site_xpos[g.tcp_site_id][2])
            grasp = self._grasps.get(side)
            if grasp is None:
                self._grasps[side] = {"q": robot.arm_qpos(d, side).copy(), "z": z, "base": robot.base_pose(d).copy(),
                                      "lift": float(robot.hold_action(d)[g1_model.ACTION_LIFT]), "up": None}
            elif grasp["up"] is None and z >= grasp["z"] + PUT_BACK_UP_M:
                grasp["up"] = robot.arm_qpos(d, side).copy()

    def _put_back_sides(self) -> list[str]:
        """The hands whose load this G1 can put back where it took it: the jaw still holds it, the hand rose off the
        grasp, and base and waist stand where they stood then (``PUT_BACK_BASE``)."""
        from agents.g1 import model as g1_model
        from restaurant.experts.g1_common import jaw_holds

        env = self.world.env
        robot, d = env.robots[self.id], env.data
        base, lift = robot.base_pose(d), float(robot.hold_action(d)[g1_model.ACTION_LIFT])
        out = []
        for side, grasp in sorted(self._grasps.items()):
            b = grasp["base"]
            yaw_err = abs((base[2] - b[2] + math.pi) % (2 * math.pi) - math.pi)
            if (grasp["up"] is not None and jaw_holds(robot, d, side, PUT_BACK_CLOSED) and math.dist(base[:2], b[:2]) <= PUT_BACK_BASE[0]
                    and yaw_err <= PUT_BACK_BASE[1] and abs(lift - grasp["lift"]) <= PUT_BACK_BASE[0]):
                out.append(side)
        return out

    def _begin_stow(self) -> None:
        """A G1's arms to ARM_HOME, grippers open, waist down, over STOW_S (minimum jerk); the base holds. A load
        still in a hand that took it from where the G1 stands (a task that ends holding it: green_tea) is put back
        first, by the joints it took it with (``_feel_grasps``): up above the grasp, down to it, open, up again."""
        from agents.g1 import constants as g1_consts
        from agents.g1 import model as g1_model
        from agents.motion import min_jerk

        if self.type != "g1":
            return
        env = self.world.env
        robot = env.robots[self.id]
        a0 = robot.hold_action(env.data)
        a0[g1_model.ACTION_BASE] = robot.base_pose(env.data)
        self._stow = []

        def to(a1: np.ndarray, seconds: float) -> np.ndarray:
            nonlocal a0
            n = max(1, int(round(seconds / env.config.control_dt)))
            self._stow += [(a0 + (a1 - a0) * float(min_jerk((i + 1) / n))).astype(np.float32) for i in range(n)]
            a0 = a1
            return a1.copy()

        for side in self._put_back_sides():
            grasp, arm, grip = self._grasps[side], g1_model.ACTION_ARM[side], g1_model.ACTION_GRIPPER[side]
            up_s, down_s, open_s, rise_s = PUT_BACK_S
            a = a0.copy()
            a[arm] = grasp["up"]
            a = to(a, up_s)
            a[arm] = grasp["q"]
            a = to(a, down_s)
            a[grip] = 1.0
            a = to(a, open_s)
            a[arm] = grasp["up"]
            to(a, rise_s)
            log.debug("%s: puts back what its %s hand holds", self.id, side)
        self._grasps.clear()
        a1 = a0.copy()
        a1[g1_model.ACTION_LIFT] = 0.0
        for side in g1_consts.SIDES:
            a1[g1_model.ACTION_ARM[side]] = g1_consts.ARM_HOME
            a1[g1_model.ACTION_GRIPPER[side]] = 1.0
        to(a1, STOW_S)

    def _finish_episode(self, ep, t: float) -> None:
        self.world.traffic.pop(self.id, None)  # its drive leg, if one was under way, is over
        precondition = ep.reason.startswith("precondition: ")
        known = None if precondition else known_failure(ep, self._progress)
        if precondition:  # nothing moved: a load in its hand still is
            held = self._holding[1] if self.job is not None and self._holds_for(self.job) else None
        else:  # a failed attempt whose expert still feels the load in its hand: the retry is its own
            held = ep.expert.held_side() if known is not None and self.job is not None else None
        self._holding = (_task_id(self.job.attempt), held) if held else None
        if known is not None:
            log.debug("%s: %s failed (%s)%s", self.id, ep.task_name, known, f", the load in its {held} hand" if held else "")
        if self._holding is None:
            self._begin_stow()  # (with the load in hand it keeps its arms as they are for the retry)
        self._record(ep, t)
        self.episode = ep  # kept until the next job: the claim repeats until acknowledged
        if precondition:
            self._failure, self.mode = ep.reason, "failed"
            return
        if self.type == "courier":
            from restaurant.world import take_in_returned

            take_in_returned(self.world.env, self.id, TRAY_LEVEL)  # at the dish return, its dishes are taken in
        if known is None:
            self._claim_p = self.driver.claim(ep)
            self.mode = "done"
        else:
            self._failure, self.mode = known, "failed"

    def _holds_for(self, job: Command) -> bool:
        """Whether its hand holds ``job``'s load, left there by its failed last attempt at the task."""
        return self._holding is not None and self._holding[0] == _task_id(job.attempt)

    def _fail_now(self, job: Command | None, t: float, reason: str) -> None:
        """The attempt fails before its episode began (a drive that could not arrive, a precondition)."""
        if job is None:
            return
        self.records.append(AttemptRecord(job.attempt or "", job.task, self.id,
                                          episode_seed(self.trial_seed, job.attempt or ""), False, reason, t, t))
        self._waiting_since = None
        self.episode = None
        self._failure, self.mode = reason, "failed"

    def _record(self, ep, t_end: float, revoked: bool = False) -> None:
        if ep.finished:
            ok, reason = ep.success, ep.reason
        else:
            ok, reason = False, ep.failed_predicate or "revoked before done"
        if revoked and not ep.finished:
            reason = f"{reason} (revoked)"
        bodies = tuple(sorted((ep.params.get("bodies") or {}).items()))
        self.records.append(AttemptRecord(self.job.attempt or "" if self.job else "", ep.task_name, self.id, ep.seed,
                                          ok, reason, self._t_work, t_end, bodies))

    def publish(self, k: int) -> None:
        job = self.job
        with self.timers.part("scheduler+bus"):
            if job is not None:
                if self.mode == "done":
                    self.link.publish_claim(k, job.attempt or "", self._claim_p)
                elif self.mode == "failed":
                    self.link.publish_failure(k, job.attempt or "", self._failure, holds=self._holds_for(job))
                elif self.mode == "work":
                    self.link.publish_progress(k, job.attempt or "", self._progress)
                    if self.recorder is not None:
                        self.recorder.log_progress(k * self.scenario.tick_s, self.id, self._progress)
            self.link.publish_state(k, self.mode, None if job is None else job.attempt, self.xy)

    def close(self) -> None:
        self.link.close()


def _task_id(attempt: str | None) -> str:
    """The task an attempt id (``<task id>#<n>``) is of."""
    return (attempt or "").partition("#")[0]


class _NotReady(Exception):
    """What the robot needs is not there yet (the order's steamer is still cooking): it waits."""


class Fleet:
    """Every robot of a world trial as one steppable of the lockstep loop: one world step per control step."""

    def __init__(self, world: World, robots: list[WorldRobot], steps_per_tick: int, timers: Timers,
                 recorder=None) -> None:
        from restaurant.traffic import RobotContacts, Separation, mobile_robots

        self.world, self.robots, self.steps, self.timers, self.recorder = world, robots, steps_per_tick, timers, recorder
        self.separation = Separation(world.env)
        self.contacts = RobotContacts(world.env)  # robot-robot, and robot-guest
        self._order = mobile_robots(world.env)
        self._met_pairs: set[tuple[str, str]] = set()  # meeting, or still beside each other after it
        self.capture: list | None = None  # benchmarks: every control step's actuator targets and mocap poses
        self.fatal: str | None = None

    def step(self, k: int, t: float) -> None:
        env = self.world.env
        for r in self.robots:
            r.poll(k, t)
        with self.timers.part("robots"):
            for r in self.robots:
                r.begin_tick(t)
        dt = env.config.control_dt
        for i in range(self.steps):
            ts = t + (i + 1) * dt
            if self.world.diners is not None:
                with self.timers.part("robots"):
                    self.world.diners.step(dt)
                if self.world.diners.fatal:
                    self.fatal = f"{self.world.diners.fatal} (the shared world, tick {k})"
                    break
            actions = {}
            with self.timers.part("robots"):
                for r in self.robots:
                    a = r.guarded(r.act)
                    actions[r.id] = a if a is not None else env.robots[r.id].hold_action(env.data)
            with self.timers.part("physics"):
                env.advance(actions)
            if self.capture is not None:
                self.capture.append((env.data.ctrl.copy(), env.data.mocap_pos.copy(), env.data.mocap_quat.copy()))
            if env.failure:
                self.fatal = f"{env.failure} (the shared world, tick {k})"
                break
            with self.timers.part("robots"):
                for r in self.robots:
                    r.guarded(r.observe, ts)
            self.separation.update(ts, self._meeting())
            self.contacts.update(ts)
            if self.recorder is not None:
                with self.timers.part("recording"):
                    self.recorder.log_scene(ts, env.model, env.data, prefix="world/restaurant", tea=env.tea)
        for r in self.robots:
            r.publish(k)
        if log.isEnabledFor(logging.DEBUG) and k % 2 == 0:  # where every mobile robot is and what it does, 1 Hz
            from restaurant.traffic import robot_pose

            log.debug("%6.1f %s", t, " | ".join(
                f"{r.id} {r.mode[:4]} {(r.job.attempt or '') if r.job else '-':12s} "
                f"{'D' + r._drive_for[0] if r.drive else '  '} "
                f"{' '.join(f'{v:5.2f}' for v in robot_pose(env, r.id))}" for r in self.robots if r.mobile))

    def _meeting(self) -> frozenset[tuple[str, str]]:
        """The pairs meeting (a G1 and the courier named in its Command), from the moment they are named until
        they are apart again by more than the safety gap once the meeting is over: not held to the gap."""
        from restaurant.traffic import RADIUS, SAFETY_M, robot_pose

        env = self.world.env
        now = set()
        for r in self.robots:
            p = r.job.partner if r.job is not None else ""
            if p and p in self._order and r.id in self._order:
                now.add(tuple(sorted((r.id, p), key=self._order.index)))
        types = dict(env.config.robots)
        for a, b in list(self._met_pairs - now):
            gap = float(np.linalg.norm(robot_pose(env, a)[:2] - robot_pose(env, b)[:2])) - RADIUS[types[a]] - RADIUS[types[b]]
            if gap > SAFETY_M:
                self._met_pairs.discard((a, b))
        self._met_pairs |= now
        return frozenset(self._met_pairs)


def _world_env(scenario: Scenario, timers: Timers):
    """This process's one-world restaurant for ``scenario`` (built once, opened again for every trial)."""
    from dataclasses import replace

    from restaurant.env import RestaurantEnv
    from restaurant.trial import _ENVS

    learned = any(r.type == "g1" and r.policy != EXPERT for r in scenario.robots)
    cfg = replace(scenario.env_config(), cameras=learned)  # a policy's G1 sees through its three cameras
    key = ("world", cfg.robots, cfg.control_dt, cfg.n_guests, cfg.layout, cfg.cameras)
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = RestaurantEnv(cfg, render_mode=None)
    env.profile = timers.part
    return env


def run_world_trial(scenario: Scenario, index: int, *, rrd: str | None = None, timers: Timers | None = None,
                    records: list[AttemptRecord] | None = None, capture: dict | None = None) -> TrialResult:
    """Runs trial ``index`` of a ``world: true`` scenario in one world and scores it (see the module docstring).

    ``records``: if given, every attempt's ground truth (with the bodies it was bound to) is appended to it,
    in the order the attempts ended (the report keeps one record per task). ``capture`` (benchmarks, tests): if
    given, gets the world's state at opening (``"opening"``: ``mj_getState``, full physics) and every control
    step's ``(ctrl, mocap_pos, mocap_quat)`` (``"controls"``): bare ``mj_step`` can replay the trial; and the
    world itself (``"env"``: as the trial left it, until this process's next trial opens it again)."""
    import dataclasses

    import mujoco

    from restaurant.diners import Diners
    from restaurant.experts.courier import park_guests
    from restaurant.trial import Crew, serve
    from restaurant.world import dishes_of, open_restaurant, park_spots

    timers = timers or Timers()
    svc = scenario.service
    stations = {(float(x), float(y)): name for name, (x, y) in sorted(svc.stations.items(), reverse=True)}
    guided = frozenset(o.name for o in svc.menu if any(n.task == "guide_party" for n in o.nodes))
    tasks = {n.task for o in svc.menu for n in o.nodes}
    tea = bool(tasks & {"tea_pouring", *CANISTER_TASKS})  # the opening sets the pour out
    canisters = bool(tasks & set(CANISTER_TASKS))  # ... and the canisters where a G1 at the pot takes them
    fruit = "fruit_grasping" in tasks  # ... and kitchen 1's plate and fruits where a G1 plates them
    bottle = "bottle_grasping" in tasks  # ... and the bar's bottle where a G1 can lift it
    clear = "desktop_organization" in tasks  # ... and the first party's table set with what its guests leave

    def build(links, seed: int, run: str, recorder) -> Crew:
        with timers.part("setup"):
            env = _world_env(scenario, timers)
            open_restaurant(env, seed, tea=tea, canisters=canisters, fruit=fruit, bottle=bottle, clear=clear)
            park_guests(env)  # the guests wait outside until their party is seated
            mujoco.mj_forward(env.model, env.data)
        tickets, traffic = Tickets(), {}
        diners = Diners(env, traffic, tickets, dishes_of(env), guided=guided)
        world = World(env, stations, tickets, traffic, park_spots(env), diners)
        if recorder is not None:
            recorder.log_scene(0.0, env.model, env.data, prefix="world/restaurant", tea=env.tea)
        robots = [WorldRobot(e, links[e.id], world, scenario=scenario, trial_seed=seed, timers=timers,
                             driver=driver_for(scenario, e, timers, run), recorder=recorder)
                  for e in scenario.robots]
        fleet = Fleet(world, robots, int(round(scenario.tick_s / scenario.control_dt)), timers, recorder)
        if capture is not None:
            spec = mujoco.mjtState.mjSTATE_INTEGRATION
            state = np.empty(mujoco.mj_stateSize(env.model, spec))
            mujoco.mj_getState(env.model, env.data, state, spec)
            capture["opening"], capture["controls"], capture["env"] = state, [], env
            fleet.capture = capture["controls"]

        def finish(result: TrialResult) -> TrialResult:
            if records is not None:
                records.extend(sorted((a for r in robots for a in r.records), key=lambda a: (a.t_end, a.attempt)))
            gap = fleet.separation.min_gap
            log.debug("trial %d: smallest gap %.3f m (%s at %.2f s), robot contacts %d (first %s), guest contacts %d "
                      "(first %s), guests short %d", index, gap, fleet.separation.pair, fleet.separation.t,
                      fleet.contacts.count, fleet.contacts.first, fleet.contacts.guest_count, fleet.contacts.guest_first,
                      world.diners.short)
            return dataclasses.replace(result, min_gap_m=round(float(gap), 4) if math.isfinite(gap) else None,
                                       robot_contacts=fleet.contacts.count, guest_contacts=fleet.contacts.guest_count)

        return Crew(robots, [fleet], lambda: fleet.fatal, finish, world.diners.follow)

    return serve(scenario, index, build, rrd=rrd, timers=timers)
