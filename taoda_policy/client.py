"""The light client interface: what any G1 arm policy looks like to the simulator.

Like openpi's `openpi-client`, this module imports only numpy, so a scripted expert, a
recorded policy, or a policy served over Zenoh can implement `BasePolicy` without
pulling in torch.
"""

from __future__ import annotations

import abc
import os
from dataclasses import dataclass
from typing import Literal, Mapping

import numpy as np

from taoda_policy.constants import DEFAULT_EXEC_STEPS, IMAGE_SIZE, STATE_DIM, STATE_KEYS, VIEW_KEYS
from taoda_policy.errors import ObservationError, PolicyError

TCP_POSE_DIM = 9
"""A TCP pose in the observation and in task-space chunks: position [m] + 6-D rotation."""
TCP_KEYS: tuple[str, str] = ("left_tcp", "right_tcp")

RouteSource = Literal["rule", "model", "held", "expert"]


@dataclass(frozen=True)
class ActionChunk:
    """One action chunk for both arms of a G1.

    left, right: per arm, in the chunk's ``space``:
        "joint": (H, 8) float32 = 7 absolute joint-position targets [rad] + gripper command
        in [0, 1] (0 close, 1 open);
        "tcp": (H, 10) float32 = the TCP pose in the torso frame (the base frame raised by the
        waist lift; position [m] + the first two columns of the rotation matrix) + gripper
        command; the robot's IK turns it into joint targets.
        An inactive arm's rows repeat its current state (hold position).
    route: (r_L, r_R), the arms the chunk drives, ∈ {(1,0), (0,1), (1,1)}.
    route_source: which DAIR case chose the route: "rule" (stage 1), "model" (stage 2),
        "held" (previous intent kept by the τ_hold rule), or "expert" (scripted policy).
    progress: estimated task progress p̂ ∈ [0, 1] (normalised trajectory time).
    """

    left: np.ndarray
    right: np.ndarray
    route: tuple[int, int]
    route_source: RouteSource
    progress: float
    space: Literal["joint", "tcp"] = "joint"

    @property
    def horizon(self) -> int:
        """H, the number of steps in the chunk."""
        return int(self.left.shape[0])


class BasePolicy(abc.ABC):
    """Anything that maps (observation, instruction) to an `ActionChunk`."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget episode state (previous route, progress) before a new task."""

    @abc.abstractmethod
    def act(self, observation: Mapping[str, np.ndarray], instruction: str) -> ActionChunk:
        """Return the next chunk for one observation (see `validate_observation`)."""


def validate_observation(observation: Mapping[str, np.ndarray]) -> None:
    """Raise `ObservationError` unless `observation` follows the G1 interface.

    Expected keys: `ego`, `left_wrist`, `right_wrist` → (64, 64, 3) uint8;
    `left_state`, `right_state` → (8,) float (7 joints [rad] + gripper in [0, 1]).
    Optional (checked when present): `left_tcp`, `right_tcp` → (9,) float, each TCP pose in the
    torso frame (position [m] + 6-D rotation, the robot's forward kinematics of its joints);
    `base_pose` → (3,) (x [m], y [m], yaw [rad]); `torso_lift` → (1,) [m].
    """
    for key in VIEW_KEYS:
        if key not in observation:
            raise ObservationError(f"observation is missing image {key!r}")
        img = np.asarray(observation[key])
        if img.shape != (IMAGE_SIZE, IMAGE_SIZE, 3) or img.dtype != np.uint8:
            raise ObservationError(
                f"observation[{key!r}] must be ({IMAGE_SIZE}, {IMAGE_SIZE}, 3) uint8; "
                f"got {img.shape} {img.dtype}"
            )
    for key in STATE_KEYS:
        if key not in observation:
            raise ObservationError(f"observation is missing state {key!r}")
        st = np.asarray(observation[key])
        if st.shape != (STATE_DIM,):
            raise ObservationError(f"observation[{key!r}] must have shape ({STATE_DIM},); got {st.shape}")
        if not np.all(np.isfinite(st)):
            raise ObservationError(f"observation[{key!r}] contains non-finite values")
    for key, dim in (("left_tcp", TCP_POSE_DIM), ("right_tcp", TCP_POSE_DIM), ("base_pose", 3), ("torso_lift", 1)):
        if key in observation:
            v = np.asarray(observation[key])
            if v.shape != (dim,) or not np.all(np.isfinite(v)):
                raise ObservationError(f"observation[{key!r}] must be ({dim},) finite; got {v.shape}")


def random_observation(seed: int = 0) -> dict[str, np.ndarray]:
    """A random observation following the G1 interface, for tests, benchmarks and a first try of a policy:
    random views, random joints with the grippers open, each TCP 0.35 m ahead of the torso, 0.2 m to its
    side, level."""
    rng = np.random.default_rng(seed)
    obs = {k: rng.integers(0, 256, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8) for k in VIEW_KEYS}
    for side in ("left", "right"):
        obs[f"{side}_state"] = np.r_[rng.uniform(-0.5, 0.5, 7), 1.0].astype(np.float32)
        obs[f"{side}_tcp"] = np.r_[0.35, 0.2 if side == "left" else -0.2, 0.1, 1, 0, 0, 0, 1, 0].astype(np.float32)
    return obs


def policy_exec_steps(policy: object) -> int:
    """A policy's receding horizon: chunk steps executed before it is asked again.

    Its ``exec_steps`` attribute, else TAO-DA's ``model.cfg.exec_steps``, else
    `DEFAULT_EXEC_STEPS`. Raises `PolicyError` unless it is an int in [1, 64].
    """
    steps = getattr(policy, "exec_steps", None)
    if steps is None:
        steps = getattr(getattr(getattr(policy, "model", None), "cfg", None), "exec_steps", DEFAULT_EXEC_STEPS)
    if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= 64:
        raise PolicyError(f"policy {type(policy).__name__}: exec_steps must be an int in [1, 64], got {steps!r}")
    return steps


def load_policy_class(spec: str, base: "os.PathLike | str | None" = None) -> type:
    """``MODULE:CLASS`` or ``FILE.py:CLASS`` → the class, imported here (a file relative to ``base``).

    The class must have callable ``act(observation, instruction)`` and ``reset()`` (a
    `BasePolicy` subclass or a plain class of the same shape). Raises one `PolicyError`
    naming ``spec`` for a malformed spec, a missing file or module, an import that fails
    or a class that is not a policy.
    """
    import importlib
    import importlib.util
    import inspect
    from pathlib import Path

    target, sep, name = spec.rpartition(":")
    if not sep or not target or not name.isidentifier():
        raise PolicyError(f"{spec!r}: expected MODULE:CLASS or FILE.py:CLASS")
    try:
        if target.endswith(".py"):
            path = Path(target)
            if not path.is_absolute() and base is not None:
                path = Path(base) / path
            if not path.is_file():
                raise PolicyError(f"{spec!r}: no file {str(path)!r}")
            mod_spec = importlib.util.spec_from_file_location(f"taoda_outside_policy_{path.stem}", path)
            module = importlib.util.module_from_spec(mod_spec)
            mod_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(target)
    except PolicyError:
        raise
    except Exception as err:  # noqa: BLE001 - the user's module: any error is "cannot import"
        raise PolicyError(f"{spec!r}: cannot import it: {type(err).__name__}: {err}") from None
    cls = getattr(module, name, None)
    if not inspect.isclass(cls) or not callable(getattr(cls, "act", None)) or not callable(getattr(cls, "reset", None)):
        raise PolicyError(f"{spec!r}: {name} is not a policy class (one with act(observation, instruction) "
                          f"and reset(), e.g. a taoda_policy.client.BasePolicy)")
    return cls
