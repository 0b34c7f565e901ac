"""The result folder ``results/<dataset>/``: summary, tables, curves, runtime, maps.

Details: ``docs/design/evaluation_report.md``.
"""

from __future__ import annotations

import csv
import json
import logging
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from surfmnet.atomic import atomic_path
from surfmnet.evaluation.metrics import summarise_errors
from surfmnet.evaluation.seeds import mean_std
from surfmnet.methods.names import is_method, paper_key, parse_method

logger = logging.getLogger(__name__)


def paper_results() -> dict[str, Any]:
    """Published numbers (one cited data file, surfmnet/data/paper_results.json)."""
    return json.loads(resources.files("surfmnet").joinpath("data/paper_results.json").read_text())


def field_results(dataset: str) -> dict[str, dict[str, Any]]:
    """Published figures of later methods on ``dataset`` (surfmnet/data/field_results.json), as
    ``{name: {"value": float, "protocol": str, "source": str}}``; empty where none are recorded."""
    data = json.loads(resources.files("surfmnet").joinpath("data/field_results.json").read_text())
    return {e["method"]: {k: e[k] for k in ("value", "protocol", "source")}
            for e in data["entries"] if e["dataset"] == dataset}


def build_field_table(dataset: str) -> str:
    """The later methods' published figures on ``dataset``, each with its protocol (quoted, not measured)."""
    rows = field_results(dataset)
    if not rows:
        return ""
    lines = ["", "## Later methods (quoted, not measured here)", "",
             "| Method | Mean | Protocol | Source |", "|---|---:|---|---|"]
    lines += [f"| {name} | {r['value'] * 1e3:.1f} | {r['protocol']} | {r['source']} |" for name, r in rows.items()]
    return "\n".join(lines) + "\n"


def read_benchmark_seconds(paths: Sequence[str | os.PathLike]) -> list[float]:
    """Wall-clock seconds (column ``s``) from Snakemake ``benchmark:`` files."""
    seconds = []
    for path in paths:
        with open(path) as fh:
            rows = list(csv.DictReader(fh, delimiter="\t"))
        if rows:
            seconds.append(float(rows[-1]["s"]))
    return seconds


def preprocess_seconds_per_shape(paths: Sequence[str | os.PathLike]) -> float | None:
    """Mean over shapes of the summed seconds of each shape's preprocessing rules.

    ``paths`` are benchmark files ``.../<rule>/<shape>.tsv``; the shape is the file's stem.
    """
    per_shape: dict[str, float] = {}
    for path in paths:
        seconds = read_benchmark_seconds([path])
        per_shape[Path(path).stem] = per_shape.get(Path(path).stem, 0.0) + (seconds[0] if seconds else 0.0)
    return sum(per_shape.values()) / len(per_shape) if per_shape else None


def error_curve(errors: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Fraction of errors <= each threshold."""
    errors = np.sort(np.asarray(errors, dtype=np.float64))
    return np.searchsorted(errors, thresholds, side="right") / max(len(errors), 1)


def _fmt(x: float | None, scale: float = 1e3) -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x * scale:.2f}"


def _fmt_seeds(stats: Mapping[str, Any], key: str) -> str:
    """``mean ± std`` over seeds (x 1e3) where a statistic comes from more than one seed."""
    if stats.get("n_seeds", 1) > 1 and stats.get(f"{key}_std") is not None:
        return f"{_fmt(stats[key])} ± {_fmt(stats[f'{key}_std'])}"
    return _fmt(stats[key])


def _seeds_note(summary: Mapping[str, Mapping[str, Any]]) -> list[str]:
    counts = sorted({int(st.get("n_seeds", 1)) for st in summary.values()})
    if counts and counts[-1] > 1:
        return ["", f"Trained methods: mean ± standard deviation over {counts[-1]} seeds of each seed's statistic "
                    "(methods that train nothing: one run)."]
    return []


def build_table(dataset: str, summary: Mapping[str, Mapping[str, float]], paper: Mapping[str, Any]) -> str:
    """Markdown table, x 1e-3, ours beside the paper's row for the same method and dataset."""
    column = paper["datasets"].get(dataset)
    lines = [f"# Geodesic error on `{dataset}` (x 10^-3, units of sqrt(area))", ""]
    if column:
        lines.append(f"Published numbers: {column} column of the paper's supplementary table.")
    else:
        lines.append("The paper has no published numbers for this dataset.")
    lines += _seeds_note(summary)
    lines += ["", "| Method | Mean | 95th pct | Max | Paper mean | Paper 95th | Paper max | Ours vs paper (mean) |",
              "|---|---:|---:|---:|---:|---:|---:|---|"]
    for method, stats in summary.items():
        pub = paper["methods"].get(paper_key(method), {}).get(column) if column else None
        if pub:
            ratio = stats["mean"] * 1e3 / pub[0]
            verdict = "matches or beats" if ratio <= 1.0 else f"{ratio:.1f}x the paper's error"
            pub_cells = [f"{v:.2f}" for v in pub]
        else:
            verdict, pub_cells = "no published row", ["–"] * 3
        lines.append(f"| {method} | {_fmt_seeds(stats, 'mean')} | {_fmt_seeds(stats, 'p95')} | "
                     f"{_fmt_seeds(stats, 'max')} | {' | '.join(pub_cells)} | {verdict} |")
    return "\n".join(lines) + "\n"


def _implemented(paper_method: str) -> bool:
    """Whether a paper row is a method this package can run (``fmap_ours_opt`` is ``fmap_ours_opt_<setting>``)."""
    return paper_method == "fmap_ours_opt" or is_method(paper_method)


def build_paper_table(dataset: str, summary: Mapping[str, Mapping[str, float]], paper: Mapping[str, Any]) -> str:
    """Every row of the paper's table for this dataset, our measured row beside it where we ran it."""
    column = paper["datasets"].get(dataset)
    if not column:
        return f"# `{dataset}`\n\nThe paper has no published numbers for this dataset.\n"
    ours_by_key: dict[str, list[str]] = {}
    for method in summary:
        ours_by_key.setdefault(paper_key(method), []).append(method)
    lines = [f"# `{dataset}` against the paper ({column}), x 10^-3", "",
             f"Source: {paper['source']}", *_seeds_note(summary), "",
             "| Paper method | Paper mean / 95th / max | Our method | Our mean / 95th / max | Verdict |",
             "|---|---|---|---|---|"]
    for key, entry in paper["methods"].items():
        if column not in entry:
            continue
        pub = entry[column]
        pub_cell = " / ".join(f"{v:.2f}" for v in pub)
        for method in ours_by_key.get(key, [None]):
            if method is None:
                missing = ("implemented, not in `evaluate.methods` of this run" if _implemented(key)
                           else "not implemented here (needs the authors' third-party code)")
                lines.append(f"| {entry['label']} | {pub_cell} | {missing} | – | – |")
                continue
            st = summary[method]
            ratio = st["mean"] * 1e3 / pub[0]
            verdict = "matches or beats the paper" if ratio <= 1.0 else f"short of the paper: {ratio:.1f}x its mean error"
            lines.append(f"| {entry['label']} | {pub_cell} | {method} | {_fmt_seeds(st, 'mean')} / {_fmt(st['p95'])} / "
                         f"{_fmt(st['max'])} | {verdict} |")
    extra = [m for m in summary if paper_key(m) not in paper["methods"] or column not in paper["methods"][paper_key(m)]]
    for method in extra:
        st = summary[method]
        lines.append(f"| (no published row) | – | {method} | {_fmt_seeds(st, 'mean')} / {_fmt(st['p95'])} / "
                     f"{_fmt(st['max'])} | – |")
    return "\n".join(lines) + "\n"


def build_runtime(dataset: str, device: str, rows: Mapping[str, Mapping[str, float | None]], paper: Mapping[str, Any]) -> str:
    """Markdown runtime table in the paper's columns, ours and the paper's.

    A row's ``adaptation`` (``_tta`` methods: test-time adaptation, mean per pair) gets its own
    column, shown when some row has one; the paper adapted nothing ("–" in its rows)."""
    paper_cols = ["pre-processing", "training", "testing", "post-processing", "total"]
    adapted = any(row.get("adaptation") is not None for row in rows.values())
    cols = paper_cols[:2] + ["adaptation"] * adapted + paper_cols[2:]
    lines = [f"# Runtime on `{dataset}` (seconds)", "",
             f"Ours measured on: **{device}**. Paper: {paper['runtime_seconds']['device']}.", "",
             "Pre-processing: mean per shape (mesh preparation + eigenbasis + descriptors, from the rules' "
             "`benchmark:` files; geodesics are for evaluation only and listed separately). Training: the "
             "train rule's wall time. Testing and post-processing (ICP): mean per pair, in-process timings. "
             + ("Adaptation: the `_tta` methods' test-time adaptation of the network, mean per pair (testing "
                "then covers the adapted network's descriptors and map). " if adapted else "")
             + "Total = sum of the columns (as the paper).", "",
             "| Method | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for method, row in rows.items():
        lines.append(f"| {method} (ours) | " + " | ".join(
            "N/A" if row.get(c) is None else f"{row[c]:.3g}" for c in cols) + " |")
    for method, values in paper["runtime_seconds"].items():
        if method in ("device", "columns"):
            continue
        cells = ["N/A" if v is None else f"{v:g}" for v in values]
        if adapted:
            cells.insert(2, "–")
        lines.append(f"| {method} (paper) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(path: str | os.PathLike, thresholds: np.ndarray, curves: Mapping[str, np.ndarray], title: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4.2), dpi=120)
    ax = fig.subplots()
    # one colour per base method, one line style per refinement, markers for _tta, so 9+ curves stay readable
    bases = list(dict.fromkeys(parse_method(m)["base"] for m in curves))
    styles = {None: "-", "icp": "--", "zo": ":"}
    for method, curve in curves.items():
        spec = parse_method(method)
        ax.plot(thresholds, curve, label=method, lw=1.8, color=f"C{bases.index(spec['base']) % 10}",
                linestyle=styles.get(spec["refine"], "-"), marker="o" if spec["tta"] else None, markevery=10, ms=3)
    ax.set_xlabel("geodesic error (units of sqrt(area))")
    ax.set_ylabel("fraction of correspondences")
    ax.set_xlim(0, thresholds[-1])
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def plot_training_balance(path: str | os.PathLike, log_csv: str | os.PathLike, title: str) -> bool:
    """Each weighted loss term, and its gradient norm w.r.t. the network, against the step.

    Two log-scale panels from a training log (:func:`surfmnet.methods.training.train`): a user sees which term
    steers. A log with a ``val_total`` column (validation monitoring) also shows that loss, dashed, on the
    value panel. Returns False (nothing written) for a log without weighted terms (e.g. FMNet's).
    """
    from matplotlib.figure import Figure

    log = np.genfromtxt(log_csv, delimiter=",", names=True)
    names = log.dtype.names or ()
    terms = [n[: -len("_weighted")] for n in names if n.endswith("_weighted")]
    if not terms or log.size < 2:
        return False
    fig = Figure(figsize=(9, 3.6), dpi=110)
    ax_value, ax_grad = fig.subplots(1, 2)
    steps = np.atleast_1d(log["step"])
    for i, term in enumerate(terms):
        values = np.atleast_1d(log[f"{term}_weighted"])
        ax_value.plot(steps, values, lw=1.0, color=f"C{i}", label=f"w·{term}")
        grad = f"grad_{term}"
        if grad in names:
            g = np.atleast_1d(log[grad])
            keep = np.isfinite(g)
            ax_grad.plot(steps[keep], g[keep], "o-", ms=2.5, lw=1.0, color=f"C{i}", label=f"|d(w·{term})/dθ|")
    if "val_total" in names:
        val = np.atleast_1d(log["val_total"])
        keep = np.isfinite(val)
        ax_value.plot(steps[keep], val[keep], "--", marker="o", ms=2.5, lw=1.2, color="k", label="validation loss")
    for ax, label in ((ax_value, "weighted term"), (ax_grad, "gradient norm w.r.t. the network")):
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        if ax.lines:
            ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return True


def by_method_and_seed(keys: Sequence[Sequence[Any]], paths: Sequence[str | os.PathLike]) -> dict[str, dict[int, Any]]:
    """``[(method, seed), ...]`` and one path each -> ``{method: {seed: path}}`` (the workflow's lists)."""
    if len(keys) != len(paths):
        raise ValueError(f"{len(keys)} (method, seed) keys for {len(paths)} paths")
    out: dict[str, dict[int, Any]] = {}
    for (method, seed), path in zip(keys, paths):
        out.setdefault(str(method), {})[int(seed)] = path
    return out


def seed_statistics(per_seed: Mapping[int, Mapping[str, float]]) -> dict[str, Any]:
    """Mean over seeds of each statistic (mean / p95 / max error of one seed's maps), and the
    standard deviation over seeds (ddof = 1; 0 for one seed) as ``mean_std``, ``p95_std``, ``max_std``."""
    out: dict[str, Any] = {"n_seeds": len(per_seed), "seeds": {int(k): dict(v) for k, v in per_seed.items()}}
    for key in ("mean", "p95", "max"):
        out[key], out[f"{key}_std"] = mean_std([st[key] for st in per_seed.values()])
    return out


def _read_eval(folder: Path) -> tuple[dict[str, Any], list[dict[str, str]], np.ndarray]:
    timing = json.loads((folder / "timing.json").read_text())
    with open(folder / "pairs.csv") as fh:
        rows = list(csv.DictReader(fh))
    return timing, rows, np.load(folder / "errors.npz")["errors"]


def build_report(dataset: str, out_dir: str | os.PathLike, eval_dirs: Mapping[str, Mapping[int, str | os.PathLike]],
                 preprocess_benchmarks: Sequence[str | os.PathLike], geodesic_benchmarks: Sequence[str | os.PathLike],
                 train_benchmarks: Mapping[str, Mapping[int, str | os.PathLike]], curve_max: float,
                 train_logs: Mapping[str, Mapping[int, str | os.PathLike]] | None = None) -> dict[str, Any]:
    """Assemble ``out_dir`` from the evaluation folders and benchmark files.

    Parameters
    ----------
    eval_dirs : method -> seed -> folder written by :func:`surfmnet.evaluation.evaluate.evaluate_method`
        (one seed for methods that train nothing). Each method's mean / p95 / max is the mean over
        its seeds of that seed's statistic, with the standard deviation over seeds beside it
        (:func:`seed_statistics`); the curves pool the errors of every seed.
    preprocess_benchmarks : benchmark TSVs of the per-shape preprocessing rules,
        ``<rule>/<shape>.tsv``: the pre-processing time per shape is the mean over shapes of the
        sum over that shape's rules
    train_benchmarks : model ("surfmnet_sub", "surfmnet_all", "fmnet") -> seed -> benchmark TSV of its
        training rule; the runtime table shows the mean over seeds
    train_logs : model -> seed -> its training log; each SURFMNet model gets ``training_<model>.png``
        from its first seed (:func:`plot_training_balance`)
    """
    out_dir = Path(out_dir)
    with atomic_path(out_dir) as tmp:
        tmp.mkdir()
        paper = paper_results()
        thresholds = np.linspace(0.0, curve_max, 101)

        summary: dict[str, Any] = {"dataset": dataset, "device": None, "methods": {}, "units": "sqrt(area)"}
        error_rows, curves, runtime_rows = [], {}, {}
        pre = preprocess_seconds_per_shape(preprocess_benchmarks)
        for method, by_seed in eval_dirs.items():
            spec = parse_method(method)
            per_seed, pooled, tests, posts, adaptations, n_evaluated = {}, [], [], [], [], 0
            for seed, folder in sorted(by_seed.items()):
                folder = Path(folder)
                timing, rows, errs = _read_eval(folder)
                summary["device"] = timing["device"]
                summary["device_name"] = timing.get("device_name", timing["device"])
                summary.setdefault("warnings", [])
                summary["warnings"] += [w for w in timing.get("warnings", []) if w not in summary["warnings"]]
                if not (tmp / "maps" / method).exists():
                    # a link to the first seed's maps, not a copy: the maps stay in their evaluation folder
                    (tmp / "maps").mkdir(exist_ok=True)
                    os.symlink(os.path.relpath(Path(os.path.abspath(folder)) / "maps",
                                               Path(os.path.abspath(out_dir)) / "maps"), tmp / "maps" / method)
                error_rows += [{"method": method, "seed": seed, **row} for row in rows]
                tests.append(timing["test_seconds_per_pair"])
                posts.append(timing["post_seconds_per_pair"])
                adaptations.append(timing.get("tta_seconds_per_pair") or 0.0)
                if len(errs):
                    per_seed[seed] = summarise_errors(errs)
                    pooled.append(errs)
                    n_evaluated = int(timing["n_evaluated"])
            seeds_trained = train_benchmarks.get(spec["model"], {}) if spec["model"] else {}
            train_s = float(np.mean(read_benchmark_seconds(list(seeds_trained.values())))) if seeds_trained else None
            post = float(np.mean(posts)) if spec["refine"] else None
            test = float(np.mean(tests))
            adaptation = float(np.mean(adaptations)) if spec["tta"] else None  # its own column of runtime.md
            runtime_rows[method] = {"pre-processing": pre, "training": train_s, "adaptation": adaptation,
                                    "testing": test, "post-processing": post,
                                    "total": sum(v for v in (pre, train_s, adaptation, test, post) if v is not None)}
            if per_seed:
                summary["methods"][method] = {**seed_statistics(per_seed), "n_pairs": n_evaluated}
                curves[method] = error_curve(np.concatenate(pooled), thresholds)
            else:
                summary["methods"][method] = {"mean": None, "p95": None, "max": None, "n_pairs": 0,
                                              "note": "no ground truth: maps written, evaluation skipped"}
        evaluated = {m: s for m, s in summary["methods"].items() if s["mean"] is not None}
        if not evaluated:
            summary["evaluation"] = "skipped: the test shapes have no ground truth"
            logger.warning("%s: no ground truth; evaluation skipped (maps are in %s/maps)", dataset, out_dir)
        if geodesic_benchmarks:
            summary["geodesics_seconds_per_shape"] = float(np.mean(read_benchmark_seconds(geodesic_benchmarks)))
        column = paper["datasets"].get(dataset)
        summary["paper"] = {m: dict(zip(("mean", "p95", "max"), [v * 1e-3 for v in paper["methods"][paper_key(m)][column]]))
                            for m in summary["methods"] if column and column in paper["methods"].get(paper_key(m), {})}
        summary["runtime_seconds"] = runtime_rows

        with open(tmp / "summary.json", "w") as fh:
            json.dump(summary, fh, indent=2)
        fields = ["method", "seed", "source", "target", "mean", "p95", "max", "seconds_tta", "seconds_test",
                  "seconds_post"]
        with open(tmp / "errors.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            writer.writerows({k: r.get(k, "") for k in fields} for r in error_rows)
        with open(tmp / "curves.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["threshold", *curves])
            for i, th in enumerate(thresholds):
                writer.writerow([f"{th:.4f}", *(f"{c[i]:.5f}" for c in curves.values())])
        if curves:
            plot_curves(tmp / "curves.png", thresholds, curves, f"{dataset}: correspondence accuracy")
        for model, by_seed in (train_logs or {}).items():
            if by_seed:
                seed, log_csv = min(by_seed.items())
                plot_training_balance(tmp / f"training_{model}.png", log_csv,
                                      f"{dataset}: {model} (seed {seed}), loss balance")
        (tmp / "table.md").write_text(build_table(dataset, evaluated, paper) + build_field_table(dataset))
        (tmp / "paper_table.md").write_text(build_paper_table(dataset, evaluated, paper))
        (tmp / "runtime.md").write_text(build_runtime(dataset, summary.get("device_name") or "?", runtime_rows, paper))
    return summary
