"""Loading, validating and normalising triangle meshes and ground-truth files.

Details: ``docs/design/geometry_mesh.md``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from surfmnet.atomic import atomic_path
from surfmnet.errors import InputError

logger = logging.getLogger(__name__)

MESH_EXTENSIONS = (".off", ".ply", ".obj")


@dataclass
class Mesh:
    """A validated triangle mesh.

    Attributes
    ----------
    verts : (V, 3) float64
    faces : (F, 3) int64
    kept_vertices : (V,) int64
        Index in the file of each kept vertex (identity unless unreferenced vertices
        were dropped).
    n_file_vertices : int
        Number of vertices in the file.
    """

    verts: np.ndarray
    faces: np.ndarray
    kept_vertices: np.ndarray = field(default=None)  # type: ignore[assignment]
    n_file_vertices: int = 0

    def __post_init__(self) -> None:
        if self.kept_vertices is None:
            self.kept_vertices = np.arange(len(self.verts), dtype=np.int64)
        if not self.n_file_vertices:
            self.n_file_vertices = len(self.verts)


# ----------------------------------------------------------------------------- reading


def _read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Strict OFF reader: header, counts, vertices, triangle faces; errors name the line."""
    try:
        text = path.read_bytes().decode("ascii")
    except UnicodeDecodeError:
        raise InputError(path, "not a text OFF file (binary or non-ASCII content)") from None
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        raise InputError(path, "file is empty")
    header = lines[0]
    if not header.startswith("OFF"):
        raise InputError(path, f"not an OFF file (first line is {header[:40]!r})")
    rest = header[3:].split()
    body = lines[1:]
    if not rest:
        if not body:
            raise InputError(path, "missing vertex/face counts after the OFF header")
        rest, body = body[0].split(), body[1:]
    try:
        n_verts, n_faces = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise InputError(path, f"bad OFF counts line {' '.join(rest)[:60]!r}") from None
    if n_verts < 0 or n_faces < 0 or n_verts > 50_000_000 or n_faces > 100_000_000:
        raise InputError(path, f"implausible OFF counts: {n_verts} vertices, {n_faces} faces")
    if len(body) < n_verts + n_faces:
        raise InputError(
            path,
            f"truncated: header announces {n_verts} vertices and {n_faces} faces, "
            f"but only {len(body)} data lines follow",
        )
    try:
        verts = np.array([ln.split()[:3] for ln in body[:n_verts]], dtype=np.float64)
    except ValueError:
        raise InputError(path, "a vertex line does not hold three numbers") from None
    if verts.shape != (n_verts, 3):
        raise InputError(path, "a vertex line does not hold three coordinates")
    faces = []
    for i, ln in enumerate(body[n_verts : n_verts + n_faces]):
        parts = ln.split()
        try:
            count = int(parts[0])
            idx = [int(p) for p in parts[1 : 1 + count]]
        except (ValueError, IndexError):
            raise InputError(path, f"face {i}: cannot parse {ln[:60]!r}") from None
        if count != 3 or len(idx) != 3:
            raise InputError(
                path, f"face {i} has {count} vertices; only triangle meshes are supported"
            )
        faces.append(idx)
    return verts, np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def _read_with_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        loaded = trimesh.load(str(path), process=False)
        if isinstance(loaded, trimesh.PointCloud) or (isinstance(loaded, trimesh.Trimesh) and len(loaded.faces) == 0):
            n = len(loaded.vertices)
            raise InputError(path, f"has {n} vertices and no faces: a point cloud, not a triangle mesh "
                             "(surfmnet needs faces; mesh the points first, e.g. MeshLab's screened Poisson)")
        if not isinstance(loaded, trimesh.Trimesh):
            loaded = trimesh.load(str(path), process=False, force="mesh")
    except InputError:
        raise
    except Exception as err:  # trimesh raises many exception types on garbage
        raise InputError(path, f"cannot be read as a mesh ({type(err).__name__}: {err})") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(path, "contains no triangle mesh (a point cloud or an empty scene?)")
    return np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces, dtype=np.int64)


def read_mesh_arrays(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read raw vertex and face arrays from ``.off``, ``.ply`` or ``.obj``.

    Returns
    -------
    verts : (V, 3) float64
    faces : (F, 3) int64
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file does not exist")
    ext = path.suffix.lower()
    if ext not in MESH_EXTENSIONS:
        raise InputError(path, f"unsupported extension {ext!r}; use one of {', '.join(MESH_EXTENSIONS)}")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    if ext == ".off":
        return _read_off(path)
    return _read_with_trimesh(path)


# -------------------------------------------------------------------------- validating


def face_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas. verts (V,3) float, faces (F,3) int -> (F,) float64."""
    v = np.asarray(verts, dtype=np.float64)
    e1 = v[faces[:, 1]] - v[faces[:, 0]]
    e2 = v[faces[:, 2]] - v[faces[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def half_edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) int64 directed half-edges of every face: (f0, f1), (f1, f2), (f2, f0)."""
    f = np.asarray(faces, dtype=np.int64)
    return np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=0)


def edge_face_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct edges (E, 2) int64 as sorted vertex pairs, and the number of faces using each (E,)."""
    return np.unique(np.sort(half_edges(faces), axis=1), axis=0, return_counts=True)


def _graph_components(edges: np.ndarray, n_nodes: int) -> np.ndarray:
    """(n_nodes,) connected-component label of each node of the undirected graph of edges (E, 2)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    graph = sp.csr_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes))
    return connected_components(graph, directed=False)[1]


def vertex_components(faces: np.ndarray, n_verts: int) -> np.ndarray:
    """(n_verts,) connected-component label of each vertex through the faces (two edges per face
    connect its three vertices; a vertex no face uses is a component of its own)."""
    f = np.asarray(faces, dtype=np.int64)
    return _graph_components(np.concatenate([f[:, [0, 1]], f[:, [1, 2]]]), n_verts)


def face_components(faces: np.ndarray, n_verts: int) -> np.ndarray:
    """(F,) connected-component label of each face (faces sharing a vertex are connected).

    Connecting through vertices (not only edges) matches what "one body" means for trimesh's
    body_count and catches bow-tie-joined pieces as one component, which the manifold check rejects.
    """
    labels = vertex_components(faces, n_verts)[np.asarray(faces, dtype=np.int64)[:, 0]]
    return np.unique(labels, return_inverse=True)[1].ravel()


def count_components(n_verts: int, faces: np.ndarray) -> int:
    """Number of connected components of the surface (on referenced vertices)."""
    return len(np.unique(face_components(faces, n_verts)))


def boundary_loops(faces: np.ndarray) -> int:
    """Number of boundary loops of a surface: connected pieces of the edges that only one face uses
    (0 for a closed surface). faces (F, 3) int."""
    edges, counts = edge_face_counts(faces)
    border = edges[counts == 1]
    if not len(border):
        return 0
    ids, local = np.unique(border, return_inverse=True)
    return int(_graph_components(local.reshape(border.shape), len(ids)).max()) + 1


def genus(faces: np.ndarray) -> int:
    """Genus of an orientable surface of one component, from its Euler characteristic
    ``V - E + F = 2 - 2 g - b`` (V: referenced vertices, E: distinct edges, b: boundary loops).
    faces (F, 3) int."""
    f = np.asarray(faces, dtype=np.int64)
    euler = len(np.unique(f)) - len(edge_face_counts(f)[0]) + len(f)
    loops = boundary_loops(f)
    rest = 2 - euler - loops
    if rest % 2 or rest < 0:
        raise ValueError(f"Euler characteristic {euler} with {loops} boundary loops: "
                         "not an orientable manifold surface of one component")
    return rest // 2


def topology_mismatch(path_1: str, faces_1: np.ndarray, path_2: str, faces_2: np.ndarray) -> str | None:
    """A warning when two shapes to be matched differ in genus or boundary loops (no continuous
    bijection between them exists), else None. faces_i (F_i, 3) int; path_i names the shape."""
    def describe(faces: np.ndarray) -> tuple[int | None, int]:
        loops = boundary_loops(faces)
        try:
            return genus(faces), loops
        except ValueError:  # non-manifold or non-orientable: no genus to compare
            return None, loops

    (g_1, b_1), (g_2, b_2) = describe(faces_1), describe(faces_2)
    if (g_1, b_1) == (g_2, b_2) or (None in (g_1, g_2) and b_1 == b_2):
        return None
    return (f"{path_1} has genus {g_1} and {b_1} boundary loops, {path_2} genus {g_2} and {b_2} boundary loops: their surfaces "
            "differ in topology, so no map between them is continuous; a meshing that joined touching parts "
            "(marching cubes fusing a hand to the head, say) or opened holes is the usual cause, and errors "
            "near the joins can be several times the usual")


def nonmanifold_edges(faces: np.ndarray) -> np.ndarray:
    """Edges (as sorted vertex pairs) shared by more than two faces. -> (E', 2) int64."""
    edges, counts = edge_face_counts(faces)
    return edges[counts > 2]


def nonmanifold_problem(faces: np.ndarray) -> str | None:
    """What is non-manifold about a mesh, in the words every message uses; None where nothing is.

    ``"non-manifold: 3 edge(s) shared by more than two faces (first: vertices [4, 9])"``
    """
    bad = nonmanifold_edges(np.asarray(faces, dtype=np.int64))
    if not len(bad):
        return None
    return f"non-manifold: {len(bad)} edge(s) shared by more than two faces (first: vertices {bad[0].tolist()})"


def validate_mesh(
    verts: np.ndarray,
    faces: np.ndarray,
    path: str | os.PathLike = "<mesh>",
    allow_nonmanifold: bool = False,
    allow_multiple_components: bool = False,
) -> Mesh:
    """Check a mesh for every problem the pipeline cannot handle, and drop unreferenced vertices.

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int
    path : used in error messages
    allow_nonmanifold : accept edges shared by more than two faces (only sensible with
        the robust Laplacian)
    allow_multiple_components : accept several connected components

    Returns
    -------
    Mesh
        With unreferenced vertices removed and faces reindexed.

    Raises
    ------
    InputError
        Naming ``path`` and the problem.
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces)
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise InputError(path, "mesh has no vertices")
    if faces.size == 0:
        raise InputError(path, f"has {len(verts)} vertices and no faces: a point cloud, not a triangle mesh")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(path, "mesh has no triangle faces")
    if not np.issubdtype(faces.dtype, np.integer):
        raise InputError(path, "face indices are not integers")
    faces = faces.astype(np.int64)
    if not np.all(np.isfinite(verts)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(verts), axis=1))[0])
        raise InputError(path, f"vertex {bad} has a NaN or infinite coordinate")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise InputError(
            path, f"face indices out of range [0, {len(verts) - 1}]: min {faces.min()}, max {faces.max()}"
        )
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    if repeated.any():
        raise InputError(
            path, f"{int(repeated.sum())} degenerate face(s) repeat a vertex (first: face {int(np.flatnonzero(repeated)[0])})"
        )
    areas = face_areas(verts, faces)
    scale = max(float(np.ptp(verts, axis=0).max()), np.finfo(float).tiny)
    zero = areas <= 1e-14 * scale**2
    if zero.any():
        raise InputError(
            path, f"{int(zero.sum())} zero-area face(s) (first: face {int(np.flatnonzero(zero)[0])}); "
            "clean the mesh (e.g. MeshLab 'remove zero area faces') first",
        )

    n_file = len(verts)
    referenced = np.zeros(n_file, dtype=bool)
    referenced[faces.ravel()] = True
    kept = np.flatnonzero(referenced)
    if len(kept) < n_file:
        logger.warning("%s: dropping %d unreferenced vertices", path, n_file - len(kept))
        remap = -np.ones(n_file, dtype=np.int64)
        remap[kept] = np.arange(len(kept))
        verts, faces = verts[kept], remap[faces]

    if not allow_nonmanifold:
        problem = nonmanifold_problem(faces)
        if problem:
            raise InputError(
                path, f"{problem}; set `laplacian: robust` or `auto` "
                "(surfmnet match: --laplacian robust or auto) to accept it",
            )
    if not allow_multiple_components:
        n_comp = count_components(len(verts), faces)
        if n_comp > 1:
            raise InputError(
                path, f"mesh has {n_comp} connected components; the pipeline needs a single surface"
            )
    return Mesh(verts=verts, faces=faces, kept_vertices=kept.astype(np.int64), n_file_vertices=n_file)


def load_mesh(path: str | os.PathLike, **validate_kwargs) -> Mesh:
    """Read and validate a mesh file (``.off``, ``.ply``, ``.obj``); see :func:`validate_mesh`."""
    verts, faces = read_mesh_arrays(path)
    return validate_mesh(verts, faces, path=path, **validate_kwargs)


# ------------------------------------------------------------------------- normalising


def surface_area(verts: np.ndarray, faces: np.ndarray) -> float:
    """Total surface area (float)."""
    return float(face_areas(verts, faces).sum())


def normalise(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre at the area-weighted centroid and scale to unit total area.

    Returns
    -------
    verts : (V, 3) float64, normalised
    centre : (3,) float64, subtracted before scaling
    scale : float, ``sqrt(original area)``; original = verts * scale + centre
    """
    verts = np.asarray(verts, dtype=np.float64)
    areas = face_areas(verts, faces)
    centroids = verts[faces].mean(axis=1)
    centre = (areas[:, None] * centroids).sum(axis=0) / areas.sum()
    scale = float(np.sqrt(areas.sum()))
    return (verts - centre) / scale, centre, scale


# ----------------------------------------------------------------------- ground truth


def read_vts(path: str | os.PathLike, n_verts: int | None = None, n_points: int | None = None) -> np.ndarray:
    """Read a ``.vts`` correspondence file (1-based vertex indices, one per line).

    Parameters
    ----------
    path : file path
    n_verts : number of vertices in the mesh file it refers to, for a range check
    n_points : expected number of lines (same for every shape of a dataset)

    Returns
    -------
    corres : (N,) int64, 0-based
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "ground-truth file does not exist")
    try:
        tokens = path.read_bytes().decode("ascii").split()
    except UnicodeDecodeError:
        raise InputError(path, "not a text .vts file (binary content)") from None
    if not tokens:
        raise InputError(path, "ground-truth file is empty")
    try:
        values = np.array([int(t) for t in tokens], dtype=np.int64)
    except (ValueError, OverflowError):
        raise InputError(path, "ground truth must hold one integer vertex index per line") from None
    if values.min() < 1:
        raise InputError(path, f"vertex index {values.min()} < 1 (.vts indices are 1-based)")
    if n_verts is not None and values.max() > n_verts:
        raise InputError(path, f"vertex index {values.max()} out of range: the mesh has {n_verts} vertices")
    if n_points is not None and len(values) != n_points:
        raise InputError(path, f"{len(values)} ground-truth lines, expected {n_points}")
    return values - 1


def write_vts(path: str | os.PathLike, corres: np.ndarray) -> None:
    """Write 0-based indices as a 1-based ``.vts`` file, atomically."""
    with atomic_path(path) as tmp:
        np.savetxt(tmp, np.asarray(corres, dtype=np.int64) + 1, fmt="%d")


def remap_corres(corres: np.ndarray, kept_vertices: np.ndarray, n_file_vertices: int, path: str | os.PathLike) -> np.ndarray:
    """Remap file vertex indices to the indices after dropping unreferenced vertices."""
    if len(kept_vertices) == n_file_vertices:
        return corres
    remap = -np.ones(n_file_vertices, dtype=np.int64)
    remap[kept_vertices] = np.arange(len(kept_vertices))
    out = remap[corres]
    if (out < 0).any():
        raise InputError(path, "ground truth refers to an unreferenced (isolated) vertex")
    return out


def find_mesh_files(dataset_dir: str | os.PathLike) -> dict[str, Path]:
    """Meshes of a dataset folder: ``off/`` or ``shapes/`` holding .off/.ply/.obj files.

    Returns a mapping shape name (file stem) -> path, sorted by name.
    """
    dataset_dir = Path(dataset_dir)
    for sub in ("off", "shapes"):
        folder = dataset_dir / sub
        if folder.is_dir():
            files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_EXTENSIONS and not p.name.startswith("."))
            out: dict[str, Path] = {}
            for p in files:
                if p.stem in out:
                    raise InputError(p, f"two mesh files share the shape name {p.stem!r}")
                out[p.stem] = p
            return out
    return {}
