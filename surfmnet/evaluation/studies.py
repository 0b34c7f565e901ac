"""The paper's studies: penalty ablation, sensitivity to K, loss/error correlation, texture transfer.

Each study is an opt-in workflow target under ``results/studies/<dataset>/``; this module
turns the evaluation folders and training logs of its variants into tables and plots.
"""

from __future__ import annotations

import csv
import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from surfmnet.atomic import atomic_path
from surfmnet.cache import read_h5
from surfmnet.evaluation.metrics import summarise_errors
from surfmnet.evaluation.seeds import plot_seed_groups, seed_groups, seed_table_lines
from surfmnet.geometry.mesh import genus

logger = logging.getLogger(__name__)

_NO_STATS = {"mean": float("nan"), "p95": float("nan"), "max": float("nan")}


def eval_stats(eval_dir: str | os.PathLike, default: dict[str, float] | None = None) -> dict[str, float] | None:
    """Mean/p95/max over all evaluated points of an evaluation folder, or ``default`` without ground truth."""
    errors = np.load(Path(eval_dir) / "errors.npz")["errors"]
    return summarise_errors(errors) if len(errors) else default


def _subplots(*args, **kwargs):
    """A figure and its axes from matplotlib's object API (no global backend switch, no pyplot state)."""
    from matplotlib.figure import Figure

    size = {k: kwargs.pop(k) for k in ("figsize", "dpi") if k in kwargs}
    fig = Figure(**size)
    return fig, fig.subplots(*args, **kwargs)


def _finish_plot(fig, ax, out_png: str | os.PathLike, schedule: str, *, legend_size: float, legend_loc: str,
                 grid_axis: str = "both", schedule_y: float = 0.99, schedule_size: float = 6.5) -> None:
    """A study plot's common ending: the schedule caption (if any), legend, grid, and the file."""
    if schedule:
        ax.text(0.01, schedule_y, schedule.replace("`", ""), transform=ax.transAxes, va="top",
                fontsize=schedule_size)
    ax.legend(fontsize=legend_size, loc=legend_loc)
    ax.grid(axis=grid_axis, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png)


def rank_agreement(ours: Sequence[float], paper: Sequence[float]) -> float | None:
    """Spearman rank correlation of two error lists (None with fewer than 3 finite pairs)."""
    from scipy.stats import spearmanr

    both = [(o, p) for o, p in zip(ours, paper) if p is not None and np.isfinite(o)]
    if len(both) < 3:
        return None
    return float(spearmanr([o for o, _ in both], [p for _, p in both])[0])


def _midway(curve: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The snapshot of a curve nearest to half its final step (None without one)."""
    final_step = curve[-1]["step"]
    earlier = [r for r in curve[:-1] if r["step"] < final_step]
    return min(earlier, key=lambda r: abs(r["step"] - final_step / 2)) if earlier else None


def ablation_report(out_md: str | os.PathLike, out_csv: str | os.PathLike, curves: Mapping[str, str | os.PathLike],
                    paper: Mapping[str, Any], dataset: str, schedule: str = "",
                    out_png: str | os.PathLike | None = None) -> list[dict[str, Any]]:
    """Table of mean/p95/max per penalty subset, beside the paper's mean error (FAUST).

    ``curves``: per variant, the ``curve.json`` of :func:`evaluate_snapshots` (the final model
    last). Ranks the variants, ours and the paper's, and gives the Spearman correlation of the
    two rankings (the studies run a short schedule, so the ordering is what can be compared),
    and that of our ranking half-way through training with the final one: near 1, the
    schedule is long enough for the ranking to have settled.
    """
    published = paper.get("ablation", {})
    rows = []
    for name, path in curves.items():
        curve = json.loads(Path(path).read_text())
        final, mid = curve[-1], _midway(curve)
        rows.append({"variant": name, **{k: final[k] for k in ("mean", "p95", "max")}, "step": final["step"],
                     "midway_step": None if mid is None else mid["step"],
                     "midway_mean": float("nan") if mid is None else mid["mean"], "paper_mean": published.get(name)})
    _add_ranks(rows, "mean", "rank")
    _add_ranks(rows, "midway_mean", "midway_rank")
    _add_ranks([r for r in rows if r["paper_mean"] is not None], "paper_mean", "paper_rank")
    rho = rank_agreement([r["mean"] for r in rows], [r["paper_mean"] for r in rows])
    stability = rank_agreement([r["mean"] for r in rows], [r["midway_mean"] for r in rows])
    midway_steps = sorted({r["midway_step"] for r in rows if r["midway_step"] is not None})
    midway = "/".join(str(s) for s in midway_steps) or "–"
    with open(out_csv, "w", newline="") as fh:
        fields = ["variant", "mean", "p95", "max", "rank", "step", "midway_mean", "midway_rank", "midway_step",
                  "paper_mean", "paper_rank"]
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# Ablation of the penalty terms on `{dataset}` (surfmnet_sub, units of sqrt(area))", ""]
    if schedule:
        lines += [f"Schedule: {schedule}.", ""]
    lines += [f"Paper: {published.get('note', '')}", "",
              f"| Penalties | Mean | 95th pct | Max | Rank | Mean at step {midway} | Rank there "
              "| Paper mean (FAUST) | Paper rank |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        pub = "–" if r["paper_mean"] is None else f"{r['paper_mean']:.3f}"
        mid = "–" if not np.isfinite(r["midway_mean"]) else f"{r['midway_mean']:.3f}"
        lines.append(f"| {r['variant']} | {r['mean']:.3f} | {r['p95']:.3f} | {r['max']:.3f} | {r.get('rank', '–')} "
                     f"| {mid} | {r.get('midway_rank', '–')} | {pub} | {r.get('paper_rank', '–')} |")
    lines += ["", "Spearman rank correlation of our ordering with the paper's: "
              + ("–" if rho is None else f"{rho:.2f}") + " (1: same order of the variants).",
              "", f"Spearman rank correlation of our ordering at step {midway} with the final one: "
              + ("–" if stability is None else f"{stability:.2f}")
              + " (near 1: the ranking has settled at this schedule; lower: a longer schedule may reorder it)."]
    Path(out_md).write_text("\n".join(lines) + "\n")
    if out_png is not None:
        _ablation_plot(out_png, rows, dataset, schedule, rho)
    return rows


def _add_ranks(rows: list[dict[str, Any]], key: str, rank_key: str) -> None:
    finite = sorted((r for r in rows if r[key] is not None and np.isfinite(r[key])), key=lambda r: r[key])
    for i, r in enumerate(finite, 1):
        r[rank_key] = i


def _ablation_plot(out_png: str | os.PathLike, rows: Sequence[Mapping[str, Any]], dataset: str, schedule: str,
                   rho: float | None) -> None:
    x = np.arange(len(rows))
    fig, ax = _subplots(figsize=(7.5, 3.8), dpi=120)
    ax.bar(x - 0.2, [r["mean"] for r in rows], 0.4, label=f"ours ({dataset})")
    ax.bar(x + 0.2, [np.nan if r["paper_mean"] is None else r["paper_mean"] for r in rows], 0.4,
           label="paper (FAUST)", color="0.6")
    ax.set_xticks(x, [r["variant"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("mean geodesic error")
    title = "Ablation of the penalty terms"
    if rho is not None:
        title += f" (rank correlation with the paper {rho:.2f})"
    ax.set_title(title, fontsize=10)
    _finish_plot(fig, ax, out_png, schedule, legend_size=8, legend_loc="upper right", grid_axis="y",
                 schedule_y=0.97, schedule_size=7)


def k_sensitivity_report(out_png: str | os.PathLike, out_csv: str | os.PathLike,
                         eval_dirs: Mapping[int, str | os.PathLike], dataset: str,
                         schedule: str = "") -> list[dict[str, Any]]:
    """Mean error against the number of eigenfunctions K (line plot with the 95th percentile, and CSV)."""
    rows = []
    for k, folder in sorted(eval_dirs.items()):
        stats = eval_stats(folder, default=_NO_STATS)
        rows.append({"k": int(k), **stats})
    with open(out_csv, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["k", "mean", "p95", "max"])
        writer.writeheader()
        writer.writerows(rows)
    fig, ax = _subplots(figsize=(5.5, 3.8), dpi=120)
    ks = [r["k"] for r in rows]
    ax.plot(ks, [r["mean"] for r in rows], "o-", lw=1.8, label="mean")
    ax.plot(ks, [r["p95"] for r in rows], "s--", lw=1.2, color="0.5", label="95th percentile")
    finite = [r for r in rows if np.isfinite(r["mean"])]
    if finite:
        best = min(finite, key=lambda r: r["mean"])
        ax.annotate(f"best K = {best['k']}", (best["k"], best["mean"]), textcoords="offset points", xytext=(0, 8),
                    ha="center", fontsize=8)
    ax.set_xlabel("number of eigenfunctions K")
    ax.set_ylabel("geodesic error")
    ax.set_title(f"{dataset}: sensitivity to K (surfmnet_sub)", fontsize=10)
    _finish_plot(fig, ax, out_png, schedule, legend_size=8, legend_loc="center right")
    return rows


def _pair_errors(eval_dir: str | os.PathLike) -> dict[tuple[str, str], float]:
    with open(Path(eval_dir) / "pairs.csv") as fh:
        return {(r["source"], r["target"]): float(r["mean"]) for r in csv.DictReader(fh) if r["mean"] not in ("", "nan")}


def correlation_report(out_png: str | os.PathLike, out_json: str | os.PathLike, train_log: str | os.PathLike,
                       snapshot_evals: Mapping[int, str | os.PathLike], dataset: str, window: int = 20,
                       pair_loss: Mapping[tuple[str, str], float] | None = None) -> dict[str, Any]:
    """Unsupervised loss against true geodesic error: over training, and (optionally) over validation pairs.

    Over training: the training log's loss (mean over the ``window`` steps before each snapshot)
    against the true mean geodesic error of that snapshot. Over pairs (``pair_loss``, the final
    model's loss per validation pair, see :func:`pair_losses`): against each pair's mean error in the
    last snapshot's evaluation. Scatter plots and Pearson (log loss) / Spearman coefficients.
    """
    from scipy.stats import pearsonr, spearmanr

    log = np.genfromtxt(train_log, delimiter=",", names=True)
    losses, errors, steps = [], [], []
    for step, folder in sorted(snapshot_evals.items()):
        stats = eval_stats(folder)
        if stats is None:
            continue
        recent = log["total"][(log["step"] > step - window) & (log["step"] <= step)]
        losses.append(float(np.mean(recent)))
        errors.append(stats["mean"])
        steps.append(int(step))
    if len(losses) < 3:
        raise ValueError(f"need at least 3 evaluated snapshots for a correlation, got {len(losses)}")
    result: dict[str, Any] = {"dataset": dataset, "steps": steps, "loss": losses, "geodesic_error": errors,
                              "pearson_r": float(pearsonr(np.log(losses), errors)[0]),
                              "spearman_rho": float(spearmanr(losses, errors)[0])}
    per_pair = None
    if pair_loss:
        last_errors = _pair_errors(snapshot_evals[steps[-1]])
        keys = [k for k in pair_loss if k in last_errors]
        if len(keys) >= 3:
            pl = np.array([pair_loss[k] for k in keys])
            pe = np.array([last_errors[k] for k in keys])
            per_pair = {"pairs": [list(k) for k in keys], "loss": pl.tolist(), "geodesic_error": pe.tolist(),
                        "step": steps[-1], "pearson_r": float(pearsonr(np.log(pl), pe)[0]),
                        "spearman_rho": float(spearmanr(pl, pe)[0])}
            result["per_pair"] = per_pair
    Path(out_json).write_text(json.dumps(result, indent=2))

    n_panels = 2 if per_pair else 1
    fig, axes = _subplots(1, n_panels, figsize=(5.2 * n_panels, 3.9), dpi=120, squeeze=False)
    ax = axes[0, 0]
    # log10 on a linear axis: the losses span less than a decade, where log-axis labels fail
    sc = ax.scatter(np.log10(losses), errors, c=steps, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="training step")
    ax.set_ylabel("mean geodesic error (ground truth)")
    ax.set_title(f"over training: Pearson r = {result['pearson_r']:.2f}, Spearman = {result['spearman_rho']:.2f}",
                 fontsize=9)
    if per_pair:
        ax2 = axes[0, 1]
        ax2.scatter(np.log10(per_pair["loss"]), per_pair["geodesic_error"], s=12, alpha=0.7)
        ax2.set_title(f"over validation pairs (step {per_pair['step']}): Pearson r = {per_pair['pearson_r']:.2f}, "
                      f"Spearman = {per_pair['spearman_rho']:.2f}", fontsize=9)
        ax2.set_ylabel("pair's mean geodesic error")
    for a in axes[0]:
        a.set_xlabel("log10 unsupervised loss (E1..E4, weighted)")
        a.grid(alpha=0.3)
    fig.suptitle(f"{dataset}: unsupervised loss against the true error", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png)
    return result


def texture_pictures(out_dir: str | os.PathLike, cache_paths: Mapping[str, str | os.PathLike],
                     map_dirs: Mapping[str, str | os.PathLike], pairs: Sequence[tuple[str, str]]) -> list[Path]:
    """Texture transfer pictures (source | ground truth | each method) for a few test pairs.

    ``map_dirs[method]`` holds ``<src>__<tgt>.txt`` (p2p_12: target vertex per source vertex). The
    texture lives on the *target* of each map file and is pulled back onto the source, so each
    panel shows the source shape coloured through the map.
    """
    from surfmnet.cache import read_h5
    from surfmnet.evaluation.render import render_transfer_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for src, tgt in pairs:
        s, _ = read_h5(cache_paths[src], ["verts", "faces"])
        t, _ = read_h5(cache_paths[tgt], ["verts", "faces"])
        maps = {m: np.loadtxt(Path(d) / f"{src}__{tgt}.txt", dtype=np.int64) for m, d in map_dirs.items()}
        gt = None
        try:
            cs = read_h5(cache_paths[src], ["corres"])[0]["corres"]
            ct = read_h5(cache_paths[tgt], ["corres"])[0]["corres"]
            n = min(len(cs), len(ct))
            # dense ground truth on the source: nearest ground-truth point's partner
            from scipy.spatial import cKDTree

            _, nearest = cKDTree(s["verts"][cs[:n]]).query(s["verts"])
            gt = ct[:n][nearest]
        except Exception:  # no ground truth: panels without it
            gt = None
        path = out_dir / f"{src}__{tgt}.png"
        # render_transfer_figure colours its `source` and pulls colours back onto `target` via p2p maps
        # (target vertex -> source vertex), which is our p2p_12 with the roles of the shapes swapped
        render_transfer_figure(path, (t["verts"], t["faces"].astype(np.int64)), (s["verts"], s["faces"].astype(np.int64)),
                               maps, gt_p2p_21=gt)
        written.append(path)
    return written


def training_report(out_md: str | os.PathLike, out_csv: str | os.PathLike, out_png: str | os.PathLike,
                    curves: Mapping[str, str | os.PathLike], overrides: Mapping[str, Mapping[str, Any]],
                    train_logs: Mapping[str, str | os.PathLike], dataset: str, schedule: str = "",
                    study: str = "training", seed: int = 0) -> list[dict[str, Any]]:
    """The training study (every variant under one wall-clock budget), the schedule study (each
    variant's own steps) or the diffusion study (DiffusionNet variants at equal steps): each variant's
    final error, its steps and time, and its curve; variants that differ only in their seed are also
    summarised over seeds (:func:`seed_groups`).

    ``curves``: variant -> JSON of :func:`evaluate_snapshots`; ``overrides``: what each variant changes;
    ``train_logs``: variant -> training CSV (steps and seconds per step); ``seed``: the seed of a variant
    without a ``seed`` override. The final model's step (``model_step``) is below the steps run when early
    stopping kept an earlier checkpoint.
    """
    rows = []
    for name, path in curves.items():
        points = json.loads(Path(path).read_text())
        final = points[-1]
        log = np.genfromtxt(train_logs[name], delimiter=",", names=True)
        steps = int(np.atleast_1d(log["step"])[-1])
        seconds = float(np.atleast_1d(log["seconds"])[-1])
        rows.append({"variant": name, "overrides": json.dumps(dict(overrides.get(name, {})), sort_keys=True),
                     "steps": steps, "model_step": int(final["step"]), "minutes": seconds / 60,
                     "seconds_per_step": seconds / max(steps, 1), "mean": final["mean"],
                     "p95": final["p95"], "max": final["max"], "curve": points})
    _add_ranks(rows, "mean", "rank")
    for r in rows:
        r.setdefault("rank", len(rows))
    with open(out_csv, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["variant", "rank", "mean", "p95", "max", "steps", "model_step",
                                                "minutes", "seconds_per_step", "overrides"])
        writer.writeheader()
        writer.writerows({k: r[k] for k in writer.fieldnames} for r in rows)
    budget = {"training": "under the same wall-clock budget",
              "diffusion": "for the same number of steps (no wall-clock budget)"}.get(
        study, "for its own number of steps (early stopping may end it sooner and keep an earlier model)")
    method = "diffusion_sub" if study == "diffusion" else "surfmnet_sub"
    lines = [f"# {study.capitalize()} study: {dataset}", "", f"Schedule: {schedule}." if schedule else "", "",
             f"Each variant trains {budget} on the train split without its validation shapes (no ground truth) "
             f"and is evaluated on the same validation pairs (`{method}`, no refinement). Errors x 1e-3; "
             "minutes: the training's wall-clock time; model step: the step of the evaluated model.", "",
             "| rank | variant | mean | 95th | max | steps | model step | minutes | s / step | changes |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: r["rank"]):
        lines.append(f"| {r['rank']} | `{r['variant']}` | {_fmt3(r['mean'])} | {_fmt3(r['p95'])} | {_fmt3(r['max'])} "
                     f"| {r['steps']} | {r['model_step']} | {r['minutes']:.1f} | {r['seconds_per_step']:.3f} "
                     f"| `{r['overrides']}` |")
    groups = seed_groups(rows, overrides, seed)
    lines += seed_table_lines(groups)
    Path(out_md).write_text("\n".join(lines) + "\n")
    # with seed groups, a second panel: each group's mean +- std over seeds against steps (machine-independent)
    fig, axes = _subplots(1, 2 if groups else 1, figsize=(11.5 if groups else 6.5, 4.2), dpi=120, squeeze=False)
    ax = axes[0][0]
    if groups:
        plot_seed_groups(axes[0][1], groups, dataset)
    for r in sorted(rows, key=lambda r: r["rank"]):
        pts = [p for p in r["curve"] if np.isfinite(p["seconds"]) and np.isfinite(p["mean"])]
        ax.plot([p["seconds"] / 60 for p in pts], [p["mean"] for p in pts], "o-", lw=1.4, ms=3,
                label=f"{r['variant']} ({r['mean'] * 1e3:.1f})")
    ax.set_xlabel("training time (minutes, wall clock)")
    ax.set_ylabel("mean geodesic error")
    ax.set_title(f"{dataset}: error against training time", fontsize=10)
    _finish_plot(fig, ax, out_png, schedule, legend_size=6.5, legend_loc="upper right")
    return rows


def _fmt3(x: float) -> str:
    return f"{x * 1e3:.1f}" if x is not None and np.isfinite(x) else "-"


def protocol_report(out_md: str | os.PathLike, out_csv: str | os.PathLike,
                    ours: Mapping[str, str | os.PathLike], ulrssm: Mapping[str, str | os.PathLike],
                    dataset: str, published: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Each method's mean geodesic error under this project's protocol and the ULRSSM family's.

    ``ours``: eval folders of the unordered test pairs with the workflow's geodesics (``preprocess.geodesics``); ``ulrssm``:
    eval folders of every ordered test pair (self-pairs included) with Dijkstra geodesics. Both
    means are pooled over all points of all pairs. ``published``: quoted figures to show beside
    them, ``{name: {"value": float, "source": str}}``.
    """
    rows = []
    for method in ours:
        row: dict[str, Any] = {"method": method}
        for key, folder in (("ours", ours[method]), ("ulrssm", ulrssm[method])):
            errors = np.load(Path(folder) / "errors.npz")
            row[f"{key}_mean"] = float(np.mean(errors["errors"])) if len(errors["errors"]) else float("nan")
            row[f"{key}_pairs"] = int(len(errors["pairs"]))
        rows.append(row)
    with atomic_path(out_csv) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["method"])
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# {dataset}: the two evaluation protocols", "",
             "Mean geodesic error (x 1e-3, units of sqrt(area)), pooled over all points of all pairs.", "",
             f"| method | this project: {rows[0]['ours_pairs'] if rows else 0} unordered pairs, its geodesics "
             f"| ULRSSM family: {rows[0]['ulrssm_pairs'] if rows else 0} ordered pairs incl. self, Dijkstra |",
             "|---|---:|---:|"]
    lines += [f"| {r['method']} (measured) | {1e3 * r['ours_mean']:.1f} | {1e3 * r['ulrssm_mean']:.1f} |" for r in rows]
    for name, entry in (published or {}).items():
        # a quoted figure sits in the column of the protocol it was measured under
        value = f"{1e3 * float(entry['value']):.1f}"
        ordered = "ordered" in entry.get("protocol", "ordered")
        quoted = f"{name} (quoted: {entry['source']}; {entry.get('protocol', 'protocol not stated')})"
        lines.append(f"| {quoted} | | {value} |" if ordered else f"| {quoted} | {value} | |")
    with atomic_path(out_md) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return rows


def _pair_means(eval_dir: str | os.PathLike) -> dict[tuple[str, str], float]:
    """(source, target) -> mean geodesic error, from an eval folder's pairs.csv."""
    with open(Path(eval_dir) / "pairs.csv") as fh:
        return {(r["source"], r["target"]): float(r["mean"]) for r in csv.DictReader(fh) if r.get("mean")}


def _genus_range(caches: Sequence[str | os.PathLike]) -> str:
    """The genus of each cached mesh, as ``"g"`` or ``"g_min-g_max"``."""
    values = [genus(read_h5(c, ["faces"])[0]["faces"]) for c in caches]
    low, high = min(values), max(values)
    return f"{low}" if low == high else f"{low}-{high}"


def remeshing_report(out_md: str | os.PathLike, out_csv: str | os.PathLike, reference: Mapping[str, str | os.PathLike],
                     variants: Mapping[str, Mapping[str, str | os.PathLike]], dataset: str,
                     descriptions: Mapping[str, str] | None = None,
                     meshes: Mapping[str, Sequence[str | os.PathLike]] | None = None) -> list[dict[str, Any]]:
    """Each method's error on differently meshed copies of ``dataset``'s test shapes, against its
    error on ``dataset`` itself on the same pairs (pairs are matched by shape names).

    ``reference``: method -> eval folder on ``dataset``; ``variants``: variant dataset -> method ->
    eval folder; ``meshes``: dataset (``dataset`` and each variant) -> its test shapes' caches, whose
    genus the table reports (a meshing that joins parts changes it). Writes a markdown table
    (x 1e-3, and the ratio to the reference) and a CSV.
    """
    genera = {d: _genus_range(c) for d, c in (meshes or {}).items()}
    rows = []
    for variant, folders in variants.items():
        for method, folder in folders.items():
            ours, ref = _pair_means(folder), _pair_means(reference[method])
            common = sorted(set(ours) & set(ref))
            if not common:
                raise ValueError(f"{variant}/{method}: no test pair in common with {dataset}")
            mean_variant = float(np.mean([ours[p] for p in common]))
            mean_reference = float(np.mean([ref[p] for p in common]))
            rows.append({"variant": variant, "method": method, "n_pairs": len(common), "reference": mean_reference,
                         "remeshed": mean_variant, "ratio": mean_variant / mean_reference,
                         "genus": genera.get(variant, "")})
    with atomic_path(out_csv) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["variant", "method", "n_pairs", "reference", "remeshed", "ratio",
                                                "genus"])
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# Robustness to meshing: networks trained on {dataset}", "",
             f"Mean geodesic error (x 1e-3) on the same pairs of shapes, meshed as in {dataset} and otherwise; "
             "ratio = remeshed / reference; genus: of the remeshed test meshes"
             + (f" ({genera[dataset]} on {dataset})" if dataset in genera else "") + ".", "",
             "| meshing | method | pairs | on " + dataset + " | remeshed | ratio | genus |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        what = (descriptions or {}).get(r["variant"], r["variant"])
        lines.append(f"| {r['variant']} ({what}) | {r['method']} | {r['n_pairs']} | {1e3 * r['reference']:.1f} "
                     f"| {1e3 * r['remeshed']:.1f} | {r['ratio']:.2f} | {r['genus']} |")
    with atomic_path(out_md) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return rows
