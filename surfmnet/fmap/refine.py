"""Refinements of a functional map: spectral ICP (Ovsjanikov et al. 2012) and ZoomOut
(Melzi et al. 2019), both checked against pyFM in the tests.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.linalg
import scipy.sparse

from surfmnet.fmap.convert import _check_fmap, fmap_from_p2p, p2p_from_fmap
from surfmnet.specs import EvaluationSpec

logger = logging.getLogger(__name__)

def icp_refine(
    C_12: np.ndarray,
    evecs_1: np.ndarray,
    evecs_2: np.ndarray,
    n_iters: int,
    mass_2: np.ndarray | scipy.sparse.spmatrix | None = None,
    dtype: type = np.float64,
    n_samples: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Spectral ICP (Ovsjanikov et al. 2012): alternate p2p and orthogonal Procrustes.

    Each iteration converts C to a point map, back to a functional map, and projects it onto the
    nearest (rectangular) orthogonal matrix ``U I V^T`` by SVD. Same as ``pyFM.refine.icp_refine``
    with ``nit=n_iters``.

    Parameters
    ----------
    C_12 : (K2, K1) float
    evecs_1 : (V1, K1') float
        K1' >= K1.
    evecs_2 : (V2, K2') float
        K2' >= K2.
    n_iters : int
    mass_2 : (V2,) float or sparse, optional
        See :func:`fmap_from_p2p` (pyFM default: None, least squares).
    dtype : precision of the nearest-neighbour search (:func:`knn_query`)
    n_samples : int, optional
        Fit each iteration's map on this many vertices of shape 2 (a fixed random subset, by
        least squares; ``mass_2`` is then not used) instead of all of them: a (K2, K1) map is
        determined by far fewer points than a mesh has, and each iteration costs n_samples / V2
        of the full one. Default: every vertex (pyFM's algorithm).
    seed : seed of the subset

    Returns
    -------
    C_12 : (K2, K1) float64
        Refined, orthogonal functional map.
    """
    C = np.asarray(C_12, dtype=np.float64).copy()
    K2, K1 = _check_fmap(C, evecs_1, evecs_2)
    # contiguous copies of the K columns: the caches hold more, and every iteration reads these
    evecs_1 = np.ascontiguousarray(np.asarray(evecs_1, dtype=np.float64)[:, :K1])
    evecs_2 = np.ascontiguousarray(np.asarray(evecs_2, dtype=np.float64)[:, :K2])
    if n_samples is not None:
        if n_samples < K2:
            raise ValueError(f"n_samples={n_samples} is below the map's K2={K2}: the fit would be underdetermined")
        if n_samples < evecs_2.shape[0]:
            rows = np.sort(np.random.default_rng(seed).choice(evecs_2.shape[0], size=n_samples, replace=False))
            evecs_2, mass_2 = evecs_2[rows], None
    # Phi_2^+ once: each iteration's functional map is then one (K2, V2) @ (V2, K1) product
    # (the least-squares solve of fmap_from_p2p, factorised once instead of n_iters times)
    pinv_2 = None if mass_2 is not None else scipy.linalg.pinv(evecs_2)
    previous = None
    for it in range(n_iters):
        p2p = p2p_from_fmap(C, evecs_1, evecs_2, dtype=dtype)
        if previous is not None and np.array_equal(p2p, previous):
            # the same point map gives the same C: every further iteration is this one again
            logger.debug("icp converged after %d iterations", it)
            break
        previous = p2p
        C_p2p = fmap_from_p2p(p2p, evecs_1, evecs_2, mass_2) if pinv_2 is None else pinv_2 @ evecs_1[p2p]
        U, _, Vt = scipy.linalg.svd(C_p2p)
        C_new = U @ np.eye(K2, K1) @ Vt
        logger.debug("icp iter %d: |dC|_max = %.3e", it, np.abs(C_new - C).max())
        C = C_new
    return C

def zoomout(
    C_12: np.ndarray,
    evecs_1: np.ndarray,
    evecs_2: np.ndarray,
    mass_2: np.ndarray | scipy.sparse.spmatrix | None = None,
    k_final: int | None = None,
    step: int = EvaluationSpec.zoomout_step,
) -> np.ndarray:
    """ZoomOut (Melzi et al. 2019): spectral upsampling from C_12 to a (k_final, k_final) map.

    Each iteration converts the current map to a point map and back with ``step`` more basis
    functions on each shape (clamped at ``k_final``). For a square input with
    ``(k_final - K) % step == 0`` this is ``pyFM.refine.zoomout_refine`` with
    ``nit = (k_final - K) // step``.

    Parameters
    ----------
    C_12 : (K2, K1) float
        Initial map.
    evecs_1 : (V1, K1') float
        K1' >= k_final.
    evecs_2 : (V2, K2') float
        K2' >= k_final.
    mass_2 : (V2,) float or sparse, optional
        See :func:`fmap_from_p2p`.
    k_final : int, optional
        Final basis size, default ``min(K1', K2')``.
    step : int
        Basis functions added per iteration (default: the workflow's ``evaluate.zoomout.step``; pyFM's is 1).

    Returns
    -------
    C_12 : (k_final, k_final) float64
    """
    C = np.asarray(C_12, dtype=np.float64)
    K2, K1 = _check_fmap(C, evecs_1, evecs_2)
    evecs_1 = np.asarray(evecs_1, dtype=np.float64)
    evecs_2 = np.asarray(evecs_2, dtype=np.float64)
    if k_final is None:
        k_final = min(evecs_1.shape[1], evecs_2.shape[1])
    if k_final < max(K1, K2):
        raise ValueError(f"k_final={k_final} is smaller than the initial map {C.shape}")
    if k_final > min(evecs_1.shape[1], evecs_2.shape[1]):
        raise ValueError(f"k_final={k_final} needs that many eigenvectors, got {evecs_1.shape[1]}, {evecs_2.shape[1]}")
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    while K1 < k_final or K2 < k_final:
        p2p = p2p_from_fmap(C, evecs_1, evecs_2)
        K1, K2 = min(K1 + step, k_final), min(K2 + step, k_final)
        C = fmap_from_p2p(p2p, evecs_1[:, :K1], evecs_2[:, :K2], mass_2)
    return C
