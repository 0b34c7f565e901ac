"""The studies' variants and schedules as the workflow reads them at parse time (torch- and numpy-free).

The reports live in :mod:`surfmnet.evaluation.studies`, the model runs in :mod:`surfmnet.evaluation.study_runs`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: the paper's ablation combinations (supplementary table), as E1..E4 switches
ABLATION_VARIANTS: dict[str, tuple[bool, bool, bool, bool]] = {
    "E1+E2+E3+E4": (True, True, True, True),
    "E3": (False, False, True, False),
    "E1+E2+E3": (True, True, True, False),
    "E1+E3+E4": (True, False, True, True),
    "E1": (True, False, False, False),
    "E2+E3+E4": (False, True, True, True),
    "E1+E2+E4": (True, True, False, True),
    "E2": (False, True, False, False),
    "E4": (False, False, False, True),
}


def variant_slug(name: str) -> str:
    """File-system name of a variant ("E1+E2" -> "E1_E2")."""
    return name.replace("+", "_")


def describe_schedule(preset: Mapping[str, Any], k_eig: int | None = None, n_pairs: int | None = None) -> str:
    """One line naming a study's training schedule and evaluation pairs, for its table and plot."""
    parts = [f"preset `{preset.get('name', 'custom')}`: {preset['n_steps']} steps x {preset['batch_size']} pairs "
             f"x {preset['n_samples']} vertices"]
    if k_eig is not None:
        parts.append(f"K = {k_eig}")
    if n_pairs is not None:
        parts.append(f"{n_pairs} validation pairs")
    return ", ".join(parts)
