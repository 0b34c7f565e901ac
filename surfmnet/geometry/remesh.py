"""Independent remeshing of a shape and transfer of ground truth through it.

Details: ``docs/design/geometry_remesh.md``.
"""

from __future__ import annotations

import logging

import numpy as np
import pymeshlab
import scipy.sparse as sp
from scipy.spatial import cKDTree

from surfmnet.geometry.mesh import face_components, half_edges, surface_area

logger = logging.getLogger(__name__)

__all__ = [
    "remesh",
    "target_edge_length",
    "is_closed_manifold",
    "carry_correspondence",
    "closest_surface_points",
    "transfer_vertex_values",
]


# ---------------------------------------------------------------------------
# small mesh utilities
# ---------------------------------------------------------------------------


def target_edge_length(area: float, target_vertices: int) -> float:
    """Edge length of an equilateral closed triangulation with the given area and vertex count.

    ``A = F sqrt(3)/4 L^2`` with ``F = 2 V`` (Euler, genus 0, large V).

    Parameters
    ----------
    area : float
        Total surface area.
    target_vertices : int
        Desired number of vertices.

    Returns
    -------
    float
    """
    if target_vertices <= 0:
        raise ValueError("target_vertices must be positive")
    return float(np.sqrt(2.0 * area / (np.sqrt(3.0) * target_vertices)))


def is_closed_manifold(verts: np.ndarray, faces: np.ndarray) -> bool:
    """Whether the mesh is a single closed, consistently oriented two-manifold.

    Checks: every undirected edge is shared by exactly two faces with opposite
    orientation, every vertex is referenced and has a single fan (disk) of faces,
    and the faces form a single connected component.

    Parameters
    ----------
    verts : (V, 3) float array
    faces : (F, 3) int array

    Returns
    -------
    bool
    """
    f = np.asarray(faces, dtype=np.int64)
    n_v = len(verts)
    if len(f) == 0 or np.any(f[:, 0] == f[:, 1]) or np.any(f[:, 1] == f[:, 2]) or np.any(f[:, 0] == f[:, 2]):
        return False
    he = half_edges(f)
    # each directed half-edge exactly once and its twin present <=> closed, oriented, edge-manifold
    key = he[:, 0] * n_v + he[:, 1]
    if len(np.unique(key)) != len(key):
        return False
    twin = he[:, 1] * n_v + he[:, 0]
    if not np.all(np.isin(twin, key)):
        return False
    if len(np.unique(f)) != n_v:
        return False
    # vertex manifoldness: on a closed edge-manifold mesh a vertex is manifold iff
    # its faces form one fan, i.e. #faces == #distinct neighbours (a single cycle).
    n_faces_at = np.bincount(f.ravel(), minlength=n_v)
    und = np.unique(np.sort(he, axis=1), axis=0)
    n_nbrs = np.bincount(und.ravel(), minlength=n_v)
    if not np.array_equal(n_faces_at, n_nbrs):
        return False
    # Euler characteristic check of single fans is implied; now connectivity
    return int(face_components(f, n_v).max()) == 0


def _largest_component(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the component with most faces and drop unreferenced vertices."""
    lab = face_components(faces, len(verts))
    if lab.max() > 0:
        keep = lab == np.argmax(np.bincount(lab))
        logger.debug("remesh: dropping %d small face(s) in %d extra component(s)", (~keep).sum(), lab.max())
        faces = faces[keep]
    used = np.unique(faces)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return verts[used], remap[faces]


# ---------------------------------------------------------------------------
# remeshing
# ---------------------------------------------------------------------------


#: ``isotropic``: uniform edge length; ``adaptive``: MeshLab's curvature-adaptive edge length
#: (dense where the surface bends, sparse where it is flat); ``anisotropic``: isotropic remeshing of
#: the shape squeezed by ``ANISOTROPY`` along its principal axis, then stretched back (triangles
#: elongated ~2:1 along that axis); ``graded``: coarse isotropic remeshing, then the half of the
#: surface highest along the principal axis remeshed ``GRADED_COARSENING`` times finer (that half
#: holds ~2.5x as many vertices as the other)
REMESH_STYLES = ("isotropic", "adaptive", "anisotropic", "graded")
ANISOTROPY = 2.0
GRADED_COARSENING = 2.5


def _principal_axis(verts: np.ndarray) -> np.ndarray:
    centred = verts - verts.mean(axis=0)
    return np.linalg.eigh(centred.T @ centred)[1][:, -1]


def _squeeze(verts: np.ndarray, axis: np.ndarray, factor: float) -> np.ndarray:
    """Scale coordinates along the unit ``axis`` by ``factor`` (an affine map: points on the
    surface stay on the mapped surface)."""
    along = verts @ axis
    return verts + ((factor - 1.0) * along)[:, None] * axis[None, :]


def _remesh_once(verts: np.ndarray, faces: np.ndarray, length: float, iterations: int,
                 style: str = "isotropic") -> tuple[np.ndarray, np.ndarray]:
    if style == "anisotropic":
        axis = _principal_axis(verts)
        v, f = _remesh_once(_squeeze(verts, axis, 1.0 / ANISOTROPY), faces, length / np.sqrt(ANISOTROPY),
                            iterations)
        return _squeeze(v, axis, ANISOTROPY), f
    if style == "graded":
        # the fine length is set so that the total is near the isotropic count; remesh() corrects it
        fine = length / np.sqrt(2.0 / (1.0 + GRADED_COARSENING ** -2))
        v, f = _remesh_once(verts, faces, fine * GRADED_COARSENING, iterations)
        return _refine_upper_half(v, f, fine, iterations)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=verts, face_matrix=faces.astype(np.int32)))
    ms.meshing_remove_unreferenced_vertices()
    # every parameter is passed: pymeshlab keeps a filter's last values between calls (a
    # `selectedonly=True` from a graded remeshing would otherwise leave the next mesh untouched)
    ms.meshing_isotropic_explicit_remeshing(
        iterations=int(iterations),
        adaptive=style == "adaptive",
        selectedonly=False,
        targetlen=pymeshlab.PureValue(float(length)),
        # reprojection keeps every new vertex on the input surface; carry_correspondence relies on it
        reprojectflag=True,
        checksurfdist=True,
    )
    ms.meshing_remove_null_faces()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    v = np.ascontiguousarray(m.vertex_matrix(), dtype=np.float64)
    f = np.ascontiguousarray(m.face_matrix(), dtype=np.int64)
    return _largest_component(v, f)


def _refine_upper_half(verts: np.ndarray, faces: np.ndarray, length: float, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic remeshing, at ``length``, of only the faces above the median along the principal
    axis of a mesh remeshed at ``GRADED_COARSENING * length``."""
    height = verts @ _principal_axis(verts)
    upper = height[faces].mean(axis=1) > np.median(height)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=verts, face_matrix=faces.astype(np.int32),
                               f_scalar_array=upper.astype(np.float64)))
    ms.compute_selection_by_condition_per_face(condselect="fq > 0.5")
    ms.meshing_isotropic_explicit_remeshing(iterations=int(iterations), selectedonly=True, adaptive=False,
                                            targetlen=pymeshlab.PureValue(float(length)), reprojectflag=True,
                                            checksurfdist=True)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return _largest_component(np.ascontiguousarray(m.vertex_matrix(), dtype=np.float64),
                              np.ascontiguousarray(m.face_matrix(), dtype=np.int64))


def remesh(
    verts: np.ndarray,
    faces: np.ndarray,
    target_vertices: int,
    iterations: int = 10,
    seed: int = 0,
    *,
    tol: float = 0.05,
    max_tries: int = 6,
    style: str = "isotropic",
) -> tuple[np.ndarray, np.ndarray]:
    """Remesh a closed surface independently to about ``target_vertices`` vertices.

    Isotropic explicit remeshing (MeshLab) with a target edge length derived from
    the surface area and ``target_vertices`` (see module docstring), corrected by
    re-running from the input until the vertex count is within ``tol`` of the target
    (or ``max_tries`` is reached; the closest valid result is returned and a warning
    logged if it is off by more than 10%).

    Parameters
    ----------
    verts : (V, 3) float array
        Input vertex positions.
    faces : (F, 3) int array
        Input triangles (a closed manifold surface; a single component is expected).
    target_vertices : int
        Desired number of output vertices.
    iterations : int, default 10
        Remeshing iterations per try (split / collapse / flip / smooth / reproject).
    seed : int, default 0
        Accepted for interface stability and recorded in the log; the MeshLab filter
        has no random component, so the output is a deterministic function of the
        input and does not depend on it.
    tol : float, default 0.05
        Relative vertex-count tolerance at which adjustment stops.
    max_tries : int, default 6
        Maximum number of remeshing runs.
    style : str, default "isotropic"
        One of :data:`REMESH_STYLES` (the others give the robustness benchmarks their
        differently sampled meshes).

    Returns
    -------
    verts : (V', 3) float64 array
    faces : (F', 3) int64 array
        A single closed two-manifold component without unreferenced vertices.

    Raises
    ------
    RuntimeError
        If no try produced a closed single-component manifold.
    """
    v = np.ascontiguousarray(verts, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError("verts must be (V, 3) and faces (F, 3)")
    if target_vertices < 4:
        raise ValueError("target_vertices must be at least 4")
    if style not in REMESH_STYLES:
        raise ValueError(f"remesh style must be one of {REMESH_STYLES}, got {style!r}")
    length = target_edge_length(surface_area(v, f), target_vertices)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    history: list[tuple[float, int]] = []
    exponent = 2.0
    for attempt in range(max_tries):
        nv, nf = _remesh_once(v, f, length, iterations, style)
        n = len(nv)
        history.append((length, n))
        err = abs(n - target_vertices) / target_vertices
        valid = is_closed_manifold(nv, nf)
        logger.debug(
            "remesh try %d: edge length %.6g -> %d vertices (target %d, err %.3f, valid %s, seed %d)",
            attempt, length, n, target_vertices, err, valid, seed,
        )
        if valid and (best is None or err < best[0]):
            best = (err, nv, nf)
        if valid and err <= tol:
            break
        if len(history) >= 2:
            (l1, n1), (l2, n2) = history[-2], history[-1]
            if l1 != l2 and n1 != n2 and n1 > 0 and n2 > 0:
                # V ~ L^-b; clip b because near the surface-distance limit the count
                # barely responds and an unclipped secant step would explode
                exponent = float(np.clip(-np.log(n2 / n1) / np.log(l2 / l1), 0.5, 4.0))
        if n == 0:
            length *= 0.5
        elif valid or n != target_vertices:
            length *= (n / target_vertices) ** (1.0 / exponent)
        else:
            # right size but broken topology: nudge the length to get a different result
            length *= 1.01
    if best is None:
        raise RuntimeError(f"remesh: no valid closed manifold after {max_tries} tries ({history})")
    err, nv, nf = best
    if err > 0.1:
        logger.warning("remesh: %d vertices, %.1f%% off target %d", len(nv), 100 * err, target_vertices)
    return nv, nf


# ---------------------------------------------------------------------------
# closest points and transfer
# ---------------------------------------------------------------------------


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
