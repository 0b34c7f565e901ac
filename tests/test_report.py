"""Tests of surfmnet.evaluation.report: curves, the tables beside the paper."""

import numpy as np
import pytest

from surfmnet.evaluation.metrics import summarise_errors
from surfmnet.evaluation.report import build_table, error_curve, paper_results


def test_summary_and_curve():
    errors = np.array([0.0, 0.1, 0.2, 0.3])
    stats = summarise_errors(errors)
    assert stats["mean"] == pytest.approx(0.15) and stats["max"] == 0.3
    assert stats["p95"] == pytest.approx(np.percentile(errors, 95))
    curve = error_curve(errors, np.array([0.0, 0.05, 0.1, 0.25, 0.3]))
    np.testing.assert_allclose(curve, [0.25, 0.25, 0.5, 0.75, 1.0])


def test_table_puts_ours_beside_the_paper():
    paper = paper_results()
    table = build_table("faust_remeshed", {"surfmnet_all": {"mean": 0.03712, "p95": 0.1, "max": 1.0}}, paper)
    assert "| surfmnet_all | 37.12 | 100.00 | 1000.00 | 18.56 | 50.25 | 1156.30 | 2.0x the paper's error |" in table
    assert "no published numbers" in build_table("synthetic", {}, paper)


def test_paper_table_lists_every_published_row():
    from surfmnet.evaluation.report import build_paper_table

    paper = paper_results()
    table = build_paper_table("faust_remeshed", {"surfmnet_sub": {"mean": 0.05, "p95": 0.2, "max": 1.0},
                                                 "surfmnet_sub_zo": {"mean": 0.02, "p95": 0.05, "max": 0.9}}, paper)
    assert "| SURFMNet Subset | 92.09 / 493.60 / 1279.40 | surfmnet_sub | 50.00 / 200.00 / 1000.00 | matches or beats" in table
    assert "| BCICP | 31.08 / 64.51 / 1149.90 | not implemented here (needs the authors' third-party code) |" in table
    assert "| FMNet + ICP | 47.53 / 237.30 / 1348.60 | implemented, not in `evaluate.methods` of this run |" in table
    assert "| (no published row) | – | surfmnet_sub_zo |" in table



def test_seed_statistics_are_the_mean_and_spread_over_seeds():
    from surfmnet.evaluation.report import by_method_and_seed, seed_statistics

    per_seed = {0: {"mean": 0.05, "p95": 0.2, "max": 1.0}, 1: {"mean": 0.03, "p95": 0.1, "max": 0.9},
                2: {"mean": 0.04, "p95": 0.15, "max": 1.1}}
    stats = seed_statistics(per_seed)
    assert stats["n_seeds"] == 3 and np.isclose(stats["mean"], 0.04) and np.isclose(stats["mean_std"], 0.01)
    assert np.isclose(stats["max"], 1.0) and np.isclose(stats["p95_std"], 0.05)
    assert seed_statistics({0: per_seed[0]})["mean_std"] == 0.0
    table = build_table("faust_remeshed", {"surfmnet_sub": stats}, paper_results())
    assert "| surfmnet_sub | 40.00 ± 10.00 |" in table and "3 seeds" in table
    keyed = by_method_and_seed([("a", 0), ("a", 1), ("b", 0)], ["x", "y", "z"])
    assert keyed == {"a": {0: "x", 1: "y"}, "b": {0: "z"}}


def test_field_figures_carry_their_protocol_and_source():
    from surfmnet.evaluation.report import build_field_table, field_results

    faust = field_results("faust_remeshed")
    assert faust["ULRSSM"]["value"] == 0.016 and "fine-tuning" in faust["ULRSSM"]["protocol"]
    assert set(field_results("scape_from_faust")) >= {"ULRSSM", "ULRSSM (no fine-tuning)", "DiffZO"}
    table = build_field_table("scape_remeshed")
    assert "quoted, not measured here" in table and "| AttentiveFMaps | 22.0 |" in table
    assert build_field_table("synthetic") == ""
