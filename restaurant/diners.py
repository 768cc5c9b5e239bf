"""The guests of a one-world trial: they come in when the scheduler seats their party, sit, eat and leave.

A party whose order has a ``guide_party`` task waits outside until its courier sets off from the entrance,
then walks in behind it (:meth:`Diners.guide`).

The scheduler's service model says when (``ServiceScheduler.parties``: seated, meal over, left); the
guests carry it out in the world. When a party is seated its guests walk in from the entrance one after
another (``SEAT_STAGGER_S`` apart) to the chairs of its table (``worlds.guests.route_to_seat``) and sit;
when its last activity (ordering, eating) is over they get up and walk out, and the dish the party ate
from (its steamer, by the kitchen's tickets) is empty: its dumplings are gone. Each guest is a
:class:`worlds.guests.GuestWalker` in the world's ``traffic``: the robots keep their distance from it
(``restaurant.traffic``) and it waits for a robot in its way. A guest kept waiting ``GUEST_PATIENCE_S``
ends the trial with that reason. Guest bodies are the scene's ``n_guests``; a party larger than its
table's chairs or than the bodies free seats as many as there are (``short`` counts the rest).
"""

from __future__ import annotations

import logging
import math

import mujoco
import numpy as np

from restaurant.trial import TABLE_RE
from worlds import constants as world_consts
from worlds.guests import GUEST_GAP, GUEST_RADIUS, GuestPlan, GuestWalker, route_to_seat

SEAT_STAGGER_S = 1.5  # the guests of one party come in this far apart [s]
GUIDE_DELAY_S = 1.0  # a guided party's first guest sets off this long after its courier [s]
GUEST_PATIENCE_S = 60.0  # a guest waiting this long for a robot in its way ends the trial [s]
DUMPLING_MAX_RADIUS = 0.02  # a steamer's dumplings: its ellipsoid geoms (worlds.props.add_steamer) [m]
log = logging.getLogger(__name__)  # DEBUG: who comes in, sits and leaves


def dumpling_geoms(model: mujoco.MjModel, view, steamer: str) -> list[int]:
    """The geoms of the dumplings inside ``steamer`` (what a guest eats)."""
    body = view.props[steamer].body
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
            and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_ELLIPSOID and model.geom_size[g][0] <= DUMPLING_MAX_RADIUS]


BEHIND_CHOICES = (0.45, 0.4, 0.35, 0.3)  # how far behind the chairs a guest's lane may run, first choice first [m]


def _polyline_distance(p: np.ndarray, pts: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(a + u[:, None] * ab - p, axis=1).min())


def seat_route(layout, table: int, seat: int) -> tuple[tuple[tuple[float, float], ...], float]:
    """A guest's way to chair ``seat`` of ``table`` in a one-world trial: ``route_to_seat`` with its last lane
    as far behind the chairs as keeps the guest ``GUEST_GAP`` clear of every dock's courier and every park's
    G1 (a courier docked by the south wall stood in the lane behind table 2's and 3's south chairs)."""
    from agents.courier import constants as courier_consts
    from agents.g1 import constants as g1_consts

    spots = [(np.asarray(d[:2]), courier_consts.FOOTPRINT_RADIUS) for d in layout.docks]
    spots += [(np.asarray(p[:2]), g1_consts.ROBOT_RADIUS) for p in layout.parks]
    for behind in BEHIND_CHOICES:
        route, yaw = route_to_seat(layout, table, seat, behind)
        pts = np.asarray(route)
        if all(_polyline_distance(c, pts) >= r + GUEST_RADIUS + GUEST_GAP for c, r in spots):
            break
    return route, yaw


class Dishes:
    """Which steamers still hold their dumplings: an eaten one's are hidden and no longer collide (their
    mass stays with the basket). The world's model is reused trial after trial: :meth:`refill` first."""

    def __init__(self, env) -> None:
        self.env = env
        m = env.model
        self._geoms = {n: dumpling_geoms(m, env.view, n) for n, h in env.view.props.items()
                       if h.kind == world_consts.STEAMER and "/" not in n}
        every = [g for gs in self._geoms.values() for g in gs]
        self._full = (m.geom_rgba[every].copy(), m.geom_contype[every].copy(), m.geom_conaffinity[every].copy())
        self._every = every
        self.eaten: list[str] = []

    def refill(self) -> None:
        m = self.env.model
        m.geom_rgba[self._every], m.geom_contype[self._every], m.geom_conaffinity[self._every] = self._full
        self.eaten = []

    def eat(self, steamer: str) -> None:
        m, gs = self.env.model, self._geoms[steamer]
        m.geom_rgba[gs, 3] = 0.0
        m.geom_contype[gs] = 0
        m.geom_conaffinity[gs] = 0
        self.eaten.append(steamer)


class Diners:
    """Every guest of one world trial (see the module docstring); ``follow`` each tick, ``step`` each control step."""

    def __init__(self, env, traffic: dict, tickets, dishes: Dishes, guided: frozenset[str] = frozenset()) -> None:
        self.env, self.traffic, self.tickets, self.dishes = env, traffic, tickets, dishes
        self.guided = guided  # menu entries whose parties a courier guides in (guide_party): they wait for it
        self.free = list(range(env.config.n_guests))  # guest bodies waiting outside
        self.walkers: dict[int, GuestWalker] = {}
        self.of_party: dict[int, list[int]] = {}
        self._up: set[int] = set()
        self.short = 0  # guests of a party that found no chair or body
        self.fatal: str | None = None

    def follow(self, parties, t: float) -> None:
        """The scheduler's parties at sim time ``t``: seat the newly seated, get up those whose meal is over."""
        lay = self.env.config.layout
        for p in parties:
            if p.seated_s is not None and p.id not in self.of_party:
                table = int(TABLE_RE.match(p.table).group(1))
                self.of_party[p.id] = []
                for k in range(p.size):
                    if k >= lay.tables[table].seats or not self.free:
                        self.short += 1
                        continue
                    g = self.free.pop(0)
                    park = tuple(float(v) for v in self.env.model.body_pos[self.env.view.guest_bodies[g]][:2])
                    route, yaw = seat_route(lay, table, k)
                    # A guided party waits outside for its courier (``guide``); the others come in at once.
                    start = math.inf if p.order in self.guided else max(p.seated_s + k * SEAT_STAGGER_S, t)
                    plan = GuestPlan(start, math.inf, route, yaw, park)
                    w = GuestWalker(g, plan, clock=t)
                    self.walkers[g] = w
                    self.traffic[w.id] = w
                    self.of_party[p.id].append(g)
                log.debug("%6.1f party %d seated at %s: %s", t, p.id, p.table,
                          ", ".join(self.walkers[g].id for g in self.of_party[p.id]))
            if p.meal_over_s is not None and p.id in self.of_party and p.id not in self._up:
                self._up.add(p.id)
                log.debug("%6.1f party %d gets up", t, p.id)
                for g in self.of_party[p.id]:
                    self.walkers[g].leave()
                steamer = self.tickets.body(p.id, "steamer")
                if steamer is not None and not p.failed and steamer not in self.dishes.eaten:
                    self.dishes.eat(steamer)

    def guide(self, party: int, t: float) -> None:
        """A courier at the entrance sets off to lead ``party`` to its table at sim time ``t``: its guests, waiting
        outside, walk in behind it (``GUIDE_DELAY_S`` later, ``SEAT_STAGGER_S`` apart); guests already on their
        way are left as they are."""
        from dataclasses import replace

        guests = self.of_party.get(party, [])
        for k, g in enumerate(guests):
            w = self.walkers[g]
            if math.isinf(w.plan.t_arrive):
                w.plan = replace(w.plan, t_arrive=max(w.clock, t) + GUIDE_DELAY_S + k * SEAT_STAGGER_S)
        if guests:
            log.debug("%6.1f party %d follows its guide", t, party)

    def step(self, dt: float) -> None:
        """One control step of every guest in the restaurant, before the world steps."""
        from restaurant.traffic import RADIUS, mobile_robots, robot_pose

        env = self.env
        types = dict(env.config.robots)
        robots = [(r, robot_pose(env, r)[:2], RADIUS[types[r]]) for r in mobile_robots(env)]
        walking = [self.walkers[g] for g in sorted(self.walkers)]
        for g in sorted(self.walkers):
            w = self.walkers[g]
            w.step(dt, robots, walking)
            pos, yaw = w.pose()
            m = env.view.guests[g]
            env.data.mocap_pos[m] = pos
            env.data.mocap_quat[m] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            if w.waited_s >= GUEST_PATIENCE_S and self.fatal is None:
                self.fatal = f"{w.id} waited {GUEST_PATIENCE_S:g} s for {w.blocked_by} in its way"
            if w.waited_s == dt:
                log.debug("%s waits for %s at %s", w.id, w.blocked_by, [round(float(v), 2) for v in w.xy])
            if w.gone:
                log.debug("%s is out of the door", w.id)
                del self.walkers[g]
                self.traffic.pop(w.id, None)
                self.free.append(g)
