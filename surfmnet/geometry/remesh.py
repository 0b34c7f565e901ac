"""Independent remeshing of a shape (isotropic, graded, anisotropic, marching cubes, shuffled) with pymeshlab,
and decimation to a subset of its vertices.

Ground truth is carried through it by :mod:`surfmnet.geometry.transfer`.

Details: ``docs/design/geometry_remesh.md``.
"""

from __future__ import annotations

import logging

import numpy as np
import pymeshlab

from surfmnet.geometry.mesh import face_components, half_edges, surface_area

logger = logging.getLogger(__name__)

__all__ = [
    "remesh",
    "shuffle_vertices",
    "target_edge_length",
    "is_closed_manifold",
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
#: surface highest along the principal axis remeshed ``GRADED_COARSENING`` times finer (edges that much
#: shorter, so several times the other half's vertices per area); ``marching``: marching cubes on the signed distance
#: sampled on a regular grid (MeshLab's uniform resampling; many slivers, vertices off the input
#: surface by a fraction of a cell); ``shuffled``: isotropic, then the vertices in a random order
REMESH_STYLES = ("isotropic", "adaptive", "anisotropic", "graded", "marching", "shuffled", "decimated")
ANISOTROPY = 2.0
GRADED_COARSENING = 2.5
#: marching cubes' cell / the isotropic edge length of the same vertex count (a marching-cubes surface
#: holds about 1.26x the vertices of an isotropic one per squared edge)
MARCHING_CELL = 1.12
#: the level set extracted, in cells outside the surface: at 0, parts thinner than a cell (fingers)
#: fall through the grid and leave holes; 0.3 keeps them closed and grows the shape by a third of a cell
MARCHING_OFFSET = 0.3
#: holes of the marching-cubes surface with fewer boundary edges than this are closed
MARCHING_MAX_HOLE = 200


def _mesh_set(verts: np.ndarray, faces: np.ndarray, **arrays: np.ndarray) -> pymeshlab.MeshSet:
    """A MeshSet holding one mesh (``arrays``: per-element attributes, e.g. ``f_scalar_array``)."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=verts, face_matrix=faces.astype(np.int32), **arrays))
    return ms


def _largest_of(ms: pymeshlab.MeshSet) -> tuple[np.ndarray, np.ndarray]:
    """The largest connected component of a MeshSet's current mesh, as (float64, int64) arrays."""
    m = ms.current_mesh()
    return _largest_component(np.ascontiguousarray(m.vertex_matrix(), dtype=np.float64),
                              np.ascontiguousarray(m.face_matrix(), dtype=np.int64))


def _principal_axis(verts: np.ndarray) -> np.ndarray:
    centred = verts - verts.mean(axis=0)
    return np.linalg.eigh(centred.T @ centred)[1][:, -1]


def _squeeze(verts: np.ndarray, axis: np.ndarray, factor: float) -> np.ndarray:
    """Scale coordinates along the unit ``axis`` by ``factor`` (an affine map: points on the
    surface stay on the mapped surface)."""
    along = verts @ axis
    return verts + ((factor - 1.0) * along)[:, None] * axis[None, :]


def _remesh_once(verts: np.ndarray, faces: np.ndarray, length: float, iterations: int,
                 style: str = REMESH_STYLES[0]) -> tuple[np.ndarray, np.ndarray]:
    if style == "anisotropic":
        axis = _principal_axis(verts)
        v, f = _remesh_once(_squeeze(verts, axis, 1.0 / ANISOTROPY), faces, length / np.sqrt(ANISOTROPY),
                            iterations)
        return _squeeze(v, axis, ANISOTROPY), f
    if style == "marching":
        return _marching_cubes(verts, faces, MARCHING_CELL * length)
    if style == "graded":
        # the fine length is set so that the total is near the isotropic count; remesh() corrects it
        fine = length / np.sqrt(2.0 / (1.0 + GRADED_COARSENING ** -2))
        v, f = _remesh_once(verts, faces, fine * GRADED_COARSENING, iterations)
        return _refine_upper_half(v, f, fine, iterations)
    ms = _mesh_set(verts, faces)
    ms.meshing_remove_unreferenced_vertices()
    # every parameter is passed: pymeshlab keeps a filter's last values between calls (a
    # `selectedonly=True` from a graded remeshing would otherwise leave the next mesh untouched)
    ms.meshing_isotropic_explicit_remeshing(
        iterations=int(iterations),
        adaptive=style == "adaptive",  # "shuffled" is isotropic here; remesh() permutes after
        selectedonly=False,
        targetlen=pymeshlab.PureValue(float(length)),
        # reprojection keeps every new vertex on the input surface; carry_correspondence relies on it
        reprojectflag=True,
        checksurfdist=True,
    )
    ms.meshing_remove_null_faces()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_unreferenced_vertices()
    return _largest_of(ms)


def _decimate(verts: np.ndarray, faces: np.ndarray, target_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge collapse (MeshLab) to ``target_vertices``, topology preserved, each collapse keeping one
    of its two vertices (no optimal placement): the output's vertices are a subset of the input's."""
    euler = len(verts) - len(half_edges(faces)) // 2 + len(faces)  # V - E + F of the input
    ms = _mesh_set(verts, faces)
    ms.meshing_remove_unreferenced_vertices()
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(2 * (target_vertices - euler)),  # F = 2V - 2 chi on a closed triangle mesh
        qualitythr=0.3, preserveboundary=False, preservenormal=True, preservetopology=True,
        optimalplacement=False, planarquadric=True, autoclean=True, selected=False,
    )
    return _largest_of(ms)


def _marching_cubes(verts: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes (MeshLab's ``generate_resampled_uniform_mesh``) on the signed distance to the
    surface, sampled in cubes of side ``cell``, at ``MARCHING_OFFSET`` cells outside it."""
    ms = _mesh_set(verts, faces)
    ms.generate_resampled_uniform_mesh(cellsize=pymeshlab.PureValue(float(cell)),
                                       offset=pymeshlab.PureValue(float(MARCHING_OFFSET * cell)),
                                       mergeclosevert=False, discretize=False, multisample=False, absdist=False)
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    # the filter leaves a few small holes where the surface is thinner than a cell; close them
    return close_small_holes(*_largest_of(ms), max_hole=MARCHING_MAX_HOLE)


def close_small_holes(verts: np.ndarray, faces: np.ndarray, max_hole: int) -> tuple[np.ndarray, np.ndarray]:
    """Close every hole of fewer than ``max_hole`` boundary edges (MeshLab's hole filling), repair
    non-manifold edges and vertices, and keep the largest component; larger holes stay open.

    Returns
    -------
    verts : (V', 3) float64 array
    faces : (F', 3) int64 array
    """
    ms = _mesh_set(verts, faces)
    ms.meshing_close_holes(maxholesize=int(max_hole), newfaceselected=False, selfintersection=False)
    ms.meshing_repair_non_manifold_edges()
    ms.meshing_repair_non_manifold_vertices()
    ms.meshing_remove_unreferenced_vertices()
    return _largest_of(ms)


def shuffle_vertices(verts: np.ndarray, faces: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The same mesh with its vertices in a random order (``numpy.random.default_rng(seed)``).

    Returns
    -------
    verts : (V, 3) array
        ``verts[perm]``.
    faces : (F, 3) int64 array
        The same triangles on the new indices.
    """
    perm = np.random.default_rng(seed).permutation(len(verts))
    new_index = np.empty(len(verts), dtype=np.int64)
    new_index[perm] = np.arange(len(verts))
    return verts[perm], new_index[np.asarray(faces, dtype=np.int64)]


def _refine_upper_half(verts: np.ndarray, faces: np.ndarray, length: float, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic remeshing, at ``length``, of only the faces above the median along the principal
    axis of a mesh remeshed at ``GRADED_COARSENING * length``."""
    height = verts @ _principal_axis(verts)
    upper = height[faces].mean(axis=1) > np.median(height)
    ms = _mesh_set(verts, faces, f_scalar_array=upper.astype(np.float64))
    ms.compute_selection_by_condition_per_face(condselect="fq > 0.5")
    ms.meshing_isotropic_explicit_remeshing(iterations=int(iterations), selectedonly=True, adaptive=False,
                                            targetlen=pymeshlab.PureValue(float(length)), reprojectflag=True,
                                            checksurfdist=True)
    ms.meshing_remove_unreferenced_vertices()
    return _largest_of(ms)


def remesh(
    verts: np.ndarray,
    faces: np.ndarray,
    target_vertices: int,
    iterations: int = 10,
    seed: int = 0,
    *,
    tol: float = 0.05,
    max_tries: int = 6,
    style: str = REMESH_STYLES[0],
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
        The vertex order of the ``shuffled`` style; the MeshLab filters have no random
        component, so every other style's output does not depend on it.
    tol : float, default 0.05
        Relative vertex-count tolerance at which adjustment stops.
    max_tries : int, default 6
        Maximum number of remeshing runs.
    style : str, default ``REMESH_STYLES[0]`` ("isotropic", the schema's ``remesh.style`` default)
        One of :data:`REMESH_STYLES` (the others give the robustness benchmarks their
        differently sampled meshes). ``decimated`` is one quadric edge collapse to the target, whose
        vertices are a subset of the input's (coarse copies for training); ``tol`` and ``max_tries``
        do not apply to it.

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
    if style == "decimated":
        nv, nf = _decimate(v, f, target_vertices)
        if not is_closed_manifold(nv, nf):
            raise RuntimeError(f"remesh: decimation to {target_vertices} vertices gave no closed manifold "
                               f"({len(nv)} vertices)")
        return nv, nf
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
    if style == "shuffled":
        return shuffle_vertices(nv, nf, seed)
    return nv, nf

