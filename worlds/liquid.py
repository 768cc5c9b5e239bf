"""Tea as an analytic stream rather than particles (FACTS: 20 free spheres cost ~30x the physics).

A vessel pours when its spout drops below its fill line: the flow rate grows with how far the
spout is below that line (tilting the pot lowers the spout). Each poured drop falls straight
down from the spout site; it lands *in* a cup when it falls within the cup's opening (radius
minus a rim margin) with the spout above the rim, otherwise it is *spilled*. Counts are in
drops (1 drop ~ 10 ml).

The poured tea is seen, not only counted: the stream an episode scores with keeps the scene's
cup fills (``fills``: ``RestaurantEnv.tea``, emptied at every reset), and the env's renderers draw
each filled cup's tea with ``draw_tea`` (a disc on the cup's top, its area the poured share of a
vessel's content), so a camera tells an empty cup from a poured one, and sees a pour go on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass

import mujoco
import numpy as np

from worlds import constants as world_consts
from worlds import props


MIN_DRAWN_SHARE = 0.15  # the drawn surface's radius share at the first drop (a smaller disc is a pixel)
TEA_RADIUS = props.CUP_SPEC.radius - 0.006  # the drawn tea surface of a served cup [m]
TEA_RGBA = np.array([0.55, 0.33, 0.1, 1.0], np.float32)
TEA_THICKNESS = 0.002  # the drawn disc [m]
TEA_LIFT = 0.0012  # its centre above the cup's top [m]: just clear of the cup's drawn top face


def tea_surfaces(data: mujoco.MjData, fills: Mapping[int, int]) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(centre (3,) [m], rotation (3, 3), radius [m]) of each filled cup's drawn tea, cups in body order:
    a disc on the cup's top (the cup is drawn as a solid cylinder) whose area is the poured share of
    FULL_DRAWN_DROPS, at least MIN_DRAWN_SHARE of the radius: it keeps growing while a vessel pours out
    (a camera sees the pour go on, and end)."""
    out = []
    for body, drops in sorted(fills.items()):
        if drops <= 0:
            continue
        share = max(MIN_DRAWN_SHARE, math.sqrt(min(1.0, drops / FULL_DRAWN_DROPS)))
        mat = data.xmat[body].reshape(3, 3)
        out.append((data.xpos[body] + mat[:, 2] * (props.CUP_SPEC.height + TEA_LIFT), mat, TEA_RADIUS * share))
    return out


def draw_tea(scene: mujoco.MjvScene, data: mujoco.MjData, fills: Mapping[int, int]) -> None:
    """Adds the tea of every cup in ``fills`` (cup body id -> drops; :func:`tea_surfaces`) to a scene
    built by ``mjv_updateScene``. Drawing only: the model is untouched, so physics and the pictures
    of empty cups stay as they are."""
    for pos, mat, radius in tea_surfaces(data, fills):
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_CYLINDER,
                            np.array([radius, TEA_THICKNESS / 2, 0.0]), pos, mat.reshape(9), TEA_RGBA)
        scene.ngeom += 1


@dataclass(frozen=True)
class PourConfig:
    """Parameters of the stream model."""

    onset: float = 0.02  # the spout must drop this far below the vessel's fill line to pour [m]
    rate: float = 400.0  # drops per second per metre of drop below the onset [1/(s m)]
    max_rate: float = 12.0  # drops per second at most
    rim_margin: float = 0.008  # a drop must clear the cup's rim by this much radially [m]
    capacity: int = 40  # drops the vessel holds

    def __post_init__(self) -> None:
        if self.onset < 0 or self.rate <= 0 or self.max_rate <= 0 or self.capacity <= 0:
            raise ValueError("PourConfig: onset must be >= 0 and rate, max_rate, capacity > 0")


FULL_DRAWN_DROPS = PourConfig.capacity  # the drawn tea surface is full when a cup holds a whole vessel


def rim_centre(data: mujoco.MjData, cup_body: int) -> np.ndarray:
    """Centre of a cup's opening (3,) [m]: the body origin is the bottom centre, so a tilted
    cup's opening is offset along its axis."""
    return data.xpos[cup_body] + data.xmat[cup_body].reshape(3, 3)[:, 2] * props.CUP_SPEC.height


class PourModel:
    """Counts drops poured from a vessel (spout site) into a cup body, or spilled, over time."""

    def __init__(self, model: mujoco.MjModel, vessel_body: int, spout_site: int, cup_body: int,
                 fill_height: float, config: PourConfig | None = None,
                 fills: MutableMapping[int, int] | None = None) -> None:
        self.cfg = config or PourConfig()
        # fills: the scene's cup fills (cup body id -> drops; RestaurantEnv.tea), kept up to date for
        # drawing; the stream an episode scores with keeps them, a second copy (an expert's own
        # estimate of what it poured) does not.
        self._fills = fills
        self.vessel, self.spout, self.cup = vessel_body, spout_site, cup_body
        self.fill_height = fill_height  # fill line above the vessel's body origin [m]
        self.remaining = float(self.cfg.capacity)
        self.in_cup = 0
        self.spilled = 0
        self._acc = 0.0

    def spout_pos(self, data: mujoco.MjData) -> np.ndarray:
        """World point (3,) [m] the drops fall from: the spout site (a subclass may compute it)."""
        return data.site_xpos[self.spout]

    def update(self, data: mujoco.MjData, dt: float) -> tuple[int, int]:
        """Advances the stream by ``dt`` [s]; returns (drops into the cup, drops spilled) this call."""
        fill_z = data.xpos[self.vessel][2] + data.xmat[self.vessel].reshape(3, 3)[2, 2] * self.fill_height
        spout = self.spout_pos(data)
        drop = fill_z - spout[2] - self.cfg.onset
        if drop <= 0 or self.remaining <= 0:
            self._acc = 0.0
            return 0, 0
        self._acc += min(self.cfg.max_rate, self.cfg.rate * drop) * dt
        n = min(int(self._acc), int(self.remaining))
        if n == 0:
            return 0, 0
        self._acc -= n
        self.remaining -= n
        rim = rim_centre(data, self.cup)
        up_z = data.xmat[self.cup].reshape(3, 3)[2, 2]
        radial = math.hypot(spout[0] - rim[0], spout[1] - rim[1])
        inside = up_z > 0.9 and spout[2] > rim[2] and radial < props.CUP_SPEC.radius - self.cfg.rim_margin
        if inside:
            self.in_cup += n
            if self._fills is not None:
                self._fills[self.cup] = self._fills.get(self.cup, 0) + n
            return n, 0
        self.spilled += n
        return 0, n


# --- vessels the arms tip (brew_tea, dispense_drink) ---------------------------------------------
# Mouths: where leaves or drops leave a tipped vessel. Its axis point at ``height`` plus ``lip``
# toward the low side of the rim (what pours over first).
BOTTLE_NECK_RADIUS = 0.013  # worlds.props.add_bottle's neck [m]
MOUTH = {world_consts.TEA_CANISTER: (props.CANISTER_SPEC.height, props.CANISTER_SPEC.radius),
         world_consts.BOTTLE: (props.BOTTLE_SPEC.height, BOTTLE_NECK_RADIUS)}  # (height, lip) [m]
# The bottle is nearly full (40 drops of its ~480 ml): the liquid line sits at its shoulder,
# so it starts to pour at ~80 degrees of tilt; a drop leaves as soon as the lip is below it.
BOTTLE_FILL_HEIGHT = 0.15  # [m]
BOTTLE_POUR = PourConfig(onset=0.005)

# Tea leaves: no leaf particles in the scene. A portion slides out of the canister's mouth once
# the canister is tipped past LEAF_TILT, then one more every LEAF_PERIOD while it stays tipped.
LEAF_TILT = math.radians(100)  # [rad]
LEAF_PERIOD = 0.5  # [s]
LEAF_PORTIONS = 4  # portions a canister holds
POT_OPENING = 0.04  # a portion lands in the pot within this of its axis at its top [m]


def mouth_point(data: mujoco.MjData, body: int, height: float, lip: float) -> np.ndarray:
    """World point (3,) [m] a tipped vessel pours from: its axis at ``height`` [m] above the
    bottom, moved ``lip`` [m] toward the rim's lowest side."""
    mat = data.xmat[body].reshape(3, 3)
    u = mat[:, 2]
    low = np.array([0.0, 0.0, -1.0]) + u[2] * u
    n = float(np.linalg.norm(low))
    return data.xpos[body] + height * u + (lip * low / n if n > 1e-6 else 0.0)


class BottleStream(PourModel):
    """The drink poured from a bottle: ``PourModel`` with drops leaving the low side of its mouth."""

    def __init__(self, model: mujoco.MjModel, bottle_body: int, cup_body: int,
                 fills: MutableMapping[int, int] | None = None) -> None:
        super().__init__(model, bottle_body, -1, cup_body, BOTTLE_FILL_HEIGHT, BOTTLE_POUR, fills=fills)

    def spout_pos(self, data: mujoco.MjData) -> np.ndarray:
        return mouth_point(data, self.vessel, *MOUTH[world_consts.BOTTLE])


class LeafModel:
    """Tea-leaf portions tipped out of a canister (see LEAF_TILT); counted in the pot or spilled.

    A portion lands in the pot when the mouth is above the pot's top and within POT_OPENING of
    its axis, with the pot upright; anywhere else it is spilled.
    """

    def __init__(self, canister_body: int, pot_body: int, portions: int = LEAF_PORTIONS) -> None:
        self.canister, self.pot = canister_body, pot_body
        self.remaining = portions
        self.in_pot = 0
        self.spilled = 0
        self._tipped_for: float | None = None  # time since the last portion while tipped [s]

    def update(self, data: mujoco.MjData, dt: float) -> None:
        """Advances the leaves by ``dt`` [s]."""
        up = data.xmat[self.canister].reshape(3, 3)[2, 2]
        if math.acos(max(-1.0, min(1.0, up))) < LEAF_TILT or self.remaining <= 0:
            self._tipped_for = None
            return
        if self._tipped_for is not None:
            self._tipped_for += dt
            if self._tipped_for < LEAF_PERIOD - 1e-9:  # (sums of control steps)
                return
        self._tipped_for = 0.0
        self.remaining -= 1
        mouth = mouth_point(data, self.canister, *MOUTH[world_consts.TEA_CANISTER])
        pot_mat = data.xmat[self.pot].reshape(3, 3)
        top = data.xpos[self.pot] + pot_mat[:, 2] * props.TEAPOT_SPEC.height
        if pot_mat[2, 2] > 0.9 and mouth[2] > top[2] and math.hypot(*(mouth[:2] - top[:2])) <= POT_OPENING:
            self.in_pot += 1
        else:
            self.spilled += 1
