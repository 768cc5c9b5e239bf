"""Configs of the TAO-DA policy and its training, and the registry that names them.

Frozen dataclasses validated in `__post_init__` (a bad value raises `ValueError`
naming the field; nothing is derived or overwritten there). `load(name)` is the only
way to get a named config; the registry is a plain module-level dict, filled at
definition, not by import side effects.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Literal

from taoda_policy.constants import TASK_NAMES
from taoda_policy.errors import ConfigError

Variant = Literal["single_tower", "dual_mask", "dual_tower"]
ACTION_SPACES: tuple[str, ...] = ("joint", "tcp")
DAE_BACKBONES: tuple[str, ...] = ("dit", "mlp")
VARIANTS: tuple[str, ...] = ("single_tower", "dual_mask", "dual_tower")
LR_SCHEDULES: tuple[str, ...] = ("constant", "cosine")
STATE_INPUTS: tuple[str, ...] = ("full", "no_position", "gripper")
LR_FLOOR = 0.05
"""The cosine schedule ends at this fraction of the peak rate."""


def scheduled_lr(schedule: str, peak: float, step: int, steps: int) -> float:
    """Learning rate of step `step` (0-based) of `steps`: constant, or cosine from `peak` to LR_FLOOR·peak."""
    if schedule == "constant":
        return peak
    u = min(1.0, step / max(1, steps))
    return peak * (LR_FLOOR + (1.0 - LR_FLOOR) * 0.5 * (1.0 + math.cos(math.pi * u)))


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            raise ValueError(f"{n} must be a positive int; got {v!r}")


def _divides(obj: Any, dim: str, heads: str) -> None:
    if getattr(obj, dim) % getattr(obj, heads) != 0:
        raise ValueError(f"{dim} ({getattr(obj, dim)}) must be divisible by {heads} ({getattr(obj, heads)})")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of one TAO-DA model (shapes in the docstrings of the modules)."""

    variant: str = "dual_tower"  # DAE variant: "single_tower" | "dual_mask" | "dual_tower" (paper's default)
    image_size: int = 64  # side of each RGB view [px]; the simulator renders 64
    conv_channels: int = 32  # channels of the keypoint CNN's hidden conv layers
    num_keypoints: int = 16  # spatial-softmax keypoints per view (each an (x, y) in [-1, 1])
    tokens_per_view: int = 4  # visual tokens per view fed to the VL backbone (few: FACTS)
    vl_dim: int = 64  # D, width of E_VL
    vl_layers: int = 2  # transformer layers of the small VL backbone
    vl_heads: int = 4  # attention heads of the VL backbone and DAIR's MHA
    max_text_tokens: int = 12  # L, language tokens per instruction (BOS + words, truncated)
    hash_buckets: int = 256  # shared ids for out-of-vocabulary words
    horizon: int = 16  # H, action-chunk length [steps]; the interface needs >= 16
    exec_steps: int = 8  # steps of a chunk executed before re-planning (receding horizon)
    action_patch: int = 1  # consecutive steps per DiT action token (H / patch tokens per arm)
    dit_dim: int = 64  # d, DiT width (tiny on purpose: CPU training, FACTS)
    dit_layers: int = 2  # DiT blocks per tower
    dit_heads: int = 4  # DiT attention heads
    flow_steps: int = 10  # Euler steps integrating the flow from noise to actions at inference
    router_hidden: int = 64  # hidden width of DAIR stage-2 MLP
    progress_hidden: int = 64  # GRU width of the task-progress head
    tau_hold: float = 0.2  # τ_hold: above this progress p̂ the previous route is held
    use_progress: bool = True  # False = the "w/o Progress" ablation: no hold, progress reported as 0
    action_space: str = "joint"  # "joint": 7 joint targets + gripper per arm; "tcp": TCP pose (9) + gripper,
    #   turned into joint targets by the robot's IK (the state then also carries the TCP pose, 9)
    dae_backbone: str = "dit"  # "dit": DiT towers (paper); "mlp": residual-MLP towers over the flattened context
    mlp_hidden: int = 512  # width of an MLP tower
    mlp_layers: int = 3  # residual blocks of an MLP tower
    pretrain_from_vl: bool = False  # pretraining regresses its targets from E_VL's visual tokens (not V):
    #   the features the DAE reads are then the ones trained to localise
    gt_context_dim: int = 0  # > 0: the ceiling study: an MLP DAE conditioned on this many ground-truth numbers
    #   (the demonstrations' prop and TCP poses, privileged) instead of Ẽ_VL(r); 0 = vision, the policy itself
    gt_with_vision: bool = False  # with gt_context_dim: the ground truth is read beside Ẽ_VL(r), not instead of
    #   it (the perception study: what exact poses add to the vision features the policy has)
    time_input: bool = False  # the DAE (and through it the progress head) also reads the episode's elapsed
    #   control steps: the policy's own count of the steps it has executed since its reset (not an observation)
    state_input: str = "full"  # what of each arm's state the DAE reads: "full"; "no_position" (task space: the
    #   joints and the TCP position zeroed, the gripper and the TCP rotation kept: where the hand is relative to
    #   a prop must then come from the views); "gripper" (only the gripper). The chunk is still an offset from
    #   the measured TCP position; the router and the encoder never read the state

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}; got {self.variant!r}")
        _positive(self, "image_size", "conv_channels", "num_keypoints", "tokens_per_view", "vl_dim",
                  "vl_layers", "vl_heads", "max_text_tokens", "hash_buckets", "horizon", "exec_steps", "action_patch",
                  "dit_dim", "dit_layers", "dit_heads", "flow_steps", "router_hidden", "progress_hidden")
        _divides(self, "vl_dim", "vl_heads")
        _divides(self, "dit_dim", "dit_heads")
        _divides(self, "progress_hidden", "vl_heads")
        if self.image_size % 4 != 0:
            raise ValueError(f"image_size must be a multiple of 4; got {self.image_size}")
        if self.horizon < 16:
            raise ValueError(f"horizon must be >= 16 (the simulator interface); got {self.horizon}")
        if self.horizon % self.action_patch != 0:
            raise ValueError(f"action_patch ({self.action_patch}) must divide horizon ({self.horizon})")
        if self.exec_steps > self.horizon:
            raise ValueError(f"exec_steps ({self.exec_steps}) must be <= horizon ({self.horizon})")
        if self.max_text_tokens < 2:
            raise ValueError(f"max_text_tokens must be >= 2; got {self.max_text_tokens}")
        if not (0.0 <= self.tau_hold <= 1.0):
            raise ValueError(f"tau_hold must be in [0, 1]; got {self.tau_hold}")
        if not isinstance(self.use_progress, bool):
            raise ValueError(f"use_progress must be a bool; got {self.use_progress!r}")
        if self.action_space not in ACTION_SPACES:
            raise ValueError(f"action_space must be one of {list(ACTION_SPACES)}; got {self.action_space!r}")
        if self.dae_backbone not in DAE_BACKBONES:
            raise ValueError(f"dae_backbone must be one of {list(DAE_BACKBONES)}; got {self.dae_backbone!r}")
        _positive(self, "mlp_hidden", "mlp_layers")
        if self.mlp_hidden % self.dit_dim != 0:
            raise ValueError(f"mlp_hidden ({self.mlp_hidden}) must be a multiple of dit_dim ({self.dit_dim}): "
                             "the progress head reads an MLP tower's last layer as tokens of dit_dim")
        if not isinstance(self.gt_context_dim, int) or self.gt_context_dim < 0:
            raise ValueError(f"gt_context_dim must be an int >= 0; got {self.gt_context_dim!r}")
        if self.gt_context_dim and self.dae_backbone != "mlp":
            raise ValueError("gt_context_dim needs dae_backbone 'mlp'")
        if not isinstance(self.gt_with_vision, bool):
            raise ValueError(f"gt_with_vision must be a bool; got {self.gt_with_vision!r}")
        if self.gt_with_vision and not 0 < self.gt_context_dim <= self.vl_dim:
            raise ValueError(f"gt_with_vision needs 0 < gt_context_dim <= vl_dim ({self.vl_dim}); "
                             f"got {self.gt_context_dim}")
        if not isinstance(self.pretrain_from_vl, bool):
            raise ValueError(f"pretrain_from_vl must be a bool; got {self.pretrain_from_vl!r}")
        if not isinstance(self.time_input, bool):
            raise ValueError(f"time_input must be a bool; got {self.time_input!r}")
        if self.time_input and self.dae_backbone != "mlp":
            raise ValueError("time_input needs dae_backbone 'mlp'")
        if self.state_input not in STATE_INPUTS:
            raise ValueError(f"state_input must be one of {list(STATE_INPUTS)}; got {self.state_input!r}")
        if self.state_input == "no_position" and self.action_space != "tcp":
            raise ValueError("state_input 'no_position' needs action_space 'tcp' (a joint state has no TCP rotation)")

    @property
    def arm_state_dim(self) -> int:
        """Per-arm state width: 7 joints + gripper (8), + the TCP pose (9) in task space."""
        return 8 + (9 if self.action_space == "tcp" else 0)

    @property
    def dae_state_dim(self) -> int:
        """Per-arm state width the DAE reads: the arm state, + the elapsed-time feature with `time_input`."""
        return self.arm_state_dim + (1 if self.time_input else 0)

    @property
    def arm_action_dim(self) -> int:
        """Per-arm action width: 7 joint targets + gripper (8), or a TCP pose (9) + gripper (10)."""
        return 10 if self.action_space == "tcp" else 8

    @property
    def gripper_index(self) -> int:
        """Index of the gripper command in a per-arm action."""
        return self.arm_action_dim - 1


@dataclass(frozen=True)
class TrainConfig:
    """Training schedule: encoder pretrain → feature cache → heads (router, DAE, progress)."""

    seed: int = 0  # seeds the split, init, batches, flow noise
    held_out_fraction: float = 0.1  # trajectory-level held-out share (paper: 10%)
    # The defaults are the shipped recipe, sized to train in well under an hour on the 2-core
    # CPU machine (README: "Training"), not the longest schedule that would still improve.
    pretrain_steps: int = 300  # optimiser steps of encoder pretraining (then frozen)
    pretrain_batch: int = 64  # frames per pretraining batch
    pretrain_lr: float = 1e-3  # AdamW learning rate of pretraining
    pretrain_progress: bool = False  # also regress normalised trajectory time t/(T-1) in pretraining
    pretrain_relative: bool = False  # also regress each prop's offset from each TCP, squashed (tanh of offset / 5 cm):
    #   most precise where a grasp needs it (needs the G1 demos' 22-number target layout)
    pretrain_tea: bool = False  # also regress the poured tea's share (the G1 targets' last number): the frozen
    #   features then carry how full the drawn cup is, which a pour's end depends on
    pretrain_lr_schedule: str = "constant"  # "constant" | "cosine" (to 5% of pretrain_lr at pretrain_steps)
    pretrain_shift: int = 0  # random shift of each view by up to this many pixels in pretraining (0 = none)
    head_steps: int = 3000  # optimiser steps of the heads on cached features
    head_batch: int = 128  # samples per head batch
    balance_tasks: bool = False  # draw each head sample's task uniformly, then a frame of it (short tasks such as
    #   bottle_grasping, ~100 steps, are otherwise seen a quarter as often as ~350-step ones); False = uniform frames
    aux_batch: int = 0  # > 0: the router and progress head train on only this many of each batch's samples
    #   (half the heads' compute at 256; they converge long before the DAE); 0 = the whole batch
    head_lr: float = 3e-4  # AdamW learning rate of the heads (peak, with head_lr_schedule)
    head_lr_schedule: str = "constant"  # "constant" | "cosine" (decays to 5% of head_lr at head_steps)
    state_noise_std: float = 0.0  # std of Gaussian noise on the input joint states during head training [rad]
    time_jitter: float = 0.0  # with model.time_input: each head sample's elapsed-steps input is scaled by
    #   exp(U(-j, j)) in training (0 = exact), so the clock tells the phase only roughly and the views must tell the rest
    weight_decay: float = 1e-4  # AdamW weight decay (both stages)
    route_weight: float = 1.0  # weight of L_route in the head loss
    progress_weight: float = 1.0  # weight of the progress regression loss
    val_every: int = 500  # head steps between validations on the held-out split
    checkpoint_every: int = 500  # head steps between resumable checkpoints
    threads: int = 2  # torch intra-op threads (2 cores; use 1 when the simulator shares the machine)
    tasks: tuple[str, ...] = ()  # train (and hold out) only episodes of these tasks; () = every task
    pretrain_frames: int = 6000  # frames sampled (seeded) from the training episodes for encoder pretraining
    frame_stride: int = 1  # cache (train the heads on) every this many steps of an episode
    episodes_per_task: int = 0  # train the heads on at most this many training episodes per task; 0 = all

    def __post_init__(self) -> None:
        _positive(self, "pretrain_batch", "head_steps", "head_batch", "val_every", "checkpoint_every", "threads",
                  "pretrain_frames", "frame_stride")
        if not isinstance(self.balance_tasks, bool):
            raise ValueError(f"balance_tasks must be a bool; got {self.balance_tasks!r}")
        if not isinstance(self.aux_batch, int) or isinstance(self.aux_batch, bool) or self.aux_batch < 0:
            raise ValueError(f"aux_batch must be an int >= 0; got {self.aux_batch!r}")
        if not isinstance(self.pretrain_steps, int) or self.pretrain_steps < 0:
            raise ValueError(f"pretrain_steps must be an int >= 0; got {self.pretrain_steps!r}")
        if not (0.0 <= self.held_out_fraction < 1.0):
            raise ValueError(f"held_out_fraction must be in [0, 1); got {self.held_out_fraction}")
        for n in ("pretrain_lr", "head_lr"):
            if not getattr(self, n) > 0:
                raise ValueError(f"{n} must be > 0; got {getattr(self, n)}")
        if not isinstance(self.pretrain_relative, bool):
            raise ValueError(f"pretrain_relative must be a bool; got {self.pretrain_relative!r}")
        if self.pretrain_lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"pretrain_lr_schedule must be one of {list(LR_SCHEDULES)}; "
                             f"got {self.pretrain_lr_schedule!r}")
        if not isinstance(self.pretrain_shift, int) or isinstance(self.pretrain_shift, bool) or not (
                0 <= self.pretrain_shift <= 8):
            raise ValueError(f"pretrain_shift must be an int in [0, 8]; got {self.pretrain_shift!r}")
        if not isinstance(self.pretrain_tea, bool):
            raise ValueError(f"pretrain_tea must be a bool; got {self.pretrain_tea!r}")
        if not isinstance(self.pretrain_progress, bool):
            raise ValueError(f"pretrain_progress must be a bool; got {self.pretrain_progress!r}")
        if not isinstance(self.episodes_per_task, int) or self.episodes_per_task < 0:
            raise ValueError(f"episodes_per_task must be an int >= 0; got {self.episodes_per_task!r}")
        if not isinstance(self.tasks, tuple) or not all(isinstance(t, str) for t in self.tasks):
            raise ValueError(f"tasks must be a tuple of task names; got {self.tasks!r}")
        unknown = [t for t in self.tasks if t not in TASK_NAMES]
        if unknown:
            raise ValueError(f"tasks: unknown {unknown}; valid tasks: {list(TASK_NAMES)}")
        if self.head_lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"head_lr_schedule must be one of {list(LR_SCHEDULES)}; got {self.head_lr_schedule!r}")
        for n in ("weight_decay", "route_weight", "progress_weight", "state_noise_std", "time_jitter"):
            if getattr(self, n) < 0:
                raise ValueError(f"{n} must be >= 0; got {getattr(self, n)}")


@dataclass(frozen=True)
class TaoDaConfig:
    """A named pair of model and training configs: what `load(name)` returns."""

    name: str  # registry name, recorded in checkpoints
    model: ModelConfig = field(default_factory=ModelConfig)  # architecture
    train: TrainConfig = field(default_factory=TrainConfig)  # schedule

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty str; got {self.name!r}")
        if not isinstance(self.model, ModelConfig):
            raise ValueError(f"model must be a ModelConfig; got {type(self.model).__name__}")
        if not isinstance(self.train, TrainConfig):
            raise ValueError(f"train must be a TrainConfig; got {type(self.train).__name__}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TaoDaConfig":
        """Inverse of `to_dict`; unknown or invalid fields raise `ConfigError`."""
        try:
            model = _build(ModelConfig, data.get("model", {}), "model")
            train = _build(TrainConfig, data.get("train", {}), "train")
            extra = set(data) - {"name", "model", "train"}
            if extra:
                raise ConfigError(f"unknown config field(s): {sorted(extra)}")
            return cls(name=data["name"], model=model, train=train)
        except KeyError as exc:
            raise ConfigError(f"config is missing field {exc.args[0]!r}") from None
        except (ValueError, TypeError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"invalid config: {exc}") from None


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    extra = set(data) - names
    if extra:
        raise ConfigError(f"unknown {where} config field(s): {sorted(extra)}")
    # JSON has no tuples: tuple-typed fields (TrainConfig.tasks) come back as lists.
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def _variant(name: str, variant: str, tasks: tuple[str, ...] = (), pretrain_steps: int = 2000,
             head_steps: int = 4000) -> TaoDaConfig:
    # The shipped recipe (README: "Training TAO-DA"). The dataclass defaults stay those of the
    # first shipped checkpoint so that its config.json, which predates the newer fields, still
    # loads as what it was; the recipe's values live here.
    #   - action tokens of 4 steps: 5 tokens per tower instead of 17, ~2x the samples/s;
    #   - the encoder also regresses trajectory time, 2000 pretraining steps instead of 300;
    #   - 4000 head steps of 256 at a cosine-decayed 1e-3 (~24 epochs; 3000 x 128 was ~9).
    return TaoDaConfig(
        name=name,
        model=ModelConfig(variant=variant, action_patch=4),
        train=TrainConfig(pretrain_steps=pretrain_steps, pretrain_progress=True, head_steps=head_steps, head_batch=256,
                          head_lr=1e-3, head_lr_schedule="cosine", threads=1, tasks=tasks),
    )


HEAD_STEPS_TCP = 60000
"""Head steps of the task-space recipe."""


def _tcp_variant(name: str, variant: str, tasks: tuple[str, ...] = (), head_steps: int = HEAD_STEPS_TCP) -> TaoDaConfig:
    # The task-space recipe (README: "Training TAO-DA"): TCP-pose actions turned into joints by the
    # robot's IK, MLP DAE towers on cached features of an encoder pretrained to localise the task's
    # props and each prop's offset from each hand (from E_VL; cosine rate), instructions never truncated (the longest G1 instruction is 18 words).
    # Heads: many passes over the data (FACTS: a light head must see the data hundreds of times),
    # tasks drawn equally often, the router and progress head on a quarter of each batch, two threads.
    # The DAE reads the policy's own count of the steps it has executed (time_input): measured in the README.
    return TaoDaConfig(
        name=name,
        model=ModelConfig(variant=variant, action_space="tcp", dae_backbone="mlp", max_text_tokens=20,
                          pretrain_from_vl=True, mlp_hidden=256, mlp_layers=3, time_input=True),
        train=TrainConfig(pretrain_steps=2500, pretrain_progress=True, pretrain_relative=True, pretrain_lr_schedule="cosine",
                          pretrain_frames=40000, frame_stride=2,
                          head_steps=head_steps, head_batch=256, head_lr=1e-3, head_lr_schedule="cosine",
                          balance_tasks=True, aux_batch=64, val_every=2000, checkpoint_every=2000, threads=2,
                          tasks=tasks),
    )


BIMANUAL_TASKS = ("collaborative_tea", "desktop_organization", "take_from_courier")
"""The G1 tasks with dual-arm demonstrations (the dual-to-single transfer study trains on these only)."""


def _tiny_test() -> TaoDaConfig:
    # Small enough for unit tests: a few seconds per training stage on one thread.
    return TaoDaConfig(
        name="tiny_test",
        model=ModelConfig(variant="dual_tower", conv_channels=8, num_keypoints=8, tokens_per_view=2, vl_dim=32,
                          vl_layers=1, vl_heads=2, max_text_tokens=8, hash_buckets=64, dit_dim=32, dit_layers=1,
                          dit_heads=2, flow_steps=4, router_hidden=32, progress_hidden=32),
        train=TrainConfig(pretrain_steps=10, pretrain_batch=8, head_steps=20, head_batch=16, val_every=10,
                          checkpoint_every=10, threads=1),
    )


REGISTRY: dict[str, Callable[[], TaoDaConfig]] = {
    "dual_tower_default": lambda: _variant("dual_tower_default", "dual_tower"),
    "dual_mask_default": lambda: _variant("dual_mask_default", "dual_mask"),
    "single_tower_default": lambda: _variant("single_tower_default", "single_tower"),
    # Dual-to-single transfer: bimanual demonstrations only (encoder included); 1000 pretraining and
    # 2000 head steps, as its frames are a sixth of the full set (~60 epochs of the heads).
    "dual_tower_bimanual": lambda: _variant("dual_tower_bimanual", "dual_tower", BIMANUAL_TASKS, 1000, 2000),
    "dual_tower_tcp": lambda: _tcp_variant("dual_tower_tcp", "dual_tower"),
    "dual_mask_tcp": lambda: _tcp_variant("dual_mask_tcp", "dual_mask"),
    "single_tower_tcp": lambda: _tcp_variant("single_tower_tcp", "single_tower"),
    "tiny_tcp_test": lambda: dataclasses.replace(
        _tiny_test(), name="tiny_tcp_test",
        model=dataclasses.replace(_tiny_test().model, action_space="tcp", dae_backbone="mlp", mlp_hidden=64,
                                  mlp_layers=1, pretrain_from_vl=True, max_text_tokens=20)),
    "tiny_test": _tiny_test,
}
"""Every named config. The default TAO-DA model is "dual_tower_default" (paper)."""

DEFAULT_CONFIG = "dual_tower_default"


def with_overrides(config: TaoDaConfig, overrides: list[str]) -> TaoDaConfig:
    """``config`` with fields set from ``SECTION.FIELD=VALUE`` strings (VALUE is JSON; a bare word is a
    string); the result is named ``NAME+SECTION.FIELD=VALUE+...`` so its checkpoint says what it is."""
    import json

    data = config.to_dict()
    for item in overrides:
        key, sep, raw = item.partition("=")
        section, dot, name = key.partition(".")
        if not sep or not dot or section not in ("model", "train"):
            raise ConfigError(f"--set {item!r}: expected model.FIELD=VALUE or train.FIELD=VALUE")
        if name not in data[section]:
            close = difflib.get_close_matches(name, list(data[section]), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"--set {item!r}: {section} config has no field {name!r}{hint}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        data[section][name] = value
    data["name"] = "+".join([config.name, *overrides])
    return TaoDaConfig.from_dict(data)


def load(name: str) -> TaoDaConfig:
    """Return the config registered as `name`; an unknown name raises `ConfigError`
    listing the valid names and the closest match."""
    factory = REGISTRY.get(name)
    if factory is None:
        close = difflib.get_close_matches(name, list(REGISTRY), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown config {name!r}; valid names: {sorted(REGISTRY)}{hint}")
    return factory()
