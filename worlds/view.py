"""A typed view of the compiled restaurant: named accessors for everything upper layers use.

Ids are resolved once at construction; accessors index ``MjData`` arrays, never look names up.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from worlds import constants as world_consts
from worlds.layout import Layout
from worlds.scene import SceneManifest


@dataclass(frozen=True)
class PropHandle:
    name: str
    kind: str
    body: int  # body id
    qpos: int  # qpos address of the free joint (pos 3 + quat 4)
    dof: int  # dof address of the free joint
    surface: str  # where it started


class SceneView:
    """Named access to the restaurant's bodies, sites, cameras and props in a compiled model."""

    def __init__(self, model: mujoco.MjModel, layout: Layout, manifest: SceneManifest) -> None:
        self.model, self.layout, self.manifest = model, layout, manifest
        self.overview_camera = model.camera(world_consts.OVERVIEW_CAMERA).id
        self.topdown_camera = model.camera(world_consts.TOPDOWN_CAMERA).id
        self.table_tops = np.array([model.site(world_consts.table_top_site(i)).id for i in range(len(layout.tables))])
        self.seats = {(i, j): model.site(world_consts.seat_site(i, j)).id
                      for i, t in enumerate(layout.tables) for j in range(t.seats)}
        self.places = {(i, j): model.site(world_consts.place_site(i, j)).id
                       for i, t in enumerate(layout.tables) for j in range(t.seats)}
        self.station_tops = {c.name: model.site(world_consts.station_site(c.name)).id for c in layout.counters}
        self.approaches = {c.name: model.site(world_consts.approach_site(c.name)).id for c in layout.counters}
        self.approaches[world_consts.ENTRANCE] = model.site(world_consts.approach_site(world_consts.ENTRANCE)).id
        for i in range(len(layout.tables)):  # a table's approach is its service end
            self.approaches[world_consts.table_body(i)] = model.site(
                world_consts.approach_site(world_consts.table_body(i))).id
        self.docks = np.array([model.site(world_consts.dock_site(i)).id for i in range(len(layout.docks))])
        self.props: dict[str, PropHandle] = {}
        for surface, names in manifest.props.items():
            for name in names:
                self._add_prop(name, surface)
                if name.startswith(world_consts.STEAMER + "_"):
                    self._add_prop(f"{name}/{world_consts.STEAMER_LID_SUFFIX}", surface)
        self.guests = np.array([model.body_mocapid[model.body(world_consts.guest_body(i)).id]
                                for i in range(manifest.n_guests)], dtype=int)
        self.guest_bodies = np.array([model.body(world_consts.guest_body(i)).id for i in range(manifest.n_guests)],
                                     dtype=int)
        self.prop_qpos = np.array([p.qpos for p in self.props.values()], dtype=int)

    def _add_prop(self, name: str, surface: str) -> None:
        b = self.model.body(name).id
        j = self.model.body_jntadr[b]
        kind = name.rsplit("_", 1)[0] if "/" not in name else world_consts.STEAMER
        self.props[name] = PropHandle(name, kind, b, int(self.model.jnt_qposadr[j]), int(self.model.jnt_dofadr[j]), surface)

    def props_of(self, kind: str) -> list[PropHandle]:
        return [p for p in self.props.values() if p.kind == kind and "/" not in p.name]

    def site_pos(self, data: mujoco.MjData, site: int) -> np.ndarray:
        return data.site_xpos[site].copy()

    def prop_pos(self, data: mujoco.MjData, name: str) -> np.ndarray:
        return data.xpos[self.props[name].body].copy()

    def prop_positions(self, data: mujoco.MjData) -> np.ndarray:
        """(n_props, 3) positions of every prop [m], in ``self.props`` order."""
        return np.stack([data.qpos[a:a + 3] for a in self.prop_qpos]) if len(self.prop_qpos) else np.zeros((0, 3))

    def approach_pose(self, station: str) -> np.ndarray:
        """(x, y, yaw) where a mobile robot stands to work at ``station``."""
        sid = self.approaches[station]
        pos = self.model.site_pos[sid]
        q = self.model.site_quat[sid]
        return np.array([pos[0], pos[1], 2 * np.arctan2(q[3], q[0])])

    def dock_pose(self, i: int) -> np.ndarray:
        x, y, yaw = self.layout.docks[i]
        return np.array([x, y, yaw])
