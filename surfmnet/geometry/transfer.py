"""Closest points on a triangle mesh, and ground truth carried from a mesh to its remeshed version.

Details: ``docs/design/geometry_remesh.md``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from surfmnet.geometry.mesh import half_edges

__all__ = ["carry_correspondence", "closest_surface_points", "transfer_vertex_values"]


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (K, 3) of the closest point of triangle (a, b, c) to p.

    Vectorised version of the Voronoi-region algorithm in Ericson, *Real-Time
    Collision Detection*, 5.1.5. All inputs (K, 3) float64.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    k = len(p)
    bary = np.zeros((k, 3))
    done = np.zeros(k, dtype=bool)
    tiny = 1e-300

    def assign(mask: np.ndarray, w: np.ndarray) -> None:
        m = mask & ~done
        bary[m] = w[m]
        done[m] = True

    one = np.ones(k)
    zero = np.zeros(k)
    # vertex regions
    assign((d1 <= 0) & (d2 <= 0), np.stack([one, zero, zero], 1))
    assign((d3 >= 0) & (d4 <= d3), np.stack([zero, one, zero], 1))
    assign((d6 >= 0) & (d5 <= d6), np.stack([zero, zero, one], 1))
    # edge regions
    with np.errstate(divide="ignore", invalid="ignore"):
        v = d1 / np.where(np.abs(d1 - d3) > tiny, d1 - d3, tiny)
        assign((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - v, v, zero], 1))
        w = d2 / np.where(np.abs(d2 - d6) > tiny, d2 - d6, tiny)
        assign((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - w, zero, w], 1))
        w = (d4 - d3) / np.where(np.abs((d4 - d3) + (d5 - d6)) > tiny, (d4 - d3) + (d5 - d6), tiny)
        assign((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([zero, 1 - w, w], 1))
        # interior
        denom = va + vb + vc
        denom = np.where(np.abs(denom) > tiny, denom, tiny)
        assign(np.ones(k, dtype=bool), np.stack([va / denom, vb / denom, vc / denom], 1))
    return np.clip(bary, 0.0, 1.0)


def closest_surface_points(
    orig_verts: np.ndarray,
    orig_faces: np.ndarray,
    query: np.ndarray,
    chunk: int = 200_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact closest point on a triangle mesh for each query point.

    Candidate triangles are pruned with a KD-tree: the nearest mesh vertex gives an
    upper bound ``u`` on the distance, so only triangles whose centroid lies within
    ``u + R_t`` (``R_t`` = largest centroid-to-corner distance of the triangle) can
    contain a closer point; the exact point-triangle distance is computed for those.

    Parameters
    ----------
    orig_verts : (V, 3) float array
    orig_faces : (F, 3) int array
    query : (M, 3) float array
    chunk : int, default 200000
        Maximum number of (query, triangle) pairs evaluated at once (memory bound).

    Returns
    -------
    triangle_ids : (M,) int64
        Index into ``orig_faces`` of the triangle holding the closest point.
    barycentric : (M, 3) float64
        Barycentric coordinates (non-negative, summing to 1) of the closest point in
        that triangle, ordered like the triangle's corners.
    """
    v = np.asarray(orig_verts, dtype=np.float64)
    f = np.asarray(orig_faces, dtype=np.int64)
    q = np.atleast_2d(np.asarray(query, dtype=np.float64))
    m = len(q)
    tri = v[f]  # (F, 3, 3)
    cent = tri.mean(axis=1)
    rad = np.linalg.norm(tri - cent[:, None, :], axis=2).max(axis=1)
    # the bound must come from a vertex that has triangles: an unreferenced vertex
    # could be close to the query while every triangle is far away
    used = np.unique(f)
    upper, _ = cKDTree(v[used]).query(q)
    ctree = cKDTree(cent)

    best_d = np.full(m, np.inf)
    best_t = np.zeros(m, dtype=np.int64)
    best_b = np.zeros((m, 3))
    # group queries so each batch stays under `chunk` candidate pairs
    start = 0
    while start < m:
        stop = min(m, start + max(1, chunk // 64))
        lists = ctree.query_ball_point(q[start:stop], upper[start:stop] + rad.max() + 1e-12)
        qi = np.concatenate([np.full(len(hits), i + start, dtype=np.int64) for i, hits in enumerate(lists)])
        ti = np.concatenate([np.asarray(hits, dtype=np.int64) for hits in lists])
        keep = np.linalg.norm(q[qi] - cent[ti], axis=1) <= upper[qi] + rad[ti] + 1e-12
        qi, ti = qi[keep], ti[keep]
        for s in range(0, len(qi), chunk):
            qs, ts = qi[s : s + chunk], ti[s : s + chunk]
            bc = _closest_on_triangles(q[qs], tri[ts, 0], tri[ts, 1], tri[ts, 2])
            pt = np.einsum("ij,ijk->ik", bc, tri[ts])
            d = np.linalg.norm(pt - q[qs], axis=1)
            # per-query minimum over this batch of candidates
            order = np.lexsort((d, qs))
            qs_o = qs[order]
            first = np.r_[True, qs_o[1:] != qs_o[:-1]]
            sel = order[first]
            upd = d[sel] < best_d[qs[sel]]
            tgt = qs[sel][upd]
            best_d[tgt] = d[sel][upd]
            best_t[tgt] = ts[sel][upd]
            best_b[tgt] = bc[sel][upd]
        start = stop
    best_b /= best_b.sum(axis=1, keepdims=True)
    return best_t, best_b


def transfer_vertex_values(
    orig_faces: np.ndarray,
    tri_ids: np.ndarray,
    bary: np.ndarray,
    values: np.ndarray,
) -> np.ndarray:
    """Interpolate per-vertex values of the original mesh at surface points.

    Parameters
    ----------
    orig_faces : (F, 3) int array
        Triangles of the mesh ``values`` live on.
    tri_ids : (M,) int array
        Triangle of each point (from :func:`closest_surface_points`).
    bary : (M, 3) float array
        Barycentric coordinates of each point in its triangle.
    values : (V, ...) array
        Per-vertex quantity (positions, texture coordinates, descriptors, ...).

    Returns
    -------
    (M, ...) float64 array
        ``sum_k bary[:, k] * values[orig_faces[tri_ids, k]]``.
    """
    f = np.asarray(orig_faces, dtype=np.int64)[np.asarray(tri_ids, dtype=np.int64)]
    val = np.asarray(values, dtype=np.float64)
    b = np.asarray(bary, dtype=np.float64).reshape((len(f), 3) + (1,) * (val.ndim - 1))
    return (b[:, 0] * val[f[:, 0]]) + (b[:, 1] * val[f[:, 1]]) + (b[:, 2] * val[f[:, 2]])


def carry_correspondence(
    orig_verts: np.ndarray,
    orig_faces: np.ndarray,
    orig_corres: np.ndarray,
    new_verts: np.ndarray,
    new_faces: np.ndarray,
) -> np.ndarray:
    """Carry ground-truth vertex indices from a mesh to its remeshed version.

    For each template point ``orig_verts[orig_corres[i]]`` the new vertex nearest to
    it is chosen. Nearest is right because isotropic remeshing reprojects every new
    vertex onto the original surface: the remeshed surface lies on the original
    one, so the point's own location is covered by new triangles whose corners are
    within one edge length, and the nearest new vertex is the discrete point that
    best represents it (this is how FAUST_r/SCAPE_r ground truth was produced).

    To avoid picking a vertex on a different, nearby part of the body (two limbs
    almost touching, closer than an edge length), the search is restricted to the
    patch where the point lands on the new surface: the closest new triangle plus
    the two-ring of its corners. In the common case this equals the global nearest
    vertex; when the new mesh equals the original the result is exactly
    ``orig_corres``.

    Parameters
    ----------
    orig_verts : (V, 3) float array
    orig_faces : (F, 3) int array
        Unused except for validation; kept so callers pass the full original mesh.
    orig_corres : (N,) int array
        0-based vertex indices on the original mesh; line i is template point i.
    new_verts : (V', 3) float array
    new_faces : (F', 3) int array

    Returns
    -------
    (N,) int64 array
        0-based vertex indices on the new mesh.
    """
    ov = np.asarray(orig_verts, dtype=np.float64)
    oc = np.asarray(orig_corres, dtype=np.int64)
    nv = np.asarray(new_verts, dtype=np.float64)
    nf = np.asarray(new_faces, dtype=np.int64)
    if np.asarray(orig_faces).max(initial=-1) >= len(ov):
        raise ValueError("orig_faces references missing vertices")
    if oc.size and (oc.min() < 0 or oc.max() >= len(ov)):
        raise ValueError("orig_corres out of range")
    pts = ov[oc]
    tri, _ = closest_surface_points(nv, nf, pts)
    # candidates: the landing triangle's corners and their two-rings (the one-ring
    # alone can miss the nearest vertex: the new surface is a chordal approximation,
    # so the closest new triangle can sit one ring off the nearest vertex)
    n = len(nv)
    he = half_edges(nf)
    adj = sp.csr_matrix((np.ones(len(he), dtype=bool), (he[:, 0], he[:, 1])), shape=(n, n))
    adj = adj + adj.T + sp.identity(n, dtype=bool, format="csr")
    m = len(pts)
    rows = np.repeat(np.arange(m), 3)
    corners = sp.csr_matrix((np.ones(3 * m, dtype=bool), (rows, nf[tri].ravel())), shape=(m, n))
    cand = ((corners @ adj) @ adj).tocsr()
    cand.sort_indices()
    qi = np.repeat(np.arange(m), np.diff(cand.indptr))
    vi = cand.indices.astype(np.int64)
    d = np.linalg.norm(nv[vi] - pts[qi], axis=1)
    order = np.lexsort((vi, d, qi))  # ties -> lowest vertex id, for determinism
    first = np.r_[True, qi[order][1:] != qi[order][:-1]]
    out = np.empty(m, dtype=np.int64)
    out[qi[order][first]] = vi[order][first]
    return out
