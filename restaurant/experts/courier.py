"""Experts of the courier tasks: plan on the static occupancy grid (other robots as discs), track.

Every episode starts from a randomised courier pose near where the task begins (the entrance,
the pass counter, the tea bar, a table's service end, the dining room) and, for carrying
tasks, with the item already on the chosen tray at a random offset and yaw (the G1 loaded it:
``setup`` writes that initial state once). Guests stay parked outside except the party of
``guide_party``, who walks in behind the courier on a :class:`~worlds.guests.GuestPlan`
(guests are kinematic: they follow their plan, whatever the robots do).

From the first tick on the courier moves only through its ``(v, omega)`` actions:
``GoToSkill`` (A* + pure pursuit) to the goal, and for docking a reverse final approach with
``DockController`` (docks face into the room with the wall behind them, so the courier
backs in).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from agents.courier import constants as courier_consts
from agents.courier.controller import DockController, GridConfig, OccupancyGrid, build_occupancy_grid
from agents.courier.skills import GoToSkill
from agents.g1 import constants as g1_consts
from restaurant.env import RestaurantEnv
from restaurant.experts.base import Expert, ExpertError, SkillQueueExpert, part_rolling_props
from restaurant.tasks import library as task_library
from worlds import constants as world_consts
from worlds import props
from worlds.guests import GuestPlan, route_to_seat

START_CLEARANCE = courier_consts.FOOTPRINT_RADIUS + 0.12  # a sampled start keeps this from furniture [m]
START_ROBOT_GAP = 0.35  # ... and this between footprints of robots [m]
TRAY_JITTER = (0.04, 0.05)  # half range of an item's start offset on the tray (depth, width) [m]
DOCK_STANDOFFS = (0.6, 0.55, 0.5, 0.45, 0.4, 0.35, 0.3, 0.25)  # reverse approach start, in front of the dock [m]
# ... the longest one whose pose keeps the footprint this clear of furniture: 0.6 m in front of
# dock 2 lies 8 cm from a table-2 chair, where the courier pinned itself turning [m].
DOCK_STANDOFF_CLEARANCE = courier_consts.FOOTPRINT_RADIUS + 0.05

_GRIDS: dict[int, OccupancyGrid] = {}


def static_grid(env: RestaurantEnv) -> OccupancyGrid:
    """The env's static occupancy grid (furniture and walls), built once per model."""
    key = id(env.model)
    if key not in _GRIDS:
        _GRIDS[key] = build_occupancy_grid(env.model, env.data, GridConfig())
    return _GRIDS[key]


def other_robots(env: RestaurantEnv, rid: str) -> tuple[np.ndarray, np.ndarray]:
    """Plan-view centres (N, 2) [m] and radii (N,) [m] of the mobile robots other than ``rid``."""
    centres, radii = [], []
    for other, rtype in env.config.robots:
        if other == rid or rtype == "arm":
            continue
        robot = env.robots[other]
        pose = robot.base_pose(env.data) if rtype == "g1" else robot.pose(env.data)
        centres.append(np.asarray(pose[:2], float))
        radii.append(g1_consts.ROBOT_RADIUS if rtype == "g1" else courier_consts.FOOTPRINT_RADIUS)
    return np.array(centres).reshape(-1, 2), np.array(radii)


def park_guests(env: RestaurantEnv, plans: list[GuestPlan] | None = None) -> None:
    """Every guest waits outside (at its park spot); ``plans`` replace the motion of the first guests."""
    env.set_guest_plans([])
    for g, body in enumerate(env.view.guest_bodies):
        env.data.mocap_pos[env.view.guests[g]] = (*env.model.body_pos[body][:2], 0.0)
        env.data.mocap_quat[env.view.guests[g]] = (1.0, 0.0, 0.0, 0.0)
    if plans:
        env.set_guest_plans(plans)


class CourierExpert(SkillQueueExpert):
    """Base of the courier experts: start-pose sampling, planning grid, a queue of skills."""

    def idle_action(self) -> np.ndarray:
        return self.robot.hold_action(self.env.data)  # stand still: zero speed and yaw rate

    start_box: tuple[float, float, float, float] | None = None  # (xmin, ymin, xmax, ymax) [m]

    # --- setup helpers ------------------------------------------------------------------
    def start_region(self) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """(box (xmin, ymin, xmax, ymax) [m], yaw range (lo, hi) [rad]) of the start pose."""
        raise NotImplementedError

    def _grid(self) -> OccupancyGrid:
        centres, radii = other_robots(self.env, self.robot_id)
        return static_grid(self.env).with_circles(centres, radii) if len(radii) else static_grid(self.env)

    def _sample_start(self) -> None:
        part_rolling_props(self.env)
        box, (ylo, yhi) = self.start_region()
        grid = static_grid(self.env)
        centres, radii = other_robots(self.env, self.robot_id)
        for _ in range(2000):
            x, y = self.rng.uniform(box[0], box[2]), self.rng.uniform(box[1], box[3])
            if grid.clearance_at((x, y)) < START_CLEARANCE:
                continue
            if len(radii) and np.any(np.hypot(centres[:, 0] - x, centres[:, 1] - y)
                                     < radii + courier_consts.FOOTPRINT_RADIUS + START_ROBOT_GAP):
                continue
            self.robot.set_pose(self.env.data, x, y, float(self.rng.uniform(ylo, yhi)))
            mujoco.mj_forward(self.env.model, self.env.data)
            return
        raise ExpertError(f"{self.task.name}: no free courier start pose in {box}")

    def _load_tray(self, name: str) -> None:
        """Puts prop ``name`` (and its lid) on the chosen tray at a random offset and yaw."""
        level = self.params["level"]
        x, y, yaw = self.robot.pose(self.env.data)
        du = self.rng.uniform(-TRAY_JITTER[0], TRAY_JITTER[0]) + courier_consts.TRAY_CENTRE_X
        dv = self.rng.uniform(-TRAY_JITTER[1], TRAY_JITTER[1])
        if name.startswith(world_consts.PLATE):  # a plate fills the tray: centre it
            du, dv = courier_consts.TRAY_CENTRE_X - 0.01, 0.0
        px = x + du * math.cos(yaw) - dv * math.sin(yaw)
        py = y + du * math.sin(yaw) + dv * math.cos(yaw)
        z = courier_consts.TRAY_HEIGHTS[level] + 0.0005
        a = float(self.rng.uniform(-math.pi, math.pi))
        quat = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        d, view = self.env.data, self.env.view
        h = view.props[name]
        d.qpos[h.qpos:h.qpos + 7] = [px, py, z, *quat]
        d.qvel[h.dof:h.dof + 6] = 0.0
        lid = f"{name}/{world_consts.STEAMER_LID_SUFFIX}"
        if lid in view.props:
            hl = view.props[lid]
            d.qpos[hl.qpos:hl.qpos + 7] = [px, py, z + props.STEAMER_SPEC.height + 0.0005, *quat]
            d.qvel[hl.dof:hl.dof + 6] = 0.0
        mujoco.mj_forward(self.env.model, d)

    def go_to(self, pose):
        """A drive to ``pose``: alone in a staged episode (round the other robots as they stand), among the
        others in a shared world (``traffic``: a :class:`restaurant.traffic.TrafficGoTo`)."""
        if self.traffic is not None:
            from restaurant.traffic import TrafficGoTo

            return TrafficGoTo(self.env, self.robot_id, pose, self.traffic, leaving=self.leaving)
        return GoToSkill(np.asarray(pose, float), self._grid(), self.dt)

    def off_tray(self, name: str) -> str | None:
        """World: why prop ``name`` is not riding the chosen tray (``params['level']``), or None."""
        level = self.params["level"]
        if not task_library.on_courier_tray(self.env.model, self.env.data, self.env.view, name, self.robot_id, level):
            return f"{name} is not on {self.robot_id}'s tray {level}"
        return None



class DeliveryExpert(CourierExpert):
    """deliver_dishes / deliver_drinks: item on the tray at the source station, drive to the table."""

    source = world_consts.PASS_COUNTER

    def start_region(self):
        x, y, yaw = self.env.view.approach_pose(self.source)
        # Beside the G1 that stands at the source station and loaded the tray.
        return (x - 0.7, y - 1.3, x + 0.7, y + 1.3), (-math.pi, math.pi)

    def setup(self) -> None:
        park_guests(self.env)
        self._sample_start()
        self._load_tray(self.task.target(self.env.view, self.params))
        self._skills = [self.go_to(self.env.view.approach_pose(world_consts.table_body(self.params["table"])))]

    def bind(self) -> str | None:
        why = self.off_tray(self.task.target(self.env.view, self.params))
        if why:
            return why
        self._skills = [self.go_to(self.env.view.approach_pose(world_consts.table_body(self.params["table"])))]
        return None


class DeliverDishes(DeliveryExpert):
    source = world_consts.PASS_COUNTER


class DeliverDrinks(DeliveryExpert):
    source = world_consts.TEA_BAR

    def start_region(self):
        x, y, _ = self.env.view.approach_pose(world_consts.TEA_BAR)
        return (x - 1.4, y - 0.9, x + 1.4, y + 0.2), (-math.pi, math.pi)


class ReturnDishes(CourierExpert):
    """return_dishes: the table's plate on the tray at the table, drive to the dish return."""

    def start_region(self):
        x, y, yaw = self.env.view.approach_pose(world_consts.table_body(self.params["table"]))
        return (x - 0.1, y - 0.12, x + 0.1, y + 0.12), (yaw - 0.3, yaw + 0.3)

    def setup(self) -> None:
        park_guests(self.env)
        self._sample_start()
        self._load_tray(self.task.target(self.env.view, self.params))
        self._skills = [self.go_to(self.env.view.approach_pose(world_consts.DISH_RETURN))]

    def bind(self) -> str | None:
        why = self.off_tray(self.task.target(self.env.view, self.params))
        if why:
            return why
        self._skills = [self.go_to(self.env.view.approach_pose(world_consts.DISH_RETURN))]
        return None


class DockToCharge(CourierExpert):
    """dock_to_charge: from anywhere in the dining room to the dock, backing in for the last 0.25-0.6 m."""

    def start_region(self):
        return self.env.config.layout.dining_area, (-math.pi, math.pi)

    def setup(self) -> None:
        park_guests(self.env)
        dock = self.params["dock"]
        dpose = self.env.view.dock_pose(dock)
        # Another courier charging on the target dock moves to a free one (the initial state).
        taken = {int(np.argmin([math.dist(self.env.robots[r].pose(self.env.data)[:2], d[:2])
                                for d in self.env.config.layout.docks]))
                 for r, t in self.env.config.robots if t == "courier" and r != self.robot_id}
        for r, t in self.env.config.robots:
            if t != "courier" or r == self.robot_id:
                continue
            x, y, _ = self.env.robots[r].pose(self.env.data)
            if math.hypot(x - dpose[0], y - dpose[1]) < 0.3:
                free = [i for i in range(len(self.env.config.layout.docks)) if i != dock and i not in taken]
                self.env.robots[r].set_pose(self.env.data, *self.env.view.dock_pose(free[0]))
                taken.add(free[0])
        mujoco.mj_forward(self.env.model, self.env.data)
        self._sample_start()
        self._plan(dpose)

    def bind(self) -> str | None:
        dock = self.params["dock"]
        dpose = self.env.view.dock_pose(dock)
        for r, t in self.env.config.robots:
            if t == "courier" and r != self.robot_id and math.dist(self.env.robots[r].pose(self.env.data)[:2],
                                                                    dpose[:2]) < 0.3:
                return f"dock {dock} is taken by {r}"
        self._plan(dpose)
        return None

    def _plan(self, dpose) -> None:
        c, s = math.cos(dpose[2]), math.sin(dpose[2])
        grid = static_grid(self.env)
        standoff = next((r for r in DOCK_STANDOFFS
                         if grid.clearance_at((dpose[0] + r * c, dpose[1] + r * s)) >= DOCK_STANDOFF_CLEARANCE),
                        DOCK_STANDOFFS[-1])
        pre = np.array([dpose[0] + standoff * c, dpose[1] + standoff * s, dpose[2]])
        self._skills = [self.go_to(pre), DockController(dpose, self.dt)]


def entrance_pose(layout) -> np.ndarray:
    """Where a courier waits for the party it guides: just inside the entrance (in the west wall), facing
    into the room (x, y, yaw); the staged episodes' start region is centred on it."""
    ex, ey = layout.entrance_point
    return np.array([ex + 0.6, ey, 0.0])


AT_ENTRANCE_M = 0.5  # world: a courier this close to the entrance pose may guide a party from it [m]
WORLD_SEATED_M = 0.05  # world: the guest is seated once it stands this close to its chair's seat site [m]


class GuideParty(CourierExpert):
    """guide_party: lead from the entrance to the table's service end; the guest walks in behind.

    Staged, the guest walks on a :class:`GuestPlan` of the episode; in one world (``bind``) the party's guests
    are the world's (``restaurant.diners``: they set off behind the courier when its episode starts), and the
    courier waits at the table until the guest it leads, ``params['guest']``, sits on chair ``params['seat']``.
    """

    GUEST_DELAY = (3.0, 5.0)  # the guest starts walking this long after the courier [s]
    plan: GuestPlan | None = None  # staged: the guest's walk; world: None (the world's guests walk on their own)

    def start_region(self):
        x, y, _ = entrance_pose(self.env.config.layout)
        return (x - 0.3, y - 0.4, x + 0.3, y + 0.4), (-0.5, 0.5)

    def setup(self) -> None:
        lay = self.env.config.layout
        g = self.params["guest"]
        wps, yaw = route_to_seat(lay, self.params["table"], self.params["seat"])
        park = tuple(self.env.model.body_pos[self.env.view.guest_bodies[g], :2])
        t0 = float(self.rng.uniform(*self.GUEST_DELAY))
        self.plan = GuestPlan(t0, t0 + 1e4, wps, yaw, park)
        plans = [GuestPlan(1e5, 2e5, wps, yaw, tuple(self.env.model.body_pos[self.env.view.guest_bodies[k], :2]))
                 for k in range(g)] + [self.plan]
        park_guests(self.env, plans)
        self._sample_start()
        self._skills = [self.go_to(self.env.view.approach_pose(world_consts.table_body(self.params["table"])))]

    def bind(self) -> str | None:
        x, y, _ = self.robot.pose(self.env.data)
        ex, ey, _ = entrance_pose(self.env.config.layout)
        off = math.hypot(x - ex, y - ey)
        if off > AT_ENTRANCE_M:
            return f"{self.robot_id} is not at the entrance ({off:.2f} m from where it waits for a party)"
        self.plan = None
        self._skills = [self.go_to(self.env.view.approach_pose(world_consts.table_body(self.params["table"])))]
        return None

    def _guest_seated(self) -> bool:
        """World: whether the guest it leads sits on its chair (the courier sees it there)."""
        d, v = self.env.data, self.env.view
        g = d.mocap_pos[v.guests[self.params["guest"]]]
        seat = d.site_xpos[v.seats[(self.params["table"], self.params["seat"])]]
        return math.hypot(g[0] - seat[0], g[1] - seat[1]) <= WORLD_SEATED_M

    @property
    def done(self) -> bool:
        # Done once at the table and the guest has sat down (the courier waits for them).
        if self.plan is None:
            return self._finished and self._guest_seated()
        return self._finished and self.env.data.time >= self.plan.t_seated + 0.1

    DRIVE_SHARE = 0.8  # of the progress: the drive to the table; the guest sitting down the rest

    @property
    def progress(self) -> float:
        """The drive's share; the rest once the party it waits for is seated."""
        return 1.0 if self.done else self.DRIVE_SHARE * super().progress


EXPERTS: dict[str, type[Expert]] = {
    "guide_party": GuideParty,
    "deliver_dishes": DeliverDishes,
    "deliver_drinks": DeliverDrinks,
    "return_dishes": ReturnDishes,
    "dock_to_charge": DockToCharge,
}
