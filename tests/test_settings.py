"""Workflow settings resolved from the config: the FMNet baseline's capped schedule."""

from surfmnet.workflow.settings import capped_schedule


def test_cap_is_added_to_a_preset_without_a_budget():
    preset = {"name": "cpu", "n_steps": 8000, "max_seconds": None}
    capped = capped_schedule(preset, 900)
    assert capped == {"name": "cpu", "n_steps": 8000, "max_seconds": 900}
    assert preset["max_seconds"] is None  # the preset itself is not changed


def test_the_smaller_of_the_two_budgets_wins():
    assert capped_schedule({"max_seconds": 600}, 900)["max_seconds"] == 600
    assert capped_schedule({"max_seconds": 1200}, 900)["max_seconds"] == 900
    assert capped_schedule({"n_steps": 10}, 900)["max_seconds"] == 900


def test_no_cap_keeps_the_preset():
    preset = {"n_steps": 10, "max_seconds": 300}
    assert capped_schedule(preset, None) == preset
    assert "max_seconds" not in capped_schedule({"n_steps": 10}, None)


def test_schedule_fields_of_the_schema_are_train_config_fields_with_the_same_defaults():
    from pathlib import Path

    import yaml

    from surfmnet.methods.train_config import SCHEDULE_KEYS, TrainConfig, configs_from_workflow

    schema = yaml.safe_load((Path(__file__).resolve().parents[1] / "workflow/schemas/config.schema.yaml").read_text())
    fields = schema["properties"]["presets"]["additionalProperties"]["properties"]
    assert set(SCHEDULE_KEYS) <= set(fields)
    defaults = TrainConfig()
    for name in ("lr_schedule", "warmup_steps", "lr_min_fraction", "monitor_every", "patience"):
        assert fields[name]["default"] == getattr(defaults, name), name  # off by default: runs unchanged
    preset = {"batch_size": 2, "n_steps": 10, "lr": 1e-3, "n_samples": 100, "lr_schedule": "cosine",
              "warmup_steps": 3, "monitor_every": 5, "patience": 2}
    _, train_config = configs_from_workflow({}, preset, 0, "shot", "cpu", overrides={"lr_min_fraction": 0.1})
    assert (train_config.lr_schedule, train_config.warmup_steps, train_config.lr_min_fraction,
            train_config.monitor_every, train_config.patience) == ("cosine", 3, 0.1, 5, 2)
