"""Geodesic distances, used for evaluation only (never by training): per-source functions for heat,
fast marching, exact MMP, edge-graph Dijkstra and ``hybrid`` (exact near the source, heat beyond),
optionally on a midpoint-subdivided mesh (:func:`distance_function`), all-pairs matrices and sampled
vertex pairs.
Details: ``docs/design/geometry_geodesics.md``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

import numpy as np

from surfmnet.errors import InputError
from surfmnet.geometry.mesh import edge_face_counts, half_edges, nonmanifold_problem, vertex_components
from surfmnet.specs import GeodesicsSpec

logger = logging.getLogger(__name__)

#: heat / fmm (potpourri3d), exact (MMP, the tvb-gdist package), dijkstra (shortest paths
#: along mesh edges, scipy: what the ULRSSM family's benchmark files use; it over-estimates surface distances)
#: hybrid: exact MMP on a patch around each source where the patch provably holds the shortest path,
#: heat (on the subdivided mesh) beyond it (:func:`hybrid_function`)
GEODESIC_METHODS = ("heat", "fmm", "exact", "dijkstra", "hybrid")

#: methods that accept ``subdivisions > 0``. Not exact: midpoint subdivision keeps the polyhedral
#: surface, so exact distances would not change, only their cost. Not dijkstra: the new edges are
#: parallel half-copies of the old ones and give no shorter edge paths between original vertices
#: (docs/design/geometry_geodesics.md).
SUBDIVIDED_METHODS = ("heat", "fmm", "hybrid")

#: methods whose solvers need every edge to have at most two faces (MMP corrupts memory, fast marching
#: refuses); ``hybrid`` leaves the faces of non-manifold edges out of its exact patches instead
MANIFOLD_ONLY_METHODS = ("exact", "fmm")

GDIST_MISSING = ("geodesics methods 'exact' and 'hybrid' need the package tvb-gdist "
                 "(pip install 'tvb-gdist>=2.9.2,<3', or pip install -e .)")


def subdivide_midpoints(verts: np.ndarray, faces: np.ndarray, rounds: int) -> tuple[np.ndarray, np.ndarray]:
    """``rounds`` rounds of midpoint subdivision (each triangle into four).

    The original vertices keep their indices (they come first) and the polyhedral surface is
    unchanged (new vertices are edge midpoints), so exact distances between original vertices are
    the same on the subdivided mesh.

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int
    rounds : int >= 0

    Returns
    -------
    verts : (V', 3) float64, ``verts[:V]`` the input vertices
    faces : (4**rounds * F, 3) int64
    """
    import trimesh

    if rounds < 0:
        raise ValueError(f"subdivisions must be >= 0, got {rounds}")
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    for _ in range(int(rounds)):
        verts, faces = trimesh.remesh.subdivide(verts, faces)
    return np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def _solver(verts: np.ndarray, faces: np.ndarray, method: str) -> Callable[[int], np.ndarray]:
    """Per-source distances to every vertex of (verts, faces), for one method."""
    if method == "heat":
        import potpourri3d as pp3d

        solver = pp3d.MeshHeatMethodDistanceSolver(verts, faces)
        return solver.compute_distance
    if method == "fmm":
        import potpourri3d as pp3d

        solver = pp3d.MeshFastMarchingDistanceSolver(verts, faces)

        def fmm(i: int) -> np.ndarray:
            # a source curve of one point, expressed as a (vertex, barycentric) surface point
            return np.asarray(solver.compute_distance([[(int(i), [])]]))

        return fmm
    if method == "exact":
        def exact(i: int) -> np.ndarray:
            return exact_distances(verts, faces, int(i))

        return exact
    if method == "dijkstra":
        import scipy.sparse as sp
        from scipy.sparse.csgraph import dijkstra

        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        edges = np.unique(np.sort(edges, axis=1), axis=0)  # each undirected edge once (no summed duplicates)
        lengths = np.linalg.norm(verts[edges[:, 0]] - verts[edges[:, 1]], axis=1)
        graph = sp.csr_matrix((lengths, (edges[:, 0], edges[:, 1])), shape=(len(verts), len(verts)))

        block: dict[int, np.ndarray] = {}
        last = [-2]

        def shortest_paths(i: int) -> np.ndarray:
            # consecutive sources (a full matrix): solve 256 at a time in one C call, not one Python
            # call each; any other order (sampled sources) solves one at a time
            i = int(i)
            if i not in block:
                block.clear()
                stop = min(i + 256, graph.shape[0]) if i == last[0] + 1 else i + 1
                rows = np.arange(i, stop)
                block.update(zip(rows.tolist(), np.atleast_2d(dijkstra(graph, directed=False, indices=rows))))
            last[0] = i
            return block[i]

        return shortest_paths
    raise ValueError(f"unknown geodesic method {method!r}; use one of {GEODESIC_METHODS}")


def exact_distances(verts: np.ndarray, faces: np.ndarray, source: int) -> np.ndarray:
    """Exact polyhedral (MMP) distances from vertex ``source`` to every vertex (tvb-gdist). -> (V,) float64

    A vertex the propagation does not reach gets ``inf``: every vertex of another connected piece,
    and now and then a vertex of the source's own piece (Kirsanov's MMP loses a few windows on some
    meshes: 2-3 vertices for 3 of FAUST 7k ``tr_reg_083``'s 6890 source patches).
    """
    try:
        import gdist
    except ImportError:
        raise ImportError(GDIST_MISSING) from None
    return np.asarray(gdist.compute_gdist(np.ascontiguousarray(verts, dtype=np.float64),
                                          np.ascontiguousarray(faces, dtype=np.int32),
                                          np.array([source], dtype=np.int32)), dtype=np.float64)


def patch_exact(verts: np.ndarray, faces: np.ndarray, source: int, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact distances from ``source`` on the patch of faces whose three vertices are ``inside``,
    and the patch vertices where they are global geodesic distances.

    A path that leaves the patch crosses its boundary; a point of a boundary edge (a, b) is at
    least ``min(d_a, d_b) - |ab| / 2`` from the source (triangle inequality along the edge), so a
    vertex whose patch distance is at most ``r_safe``, the smallest such bound over the boundary,
    has no shorter path outside the patch: its patch distance is the global one.

    Returns
    -------
    vertices : (P,) int, the patch vertices (indices into ``verts``) that hold global distances
    dist : (P,) float64, their exact distances from ``source``
    """
    patch_faces = faces[inside[faces].all(axis=1)]
    patch_verts, local = np.unique(patch_faces, return_inverse=True)
    local = local.reshape(-1, 3)
    where = np.searchsorted(patch_verts, source)
    if where >= len(patch_verts) or patch_verts[where] != source:
        return np.empty(0, dtype=np.int64), np.empty(0)
    # only the source's connected piece (MMP cannot reach the others): their vertices keep the heat distances
    labels = vertex_components(local, len(patch_verts))
    piece = labels[local[:, 0]] == labels[where]
    if not piece.all():
        patch_verts, local = np.unique(patch_verts[local[piece]], return_inverse=True)
        local = local.reshape(-1, 3)
        where = np.searchsorted(patch_verts, source)
    dist = exact_distances(verts[patch_verts], local, int(where))
    unique, count = edge_face_counts(local)
    boundary = unique[count == 1]  # edges of one patch face
    unreached = ~np.isfinite(dist)
    if unreached.any():  # the faces at a vertex MMP did not reach leave the patch: their edges bound it too
        boundary = np.concatenate([boundary, half_edges(local[unreached[local].any(axis=1)])])
    if len(boundary):
        lv = verts[patch_verts]
        half = 0.5 * np.linalg.norm(lv[boundary[:, 0]] - lv[boundary[:, 1]], axis=1)
        r_safe = float((np.minimum(dist[boundary[:, 0]], dist[boundary[:, 1]]) - half).min())
    else:
        r_safe = np.inf  # the patch is the whole (closed) surface
    keep = np.isfinite(dist) & (dist <= r_safe)
    return patch_verts[keep], dist[keep]


def faces_off_nonmanifold_edges(faces: np.ndarray) -> np.ndarray:
    """Mask of the faces none of whose edges is shared by more than two faces. -> (F,) bool"""
    edges = np.sort(half_edges(faces), axis=1)  # face f's edges at rows f, F + f, 2F + f
    _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    return ~(counts[inverse.ravel()] > 2).reshape(3, len(faces)).any(axis=0)


def hybrid_function(verts: np.ndarray, faces: np.ndarray, radius: float,
                    subdivisions: int = GeodesicsSpec.subdivisions) -> Callable[[int], np.ndarray]:
    """Per-source distances, exact within about ``radius`` of the source, heat beyond.

    The heat method on the (subdivided) mesh gives every distance; the faces whose vertices it puts
    within ``1.2 * radius`` of the source (a margin for its short-range under-reading) form a patch
    on which exact MMP distances replace the heat ones wherever :func:`patch_exact` proves them
    global. Map errors are mostly short, where the heat method reads lowest; far from the source
    the heat method's relative error is small (docs/design/geometry_geodesics.md). On a mesh with
    non-manifold edges the patches leave out the faces of those edges (MMP needs a manifold patch);
    the proof still holds, those faces' edges becoming patch boundary, and near them the heat
    distances stay.
    """
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    far = distance_function(verts, faces, "heat", subdivisions)
    exact_distances(verts[:3], np.array([[0, 1, 2]]), 0)  # a missing tvb-gdist fails here, not per source
    manifold_faces = faces[faces_off_nonmanifold_edges(faces)]

    def hybrid(i: int) -> np.ndarray:
        dist = far(int(i))
        near, exact = patch_exact(verts, manifold_faces, int(i), dist < 1.2 * radius)
        dist[near] = exact
        return dist

    return hybrid


def distance_function(verts: np.ndarray, faces: np.ndarray, method: str, subdivisions: int = GeodesicsSpec.subdivisions,
                      radius: float | None = None, source: str = "<mesh>") -> Callable[[int], np.ndarray]:
    """A reusable per-source geodesic distance function (one factorisation / set-up, many sources).

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int
    method : one of :data:`GEODESIC_METHODS`
    subdivisions : int >= 0, rounds of midpoint subdivision before solving (heat, fmm, and the heat
        part of hybrid, see :data:`SUBDIVIDED_METHODS`); sources and returned distances are the
        original vertices'.
    radius : hybrid only (required there): the exact neighbourhood of each source, in the mesh's
        units (:func:`hybrid_function`; the workflow's is ``specs.GeodesicsSpec.radius`` x sqrt(area))
    source : the mesh's file, named in errors

    Returns
    -------
    fn : callable, ``fn(i)`` -> (V,) float64, distances from vertex ``i`` to every original vertex
        (unsymmetrised, unclipped)

    Raises
    ------
    InputError
        ``exact`` or ``fmm`` on a mesh with non-manifold edges (:data:`MANIFOLD_ONLY_METHODS`)
    """
    if method not in GEODESIC_METHODS:
        raise ValueError(f"unknown geodesic method {method!r}; use one of {GEODESIC_METHODS}")
    subdivisions = int(subdivisions)
    if subdivisions < 0:
        raise ValueError(f"subdivisions must be >= 0, got {subdivisions}")
    if subdivisions and method not in SUBDIVIDED_METHODS:
        reason = {"exact": "it leaves exact polyhedral distances unchanged",
                  "dijkstra": "it adds no shorter edge paths between the original vertices"}[method]
        raise ValueError(f"geodesics method {method!r} takes no subdivisions (midpoint subdivision: {reason}); "
                         f"use subdivisions 0 or one of {SUBDIVIDED_METHODS}")
    if method in MANIFOLD_ONLY_METHODS:
        problem = nonmanifold_problem(faces)
        if problem:
            raise InputError(source, f"{problem}: geodesics method {method!r} needs a manifold mesh; "
                             "use 'hybrid' or 'heat'")
    if method == "hybrid":
        if radius is None:
            raise ValueError("geodesics method 'hybrid' needs its exact neighbourhood's radius")
        return hybrid_function(verts, faces, radius=radius, subdivisions=subdivisions)
    n = len(verts)
    verts, faces = subdivide_midpoints(verts, faces, subdivisions)
    solve = _solver(np.ascontiguousarray(verts), np.ascontiguousarray(faces), method)
    if not subdivisions:
        return lambda i: np.asarray(solve(int(i)), dtype=np.float64)
    return lambda i: np.asarray(solve(int(i)), dtype=np.float64)[:n]


def geodesic_distances(
    verts: np.ndarray,
    faces: np.ndarray,
    sources: Iterable[int] | None = None,
    *,
    method: str,
    progress: bool = False,
    subdivisions: int = GeodesicsSpec.subdivisions,
    radius: float | None = None,
    source: str = "<mesh>",
) -> np.ndarray:
    """Geodesic distances from each source vertex to every vertex.

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int
    sources : source vertex indices (default: all vertices)
    method : one of :data:`GEODESIC_METHODS`
    subdivisions : int >= 0, rounds of midpoint subdivision the solver works on (see
        :func:`distance_function`); the result is restricted to the original vertices
    radius : the hybrid method's exact neighbourhood (required for it; :func:`hybrid_function`)
    source : the mesh's file, named in errors

    Returns
    -------
    dist : (S, V) float64 ; for all sources the matrix is symmetrised, ``(D + D.T) / 2``, since
        the heat method (and fast marching) is not exactly symmetric.
    """
    n = len(verts)
    all_sources = sources is None
    src = np.arange(n) if all_sources else np.asarray(list(sources), dtype=np.int64)
    fn = distance_function(verts, faces, method, subdivisions, radius, source)
    out = np.empty((len(src), n), dtype=np.float64)
    iterator = src
    if progress:
        from tqdm import tqdm

        label = f"{method}, {subdivisions} subdivisions" if subdivisions else method
        iterator = tqdm(src, desc=f"geodesics ({label})", unit="src", mininterval=2.0)
    for row, s in enumerate(iterator):
        out[row] = fn(int(s))
    bad = ~np.isfinite(out)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise InputError(source, f"geodesics method {method!r} left {int(bad.sum())} distance(s) unreached "
                         f"(first from vertex {int(src[row])}: {int(bad[row].sum())} vertices); a mesh in several "
                         "pieces, or MMP's occasional lost windows with 'exact' (use 'hybrid')")
    np.maximum(out, 0.0, out=out)
    if all_sources:
        out = 0.5 * (out + out.T)
        np.fill_diagonal(out, 0.0)
    return out


def pair_distances(fn: Callable[[int], np.ndarray], sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Distances between vertex pairs, one call of a per-source function per distinct source.

    Parameters
    ----------
    fn : per-source distance function (:func:`distance_function`)
    sources, targets : (N,) int, the pairs ``(sources[k], targets[k])``

    Returns
    -------
    dist : (N,) float64, ``fn(sources[k])[targets[k]]`` clipped at 0
    """
    sources, targets = np.asarray(sources, dtype=np.int64), np.asarray(targets, dtype=np.int64)
    if sources.shape != targets.shape:
        raise ValueError(f"sources {sources.shape} and targets {targets.shape} differ in shape")
    out = np.empty(len(sources), dtype=np.float64)
    distinct, inverse = np.unique(sources, return_inverse=True)
    for j, s in enumerate(distinct):
        rows = np.flatnonzero(inverse == j)
        out[rows] = fn(int(s))[targets[rows]]
    if not np.all(np.isfinite(out)):
        raise RuntimeError("geodesic solver returned non-finite distances (disconnected mesh?)")
    return np.maximum(out, 0.0)
