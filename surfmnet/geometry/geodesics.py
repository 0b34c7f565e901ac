"""Geodesic distance matrices, used for evaluation only (never by training).

Details: ``docs/design/geometry_geodesics.md``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

import numpy as np

logger = logging.getLogger(__name__)

#: heat / fmm (potpourri3d), exact (gdist, optional), dijkstra (shortest paths along mesh edges,
#: scipy: what the ULRSSM family's benchmark files use; it over-estimates surface distances)
GEODESIC_METHODS = ("heat", "fmm", "exact", "dijkstra")


def _distance_function(verts: np.ndarray, faces: np.ndarray, method: str) -> Callable[[int], np.ndarray]:
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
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
        try:
            import gdist
        except ImportError:
            raise ImportError("geodesics method 'exact' needs the optional package gdist (pip install gdist)") from None
        faces32 = faces.astype(np.int32)

        def exact(i: int) -> np.ndarray:
            return gdist.compute_gdist(verts, faces32, source_indices=np.array([i], dtype=np.int32))

        return exact
    if method == "dijkstra":
        import scipy.sparse as sp
        from scipy.sparse.csgraph import dijkstra

        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        edges = np.unique(np.sort(edges, axis=1), axis=0)  # each undirected edge once (no summed duplicates)
        lengths = np.linalg.norm(verts[edges[:, 0]] - verts[edges[:, 1]], axis=1)
        graph = sp.csr_matrix((lengths, (edges[:, 0], edges[:, 1])), shape=(len(verts), len(verts)))

        block: dict[int, np.ndarray] = {}

        def shortest_paths(i: int) -> np.ndarray:
            # sources come in order: solve 256 at a time in one C call, not one Python call each
            if int(i) not in block:
                block.clear()
                rows = np.arange(int(i), min(int(i) + 256, len(verts)))
                block.update(zip(rows.tolist(), dijkstra(graph, directed=False, indices=rows)))
            return block[int(i)]

        return shortest_paths
    raise ValueError(f"unknown geodesic method {method!r}; use one of {GEODESIC_METHODS}")


def geodesic_distances(
    verts: np.ndarray,
    faces: np.ndarray,
    sources: Iterable[int] | None = None,
    method: str = "heat",
    progress: bool = False,
) -> np.ndarray:
    """Geodesic distances from each source vertex to every vertex.

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int
    sources : source vertex indices (default: all vertices)
    method : one of :data:`GEODESIC_METHODS`

    Returns
    -------
    dist : (S, V) float64 ; for all sources and the heat method the matrix is
        symmetrised, ``(D + D.T) / 2``, since the heat method is not exactly symmetric.
    """
    n = len(verts)
    all_sources = sources is None
    src = np.arange(n) if all_sources else np.asarray(list(sources), dtype=np.int64)
    fn = _distance_function(verts, faces, method)
    out = np.empty((len(src), n), dtype=np.float64)
    iterator = src
    if progress:
        from tqdm import tqdm

        iterator = tqdm(src, desc=f"geodesics ({method})", unit="src", mininterval=2.0)
    for row, s in enumerate(iterator):
        out[row] = fn(int(s))
    if not np.all(np.isfinite(out)):
        raise RuntimeError("geodesic solver returned non-finite distances (disconnected mesh?)")
    np.maximum(out, 0.0, out=out)
    if all_sources:
        out = 0.5 * (out + out.T)
        np.fill_diagonal(out, 0.0)
    return out
