"""Tea as an analytic stream rather than particles (FACTS: 20 free spheres cost ~30x the physics).

A vessel pours when its spout drops below its fill line: the flow rate grows with how far the
spout is below that line (tilting the pot lowers the spout). Each poured drop falls straight
down from the spout site; it lands *in* a cup when it falls within the cup's opening (radius
minus a rim margin) with the spout above the rim, otherwise it is *spilled*. Counts are in
drops (1 drop ~ 10 ml).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from worlds import props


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


def rim_centre(data: mujoco.MjData, cup_body: int) -> np.ndarray:
    """Centre of a cup's opening (3,) [m]: the body origin is the bottom centre, so a tilted
    cup's opening is offset along its axis."""
    return data.xpos[cup_body] + data.xmat[cup_body].reshape(3, 3)[:, 2] * props.CUP_SPEC.height


class PourModel:
    """Counts drops poured from a vessel (spout site) into a cup body, or spilled, over time."""

    def __init__(self, model: mujoco.MjModel, vessel_body: int, spout_site: int, cup_body: int,
                 fill_height: float, config: PourConfig | None = None) -> None:
        self.cfg = config or PourConfig()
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
            return n, 0
        self.spilled += n
        return 0, n
