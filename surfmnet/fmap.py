"""Functional-map utilities used at evaluation time (numpy in, numpy out, float64).

Conventions (as :mod:`surfmnet.model` and pyFM / Ovsjanikov et al. 2012):

* ``C_12`` (K2, K1) maps coefficient vectors on shape 1 to shape 2.
* ``p2p_21`` (V2,) int64: ``p2p_21[i]`` is the vertex of shape 1 matched to vertex i of shape 2.
* Conversion: ``p2p_21[i]`` = nearest neighbour of ``evecs_2[i, :K2]`` among the rows of
  ``evecs_1[:, :K1] @ C_12.T``; back: ``C_12 = Phi_2^+ Pi_21 Phi_1``.
* ``mass`` is the (V,) lumped vertex area (a scipy sparse diagonal matrix is accepted too);
  ``Phi^+ = Phi^T diag(mass)`` requires ``Phi^T diag(mass) Phi = I``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.sparse
import torch
from scipy.spatial import cKDTree

from .model import (
    bijectivity_loss,
    laplacian_commutativity_loss,
    multiplication_operators,
    operator_commutativity_loss,
    orthogonality_loss,
    solve_fmap,
)

logger = logging.getLogger(__name__)

__all__ = ["knn_query", "p2p_from_fmap", "fmap_from_p2p", "icp_refine", "zoomout", "fmap_basic"]

# Below this embedding dimension a k-d tree beats brute force.
_KDTREE_MAX_DIM = 8
# Brute force works on chunks of queries whose (chunk, N) distance block holds about this many
# float64 entries (64 MiB), so memory stays bounded for large meshes.
_BRUTE_BLOCK = 2**23


def knn_query(data: np.ndarray, query: np.ndarray, batch: int | None = None) -> np.ndarray:
    """Exact nearest neighbour of each query row among the data rows (Euclidean).

    k-d tree for dimension <= 8, otherwise brute force in float64 on chunks of queries using
    ``|x|^2 - 2 q.x`` (the ``|q|^2`` term does not change the argmin).

    Parameters
    ----------
    data : (N, d) float
        Reference points.
    query : (M, d) float
        Query points.
    batch : int, optional
        Queries per brute-force chunk; default keeps each (batch, N) block near 64 MiB.

    Returns
    -------
    idx : (M,) int64
        ``idx[j]`` is the row of ``data`` closest to ``query[j]`` (first one on exact ties).
    """
    data = np.asarray(data, dtype=np.float64)
    query = np.asarray(query, dtype=np.float64)
    if data.ndim != 2 or query.ndim != 2 or data.shape[1] != query.shape[1]:
        raise ValueError(f"data (N, d) and query (M, d) must share d, got {data.shape}, {query.shape}")
    if data.shape[0] == 0:
        raise ValueError("data must contain at least one point")
    N, d = data.shape
    if d <= _KDTREE_MAX_DIM:
        return cKDTree(data).query(query, k=1)[1].astype(np.int64)
    if batch is None:
        batch = max(1, _BRUTE_BLOCK // N)
    # torch: the fused multiply-add and the argmin run multi-threaded (numpy's do not)
    data_t, query_t = torch.from_numpy(data), torch.from_numpy(query)
    sq = (data_t * data_t).sum(dim=1)  # (N,)
    out = np.empty(query.shape[0], dtype=np.int64)
    for s in range(0, query.shape[0], batch):
        d2 = torch.addmm(sq[None, :], query_t[s : s + batch], data_t.T, alpha=-2.0)  # (b, N) shifted squared distances
        out[s : s + batch] = d2.argmin(dim=1).numpy()
    return out


def _check_fmap(C_12: np.ndarray, evecs_1: np.ndarray, evecs_2: np.ndarray) -> tuple[int, int]:
    if C_12.ndim != 2:
        raise ValueError(f"C_12 must be (K2, K1), got {C_12.shape}")
    K2, K1 = C_12.shape
    if evecs_1.ndim != 2 or evecs_1.shape[1] < K1:
        raise ValueError(f"evecs_1 must be (V1, >= K1={K1}), got {evecs_1.shape}")
    if evecs_2.ndim != 2 or evecs_2.shape[1] < K2:
        raise ValueError(f"evecs_2 must be (V2, >= K2={K2}), got {evecs_2.shape}")
    return K2, K1


def p2p_from_fmap(C_12: np.ndarray, evecs_1: np.ndarray, evecs_2: np.ndarray) -> np.ndarray:
    """Point-to-point map from a functional map by nearest neighbours in the spectral embedding.

    Parameters
    ----------
    C_12 : (K2, K1) float
    evecs_1 : (V1, K1') float
        K1' >= K1; the first K1 columns are used.
    evecs_2 : (V2, K2') float
        K2' >= K2; the first K2 columns are used.

    Returns
    -------
    p2p_21 : (V2,) int64
        Vertex of shape 1 matched to each vertex of shape 2.
    """
    C_12 = np.asarray(C_12, dtype=np.float64)
    K2, K1 = _check_fmap(C_12, evecs_1, evecs_2)
    emb_1 = np.asarray(evecs_1, dtype=np.float64)[:, :K1] @ C_12.T  # (V1, K2): deltas of shape 1 pushed to 2
    emb_2 = np.asarray(evecs_2, dtype=np.float64)[:, :K2]  # (V2, K2)
    return knn_query(emb_1, emb_2)


def _apply_mass(mass: np.ndarray | scipy.sparse.spmatrix, X: np.ndarray) -> np.ndarray:
    """diag(mass) @ X for a (V,) vector or a (V, V) sparse/dense matrix."""
    if scipy.sparse.issparse(mass):
        return np.asarray(mass @ X)
    mass = np.asarray(mass, dtype=np.float64)
    if mass.ndim == 1:
        return mass[:, None] * X
    return mass @ X


def fmap_from_p2p(
    p2p_21: np.ndarray,
    evecs_1: np.ndarray,
    evecs_2: np.ndarray,
    mass_2: np.ndarray | scipy.sparse.spmatrix | None = None,
) -> np.ndarray:
    """Functional map of a point-to-point map, ``C_12 = Phi_2^+ Pi_21 Phi_1``.

    Parameters
    ----------
    p2p_21 : (V2,) int
        Vertex of shape 1 for each vertex of shape 2.
    evecs_1 : (V1, K1) float
        All K1 columns are used.
    evecs_2 : (V2, K2) float
        All K2 columns are used.
    mass_2 : (V2,) float or (V2, V2) sparse, optional
        If given, ``Phi_2^+ = Phi_2^T diag(mass_2)``; otherwise a least-squares solve (valid on
        sub-sampled vertices too).

    Returns
    -------
    C_12 : (K2, K1) float64
    """
    p2p_21 = np.asarray(p2p_21)
    evecs_1 = np.asarray(evecs_1, dtype=np.float64)
    evecs_2 = np.asarray(evecs_2, dtype=np.float64)
    if p2p_21.ndim != 1 or p2p_21.shape[0] != evecs_2.shape[0]:
        raise ValueError(f"p2p_21 must be (V2={evecs_2.shape[0]},), got {p2p_21.shape}")
    if p2p_21.size and (p2p_21.min() < 0 or p2p_21.max() >= evecs_1.shape[0]):
        raise ValueError(f"p2p_21 entries must index the {evecs_1.shape[0]} vertices of shape 1")
    pulled = evecs_1[p2p_21]  # (V2, K1): basis of shape 1 pulled back to shape 2
    if mass_2 is not None:
        if not scipy.sparse.issparse(mass_2):
            mass_2 = np.asarray(mass_2, dtype=np.float64)
        if mass_2.shape[0] != evecs_2.shape[0]:
            raise ValueError(f"mass_2 has {mass_2.shape[0]} entries for {evecs_2.shape[0]} vertices")
        return evecs_2.T @ _apply_mass(mass_2, pulled)  # (K2, K1)
    return scipy.linalg.lstsq(evecs_2, pulled)[0]  # (K2, K1)


def icp_refine(
    C_12: np.ndarray,
    evecs_1: np.ndarray,
    evecs_2: np.ndarray,
    n_iters: int = 10,
    mass_2: np.ndarray | scipy.sparse.spmatrix | None = None,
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

    Returns
    -------
    C_12 : (K2, K1) float64
        Refined, orthogonal functional map.
    """
    C = np.asarray(C_12, dtype=np.float64).copy()
    K2, K1 = _check_fmap(C, evecs_1, evecs_2)
    evecs_1 = np.asarray(evecs_1, dtype=np.float64)[:, :K1]
    evecs_2 = np.asarray(evecs_2, dtype=np.float64)[:, :K2]
    # Phi_2^+ once: each iteration's functional map is then one (K2, V2) @ (V2, K1) product
    # (the least-squares solve of fmap_from_p2p, factorised once instead of n_iters times)
    pinv_2 = None if mass_2 is not None else scipy.linalg.pinv(evecs_2)
    for it in range(n_iters):
        p2p = p2p_from_fmap(C, evecs_1, evecs_2)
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
    step: int = 1,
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
        Basis functions added per iteration.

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


def fmap_basic(
    descr_1: np.ndarray,
    descr_2: np.ndarray,
    evecs_1: np.ndarray,
    mass_1: np.ndarray,
    evals_1: np.ndarray,
    evecs_2: np.ndarray,
    mass_2: np.ndarray,
    evals_2: np.ndarray,
    weights: Sequence[float] = (1.0, 1e3, 1e3, 1.0, 1e5),
    n_iters: int = 100,
    e4_channels: np.ndarray | None = None,
    eps: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's "Fmap Basic" baseline: optimise C_12 and C_21 directly, no network.

    Minimises, in float64 with L-BFGS (strong Wolfe line search) started from the least-squares
    maps of :func:`surfmnet.model.solve_fmap`::

        w_d (||C_12 A_1 - A_2||^2 + ||C_21 A_2 - A_1||^2) + w1 E1 + w2 E2 + w3 E3 + w4 E4

    with E1..E4 the functions of :mod:`surfmnet.model` and E4 on the fixed input descriptors.
    The multiplicative operators of E4 are built once, so each L-BFGS evaluation costs
    O(D K^3), independent of V. The descriptor term is not normalised: its balance against the
    structural terms depends on the descriptor scale.

    Parameters
    ----------
    descr_1 : (V1, D) float
        Descriptors on shape 1.
    descr_2 : (V2, D) float
        Corresponding descriptors on shape 2.
    evecs_1 : (V1, K1) float
    mass_1 : (V1,) float
        Vertex areas (a sparse diagonal matrix is accepted).
    evals_1 : (K1,) float
    evecs_2 : (V2, K2) float
    mass_2 : (V2,) float
    evals_2 : (K2,) float
    weights : 5 floats
        (w_desc, w1, w2, w3, w4); a zero weight skips the term.
    n_iters : int
        Maximum L-BFGS iterations.
    e4_channels : (C,) int, optional
        Descriptor channels used in E4 (default all).
    eps : float
        Relative ridge of the initial least-squares solve.

    Returns
    -------
    C_12 : (K2, K1) float64
    C_21 : (K1, K2) float64
    """
    if len(weights) != 5:
        raise ValueError(f"weights must be (w_desc, w1, w2, w3, w4), got {weights}")
    w_d, w1, w2, w3, w4 = (float(w) for w in weights)

    def t(x: np.ndarray) -> torch.Tensor:
        if scipy.sparse.issparse(x):
            x = x.diagonal()
        return torch.as_tensor(np.asarray(x, dtype=np.float64))[None]  # add batch dim

    F1, F2, P1, P2, m1, m2, l1, l2 = map(t, (descr_1, descr_2, evecs_1, evecs_2, mass_1, mass_2, evals_1, evals_2))
    if F1.shape[-1] != F2.shape[-1]:
        raise ValueError(f"descr_1 {tuple(F1.shape[1:])} and descr_2 {tuple(F2.shape[1:])} need the same D")
    if l1.shape != (1, P1.shape[-1]) or l2.shape != (1, P2.shape[-1]):
        raise ValueError("evals_1, evals_2 must have one entry per eigenvector")
    with torch.no_grad():
        A_1 = (P1 * m1[..., None]).transpose(1, 2) @ F1  # (1, K1, D)
        A_2 = (P2 * m2[..., None]).transpose(1, 2) @ F2  # (1, K2, D)
        if w4 > 0:
            ch = None if e4_channels is None else torch.as_tensor(np.asarray(e4_channels), dtype=torch.int64)
            f1 = F1 if ch is None else F1[..., ch]
            f2 = F2 if ch is None else F2[..., ch]
            # chunks of 16 channels bound the (V, 16, K) contraction intermediate
            M_1 = torch.cat([multiplication_operators(P1, m1, f1[..., s : s + 16]) for s in range(0, f1.shape[-1], 16)], 1)
            M_2 = torch.cat([multiplication_operators(P2, m2, f2[..., s : s + 16]) for s in range(0, f2.shape[-1], 16)], 1)
        C_12 = solve_fmap(A_1, A_2, eps).clone().requires_grad_(True)  # (1, K2, K1)
        C_21 = solve_fmap(A_2, A_1, eps).clone().requires_grad_(True)  # (1, K1, K2)

    def energy() -> torch.Tensor:
        e = C_12.new_zeros(())
        if w_d:
            e = e + w_d * ((C_12 @ A_1 - A_2).square().sum() + (C_21 @ A_2 - A_1).square().sum())
        if w1:
            e = e + w1 * bijectivity_loss(C_12, C_21).sum()
        if w2:
            e = e + w2 * orthogonality_loss(C_12, C_21).sum()
        if w3:
            e = e + w3 * laplacian_commutativity_loss(C_12, C_21, l1, l2).sum()
        if w4:
            e = e + w4 * operator_commutativity_loss(C_12, C_21, M_1, M_2).sum()
        return e

    opt = torch.optim.LBFGS(
        [C_12, C_21],
        lr=1.0,
        max_iter=n_iters,
        max_eval=int(1.25 * n_iters) + 1,
        tolerance_grad=1e-12,
        tolerance_change=1e-15,
        history_size=20,
        line_search_fn="strong_wolfe",
    )

    def closure() -> torch.Tensor:
        opt.zero_grad()
        e = energy()
        e.backward()
        return e

    with torch.no_grad():
        e0 = float(energy())
    opt.step(closure)
    with torch.no_grad():
        logger.debug("fmap_basic: energy %.4e -> %.4e", e0, float(energy()))
    return C_12.detach()[0].numpy(), C_21.detach()[0].numpy()
