"""Study variants that differ only in their seed, summarised over seeds: the groups, their table and their plot.

A group is named by its first variant; see :func:`seed_groups`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def seed_groups(rows: Sequence[Mapping[str, Any]], overrides: Mapping[str, Mapping[str, Any]],
                default_seed: int = 0) -> list[dict[str, Any]]:
    """Study variants that differ only in their ``seed`` override, grouped: per group, the seeds, and the mean
    and sample standard deviation over seeds of the final model's mean error and of the error at every step
    all its curves share (a snapshot's, or a final model's at its step). Groups of one variant are left
    out; a group is named by its first variant."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        fields = {k: v for k, v in overrides.get(r["variant"], {}).items() if k != "seed"}
        groups.setdefault(json.dumps(fields, sort_keys=True), []).append(r)
    out = []
    for members in groups.values():
        if len(members) < 2:
            continue
        # every evaluated model at its step: the snapshots, and the final model (the model at its step too)
        by_step = [{p["step"]: p["mean"] for p in m["curve"]} for m in members]
        shared = sorted(set.intersection(*(set(b) for b in by_step)))
        mean, std = mean_std([m["mean"] for m in members])
        out.append({"variant": members[0]["variant"], "variants": [m["variant"] for m in members],
                    "seeds": [int(overrides.get(m["variant"], {}).get("seed", default_seed)) for m in members],
                    "mean": mean, "std": std, "at_step": {k: mean_std([b[k] for b in by_step]) for k in shared}})
    return out


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof 1; 0 for one value) of the values."""
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0


def seed_table_lines(groups: Sequence[Mapping[str, Any]]) -> list[str]:
    """The over-seeds table of :func:`seed_groups` (markdown lines; none without groups)."""
    if not groups:
        return []
    steps = sorted(set().union(*(g["at_step"] for g in groups)))
    lines = ["", "Over seeds (variants that differ only in `seed`): mean ± standard deviation over seeds of each "
             "seed's mean error (x 1e-3), of the final model and at each step every seed was evaluated at.", "",
             "| variant | seeds | final model | " + " | ".join(f"at {k}" for k in steps) + " |",
             "|---|---|---|" + "---|" * len(steps)]
    for g in groups:
        cells = [f"{1e3 * g['at_step'][k][0]:.1f} ± {1e3 * g['at_step'][k][1]:.1f}" if k in g["at_step"] else ""
                 for k in steps]
        lines.append(f"| `{g['variant']}` | {', '.join(map(str, g['seeds']))} | **{1e3 * g['mean']:.1f} ± "
                     f"{1e3 * g['std']:.1f}** | " + " | ".join(cells) + " |")
    return lines


def plot_seed_groups(ax, groups: Sequence[Mapping[str, Any]], dataset: str) -> None:
    """Each group's mean error over seeds (± one standard deviation, shaded) at every snapshot step, on
    ``ax``; the legend gives the final models' mean ± std."""
    for g in groups:
        steps = sorted(g["at_step"])
        mean = np.array([g["at_step"][k][0] for k in steps])
        std = np.array([g["at_step"][k][1] for k in steps])
        line, = ax.plot(steps, mean, "o-", lw=1.4, ms=3,
                        label=f"{g['variant']} ({1e3 * g['mean']:.1f} ± {1e3 * g['std']:.1f}, seeds "
                              f"{', '.join(map(str, g['seeds']))})")
        ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.15)
    ax.set_xlabel("training step")
    ax.set_ylabel("mean geodesic error (mean ± std over seeds)")
    ax.set_title(f"{dataset}: over seeds, against steps (legend: final models)", fontsize=10)
    ax.legend(fontsize=6.5, loc="upper right")
    ax.grid(alpha=0.3)
