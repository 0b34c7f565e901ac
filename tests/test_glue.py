"""Tests of surfmnet.workflow.glue: a rule's log holds every error, with its traceback."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from surfmnet.errors import InputError
from surfmnet.workflow.glue import run_rule


def _fake_snakemake(log):
    return SimpleNamespace(log=[str(log)], rule="demo")


def test_an_unexpected_error_is_logged_with_its_traceback(tmp_path):
    log = tmp_path / "rule.log"

    def broken():
        raise RuntimeError("the solver fell over")

    with pytest.raises(RuntimeError):
        run_rule(_fake_snakemake(log), broken)
    text = log.read_text()
    assert "rule demo failed: RuntimeError: the solver fell over" in text
    assert "Traceback (most recent call last)" in text and "in broken" in text


def test_a_bad_input_is_one_line_naming_the_file(tmp_path):
    log = tmp_path / "rule.log"

    def bad():
        raise InputError("data/x.off", "mesh has no vertices")

    with pytest.raises(SystemExit) as exit_info:
        run_rule(_fake_snakemake(log), bad)
    assert exit_info.value.code == 1
    assert "bad input: data/x.off: mesh has no vertices" in log.read_text()
    assert "Traceback" not in log.read_text()
