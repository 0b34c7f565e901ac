"""The project's own small correspondence dataset with exact ground truth.

Details: ``docs/design/workflow_synthetic.md``.
"""

from __future__ import annotations

import functools
import logging
import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from surfmnet.atomic import atomic_path
from surfmnet.geometry.isosurface import marching_tetrahedra
from surfmnet.geometry.remesh import remesh
from surfmnet.geometry.transfer import carry_correspondence
from surfmnet.workflow.creature import (
    BODY_CENTER,
    BODY_RADII,
    LIMBS,
    SMOOTH_K,
    creature_sdf,
    pose,
    skinning_weights,
)

logger = logging.getLogger(__name__)

__all__ = [
    "N_SAMPLES",
    "TEMPLATE_VERTICES",
    "make_template",
    "farthest_point_sampling",
    "template_samples",
    "sample_angles",
    "random_rigid_motion",
    "make_shape",
    "write_shape",
]

#: number of ground-truth template points (lines of every ``.vts`` file)
N_SAMPLES = 800
#: vertex count the template is remeshed to
TEMPLATE_VERTICES = 3000


# ---------------------------------------------------------------------------
# template
# ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _template_cached(n_vertices: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    pts = [np.array(limb.end) for limb in LIMBS] + [BODY_CENTER + s * BODY_RADII for s in (-1, 1)]
    pad = max(max(limb.r_start, limb.r_end, limb.knob) for limb in LIMBS) + 3 * spacing + SMOOTH_K
    lo = np.min(pts, axis=0) - pad
    hi = np.max(pts, axis=0) + pad
    shape = np.ceil((hi - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    field = creature_sdf(grid)
    v, f = marching_tetrahedra(field, lo, spacing)
    logger.debug("template: marching tetrahedra %d vertices, %d faces", len(v), len(f))
    v, f = remesh(v, f, n_vertices, iterations=15, tol=0.03)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def make_template(n_vertices: int = TEMPLATE_VERTICES, spacing: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """The rest-pose creature.

    Parameters
    ----------
    n_vertices : int, default TEMPLATE_VERTICES
        Vertex count after isotropic remeshing of the marching-tetrahedra surface.
    spacing : float, default 0.05
        Grid step of the signed distance samples (body length is about 3.3).

    Returns
    -------
    verts : (V, 3) float64 array
    faces : (F, 3) int64 array
        Closed, genus-0, single-component manifold. Fresh copies (cached internally).
    """
    v, f = _template_cached(int(n_vertices), float(spacing))
    return v.copy(), f.copy()


def farthest_point_sampling(verts: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """Euclidean farthest point sampling.

    Parameters
    ----------
    verts : (V, 3) float array
    n : int
        Number of samples (``<= V``).
    start : int
        First sample.

    Returns
    -------
    (n,) int64 array of distinct vertex indices
    """
    v = np.asarray(verts, dtype=np.float64)
    if n > len(v):
        raise ValueError("more samples than vertices")
    idx = np.empty(n, dtype=np.int64)
    idx[0] = start
    d = np.linalg.norm(v - v[start], axis=1)
    for i in range(1, n):
        idx[i] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(v - v[idx[i]], axis=1))
    return idx


def template_samples(n_samples: int = N_SAMPLES, n_vertices: int = TEMPLATE_VERTICES) -> np.ndarray:
    """Template vertices that define the ground truth (line ``i`` = sample ``i``).

    Farthest point sampling from the vertex with the largest x (the head tip), so
    the set is spread evenly and fixed once per template.

    Parameters
    ----------
    n_samples : int, default N_SAMPLES
    n_vertices : int, default TEMPLATE_VERTICES

    Returns
    -------
    (n_samples,) int64 array of template vertex indices
    """
    v, _ = make_template(n_vertices)
    return farthest_point_sampling(v, n_samples, start=int(np.argmax(v[:, 0])))


# ---------------------------------------------------------------------------
# dataset
# ---------------------------------------------------------------------------


def _limbs_clear(posed: np.ndarray, weights: np.ndarray, min_gap: float) -> bool:
    """No two limbs (or a limb and the body) came closer than ``min_gap``."""
    part = np.where(weights.max(axis=1) > 0.5, np.argmax(weights, axis=1), -1)
    for i in range(weights.shape[1]):
        mine = part == i
        # only the outer half of the limb can hit something; near the joint it is
        # attached to the body by construction
        outer = mine & (weights[:, i] > 0.99)
        if not outer.any():
            continue
        others = ~mine & (weights[:, i] < 0.01)
        dist, _ = cKDTree(posed[others]).query(posed[outer])
        if dist.min() < min_gap:
            return False
    return True


def sample_angles(index: int, seed: int = 0, max_tries: int = 100) -> np.ndarray:
    """Random bend angles for shape ``index`` (deterministic per ``(index, seed)``).

    Angles are uniform in ``[-max_angle, max_angle]`` per limb and axis; draws that
    would bring a limb within 0.1 of another part (self contact, where ground truth
    by nearest vertex would be ambiguous) are rejected and redrawn.

    Parameters
    ----------
    index : int
    seed : int
    max_tries : int

    Returns
    -------
    (L, 2) float64 array of radians
    """
    rng = np.random.default_rng([int(seed), int(index), 0x5EED])
    v, _ = make_template()
    w = skinning_weights(v)
    amp = np.array([limb.max_angle for limb in LIMBS])[:, None]
    for _ in range(max_tries):
        ang = rng.uniform(-1.0, 1.0, size=(len(LIMBS), 2)) * amp
        if _limbs_clear(pose(v, ang, weights=w), w, 0.1):
            return ang
    raise RuntimeError(f"sample_angles: no contact-free pose for index {index}")


def random_rigid_motion(index: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Uniformly random rotation and a small translation for shape ``index``.

    Returns
    -------
    rotation : (3, 3) float64 array
    translation : (3,) float64 array
    """
    rng = np.random.default_rng([int(seed), int(index), 0x0416])
    rot = Rotation.random(random_state=rng).as_matrix()
    return rot, rng.normal(scale=0.2, size=3)


def make_shape(
    index: int,
    *,
    n_vertices: int,
    seed: int,
    n_samples: int = N_SAMPLES,
    rigid: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One dataset shape: posed, rigidly moved, independently remeshed template.

    Parameters
    ----------
    index : int
        Shape number; with ``seed`` it determines the pose and rigid motion.
    n_vertices : int
        Target vertex count of the remeshing (result within ~10%); the workflow passes the dataset's
        ``generator.n_vertices`` (schema default 1000).
    seed : int
        With ``index``, the pose, the rigid motion and the remeshing's vertex order.
    n_samples : int, default N_SAMPLES
        Number of ground-truth points.
    rigid : bool, default True
        Apply the random rigid motion.

    Returns
    -------
    verts : (V, 3) float64 array
    faces : (F, 3) int64 array
    corres : (n_samples,) int64 array
        0-based vertex index on this shape of template sample ``i``.
    """
    tv, tf = make_template()
    samples = template_samples(n_samples)
    posed = pose(tv, sample_angles(index, seed))
    if rigid:
        rot, trans = random_rigid_motion(index, seed)
        posed = posed @ rot.T + trans
    v, f = remesh(posed, tf, n_vertices, seed=seed)
    corres = carry_correspondence(posed, tf, samples, v, f)
    return v, f, corres


def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_shape(out_dir: str | os.PathLike, name: str, verts: np.ndarray, faces: np.ndarray, corres: np.ndarray) -> None:
    """Write ``out_dir/off/<name>.off`` and ``out_dir/corres/<name>.vts`` atomically.

    Each file is written to a temporary file in its destination directory and then
    renamed with :func:`os.replace`, so readers never see a partial file.

    Parameters
    ----------
    out_dir : path
    name : str
    verts : (V, 3) float array
    faces : (F, 3) int array, 0-based
    corres : (N,) int array, 0-based (written 1-based, one per line, as in FAUST_r)
    """
    out = Path(out_dir)
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    c = np.asarray(corres, dtype=np.int64)
    if c.size and (c.min() < 0 or c.max() >= len(v)):
        raise ValueError("corres out of range")
    lines = [f"OFF\n{len(v)} {len(f)} 0\n"]
    lines.append("".join(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in v))
    lines.append("".join(f"3 {a} {b} {c_}\n" for a, b, c_ in f))
    _atomic_write_text(out / "off" / f"{name}.off", "".join(lines))
    _atomic_write_text(out / "corres" / f"{name}.vts", "".join(f"{i + 1}\n" for i in c))
