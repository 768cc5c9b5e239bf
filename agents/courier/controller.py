"""Navigation for the courier: occupancy grid, A* (networkx), path smoothing, tracking, docking.

Everything here is plain numpy on plan-view geometry; nothing steps the physics. The
controllers take the courier's observation (``CourierRobot.observe``: ``pose`` (3,) and
``velocity`` (2,)) and return an action ``(v [m/s], omega [rad/s])``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math

import mujoco
import networkx as nx
import numpy as np
from scipy import ndimage

from agents.courier import constants as courier_consts
from agents.errors import ControlError, PlanningError
from worlds.geometry import wrap_angle

_SQRT2 = math.sqrt(2.0)


# --------------------------------------------------------------------------------------
# Occupancy grid
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """How the world is rasterised for planning."""

    resolution: float = 0.05
    """cell size [m]."""
    robot_radius: float = courier_consts.FOOTPRINT_RADIUS
    """radius of the robot's plan-view bounding circle [m]; cells closer than this to an
    obstacle are blocked."""
    margin: float = 0.12
    """extra clearance the planner prefers [m]; cells inside it cost more but stay usable,
    so docks near furniture remain reachable."""
    max_height: float = courier_consts.HEIGHT + 0.05
    """geoms entirely above this height [m] (lamps, shelves) do not block the base."""
    min_height: float = 0.005
    """geoms entirely below this height [m] (floor markings) do not block the base."""
    padding: float = 0.5
    """the grid extends this far beyond the outermost obstacle [m]."""

    def __post_init__(self) -> None:
        for f in ("resolution", "robot_radius"):
            if not getattr(self, f) > 0:
                raise ValueError(f"GridConfig.{f} must be > 0, got {getattr(self, f)}")
        if self.margin < 0 or self.padding < 0:
            raise ValueError("GridConfig.margin and padding must be >= 0")
        if not self.max_height > self.min_height:
            raise ValueError("GridConfig.max_height must exceed min_height")


@dataclasses.dataclass
class OccupancyGrid:
    """Plan-view clearance map. Cell (i, j) has its centre at origin + (j, i) * resolution.

    ``clearance`` (H, W) [m]: conservative distance from each cell centre to the nearest
    static obstacle footprint (0 inside one).
    """

    origin: np.ndarray
    """(2,) world (x, y) of cell (0, 0)'s centre [m]."""
    resolution: float
    clearance: np.ndarray
    config: GridConfig
    base: "OccupancyGrid | None" = None
    """the static grid this one adds obstacles to (:meth:`with_circles`), whose search graph it shares."""

    @property
    def shape(self) -> tuple[int, int]:
        return self.clearance.shape

    def blocked(self) -> np.ndarray:
        """(H, W) bool: cells where the robot's footprint would touch an obstacle."""
        return self.clearance < self.config.robot_radius

    def to_cell(self, xy) -> tuple[int, int]:
        """(row, col) of the cell containing world point xy (2,) [m] (may be off-grid)."""
        col = int(round((xy[0] - self.origin[0]) / self.resolution))
        row = int(round((xy[1] - self.origin[1]) / self.resolution))
        return row, col

    def to_world(self, cells: np.ndarray) -> np.ndarray:
        """World (x, y) [m] of cell centres, cells shape (N, 2) of (row, col) → (N, 2)."""
        cells = np.asarray(cells, float)
        return self.origin + cells[:, ::-1] * self.resolution

    def inside(self, cell: tuple[int, int]) -> bool:
        h, w = self.shape
        return 0 <= cell[0] < h and 0 <= cell[1] < w

    def clearance_at(self, xy) -> float:
        """Clearance [m] at a world point; 0 off the grid."""
        cell = self.to_cell(xy)
        return float(self.clearance[cell]) if self.inside(cell) else 0.0

    def with_circles(self, centres: np.ndarray, radii: np.ndarray) -> "OccupancyGrid":
        """A copy with extra circular obstacles (other robots), centres (N, 2), radii (N,) [m]."""
        h, w = self.shape
        rows, cols = np.mgrid[0:h, 0:w]
        xs = self.origin[0] + cols * self.resolution
        ys = self.origin[1] + rows * self.resolution
        clearance = self.clearance.copy()
        for (cx, cy), r in zip(np.atleast_2d(centres), np.atleast_1d(radii)):
            d = np.hypot(xs - cx, ys - cy) - r
            np.minimum(clearance, np.maximum(d, 0.0), out=clearance)
        return dataclasses.replace(self, clearance=clearance, base=self.base or self)


def static_obstacle_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of geoms that block the base: on bodies welded to the world, colliding, not planes."""
    static = model.body_weldid[model.geom_bodyid] == 0
    colliding = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    not_plane = model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
    return np.flatnonzero(static & colliding & not_plane)


def _footprint(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> tuple[np.ndarray, float, float]:
    """Plan-view corners (8, 2) of geom g's oriented bounding box and its z extent [m]."""
    centre_local = model.geom_aabb[g, :3]
    half = model.geom_aabb[g, 3:]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    rot = data.geom_xmat[g].reshape(3, 3)
    corners = data.geom_xpos[g] + (centre_local + signs * half) @ rot.T
    return corners[:, :2], float(corners[:, 2].min()), float(corners[:, 2].max())


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (monotone chain) of (N, 2) points → (M, 2)."""
    pts = sorted(set(map(tuple, np.round(points, 9))))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def build_occupancy_grid(model: mujoco.MjModel, data: mujoco.MjData,
                         config: GridConfig | None = None,
                         bounds: tuple[float, float, float, float] | None = None) -> OccupancyGrid:
    """Rasterise every static geom (welded to the world, colliding, not the floor plane).

    Args:
      model, data: compiled scene after ``mj_forward`` (geom poses are read from data).
      config: grid parameters.
      bounds: (xmin, ymin, xmax, ymax) [m]; default: the obstacles' extent plus padding.

    Each geom's oriented bounding box (exact for boxes, conservative for round shapes) is
    projected onto the floor; a cell is occupied when its centre lies within half a cell
    diagonal of that footprint, so geoms thinner than a cell (table legs) are never missed.
    Clearance is then the Euclidean distance transform, lowered by that half diagonal so it
    never overestimates.
    """
    cfg = config or GridConfig()
    res = cfg.resolution
    shapes = []
    for g in static_obstacle_geoms(model):
        corners, zmin, zmax = _footprint(model, data, g)
        if zmax < cfg.min_height or zmin > cfg.max_height:
            continue
        shapes.append(_convex_hull(corners))
    if bounds is None:
        if not shapes:
            raise PlanningError("no static obstacles in the model and no grid bounds given")
        allp = np.concatenate(shapes)
        lo, hi = allp.min(0) - cfg.padding, allp.max(0) + cfg.padding
    else:
        lo, hi = np.array(bounds[:2], float), np.array(bounds[2:], float)
    w = int(math.ceil((hi[0] - lo[0]) / res)) + 1
    h = int(math.ceil((hi[1] - lo[1]) / res)) + 1
    occupied = np.zeros((h, w), bool)
    half_diag = res * _SQRT2 / 2
    for hull in shapes:
        # Window of cells around this footprint.
        c0 = np.floor((hull.min(0) - half_diag - lo) / res).astype(int)
        c1 = np.ceil((hull.max(0) + half_diag - lo) / res).astype(int)
        c0 = np.maximum(c0, 0)
        c1 = np.minimum(c1, [w - 1, h - 1])
        if np.any(c1 < c0):
            continue
        cols, rows = np.meshgrid(np.arange(c0[0], c1[0] + 1), np.arange(c0[1], c1[1] + 1))
        px = lo[0] + cols * res
        py = lo[1] + rows * res
        if len(hull) < 3:
            # Degenerate (a vertical thin geom): occupy cells near its points.
            d = np.min([np.hypot(px - x, py - y) for x, y in hull], axis=0)
            occupied[rows, cols] |= d <= half_diag
            continue
        # Signed distance to a convex polygon ≈ max over edges of the distance to the
        # edge's line (exact inside; slightly more conservative near outer corners).
        edges = np.roll(hull, -1, axis=0) - hull
        normals = np.stack([edges[:, 1], -edges[:, 0]], 1)   # outward for CCW
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        offsets = np.einsum("ij,ij->i", normals, hull)
        sd = np.max(px[..., None] * normals[:, 0] + py[..., None] * normals[:, 1] - offsets, axis=-1)
        occupied[rows, cols] |= sd <= half_diag
    if occupied.any():
        dist = ndimage.distance_transform_edt(~occupied) * res
        clearance = np.maximum(dist - half_diag, 0.0)
    else:
        clearance = np.full((h, w), np.inf)
    clearance[occupied] = 0.0
    return OccupancyGrid(origin=lo.astype(float), resolution=res, clearance=clearance, config=cfg)


# --------------------------------------------------------------------------------------
# A* and smoothing
# --------------------------------------------------------------------------------------


def _cell_costs(grid: OccupancyGrid, margin_weight: float) -> np.ndarray:
    cfg = grid.config
    excess = np.clip((cfg.robot_radius + cfg.margin - grid.clearance) / max(cfg.margin, 1e-9), 0, 1)
    cost = 1.0 + margin_weight * excess
    cost[grid.blocked()] = np.inf
    return cost


def _nearest_free(grid: OccupancyGrid, cell: tuple[int, int], max_cells: int) -> tuple[int, int] | None:
    free = ~grid.blocked()
    h, w = grid.shape
    r0, c0 = cell
    for rad in range(0, max_cells + 1):
        best = None
        for r in range(r0 - rad, r0 + rad + 1):
            for c in range(c0 - rad, c0 + rad + 1):
                if max(abs(r - r0), abs(c - c0)) != rad or not (0 <= r < h and 0 <= c < w):
                    continue
                if free[r, c]:
                    d = (r - r0) ** 2 + (c - c0) ** 2
                    if best is None or d < best[0]:
                        best = (d, (r, c))
        if best is not None:
            return best[1]
    return None


def reachable(grid: OccupancyGrid, start_xy, snap_distance: float = 0.15) -> np.ndarray:
    """(H, W) bool: the free cells of ``grid`` connected to the start's (8-connected, as :func:`astar` searches;
    a start inside the inflation snaps as there). A cell outside this set has no path from the start; one inside
    it may still need :func:`astar` to confirm it (the search does not cut corners past a blocked cell)."""
    free = ~grid.blocked()
    cell = grid.to_cell(start_xy)
    if not grid.inside(cell):
        return np.zeros_like(free)
    if not free[cell]:
        cell = _nearest_free(grid, cell, int(math.ceil(snap_distance / grid.resolution)))
        if cell is None:
            return np.zeros_like(free)
    labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))
    return labels == labels[cell]


_GRAPHS: "dict[tuple, nx.Graph]" = {}
_MAX_GRAPHS = 4  # static grids whose search graph a process keeps


def grid_graph(grid: OccupancyGrid) -> nx.Graph:
    """The 8-connected lattice of ``grid``'s free cells as a networkx graph (cached per static grid).

    Nodes are (row, col) cells; each edge carries ``step``, its length in cells (1 or √2). A
    diagonal edge exists only where both cells beside it are free too (no corner cutting). A
    grid made by :meth:`OccupancyGrid.with_circles` shares its static grid's graph: its extra
    obstacles are excluded at search time by :func:`astar`'s edge weights.
    """
    static = grid.base or grid
    free = ~static.blocked()
    key = (static.shape, tuple(np.round(static.origin, 9)), static.resolution,
           hashlib.blake2b(np.packbits(free).tobytes(), digest_size=16).digest())
    graph = _GRAPHS.get(key)
    if graph is None:
        graph = nx.Graph()
        h, w = free.shape
        for dr, dc, step in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, _SQRT2), (1, -1, _SQRT2)):
            c0, c1 = max(0, -dc), w - max(0, dc)
            ok = free[0:h - dr, c0:c1] & free[dr:h, c0 + dc:c1 + dc]
            if dr and dc:
                ok &= free[0:h - dr, c0 + dc:c1 + dc] & free[dr:h, c0:c1]
            rows, cols = np.nonzero(ok)
            cols = cols + c0
            graph.add_edges_from(zip(zip(rows.tolist(), cols.tolist()),
                                     zip((rows + dr).tolist(), (cols + dc).tolist())), step=step)
        while len(_GRAPHS) >= _MAX_GRAPHS:
            _GRAPHS.pop(next(iter(_GRAPHS)))
        _GRAPHS[key] = graph
    return graph


def astar(grid: OccupancyGrid, start_xy, goal_xy, *, margin_weight: float = 4.0,
          snap_distance: float = 0.15) -> np.ndarray:
    """Least-cost path from start to goal on the grid (networkx A* over :func:`grid_graph`);
    returns world waypoints (N, 2) [m].

    Cells within the robot radius of an obstacle are impassable; cells inside the margin
    cost up to ``1 + margin_weight`` times more, so paths keep their distance where they can
    (an edge costs its length times the mean of its two cells' costs; the heuristic is the
    octile distance, admissible since every cost is at least 1).
    A start or goal inside a blocked cell is snapped to the nearest free cell within
    ``snap_distance`` [m] (the robot may stand slightly inside the inflation at a dock).
    The first and last waypoints are the exact start and goal.

    Raises:
      PlanningError: start/goal off the grid or blocked beyond the snap distance, or no path.
    """
    cost_array = _cell_costs(grid, margin_weight)
    snap = int(math.ceil(snap_distance / grid.resolution))
    ends = []
    for label, xy in (("start", start_xy), ("goal", goal_xy)):
        cell = grid.to_cell(xy)
        if not grid.inside(cell):
            raise PlanningError(f"{label} {np.round(xy, 3).tolist()} is outside the grid")
        if not np.isfinite(cost_array[cell]):
            snapped = _nearest_free(grid, cell, snap)
            if snapped is None:
                raise PlanningError(
                    f"{label} {np.round(xy, 3).tolist()} is blocked: clearance "
                    f"{grid.clearance[cell]:.2f} m < robot radius {grid.config.robot_radius:.2f} m")
            cell = snapped
        ends.append(cell)
    start, goal = ends
    cost = cost_array.tolist()  # nested lists: fast scalar reads in the weight callback
    inf = math.inf

    def weight(u: tuple[int, int], v: tuple[int, int], edge: dict) -> float | None:
        cu, cv = cost[u[0]][u[1]], cost[v[0]][v[1]]
        if cu == inf or cv == inf:
            return None  # blocked in this grid (another robot): the edge is hidden
        if edge["step"] > 1.0 and (cost[u[0]][v[1]] == inf or cost[v[0]][u[1]] == inf):
            return None  # no corner cutting past a blocked cell
        return edge["step"] * 0.5 * (cu + cv)

    def heuristic(a: tuple[int, int], b: tuple[int, int]) -> float:
        dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
        return (dr + dc) + (_SQRT2 - 2) * min(dr, dc)

    if start == goal:
        cells = [start]
    else:
        try:
            cells = nx.astar_path(grid_graph(grid), start, goal, heuristic=heuristic, weight=weight)
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            raise PlanningError(
                f"no path from {np.round(start_xy, 3).tolist()} to {np.round(goal_xy, 3).tolist()}") from None
    pts = grid.to_world(np.array(cells))
    pts[0] = start_xy[:2]
    pts[-1] = goal_xy[:2]
    return pts


def segment_clear(grid: OccupancyGrid, a, b, min_clearance: float) -> bool:
    """True if every point of segment a→b (world, [m]) has clearance ≥ min_clearance [m]."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / (grid.resolution * 0.5))) + 1)
    pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
    cols = np.rint((pts[:, 0] - grid.origin[0]) / grid.resolution).astype(int)
    rows = np.rint((pts[:, 1] - grid.origin[1]) / grid.resolution).astype(int)
    h, w = grid.shape
    if np.any((rows < 0) | (rows >= h) | (cols < 0) | (cols >= w)):
        return False
    return bool(np.all(grid.clearance[rows, cols] >= min_clearance))


def smooth_path(grid: OccupancyGrid, path: np.ndarray) -> np.ndarray:
    """Shortcut a grid path with line-of-sight checks; returns waypoints (M, 2) [m].

    A shortcut is taken only where the whole segment keeps the clearance the path already
    had (at least the robot radius plus the margin, or the path's own minimum near a dock).
    """
    if len(path) <= 2:
        return path.copy()
    cfg = grid.config
    own = min(grid.clearance_at(p) for p in path[1:-1]) if len(path) > 2 else cfg.robot_radius
    need = max(cfg.robot_radius, min(cfg.robot_radius + cfg.margin, own))
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not segment_clear(grid, path[i], path[j],
                                              need if 0 < i and j < len(path) - 1 else cfg.robot_radius):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def plan_path(grid: OccupancyGrid, start_xy, goal_xy, **astar_kwargs) -> np.ndarray:
    """A* then smoothing: world waypoints (M, 2) [m] from start to goal."""
    return smooth_path(grid, astar(grid, start_xy, goal_xy, **astar_kwargs))


# --------------------------------------------------------------------------------------
# Tracking and docking
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """Pure-pursuit path tracking for the differential-drive base."""

    max_speed: float = courier_consts.MAX_SPEED
    """[m/s]."""
    max_yaw_rate: float = courier_consts.MAX_YAW_RATE
    """[rad/s]."""
    max_accel: float = courier_consts.MAX_ACCEL
    """[m/s²]; also the braking used to slow down at the goal."""
    max_yaw_accel: float = courier_consts.MAX_YAW_ACCEL
    """[rad/s²]."""
    lookahead: float = 0.45
    """pure-pursuit lookahead distance [m]."""
    turn_in_place: float = 0.7
    """heading error above which the base stops and turns in place [rad]."""
    heading_gain: float = 2.5
    """yaw rate per rad of heading error when turning in place [1/s]."""
    goal_tolerance: float = 0.05
    """position tolerance that ends the path [m]."""
    yaw_tolerance: float = 0.05
    """final heading tolerance when a goal yaw is given [rad]."""

    def __post_init__(self) -> None:
        for f in ("max_speed", "max_yaw_rate", "max_accel", "max_yaw_accel", "lookahead",
                  "turn_in_place", "heading_gain", "goal_tolerance", "yaw_tolerance"):
            if not getattr(self, f) > 0:
                raise ValueError(f"TrackerConfig.{f} must be > 0, got {getattr(self, f)}")


class RateLimiter:
    """Limits the change of (v, omega) per tick to the acceleration limits."""

    def __init__(self, max_accel: float, max_yaw_accel: float, dt: float) -> None:
        self.dv = max_accel * dt
        self.dw = max_yaw_accel * dt
        self.last = np.zeros(2)

    def __call__(self, cmd: np.ndarray) -> np.ndarray:
        lim = np.array([self.dv, self.dw])
        self.last = self.last + np.clip(np.asarray(cmd, float) - self.last, -lim, lim)
        return self.last.copy()


class PathTracker:
    """Pure pursuit along waypoints, turn in place on large heading error, slow at the goal.

    Args:
      path: (N, 2) world waypoints [m]; the last one is the goal.
      dt: control period [s].
      goal_yaw: heading to turn to once at the goal [rad]; None: no final turn.
    """

    def __init__(self, path: np.ndarray, dt: float, goal_yaw: float | None = None,
                 config: TrackerConfig | None = None) -> None:
        path = np.asarray(path, float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 1:
            raise ControlError(f"path must have shape (N, 2) with N >= 1, got {path.shape}")
        if dt <= 0:
            raise ControlError(f"control period dt must be > 0 s, got {dt}")
        self.config = cfg = config or TrackerConfig()
        self.path = path if len(path) > 1 else np.vstack([path, path])
        self.dt = dt
        self.goal_yaw = goal_yaw
        self.limiter = RateLimiter(cfg.max_accel, cfg.max_yaw_accel, dt)
        self._seg = 0
        self._at_goal = False
        self.done = False
        self.length = float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())
        self.remaining = self.length  # path length still ahead [m], as of the last step

    @property
    def fraction(self) -> float:
        """Share of the path behind the robot, in [0, 1] (1 once done)."""
        if self.done:
            return 1.0
        return 0.0 if self.length <= 1e-9 else float(np.clip(1.0 - self.remaining / self.length, 0.0, 1.0))

    def _progress(self, xy: np.ndarray) -> tuple[np.ndarray, float]:
        """Lookahead point and remaining path length [m] from the closest point on the path."""
        p = self.path
        best = (np.inf, self._seg, 0.0)
        # Search forward from the current segment only, so the robot never skips back.
        for k in range(self._seg, len(p) - 1):
            a, b = p[k], p[k + 1]
            ab = b - a
            L2 = float(ab @ ab)
            t = 0.0 if L2 == 0 else float(np.clip((xy - a) @ ab / L2, 0, 1))
            d = float(np.linalg.norm(a + t * ab - xy))
            if d < best[0] - 1e-9:
                best = (d, k, t)
        _, k, t = best
        self._seg = k
        seg_len = np.linalg.norm(np.diff(p, axis=0), axis=1)
        remaining = seg_len[k] * (1 - t) + seg_len[k + 1:].sum()
        # Walk the lookahead distance along the path.
        left = self.config.lookahead
        pos = p[k] + t * (p[k + 1] - p[k])
        idx = k
        while idx < len(p) - 1:
            to_end = np.linalg.norm(p[idx + 1] - pos)
            if to_end >= left:
                pos = pos + (p[idx + 1] - pos) / max(to_end, 1e-12) * left
                break
            left -= to_end
            pos = p[idx + 1]
            idx += 1
        return pos, float(remaining)

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (2,) float32 (v [m/s], omega [rad/s]) for this tick."""
        cfg = self.config
        x, y, yaw = (float(v) for v in obs["pose"])
        xy = np.array([x, y])
        goal = self.path[-1]
        if not self._at_goal:
            target, remaining = self._progress(xy)
            self.remaining = min(self.remaining, remaining)
            dist_goal = float(np.linalg.norm(goal - xy))
            if dist_goal < cfg.goal_tolerance or (remaining < cfg.goal_tolerance):
                self._at_goal = True
                self.remaining = 0.0
            else:
                if np.linalg.norm(target - xy) < 1e-6:
                    target = goal
                alpha = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)
                if abs(alpha) > cfg.turn_in_place:
                    cmd = np.array([0.0, np.clip(cfg.heading_gain * alpha, -cfg.max_yaw_rate,
                                                 cfg.max_yaw_rate)])
                else:
                    # Brake so that v²/(2a) ≤ remaining distance; keep a crawl speed.
                    v_stop = math.sqrt(2 * 0.8 * cfg.max_accel * max(dist_goal - 0.5 * cfg.goal_tolerance, 0))
                    v = min(cfg.max_speed, max(v_stop, 0.05)) * max(math.cos(alpha), 0.0)
                    lookahead = max(float(np.linalg.norm(target - xy)), 1e-3)
                    w = v * 2 * math.sin(alpha) / lookahead
                    if abs(w) > cfg.max_yaw_rate:
                        v *= cfg.max_yaw_rate / abs(w)
                        w = math.copysign(cfg.max_yaw_rate, w)
                    cmd = np.array([v, w])
                return self.limiter(cmd).astype(np.float32)
        # At the goal: stop, then optionally turn to the goal heading.
        if self.goal_yaw is None:
            out = self.limiter(np.zeros(2))
            self.done = bool(np.all(np.abs(out) < 1e-9))
            return out.astype(np.float32)
        err = wrap_angle(self.goal_yaw - yaw)
        w = float(np.clip(cfg.heading_gain * err, -cfg.max_yaw_rate, cfg.max_yaw_rate))
        w_stop = math.sqrt(2 * 0.8 * cfg.max_yaw_accel * abs(err))
        w = math.copysign(min(abs(w), w_stop), w) if abs(err) > 1e-4 else 0.0
        if abs(err) < cfg.yaw_tolerance:
            w = 0.0
        out = self.limiter(np.array([0.0, w]))
        self.done = abs(err) < cfg.yaw_tolerance and bool(np.all(np.abs(out) < 1e-9))
        return out.astype(np.float32)


@dataclasses.dataclass(frozen=True)
class DockConfig:
    """Final straight-line approach to a dock pose."""

    pre_dock_distance: float = 0.6
    """the approach starts this far behind the dock along its heading [m]."""
    approach_speed: float = 0.15
    """top speed of the final approach [m/s]."""
    position_tolerance: float = 0.02
    """[m]."""
    yaw_tolerance: float = 0.03
    """[rad] (~1.7°)."""
    lateral_gain: float = 3.0
    """heading correction per metre of lateral offset from the dock line [rad/m]."""
    heading_gain: float = 2.0
    """yaw rate per rad of heading error [1/s]."""
    retry_distance: float = 0.5
    """a stop on the dock off its line by more than position_tolerance backs out this far along
    the line and approaches again: turning in place cannot remove a lateral error [m]."""
    max_retries: int = 3
    """approaches after the first; then the controller stops where it is and reports done [-]."""

    def __post_init__(self) -> None:
        if self.max_retries < 0:
            raise ValueError(f"DockConfig.max_retries must be >= 0, got {self.max_retries}")
        for f in ("pre_dock_distance", "approach_speed", "position_tolerance", "yaw_tolerance",
                  "lateral_gain", "heading_gain", "retry_distance"):
            if not getattr(self, f) > 0:
                raise ValueError(f"DockConfig.{f} must be > 0, got {getattr(self, f)}")


class DockController:
    """Drive along the dock line (from the pre-dock point to the dock) and stop on the pose.

    The robot must start near the line, facing along it (``go_to`` the pre-dock pose first).
    Lateral error is removed by steering toward the line while driving forward, heading
    error at the end by turning in place; along-line error by a crawl forward or backward.
    The same holds driving backward (a pre-dock pose in front of the dock, facing away from
    it, backs in). A stop off the line (the correction fades near the dock, so a start far
    off the line can end a few cm beside it) drives back out ``retry_distance`` along the
    line, steering onto it, and approaches again.
    """

    def __init__(self, dock_pose, dt: float, config: DockConfig | None = None,
                 tracker: TrackerConfig | None = None) -> None:
        self.config = config or DockConfig()
        self.dock = np.asarray(dock_pose, float).reshape(3)
        self.dt = dt
        t = tracker or TrackerConfig()
        self.limiter = RateLimiter(t.max_accel, t.max_yaw_accel, dt)
        self._final_turn = False
        self._retreat_to: float | None = None  # along-line error to back out to [m]
        self._side = 0.0  # sign of the along error at the start: the side the robot comes from
        self.retries = 0
        self.done = False

    def errors(self, pose) -> tuple[float, float, float]:
        """(along, lateral, yaw) error of a pose relative to the dock [m, m, rad].

        ``along`` > 0 means the dock is still ahead.
        """
        x, y, yaw = (float(v) for v in pose)
        th = self.dock[2]
        dx, dy = self.dock[0] - x, self.dock[1] - y
        along = dx * math.cos(th) + dy * math.sin(th)
        lateral = -dx * math.sin(th) + dy * math.cos(th)   # > 0: dock line is to the left
        return along, lateral, wrap_angle(th - yaw)

    def step(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Action (2,) float32 (v [m/s], omega [rad/s]) for this tick."""
        cfg = self.config
        along, lateral, yaw_err = self.errors(obs["pose"])
        if self._side == 0.0:
            self._side = math.copysign(1.0, along)
        if self._retreat_to is not None:
            rem = along - self._retreat_to
            if abs(rem) > cfg.position_tolerance:
                desired = float(np.clip(cfg.lateral_gain * lateral, -0.5, 0.5)) * math.copysign(1, rem)
                v = math.copysign(min(cfg.approach_speed, 1.2 * abs(rem) + 0.01), rem)
                w = float(np.clip(cfg.heading_gain * wrap_angle(yaw_err + desired), -0.8, 0.8))
                return self.limiter(np.array([v, w])).astype(np.float32)
            self._retreat_to = None
            self._final_turn = False
        if not self._final_turn and abs(along) > cfg.position_tolerance * 0.5:
            # Steer toward the line, fading the correction as the dock comes near.
            fade = min(1.0, abs(along) / 0.15)
            desired = float(np.clip(cfg.lateral_gain * lateral * fade, -0.5, 0.5)) * math.copysign(1, along)
            err = wrap_angle(yaw_err + desired)
            v = math.copysign(min(cfg.approach_speed, 1.2 * abs(along) + 0.01), along)
            w = float(np.clip(cfg.heading_gain * err, -0.8, 0.8))
            out = self.limiter(np.array([v, w]))
        else:
            self._final_turn = True
            if abs(along) > 2 * cfg.position_tolerance:
                self._final_turn = False
            w = float(np.clip(cfg.heading_gain * yaw_err, -0.5, 0.5))
            if abs(yaw_err) < 0.5 * cfg.yaw_tolerance:
                w = 0.0
            out = self.limiter(np.array([0.0, w]))
            stopped = abs(yaw_err) < cfg.yaw_tolerance and bool(np.all(np.abs(out) < 1e-9))
            on_pose = math.hypot(along, lateral) < cfg.position_tolerance
            if stopped and not on_pose and self.retries < cfg.max_retries:
                self.retries += 1
                self._retreat_to = self._side * cfg.retry_distance
            self.done = stopped and (on_pose or self.retries >= cfg.max_retries)
        return out.astype(np.float32)

    def pre_dock_pose(self) -> np.ndarray:
        """(3,) pose on the dock line, pre_dock_distance behind the dock, facing it."""
        th = self.dock[2]
        d = self.config.pre_dock_distance
        return np.array([self.dock[0] - d * math.cos(th), self.dock[1] - d * math.sin(th), th])
