"""Config registry and validation."""

from __future__ import annotations

import dataclasses

import pytest

from taoda_policy.config import REGISTRY, ModelConfig, TaoDaConfig, TrainConfig, load
from taoda_policy.errors import ConfigError


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registered_config_builds_and_round_trips(name):
    cfg = load(name)
    assert cfg.name == name
    assert TaoDaConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.name = "x"  # type: ignore[misc]


def test_unknown_name_lists_names_and_close_match():
    with pytest.raises(ConfigError) as exc:
        load("dual_tower_defualt")
    assert str(exc.value) == (f"unknown config 'dual_tower_defualt'; valid names: {sorted(REGISTRY)}; "
                              f"did you mean 'dual_tower_default'?")


@pytest.mark.parametrize("kwargs,message", [
    ({"variant": "triple"}, "variant must be one of ['single_tower', 'dual_mask', 'dual_tower']; got 'triple'"),
    ({"horizon": 8}, "horizon must be >= 16 (the simulator interface); got 8"),
    ({"dit_dim": 30}, "dit_dim (30) must be divisible by dit_heads (4)"),
    ({"tau_hold": 1.5}, "tau_hold must be in [0, 1]; got 1.5"),
    ({"exec_steps": 20}, "exec_steps (20) must be <= horizon (16)"),
])
def test_model_config_validation(kwargs, message):
    with pytest.raises(ValueError) as exc:
        ModelConfig(**kwargs)
    assert str(exc.value) == message


def test_train_config_validation():
    with pytest.raises(ValueError) as exc:
        TrainConfig(held_out_fraction=1.0)
    assert str(exc.value) == "held_out_fraction must be in [0, 1); got 1.0"


def test_from_dict_rejects_unknown_fields():
    d = load("tiny_test").to_dict()
    d["model"]["dit_width"] = 3
    with pytest.raises(ConfigError) as exc:
        TaoDaConfig.from_dict(d)
    assert str(exc.value) == "unknown model config field(s): ['dit_width']"
