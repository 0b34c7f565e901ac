"""Study reports: ablation ranks against the paper, K plot, loss/error correlation."""

import csv
import json

import numpy as np
import pytest

from surfmnet.evaluation.studies import (
    ablation_report,
    correlation_report,
    k_sensitivity_report,
    rank_agreement,
    training_report,
)
from surfmnet.workflow.study_specs import ABLATION_VARIANTS, describe_schedule


def _eval_dir(root, name, mean):
    """An evaluation folder whose errors have the given mean (a constant error per point)."""
    folder = root / name
    folder.mkdir(parents=True)
    np.savez(folder / "errors.npz", errors=np.full(50, mean))
    return folder


PAPER = {"ablation": {name: 0.01 * (i + 1) for i, name in enumerate(ABLATION_VARIANTS)}, "note": "test"}


def _curve(root, name, means_by_step):
    """A curve.json of evaluate_snapshots: one row per snapshot, the final model last."""
    path = root / f"{name}.json"
    path.write_text(json.dumps([{"step": step, "seconds": 1.0, "mean": m, "p95": 2 * m, "max": 3 * m, "eval": ""}
                                for step, m in means_by_step]))
    return path


@pytest.mark.parametrize("order, rho", [(1, 1.0), (-1, -1.0)])
def test_ablation_ranks_follow_the_errors_and_compare_with_the_paper(tmp_path, order, rho):
    names = list(ABLATION_VARIANTS)
    means = [0.1 + order * 0.01 * i for i in range(len(names))]
    # half-way, the ranking is the final one but for the first two variants, swapped
    midway = [m + 0.1 for m in means]
    midway[0], midway[1] = midway[1], midway[0]
    curves = {n: _curve(tmp_path, f"v{i}", [(100, 0.5), (125, mid), (250, m)])
              for i, (n, m, mid) in enumerate(zip(names, means, midway))}
    schedule = describe_schedule({"name": "quick", "n_steps": 250, "batch_size": 4, "n_samples": 600},
                                 k_eig=30, n_pairs=60)
    rows = ablation_report(tmp_path / "a.md", tmp_path / "a.csv", curves, PAPER, "toy", schedule=schedule,
                           out_png=tmp_path / "a.png")
    expected_rank = list(range(1, 10)) if order == 1 else list(range(9, 0, -1))
    assert [r["rank"] for r in rows] == expected_rank
    swapped = expected_rank.copy()
    swapped[0], swapped[1] = swapped[1], swapped[0]
    assert [r["midway_rank"] for r in rows] == swapped
    assert [r["paper_rank"] for r in rows] == list(range(1, 10))
    md = (tmp_path / "a.md").read_text()
    assert f"correlation of our ordering with the paper's: {rho:.2f}" in md
    stability = 1 - 6 * 2 / (9 * (81 - 1))  # Spearman with one adjacent swap
    assert f"ordering at step 125 with the final one: {stability:.2f}" in md
    assert "250 steps x 4 pairs x 600 vertices, K = 30, 60 validation pairs" in md
    assert (tmp_path / "a.png").stat().st_size > 1000
    with open(tmp_path / "a.csv") as fh:
        table = list(csv.DictReader(fh))
    assert float(table[0]["mean"]) == pytest.approx(means[0])
    assert float(table[0]["midway_mean"]) == pytest.approx(midway[0])


def test_rank_agreement_ignores_variants_without_a_published_number():
    assert rank_agreement([0.3, 0.1, 0.2, 0.5], [3.0, 1.0, 2.0, None]) == pytest.approx(1.0)
    assert rank_agreement([0.3, 0.1], [3.0, 1.0]) is None
    assert rank_agreement([0.3, float("nan"), 0.2, 0.1], [3.0, 1.0, 2.0, 1.5]) == pytest.approx(1.0)


def test_k_sensitivity_rows_are_sorted_by_k(tmp_path):
    dirs = {120: _eval_dir(tmp_path, "k120", 0.3), 20: _eval_dir(tmp_path, "k20", 0.1),
            50: _eval_dir(tmp_path, "k50", 0.2)}
    rows = k_sensitivity_report(tmp_path / "k.png", tmp_path / "k.csv", dirs, "toy", schedule="preset `quick`")
    assert [(r["k"], round(r["mean"], 6)) for r in rows] == [(20, 0.1), (50, 0.2), (120, 0.3)]
    assert (tmp_path / "k.png").stat().st_size > 1000


def test_correlation_of_a_loss_that_tracks_the_error(tmp_path):
    log = tmp_path / "train.csv"
    steps = np.arange(1, 101)
    loss = 1e6 * np.exp(-steps / 30)
    with open(log, "w") as fh:
        fh.write("step,seconds,total\n")
        fh.writelines(f"{s},{s * 0.1},{v}\n" for s, v in zip(steps, loss))
    evals = {s: _eval_dir(tmp_path, f"s{s}", 0.05 + 0.3 * np.exp(-s / 30)) for s in (20, 40, 60, 80, 100)}
    # the last snapshot's per-pair errors, and per-pair losses in the reverse order of the errors
    pairs = [("a", "b"), ("a", "c"), ("b", "c"), ("b", "d")]
    with open(evals[100] / "pairs.csv", "w") as fh:
        fh.write("source,target,mean,p95,max,seconds_test,seconds_post\n")
        fh.writelines(f"{s},{t},{0.1 * (i + 1)},0,0,0,0\n" for i, (s, t) in enumerate(pairs))
    pair_loss = {p: 10.0 ** (4 - i) for i, p in enumerate(pairs)}
    result = correlation_report(tmp_path / "c.png", tmp_path / "c.json", log, evals, "toy", pair_loss=pair_loss)
    assert result["spearman_rho"] == pytest.approx(1.0)
    assert result["pearson_r"] > 0.9
    assert result["per_pair"]["spearman_rho"] == pytest.approx(-1.0) and result["per_pair"]["step"] == 100
    assert json.loads((tmp_path / "c.json").read_text())["steps"] == [20, 40, 60, 80, 100]


def _pairs_eval(root, name, pair_means, n_points=10):
    """An eval folder with pairs.csv and errors.npz: each pair's errors are constant at its mean."""
    folder = root / name
    folder.mkdir(parents=True)
    with open(folder / "pairs.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["source", "target", "mean"])
        writer.writeheader()
        writer.writerows({"source": a, "target": b, "mean": m} for (a, b), m in pair_means.items())
    np.savez(folder / "errors.npz", errors=np.repeat(list(pair_means.values()), n_points),
             pairs=np.asarray([f"{a}__{b}" for a, b in pair_means]))
    return folder


def test_protocol_report_pools_over_points_and_quotes_published_figures(tmp_path):
    from surfmnet.evaluation.studies import protocol_report

    ours = _pairs_eval(tmp_path, "ours", {("a", "b"): 0.02, ("a", "c"): 0.04})
    ordered = _pairs_eval(tmp_path, "ordered", {("a", "a"): 0.0, ("a", "b"): 0.03, ("b", "a"): 0.03})
    rows = protocol_report(tmp_path / "p.md", tmp_path / "p.csv", {"m": ours}, {"m": ordered}, "d",
                           published={"X": {"value": 0.016, "source": "somewhere"}})
    assert rows[0]["ours_mean"] == pytest.approx(0.03) and rows[0]["ulrssm_mean"] == pytest.approx(0.02)
    assert rows[0]["ours_pairs"] == 2 and rows[0]["ulrssm_pairs"] == 3
    text = (tmp_path / "p.md").read_text()
    assert "| m (measured) | 30.0 | 20.0 |" in text and "X (quoted: somewhere; protocol not stated)" in text and "16.0" in text


def test_remeshing_report_compares_the_pairs_both_datasets_hold(tmp_path):
    from surfmnet.evaluation.studies import remeshing_report

    reference = _pairs_eval(tmp_path, "ref", {("a", "b"): 0.02, ("a", "c"): 0.04, ("b", "c"): 0.5})
    variant = _pairs_eval(tmp_path, "var", {("a", "b"): 0.03, ("a", "c"): 0.06})
    rows = remeshing_report(tmp_path / "r.md", tmp_path / "r.csv", {"m": reference}, {"v": {"m": variant}}, "d",
                            descriptions={"v": "graded remeshing"})
    assert rows[0]["n_pairs"] == 2 and rows[0]["reference"] == pytest.approx(0.03)
    assert rows[0]["ratio"] == pytest.approx(1.5)
    assert "graded remeshing" in (tmp_path / "r.md").read_text()
    assert rows[0]["genus"] == ""  # no meshes given
    with pytest.raises(ValueError, match="no test pair in common"):
        remeshing_report(tmp_path / "r2.md", tmp_path / "r2.csv", {"m": reference},
                         {"v": {"m": _pairs_eval(tmp_path, "other", {("x", "y"): 0.1})}}, "d")


def test_remeshing_report_gives_the_genus_of_each_dataset_s_meshes(tmp_path):
    import trimesh

    from surfmnet.cache import FORMAT_VERSION, write_h5
    from surfmnet.evaluation.studies import remeshing_report

    def cached(name, mesh):
        path = tmp_path / f"{name}.h5"
        write_h5(path, {"faces": np.asarray(mesh.faces)}, {"format_version": FORMAT_VERSION})
        return path

    sphere = trimesh.creation.icosphere(subdivisions=2)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    reference = _pairs_eval(tmp_path, "ref", {("a", "b"): 0.02})
    variant = _pairs_eval(tmp_path, "var", {("a", "b"): 0.08})
    rows = remeshing_report(tmp_path / "r.md", tmp_path / "r.csv", {"m": reference}, {"v": {"m": variant}}, "d",
                            meshes={"d": [cached("a", sphere), cached("b", sphere)],
                                    "v": [cached("va", sphere), cached("vb", torus)]})
    assert rows[0]["genus"] == "0-1"
    text = (tmp_path / "r.md").read_text()
    assert "(0 on d)" in text and "| 4.00 | 0-1 |" in text


def test_training_report_ranks_variants_by_their_final_model_and_reads_steps_from_the_log(tmp_path):
    # variant b ends best although its first snapshot is the worst; a was stopped early at step 200
    curves = {"a": _curve(tmp_path, "a", [(100, 0.05), (200, 0.04)]),
              "b": _curve(tmp_path, "b", [(100, 0.09), (300, 0.03)])}
    logs = {}
    for name, (steps, seconds) in {"a": (400, 80.0), "b": (300, 30.0)}.items():
        logs[name] = tmp_path / f"{name}.csv"
        logs[name].write_text("step,seconds,total\n" + "".join(f"{k},{seconds * k / steps},1.0\n"
                                                                 for k in range(100, steps + 1, 100)))
    out_md, out_csv, out_png = tmp_path / "t.md", tmp_path / "t.csv", tmp_path / "t.png"
    rows = training_report(out_md, out_csv, out_png, curves, {"b": {"lr": 0.003}}, logs, "toy",
                           schedule="`study` preset", study="schedule")
    by = {r["variant"]: r for r in rows}
    assert by["b"]["rank"] == 1 and by["a"]["rank"] == 2
    assert by["a"]["steps"] == 400 and by["a"]["model_step"] == 200  # the kept checkpoint, not the last step
    assert by["a"]["seconds_per_step"] == pytest.approx(0.2) and by["b"]["minutes"] == pytest.approx(0.5)
    table = out_md.read_text()
    assert table.index("`b`") < table.index("`a`") and "| 30.0 |" in table and '{"lr": 0.003}' in table
    assert "Schedule: `study` preset." in table and "for its own number of steps" in table
    with open(out_csv) as fh:
        assert [r["variant"] for r in csv.DictReader(fh)] == ["a", "b"]
    assert out_png.stat().st_size > 0
