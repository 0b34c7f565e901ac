"""Conversions between point-to-point and functional maps (numpy, float64): nearest neighbours
in the spectral embedding, and ``C_12 = Phi_2^+ Pi_21 Phi_1``. Conventions:
``docs/design/conventions.md``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse
import torch
from scipy.spatial import cKDTree

# Below this embedding dimension a k-d tree beats brute force.
_KDTREE_MAX_DIM = 8

# Brute force works on chunks of queries whose (chunk, N) distance block holds about this many
# entries (4 MiB in float32): a block that stays in cache is faster than a larger one (measured by
# benchmarks/bench_evaluate.py; docs/results.md), and memory stays bounded for large meshes.
_BRUTE_BLOCK = 2**20

def knn_query(data: np.ndarray, query: np.ndarray, batch: int | None = None,
              dtype: type = np.float64) -> np.ndarray:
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
        Queries per brute-force chunk; default keeps each (batch, N) block near 2^20 entries.
    dtype : float64 (exact; the default, as pyFM) or float32 (twice as fast: the brute-force
        distances are then rounded to float32, so near-ties within ~1e-6 relative may resolve
        differently)

    Returns
    -------
    idx : (M,) int64
        ``idx[j]`` is the row of ``data`` closest to ``query[j]`` (first one on exact ties).
    """
    data = np.asarray(data, dtype=dtype)
    query = np.asarray(query, dtype=dtype)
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
        # min(dim).indices: same first-minimum rule as argmin, and faster on CPU
        out[s : s + batch] = d2.min(dim=1).indices.numpy()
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

def p2p_from_fmap(C_12: np.ndarray, evecs_1: np.ndarray, evecs_2: np.ndarray, dtype: type = np.float64) -> np.ndarray:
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
    # contiguous copies first: a column slice of a wider basis makes the products several times slower
    emb_1 = np.ascontiguousarray(np.asarray(evecs_1, dtype=np.float64)[:, :K1]) @ C_12.T  # (V1, K2): deltas of 1 pushed to 2
    emb_2 = np.ascontiguousarray(np.asarray(evecs_2, dtype=np.float64)[:, :K2])  # (V2, K2)
    return knn_query(emb_1, emb_2, dtype=dtype)

def p2p_from_features(feats_1: np.ndarray, feats_2: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """Point-to-point map by nearest neighbours of unit-norm per-vertex descriptors (cosine similarity).

    Parameters
    ----------
    feats_1 : (V1, D) float
    feats_2 : (V2, D) float
    dtype : as :func:`knn_query`'s

    Returns
    -------
    p2p_21 : (V2,) int64
        Vertex of shape 1 whose descriptor is closest in angle to each vertex of shape 2's.
    """
    feats_1, feats_2 = np.asarray(feats_1, dtype=np.float64), np.asarray(feats_2, dtype=np.float64)
    if feats_1.ndim != 2 or feats_2.ndim != 2 or feats_1.shape[1] != feats_2.shape[1]:
        raise ValueError(f"feats_1 (V1, D) and feats_2 (V2, D) must share D, got {feats_1.shape}, {feats_2.shape}")
    unit = lambda f: f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)  # noqa: E731
    return knn_query(unit(feats_1), unit(feats_2), dtype=dtype)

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
