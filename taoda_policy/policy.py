"""`TaoDaPolicy`: the inference API (one G1, one control step → one `ActionChunk`).

Per call of `act(observation, instruction)`:

1. tokenize the instruction; encode the 3 views → E_VL (unmasked);
2. DAIR: r̂_rule = parse_arm_intent(instruction); r̂_model = φ(argmax RouteHead(E_VL));
   r̂_t from the τ_hold rule with r̂_{t−1} and the progress estimate. The current
   chunk's p̂_t needs the route (the DAE runs on Ẽ_VL(r)), so the hold rule uses the
   progress predicted with the previous chunk;
3. Ẽ_VL(r̂_t) with the inactive wrist view masked; the DAE samples the chunk; the
   inactive arm holds its current state; the progress head gives p̂_t.
4. The published progress rises at most ``progress_rate`` per control step since the previous
   chunk (``exec_steps`` steps, the policy's call period: the config's unless the runner executes
   chunks otherwise): p_t = min(p̂_t, p_{t−1} + progress_rate · exec_steps), p_0 = 0.
   ``progress_rate`` is the fastest rise the training demonstrations show, 1 / (T_min − 1) for
   their shortest episode of T_min steps (labels are t / (T − 1)); training stores it in the
   checkpoint. A single frame can look like the end of its task (at the start of wiping the arms
   rest where they rest when it is done: the head read wipe_table's first frame as 0.96 done), and
   the policy's own history says it cannot be done yet. It may fall freely.
5. Optional chunk blending (``blend_steps`` = B > 0, off by default): a chunk's first B rows are
   crossfaded from the previous chunk's rows for the same control steps (that chunk's rows
   ``exec_steps`` + i), out_i = a_i new_i + (1 − a_i) prev_{exec+i}, a_i = (i + 1) / (B + 1), for
   every arm both chunks drive. This is temporal ensembling of overlapping chunks (as ACT does
   with exponential weights): consecutive chunks start from different flow noise, and without it
   the commands jump at every switch (a gripper's release has been seen to flip between chunks).
6. Optional gripper snap (``gripper_close_below`` = g > 0, off by default): a gripper command below g
   becomes 0, fully closed. The demonstrations' commands are 0 while a hand holds and ramp between
   0 and the open level only while it closes or opens; a sampled chunk can land between those modes
   mid-carry (0.2–0.4 seen while a hand carried a cup off a courier's tray), which weakens the grip.
   Measured on tuning seeds, it did not help (README); it stays off.
7. Optional sample consensus (``samples`` = K > 1, off by default): the DAE samples K chunks from K
   noise draws of the policy's own stream in one batched pass, and the chunk executed is their
   ``consensus``: "mean" (each row averaged over the K samples: an estimate of the expected action,
   whose spread between draws is the flow's sampling noise) or "medoid" (the one sample nearest to
   the others, every column in units of its spread in the training chunks: a real sample from the
   densest mode, never a blend of two modes) or "coherent" (the sample whose first rows lie nearest to
   the rows the previous chunk planned for the same control steps: backward coherence, as Bidirectional
   Decoding picks among sampled chunks; the first chunk of an episode takes the medoid). Consecutive
   chunks start from fresh noise and can land in different modes of the demonstrations' timing (one
   closes the hand, the next already lifts): coherence keeps the mode the previous chunk was in. The
   published progress is the mean of the K estimates.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from taoda_policy.client import ActionChunk, BasePolicy, validate_observation
from taoda_policy.config import TaoDaConfig
from taoda_policy.constants import VIEW_KEYS, class_to_route
from taoda_policy.errors import ObservationError
from taoda_policy.model import TaoDaModel
from taoda_policy.routing import hold_rule, parse_arm_intent


def stack_observation(observation: Mapping[str, np.ndarray], tcp: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """→ images (1, 3, 64, 64, 3) uint8 in VIEW_KEYS order, state (1, 2, S) float32
    (S = 8, or 17 with ``tcp``: joints, gripper, then the TCP pose)."""
    images = torch.from_numpy(np.stack([np.asarray(observation[k]) for k in VIEW_KEYS]))[None]
    arms = []
    for side in ("left", "right"):
        parts = [np.asarray(observation[f"{side}_state"], dtype=np.float32)]
        if tcp:
            if f"{side}_tcp" not in observation:
                raise ObservationError(f"observation is missing {side}_tcp: this checkpoint acts in task space "
                                       "and needs both TCP poses (the robot's forward kinematics)")
            parts.append(np.asarray(observation[f"{side}_tcp"], dtype=np.float32))
        arms.append(np.concatenate(parts))
    return images, torch.from_numpy(np.stack(arms))[None]


NOISE_MODES = ("fresh", "episode")
CONSENSUS = ("mean", "medoid", "coherent")


class TaoDaPolicy(BasePolicy):
    """TAO-DA for one G1. seed: seeds the flow-matching noise (reset restarts it).

    noise: "fresh" draws the flow's initial noise anew for every chunk; "episode" starts every chunk
    of an episode from the same draw (the chunks then differ only by what the policy sees, not by
    switching between samples of the action distribution).
    """

    def __init__(self, model: TaoDaModel, config: TaoDaConfig, seed: int = 0, noise_scale: float = 1.0,
                 noise: str = "fresh", progress_rate: float = 0.0, exec_steps: int | None = None,
                 blend_steps: int = 0, gripper_close_below: float = 0.0, samples: int = 1,
                 consensus: str = "mean"):
        if noise not in NOISE_MODES:
            raise ValueError(f"noise must be one of {NOISE_MODES}, got {noise!r}")
        if not (isinstance(progress_rate, (int, float)) and 0.0 <= progress_rate <= 1.0):
            raise ValueError(f"progress_rate must be in [0, 1] per control step (0: no cap), got {progress_rate!r}")
        self.model = model.eval()
        self.config = config
        self.seed = seed
        self.noise_scale = noise_scale  # scale of the flow's initial noise (0: deterministic chunks)
        self.noise = noise
        self.progress_rate = float(progress_rate)  # max rise of the published progress per control step (0: none)
        steps = model.cfg.exec_steps if exec_steps is None else exec_steps
        if not (isinstance(steps, int) and 1 <= steps <= model.cfg.horizon):
            raise ValueError(f"exec_steps must be an int in [1, {model.cfg.horizon}], got {exec_steps!r}")
        self.exec_steps = steps  # control steps between calls (runners read it: client.policy_exec_steps)
        if not (isinstance(blend_steps, int) and 0 <= blend_steps <= model.cfg.horizon - steps):
            raise ValueError(f"blend_steps must be an int in [0, {model.cfg.horizon - steps}] (the rows a chunk "
                             f"shares with the next), got {blend_steps!r}")
        self.blend_steps = blend_steps  # step 5 of the module docstring (0: off)
        if not (isinstance(gripper_close_below, (int, float)) and 0.0 <= gripper_close_below < 1.0):
            raise ValueError(f"gripper_close_below must be in [0, 1) (0: off), got {gripper_close_below!r}")
        self.gripper_close_below = float(gripper_close_below)  # step 6 of the module docstring (0: off)
        if not (isinstance(samples, int) and samples >= 1):
            raise ValueError(f"samples must be an int >= 1 (1: off), got {samples!r}")
        if consensus not in CONSENSUS:
            raise ValueError(f"consensus must be one of {CONSENSUS}, got {consensus!r}")
        self.samples, self.consensus = samples, consensus  # step 7 of the module docstring (1: off)
        self.reset()

    @classmethod
    def from_checkpoint(cls, path: str | Path, seed: int = 0, expected: TaoDaConfig | None = None,
                        noise_scale: float = 1.0, noise: str = "fresh",
                        progress_cap: bool = True, blend_steps: int = 0,
                        flow_steps: int | None = None, gripper_close_below: float = 0.0, samples: int = 1,
                        consensus: str = "mean") -> "TaoDaPolicy":
        """Load a checkpoint written by `save_checkpoint` / `train`. progress_cap: apply the
        checkpoint's ``progress_rate`` (step 4 of the module docstring; absent in older checkpoints);
        blend_steps: step 5; flow_steps: Euler steps from noise to a chunk at inference (default: the
        checkpoint's ``model.flow_steps``; flow matching trains the velocity at every time, so fewer
        steps run the same weights on a coarser integration); gripper_close_below: step 6 (0: off);
        samples, consensus: step 7 (1: off)."""
        import dataclasses

        from taoda_policy.checkpoint import load_checkpoint

        model, config, extra = load_checkpoint(path, expected)
        if flow_steps is not None:
            if not (isinstance(flow_steps, int) and flow_steps >= 1):
                raise ValueError(f"flow_steps must be an int >= 1, got {flow_steps!r}")
            model.cfg = dataclasses.replace(model.cfg, flow_steps=flow_steps)
            config = dataclasses.replace(config, model=model.cfg)
        rate = float(extra.get("progress_rate", 0.0)) if progress_cap else 0.0
        return cls(model, config, seed, noise_scale, noise, rate, blend_steps=blend_steps,
                   gripper_close_below=gripper_close_below, samples=samples, consensus=consensus)

    def spawn(self) -> "TaoDaPolicy":
        """A policy of its own (route, progress and noise state) sharing these weights and settings:
        one per robot."""
        return TaoDaPolicy(self.model, self.config, self.seed, self.noise_scale, self.noise, self.progress_rate,
                           self.exec_steps, self.blend_steps, self.gripper_close_below, self.samples, self.consensus)

    def reset(self) -> None:
        """New episode: forget r̂_{t−1} and p̂, restart the noise generator."""
        self._prev_route: tuple[int, int] | None = None
        self._prev_progress = 0.0
        self._steps = 0  # control steps executed since the reset: one chunk's exec_steps per act (time_input)
        self._prev_chunk: np.ndarray | None = None  # (2, H, A) rows of the previous chunk (blending)
        self._generator = torch.Generator().manual_seed(self.seed)

    def _blend(self, c: np.ndarray, route: tuple[int, int], prev_route: tuple[int, int]) -> np.ndarray:
        """Step 5: the first ``blend_steps`` rows of chunk ``c`` (2, H, A) crossfaded from the previous
        chunk's rows for the same control steps, for each arm both chunks drive."""
        out = c.copy()
        b, e = self.blend_steps, self.exec_steps
        a = (np.arange(1, b + 1, dtype=np.float32) / (b + 1))[:, None]
        for arm in (0, 1):
            if route[arm] and prev_route[arm]:
                out[arm, :b] = a * c[arm, :b] + (1.0 - a) * self._prev_chunk[arm, e:e + b]
        return out

    def act(self, observation: Mapping[str, np.ndarray], instruction: str) -> ActionChunk:
        """One chunk: left/right (H, 8) absolute joint targets [rad] + gripper [0, 1], or (H, 10) TCP
        poses + gripper for a task-space checkpoint (``ActionChunk.space``)."""
        return TaoDaPolicy.act_batch([self], [observation], [instruction])[0]

    @staticmethod
    def act_batch(policies: list["TaoDaPolicy"], observations: list[Mapping[str, np.ndarray]],
                  instructions: list[str]) -> list[ActionChunk]:
        """One chunk for each of several robots' policies (each with its own route, progress and noise
        state) that share one model, in one forward pass: the encoder, router and DAE run once on the
        stacked batch. Each policy's flow noise comes from its own generator, so a policy gets the chunk
        it would get alone, up to float rounding (a batched matrix product may round differently from a
        single row's: measured here at most 3e-7 of a chunk's values)."""
        if not policies or not (len(policies) == len(observations) == len(instructions)):
            raise ValueError("act_batch needs as many observations and instructions as policies (at least one)")
        model = policies[0].model
        if any(p.model is not model for p in policies):
            raise ValueError("act_batch: every policy must share one model")
        cfg = model.cfg
        tcp = cfg.action_space == "tcp"
        ids, masks, images, states, gts = [], [], [], [], []
        for obs, instruction in zip(observations, instructions):
            validate_observation(obs)
            i, m = model.tokenizer.encode(instruction)
            im, st = stack_observation(obs, tcp)
            ids.append(torch.from_numpy(i))
            masks.append(torch.from_numpy(m))
            images.append(im)
            states.append(st)
            if cfg.gt_context_dim:  # the ceiling study only: a privileged observation
                if "ground_truth" not in obs:
                    raise ObservationError("this checkpoint is a ground-truth ceiling model: the observation needs "
                                           "'ground_truth' (closed-loop evaluation with privileged inputs)")
                gts.append(torch.from_numpy(np.asarray(obs["ground_truth"], np.float32)))
        ids_t, mask_t = torch.stack(ids), torch.stack(masks)
        state = torch.cat(states)
        with torch.no_grad():
            vis = model.encoder.visual_tokens(torch.cat(images))
            e, v = model.encoder.fuse(vis, ids_t, mask_t, None)
            model_classes = model.router(e, v).argmax(-1).tolist()
            tau = cfg.tau_hold if cfg.use_progress else 2.0  # w/o progress: never hold
            routes, sources = [], []
            for p, instruction, cls in zip(policies, instructions, model_classes):
                route, source = hold_rule(parse_arm_intent(instruction), class_to_route(int(cls)), p._prev_route,
                                          p._prev_progress, tau)
                routes.append(route)
                sources.append(source)
            r = torch.tensor(routes, dtype=torch.float32)
            er, vr = model.encoder.fuse(vis, ids_t, mask_t, r)
            shape = (1, cfg.horizon, cfg.arm_action_dim)
            draws = []
            for p in policies:  # each robot's own stream, drawn as a lone call would draw it
                gen = p._generator if p.noise == "fresh" else torch.Generator().manual_seed(p.seed)
                for _ in range(p.samples):  # step 7: K draws in a row (one draw, as before, with K = 1)
                    draws.append((torch.randn(shape, generator=gen), torch.randn(shape, generator=gen)))
            noise = (torch.cat([d[0] for d in draws]), torch.cat([d[1] for d in draws]))
            owner = [k for k, p in enumerate(policies) for _ in range(p.samples)]  # each draw's policy
            scale = torch.tensor([policies[k].noise_scale for k in owner], dtype=torch.float32)[:, None, None]
            steps = torch.tensor([policies[k]._steps for k in owner], dtype=torch.int64)
            inputs = [er, vr, e, v, state, r, torch.stack(gts) if gts else None]
            if len(owner) > len(policies):  # step 7: each policy's inputs once per draw (K = 1: the batch as it is)
                rows = torch.tensor(owner)
                inputs = [x[rows] if x is not None else None for x in inputs]
            *ctx, gt = inputs
            chunks, p_hat = model.generate(*ctx, torch.Generator(), gt, 1.0, steps,
                                           noise=(scale * noise[0], scale * noise[1]))
        out, first = [], 0
        for k, p in enumerate(policies):
            mine = slice(first, first + p.samples)
            first += p.samples
            c = p._consensus(chunks[mine].numpy().astype(np.float32))
            out.append(p._finish(c, float(p_hat[mine].mean()), routes[k], sources[k]))
        return out

    def _consensus(self, samples: np.ndarray) -> np.ndarray:
        """Step 7: the chunk (2, H, A) executed of K sampled chunks (K, 2, H, A)."""
        if len(samples) == 1:
            return samples[0]
        if self.consensus == "mean":
            return samples.mean(0)
        std = self.model.delta_std.numpy()[None, :, None, :]  # every column in units of its training spread
        z = samples / std
        if self.consensus == "coherent" and self._prev_chunk is not None:
            # The rows the previous chunk planned for the steps this one starts with (BID's backward coherence).
            e = self.exec_steps
            prev = self._prev_chunk[None, :, e:] / std
            dist = np.linalg.norm((z[:, :, :z.shape[2] - e] - prev).reshape(len(z), -1), axis=-1)
        else:  # the medoid (also a coherent policy's first chunk: nothing to be coherent with yet)
            flat = z.reshape(len(z), -1)
            dist = np.linalg.norm(flat[:, None] - flat[None], axis=-1).sum(1)
        return samples[int(np.argmin(dist))]

    def _finish(self, c: np.ndarray, progress: float, route: tuple[int, int], source: str) -> ActionChunk:
        """Steps 4–5 for this policy's chunk c (2, H, A) and raw progress; advances its state."""
        self._steps += self.exec_steps
        if self.progress_rate > 0.0:
            progress = min(progress, self._prev_progress + self.progress_rate * self.exec_steps)
        prev_route = self._prev_route
        self._prev_route = route
        self._prev_progress = progress
        if self.blend_steps and self._prev_chunk is not None and prev_route is not None:
            c = self._blend(c, route, prev_route)
        self._prev_chunk = c
        if self.gripper_close_below > 0.0:
            c = c.copy()
            g = c[..., -1]  # both action spaces end in the gripper command (0 closed, 1 open)
            g[g < self.gripper_close_below] = 0.0
        return ActionChunk(left=c[0], right=c[1], route=route, route_source=source, progress=progress,
                           space=self.model.cfg.action_space)
