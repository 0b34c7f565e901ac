"""Geodesic error of a point map and its summaries (numpy only, torch-free)."""

from __future__ import annotations

import numpy as np


def geodesic_error(dist_2: np.ndarray, p2p_12: np.ndarray, corres_1: np.ndarray, corres_2: np.ndarray,
                   area_2: float = 1.0) -> np.ndarray:
    """Per-point geodesic error of a map, in units of sqrt(target area).

    Parameters
    ----------
    dist_2 : (V2, V2) float, geodesic distances on the target
    p2p_12 : (V1,) int, target vertex for each source vertex
    corres_1, corres_2 : (N,) int, ground truth: template point i is vertex corres_1[i]
        on the source and corres_2[i] on the target
    area_2 : target surface area (in the units of ``dist_2``)

    Returns
    -------
    errors : (N,) float64
    """
    if len(corres_1) != len(corres_2):
        raise ValueError(f"ground truth lengths differ: {len(corres_1)} vs {len(corres_2)}")
    predicted = np.asarray(p2p_12)[np.asarray(corres_1)]
    return np.asarray(dist_2[predicted, np.asarray(corres_2)], dtype=np.float64) / np.sqrt(area_2)


def summarise_errors(errors: np.ndarray) -> dict[str, float]:
    """Mean, 95th percentile and maximum."""
    errors = np.asarray(errors, dtype=np.float64)
    return {"mean": float(errors.mean()), "p95": float(np.percentile(errors, 95)), "max": float(errors.max())}
