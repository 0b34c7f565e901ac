"""Over-seed summaries of study variants: the groups, their table and their plot."""

import json

import numpy as np
import pytest

from surfmnet.evaluation.seeds import plot_seed_groups, seed_groups, seed_table_lines


def _points(means_by_step):
    """A curve of evaluate_snapshots: one row per snapshot, the final model last."""
    return [{"step": step, "seconds": 1.0, "mean": m, "p95": 2 * m, "max": 3 * m, "eval": ""} for step, m in means_by_step]


def _curve(root, name, means_by_step):
    path = root / f"{name}.json"
    path.write_text(json.dumps(_points(means_by_step)))
    return path


def test_seed_groups_summarise_variants_that_differ_only_in_their_seed(tmp_path):
    # a (seed 0 by default), a1 and a2 are one configuration over three seeds; b differs in lr; c is a alone
    # with another schedule (its curve has no step 200)
    means = {"a": [(100, 0.05), (200, 0.04), (300, 0.030)], "a1": [(100, 0.07), (200, 0.05), (300, 0.032)],
             "a2": [(100, 0.06), (200, 0.06), (300, 0.034)], "b": [(100, 0.09), (300, 0.03)],
             "c": [(100, 0.09), (300, 0.02)]}
    rows = [{"variant": v, "mean": m[-1][1], "curve": json.loads(_curve(tmp_path, v, m).read_text())}
            for v, m in means.items()]
    overrides = {"a": {"n_steps": 300}, "a1": {"n_steps": 300, "seed": 1}, "a2": {"seed": 2, "n_steps": 300},
                 "b": {"lr": 0.003}, "c": {"n_steps": 300, "lr": 0.003, "seed": 1}}
    groups = seed_groups(rows, overrides, default_seed=0)
    assert len(groups) == 1 and groups[0]["variants"] == ["a", "a1", "a2"] and groups[0]["seeds"] == [0, 1, 2]
    assert groups[0]["mean"] == pytest.approx(0.032) and groups[0]["std"] == pytest.approx(0.002)
    assert sorted(groups[0]["at_step"]) == [100, 200, 300]  # the final models are the models at step 300
    assert groups[0]["at_step"][300] == pytest.approx((groups[0]["mean"], groups[0]["std"]))
    assert groups[0]["at_step"][100] == pytest.approx((0.06, 0.01))
    assert seed_groups(rows, overrides, default_seed=5)[0]["seeds"] == [5, 1, 2]


def test_the_over_seeds_table_and_plot_show_each_group_at_its_shared_steps():
    from matplotlib.figure import Figure

    rows = [{"variant": v, "mean": m[-1][1], "curve": _points(m)} for v, m in {
        "a": [(100, 0.05), (200, 0.04), (200, 0.04)], "a_seed1": [(100, 0.07), (200, 0.06), (200, 0.06)]}.items()]
    groups = seed_groups(rows, {"a_seed1": {"seed": 1}})
    lines = seed_table_lines(groups)
    assert any(line.startswith("| `a` | 0, 1 | **50.0 ± 14.1** | 60.0 ± 14.1 | 50.0 ± 14.1 |") for line in lines), lines
    assert seed_table_lines([]) == []
    ax = Figure().subplots()
    plot_seed_groups(ax, groups, "toy")
    (line,) = ax.get_lines()
    np.testing.assert_allclose(line.get_xdata(), [100, 200])
    np.testing.assert_allclose(line.get_ydata(), [0.06, 0.05])
    assert "50.0 ± 14.1" in line.get_label() and len(ax.collections) == 1  # the ± std band
