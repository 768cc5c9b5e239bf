"""An outside policy for a G1: a plain Python class that maps an observation to an action chunk.

Any object with ``reset()`` and ``act(observation, instruction) -> ActionChunk`` can drive a G1
(``taoda_policy.client.BasePolicy`` states the interface; the README's "Bring your own policy"
lists the observation's keys, units and frames). Run it in the default scenario's trials:

    restaurant run smoke --trials 1 --policy g1=py:examples/outside_policy.py:HoldAndClaim

This one is a template, not a skill: it holds both arms where they are and claims the task done
after a few chunks, so the scorer (the task's ground truth) fails it with "not done".
"""

from __future__ import annotations

import numpy as np

from taoda_policy.client import ActionChunk, BasePolicy


class HoldAndClaim(BasePolicy):
    exec_steps = 8  # chunk steps executed before the next act() (optional; 8 if absent)
    horizon = 16  # rows per chunk (at least exec_steps)
    chunks_to_claim = 5  # its progress estimate reaches 1.0 at the 5th chunk

    def __init__(self) -> None:
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def act(self, observation, instruction: str) -> ActionChunk:
        self.calls += 1
        text = instruction.lower()
        left, right = "left" in text, "right" in text
        route = (1, 0) if left and not right else (0, 1) if right and not left else (1, 1)

        def hold(side: str) -> np.ndarray:  # 7 joint targets [rad] + gripper [0 close, 1 open], H rows
            return np.repeat(np.asarray(observation[f"{side}_state"], np.float32)[None], self.horizon, axis=0)

        return ActionChunk(left=hold("left"), right=hold("right"), route=route, route_source="rule",
                           progress=min(1.0, self.calls / self.chunks_to_claim))
