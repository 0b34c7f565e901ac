"""Tests of surfmnet.methods.train_config: the learning-rate schedule, and the workflow schema's
model and preset fields against the dataclasses (same names, same defaults)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from helpers import quick_config

from surfmnet.methods.surfmnet import SurfmnetConfig
from surfmnet.methods.train_config import (
    MODEL_KEYS,
    NOT_MODEL_KEYS,
    SCHEDULE_KEYS,
    TrainConfig,
    configs_from_run,
    learning_rate,
)
from surfmnet.specs import RunSpec

SCHEMA = Path(__file__).resolve().parents[1] / "workflow/schemas/config.schema.yaml"


def _plain(value):
    """Dataclass defaults as the YAML schema writes them (tuples are lists)."""
    return list(value) if isinstance(value, tuple) else value


def _defaults(cls) -> dict:
    return {f.name: _plain(f.default) for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def test_learning_rate_schedule_values():
    lr, n, warm, floor = 1e-3, 110, 10, 0.01
    cosine = dict(n_steps=n, lr=lr, schedule="cosine", warmup_steps=warm, min_fraction=floor)
    assert learning_rate(0, **cosine) == 0.0
    assert learning_rate(5, **cosine) == pytest.approx(lr / 2)
    assert learning_rate(warm, **cosine) == pytest.approx(lr)  # end of the warm-up
    assert learning_rate(warm + (n - warm) // 2, **cosine) == pytest.approx(lr * (floor + (1 - floor) / 2))
    assert learning_rate(n, **cosine) == pytest.approx(lr * floor)
    assert learning_rate(n + 50, **cosine) == pytest.approx(lr * floor)  # past the end: the floor
    assert learning_rate(warm + 1, **cosine) > learning_rate(warm + 2, **cosine)
    constant = dict(n_steps=n, lr=lr, schedule="constant", min_fraction=floor)
    assert all(learning_rate(k, **constant, warmup_steps=0) == lr for k in (0, 1, 50, n))  # no warm-up: lr itself
    assert learning_rate(3, **constant, warmup_steps=6) == pytest.approx(lr / 2)
    assert learning_rate(6, **constant, warmup_steps=6) == lr == learning_rate(n, **constant, warmup_steps=6)
    with pytest.raises(ValueError, match="lr_schedule"):
        learning_rate(1, n, lr, schedule="step", warmup_steps=0, min_fraction=floor)
    with pytest.raises(ValueError, match="lr_schedule"):
        quick_config(lr_schedule="linear")


def test_model_keys_are_the_config_fields_the_workflow_sets():
    names = [f.name for f in dataclasses.fields(SurfmnetConfig)]
    assert set(MODEL_KEYS) | set(NOT_MODEL_KEYS) == set(names) and not set(MODEL_KEYS) & set(NOT_MODEL_KEYS)


def test_schema_model_and_preset_fields_are_the_dataclass_fields_with_their_defaults():
    schema = yaml.safe_load(SCHEMA.read_text())
    props, defs = schema["properties"], schema["$defs"]
    model_defaults, train_defaults = _defaults(SurfmnetConfig), _defaults(TrainConfig)
    # every model field once in $defs/model, every schedule field once in $defs/schedule, neither with a default
    assert set(defs["model"]["properties"]) == set(MODEL_KEYS)
    assert set(defs["schedule"]["properties"]) == set(SCHEDULE_KEYS)
    for name, field in {**defs["model"]["properties"], **defs["schedule"]["properties"]}.items():
        assert "default" not in field, f"$defs: {name} (a preset, diffusion.model or a study variant would get it)"
    # the `model` section: every field with the dataclass default
    model = props["model"]["properties"]
    assert set(model) == set(MODEL_KEYS)
    for name in MODEL_KEYS:
        assert model[name]["default"] == model_defaults[name], f"model.{name}"
    # presets: the schedule fields, each with TrainConfig's default or required; model fields get no default
    preset = props["presets"]["additionalProperties"]
    assert set(preset["properties"]) <= set(SCHEDULE_KEYS)
    for name in SCHEDULE_KEYS:
        if name in preset["properties"]:
            assert preset["properties"][name]["default"] == train_defaults[name], f"presets.<p>.{name}"
        else:
            assert name in preset["required"], f"presets.<p>.{name} has neither a default nor is required"
    # what a run record carries from the train section
    for name in ("descriptor", "device"):
        assert props["train"]["properties"][name]["default"] == train_defaults[name], f"train.{name}"


def test_preset_schedule_fields_reach_the_train_config():
    preset = {"batch_size": 2, "n_steps": 10, "lr": 1e-3, "n_samples": 100, "lr_schedule": "cosine",
              "warmup_steps": 3, "monitor_every": 5, "patience": 2}
    _, train_config = configs_from_run(RunSpec.from_config({}, preset, {"lr_min_fraction": 0.1}, device="cpu"))
    assert (train_config.lr_schedule, train_config.warmup_steps, train_config.lr_min_fraction,
            train_config.monitor_every, train_config.patience) == ("cosine", 3, 0.1, 5, 2)
    with pytest.raises(ValueError, match=r"unknown model or schedule fields \['fmap_eps'\]"):
        configs_from_run(RunSpec.from_config({}, preset, {"fmap_eps": 1e-3}))
