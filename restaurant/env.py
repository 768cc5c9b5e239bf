"""``RestaurantEnv``: the restaurant as a PettingZoo ``ParallelEnv``.

A thin adapter (as dm_control separates physics, task and environment): the world comes from
``worlds``, each robot's action/observation handling from its ``agents`` adapter. One
``step`` applies every agent's action, advances ``n_substeps`` physics steps in one
``mj_step`` call, and checks ``data.warning``: a physics blow-up ends the episode for every
agent with the reason in ``infos[agent]["failure"]``. MuJoCo's own auto-reset is disabled so
that a blow-up is never silently undone.
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import dataclass, field
from typing import Callable, ContextManager

import gymnasium as gym
import mujoco
import numpy as np
from pettingzoo import ParallelEnv

from restaurant import robots as robot_types
from restaurant.errors import ScenarioError
from worlds import constants as world_consts
from agents.arm import constants as arm_consts
from worlds import liquid
from worlds.guests import GuestPlan, route_to_seat
from worlds.layout import Layout, default_layout
from worlds.scene import RobotMount, build_restaurant, rest_qpos, sample_placements
from worlds.view import SceneView

DEFAULT_ROBOTS = (("g1_0", "g1"), ("g1_1", "g1"), ("courier_0", "courier"), ("courier_1", "courier"),
                  ("arm_0", "arm"), ("arm_1", "arm"))
G1_VIEWS = ("ego", "left_wrist", "right_wrist")
FLOOR_BOX_HALF_M = 0.0005  # half thickness of the box the policy views draw the floor plane as [m]


@dataclass(frozen=True)
class EnvConfig:
    """What the env builds and how it steps."""

    robots: tuple[tuple[str, str], ...] = DEFAULT_ROBOTS  # (robot id, robot type) pairs
    control_dt: float = 0.05  # control period [s]; a multiple of the physics step
    episode_seconds: float = 60.0  # episode length before truncation [s]
    n_guests: int = 8  # guest bodies in the scene
    cameras: bool = True  # render the G1 policy views into observations
    render_width: int = 960  # overview picture size [px]
    render_height: int = 720
    layout: Layout = field(default_factory=default_layout)  # floor plan

    def __post_init__(self) -> None:
        ids = [r for r, _ in self.robots]
        if not ids:
            raise ScenarioError("robots: at least one robot is needed")
        if len(set(ids)) != len(ids):
            raise ScenarioError(f"robots: duplicate robot ids in {ids}")
        for rid, rtype in self.robots:
            if rtype not in robot_types.ROBOT_TYPES:
                robot_types.load(rtype)
            if not rid or "/" in rid:
                raise ScenarioError(f"robots: robot id {rid!r} must be non-empty and contain no '/'")
        if not 0.002 <= self.control_dt <= 1.0:
            raise ScenarioError(f"control_dt must be in [0.002, 1.0] s, got {self.control_dt}")
        if abs(round(self.control_dt / 0.002) * 0.002 - self.control_dt) > 1e-9:
            raise ScenarioError(f"control_dt must be a multiple of the 0.002 s physics step, got {self.control_dt}")
        if self.episode_seconds <= 0:
            raise ScenarioError(f"episode_seconds must be > 0, got {self.episode_seconds}")
        if self.n_guests < 0:
            raise ScenarioError(f"n_guests must be >= 0, got {self.n_guests}")


WARNING_NAMES = {int(v): k for k, v in mujoco.mjtWarning.__members__.items() if k != "mjNWARNING"}


def _untimed(part: str) -> ContextManager:
    return contextlib.nullcontext()


class RestaurantEnv(ParallelEnv):
    """Six robots of three types in one MuJoCo restaurant (counts and types from the config)."""

    metadata = {"render_modes": ["rgb_array"], "name": "restaurant_v0", "is_parallelizable": True}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = "rgb_array") -> None:
        self.config = config or EnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ScenarioError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        self.possible_agents = [rid for rid, _ in cfg.robots]
        self.agents: list[str] = []
        types = {rid: robot_types.load(rtype) for rid, rtype in cfg.robots}
        self._types = {rid: rtype for rid, rtype in cfg.robots}
        self._poses = robot_types.start_poses(cfg.layout, list(cfg.robots))
        # Mobile robots are mounted at the origin: their planar joints then read world
        # coordinates, and reset() puts them at their start pose through qpos.
        mounts = tuple(RobotMount(rid, types[rid].build(), types[rid].root_body,
                                  *(self._poses[rid] if not types[rid].mobile else ((0.0, 0.0, 0.0), 0.0)))
                       for rid in self.possible_agents)
        # Discs (x, y, r) [m] per surface where no prop may stand: the station arms' bases.
        self.keepout = self._arm_keepout()
        spec, manifest = build_restaurant(cfg.layout, seed=0, robots=mounts, n_guests=cfg.n_guests,
                                          keepout=self.keepout)
        # A blow-up must end the episode visibly, not be reset away by MuJoCo.
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.view = SceneView(self.model, cfg.layout, manifest)
        self.n_substeps = int(round(cfg.control_dt / self.model.opt.timestep))
        self.robots = {rid: types[rid].adapter(self.model, f"{rid}/", cfg.control_dt) for rid in self.possible_agents}
        self._g1s = [rid for rid in self.possible_agents if self._types[rid] == "g1"]
        self._spaces_obs = {rid: self._make_obs_space(rid) for rid in self.possible_agents}
        self._policy_renderer: mujoco.Renderer | None = None
        self._floor_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, world_consts.FLOOR_GEOM)
        self._floor_scene_idx: int | None = None  # where the floor stands in the policy renderer's scene
        self._overview_renderer: mujoco.Renderer | None = None
        self._guest_plans: list[GuestPlan] = []
        # Tea poured into each cup (cup body id -> drops), kept by the scoring stream (worlds.liquid) and
        # drawn by the renderers: no liquid bodies in the scene, but a camera sees a cup's fill.
        self.tea: dict[int, int] = {}
        self._steps = 0
        self._max_steps = int(math.ceil(cfg.episode_seconds / cfg.control_dt))
        self._failure: str | None = None
        # Render the G1 policy views into observations. Starts as ``config.cameras``; turning
        # it off drops the image keys (observations then no longer match the space): for
        # scripted runs and benchmarks that need no pictures.
        self.policy_views = cfg.cameras
        # Wall-time attribution of the parts of a step (benchmarks, a trial's timers): a callable that
        # takes a part's name and returns a context manager; by default nothing is timed.
        self.profile: Callable[[str], ContextManager] = _untimed

    # --- spaces -------------------------------------------------------------------------
    def _make_obs_space(self, rid: str) -> gym.spaces.Space:
        robot = self.robots[rid]
        if self._types[rid] == "g1" and not self.config.cameras:
            return robot.proprio_space
        return robot.observation_space

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> gym.spaces.Space:
        return self._spaces_obs[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> gym.spaces.Space:
        return self.robots[agent].action_space

    # --- reset / step -------------------------------------------------------------------
    def _arm_keepout(self) -> dict[str, list[tuple[float, float, float]]]:
        out: dict[str, list[tuple[float, float, float]]] = {}
        for rid, rtype in self.config.robots:
            if rtype == "arm":
                (x, y, _), _ = self._poses[rid]
                station = min(self.config.layout.counters, key=lambda c: math.hypot(c.x - x, c.y - y)).name
                out.setdefault(station, []).append((x, y, 0.14))
        return out

    def _place_props(self, rng: np.random.Generator) -> None:
        for pl in sample_placements(self.config.layout, rng, self.keepout):
            for name, q in rest_qpos(pl.name, pl.pos, pl.yaw):
                a = self.view.props[name].qpos
                self.data.qpos[a:a + 7] = q

    def _sample_guests(self, rng: np.random.Generator) -> list[GuestPlan]:
        lay = self.config.layout
        seats = [(i, j) for i, t in enumerate(lay.tables) for j in range(t.seats)]
        order = rng.permutation(len(seats))
        plans = []
        for g in range(self.config.n_guests):
            table, seat = seats[order[g % len(seats)]]
            wps, yaw = route_to_seat(lay, table, seat)
            t0 = float(rng.uniform(0.0, 0.5 * self.config.episode_seconds))
            stay = float(rng.uniform(0.3, 0.6) * self.config.episode_seconds)
            park = tuple(self.model.body_pos[self.view.guest_bodies[g], :2])
            plans.append(GuestPlan(t0, t0 + max(stay, 1.0) + 20.0, wps, yaw, park))
        return plans

    def set_guest_plans(self, plans: list[GuestPlan]) -> None:
        """Replaces the guests' motion (e.g. the scheduler's arrivals); at most ``n_guests`` plans.

        Guests beyond the plans go back to their park spot outside the entrance."""
        if len(plans) > self.config.n_guests:
            raise ScenarioError(f"{len(plans)} guest plans for {self.config.n_guests} guest bodies")
        self._guest_plans = list(plans)
        # Guests without a plan wait at their park spot outside the entrance.
        for g in range(len(plans), self.config.n_guests):
            m = self.view.guests[g]
            self.data.mocap_pos[m] = self.model.body_pos[self.view.guest_bodies[g]]
            self.data.mocap_quat[m] = (1.0, 0.0, 0.0, 0.0)
        self._update_guests(self.data.time)

    def _update_guests(self, t: float) -> None:
        for g, plan in enumerate(self._guest_plans):
            pos, yaw = plan.pose_at(t)
            m = self.view.guests[g]
            self.data.mocap_pos[m] = pos
            self.data.mocap_quat[m] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    def reset(self, seed: int | None = None, options: dict | None = None):
        rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        self.tea.clear()  # every episode's cups start empty
        self._place_props(rng)
        for rid in self.possible_agents:
            pos, yaw = self._poses[rid]
            robot = self.robots[rid]
            if self._types[rid] == "arm":
                robot.set_joint_state(self.data, np.array(arm_consts.HOME_QPOS), 1.0)
            elif self._types[rid] == "g1":
                robot.home(self.model, self.data, (pos[0], pos[1], yaw))
            else:
                robot.set_pose(self.data, pos[0], pos[1], yaw)
        self._guest_plans = self._sample_guests(rng)
        self._update_guests(0.0)
        mujoco.mj_forward(self.model, self.data)
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._failure = None
        obs = {a: self._observe(a) for a in self.agents}
        return obs, {a: {} for a in self.agents}

    def _physics_failure(self) -> str | None:
        w = self.data.warning
        raised = [name for i, name in WARNING_NAMES.items() if w[i].number > 0]
        return f"physics: {', '.join(raised)} by t={self.data.time:.3f}s" if raised else None

    def advance(self, actions: dict[str, np.ndarray]) -> str | None:
        """One control step of physics without building observations; returns the failure, if any.

        :meth:`step` is this plus the PettingZoo returns. Callers that read the state
        themselves (task episodes, full-service trials) use it directly: the observations of
        every agent cost ~9% of an episode's time and nobody would read them.
        """
        if not self.agents:
            raise ScenarioError("step() called on a finished episode; call reset()")
        for a in self.agents:
            if a in actions:
                self.robots[a].apply(self.data, actions[a])
        self._update_guests(self.data.time + self.config.control_dt)
        try:
            mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
            self._failure = self._physics_failure()
        except mujoco.FatalError as err:  # e.g. the arena overflows once the state is NaN
            self._failure = self._physics_failure() or f"physics: {err}".splitlines()[0]
        self._steps += 1
        return self._failure

    def step(self, actions: dict[str, np.ndarray]):
        self.advance(actions)
        done = self._failure is not None
        truncated = self._steps >= self._max_steps
        obs = {a: self._observe(a) for a in self.agents}
        rewards = {a: 0.0 for a in self.agents}
        terms = {a: done for a in self.agents}
        truncs = {a: truncated and not done for a in self.agents}
        infos = {a: ({"failure": self._failure} if done else {}) for a in self.agents}
        if done or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    # --- observations and rendering -----------------------------------------------------
    def _observe(self, rid: str) -> dict[str, np.ndarray]:
        robot = self.robots[rid]
        if self._types[rid] != "g1":
            return robot.observe(self.data)
        obs = robot.observe_proprio(self.data)
        if self.policy_views:
            obs.update(self.render_views(rid))
        return obs

    def render_views(self, rid: str) -> dict[str, np.ndarray]:
        """The three (64, 64, 3) uint8 policy views of G1 ``rid``, rendered without shadows
        (timed as ``profile("render")``: a trial's timers when it sets them)."""
        with self.profile("render"):
            return self._render_views(rid)

    def _render_views(self, rid: str, floor_as_box: bool = True) -> dict[str, np.ndarray]:
        if self._policy_renderer is None:
            from agents.g1 import constants as g1_consts
            w, h = g1_consts.POLICY_RESOLUTION
            # Coarser tessellation and no multisampling for 64 px views: software rendering
            # cost grows with drawn triangles. The context copies these at creation, so the
            # model's settings are restored for the overview renderer.
            q = self.model.vis.quality
            saved = (q.offsamples, q.numslices, q.numstacks)
            q.offsamples, q.numslices, q.numstacks = 0, 12, 6
            try:
                self._policy_renderer = mujoco.Renderer(self.model, h, w)
            finally:
                q.offsamples, q.numslices, q.numstacks = saved
            # Shadows cost ~40x per frame in software EGL (FACTS); policies do not need them.
            self._policy_renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._policy_renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        r = self._policy_renderer
        out = {}
        for view, cam in zip(G1_VIEWS, (self.robots[rid].cameras[v] for v in G1_VIEWS)):
            r.update_scene(self.data, camera=cam)
            if floor_as_box:
                self._floor_as_box(r.scene)
            liquid.draw_tea(r.scene, self.data, self.tea)
            out[view] = r.render().copy()
        return out

    def _floor_as_box(self, scene: mujoco.MjvScene) -> None:
        """The floor plane drawn as a box whose top face is the plane: the same pictures but for rounding (the
        texture maps alike, the lights are directional, no shadows or reflections in policy views; now and then
        one pixel of a view differs by one level of 255), at a fraction of the cost: software EGL draws a plane
        as a fine grid of quads, which took ~40% of a 64 px view in the full restaurant (``benchmarks/render.py``)."""
        idx = self._floor_scene_idx
        if idx is None or idx >= scene.ngeom or scene.geoms[idx].objid != self._floor_geom \
                or scene.geoms[idx].type != mujoco.mjtGeom.mjGEOM_PLANE:
            idx = next((i for i in range(scene.ngeom) if scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_PLANE
                        and scene.geoms[i].objtype == mujoco.mjtObj.mjOBJ_GEOM
                        and scene.geoms[i].objid == self._floor_geom), None)
            self._floor_scene_idx = idx
            if idx is None:
                return
        g = scene.geoms[idx]
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size[2] = FLOOR_BOX_HALF_M
        g.pos[:] = g.pos - FLOOR_BOX_HALF_M * g.mat.reshape(3, 3)[:, 2]  # top face where the plane was

    def render(self, camera: str = world_consts.OVERVIEW_CAMERA) -> np.ndarray | None:
        """Overview picture (H, W, 3) uint8 with shadows, from ``camera``."""
        if self.render_mode is None:
            return None
        if self._overview_renderer is None:
            self._overview_renderer = mujoco.Renderer(self.model, self.config.render_height, self.config.render_width)
        self._overview_renderer.update_scene(self.data, camera=camera)
        liquid.draw_tea(self._overview_renderer.scene, self.data, self.tea)
        return self._overview_renderer.render().copy()

    @property
    def failure(self) -> str | None:
        """Why the last episode ended early, or None."""
        return self._failure

    def close(self) -> None:
        for r in (self._policy_renderer, self._overview_renderer):
            if r is not None:
                r.close()
        self._policy_renderer = self._overview_renderer = None
