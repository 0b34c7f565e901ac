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
