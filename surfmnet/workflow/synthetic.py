"""The project's own small correspondence dataset with exact ground truth.

Details: ``docs/design/workflow_synthetic.md``.
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from surfmnet.atomic import atomic_path
from surfmnet.geometry.remesh import carry_correspondence, remesh

logger = logging.getLogger(__name__)

__all__ = [
    "Limb",
    "LIMBS",
    "N_SAMPLES",
    "TEMPLATE_VERTICES",
    "creature_sdf",
    "make_template",
    "farthest_point_sampling",
    "template_samples",
    "part_labels",
    "skinning_weights",
    "pose",
    "sample_angles",
    "random_rigid_motion",
    "make_shape",
    "write_shape",
    "write_dataset",
    "marching_tetrahedra",
]

#: number of ground-truth template points (lines of every ``.vts`` file)
N_SAMPLES = 800
#: vertex count the template is remeshed to
TEMPLATE_VERTICES = 3000


# ---------------------------------------------------------------------------
# creature definition
# ---------------------------------------------------------------------------

_BODY_CENTER = np.array([0.0, 0.0, 0.0])
_BODY_RADII = np.array([0.9, 0.5, 0.4])


@dataclass(frozen=True)
class Limb:
    """A tapered capsule attached to the body, bending about its base.

    Attributes
    ----------
    name : str
    start, end : tuple of 3 floats
        Axis end points; ``start`` lies inside the body.
    r_start, r_end : float
        Radii at ``start`` and ``end``.
    max_angle : float
        Largest bend angle (radians) about each of the two axes perpendicular to
        the limb axis.
    knob : float
        Radius of a sphere at ``end`` (a head), 0 for none.
    """

    name: str
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    r_start: float
    r_end: float
    max_angle: float
    knob: float = 0.0


# Positions, lengths and thicknesses are deliberately all different, and no two
# limbs mirror each other, so the creature has no intrinsic symmetry.
LIMBS: tuple[Limb, ...] = (
    Limb("neck", (0.55, 0.02, 0.15), (1.25, 0.08, 0.55), 0.17, 0.15, 0.45, knob=0.28),
    Limb("leg_fl", (0.50, 0.26, -0.15), (0.66, 0.40, -0.98), 0.14, 0.11, 0.45),
    Limb("leg_fr", (0.38, -0.28, -0.15), (0.33, -0.48, -0.86), 0.13, 0.11, 0.45),
    Limb("leg_bl", (-0.45, 0.24, -0.15), (-0.68, 0.44, -1.08), 0.16, 0.12, 0.45),
    Limb("leg_br", (-0.62, -0.22, -0.15), (-0.52, -0.52, -1.00), 0.15, 0.13, 0.45),
    Limb("tail", (-0.70, 0.05, 0.05), (-1.65, 0.22, 0.45), 0.13, 0.10, 0.5),
    Limb("horn", (0.05, 0.18, 0.20), (-0.10, 0.45, 0.92), 0.12, 0.10, 0.4),
)

_SMOOTH_K = 0.12  # fillet size of the smooth union (radius of the limb/body blend)


def _ellipsoid_sdf(p: np.ndarray, center: np.ndarray, radii: np.ndarray) -> np.ndarray:
    # Quilez's bound-corrected ellipsoid distance; exact on the surface, which is
    # all marching tetrahedra needs, and well-behaved (no gradient blow-up) near it.
    q = (p - center) / radii
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / radii, axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _tapered_capsule_sdf(p: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    d = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)
    return d - (ra + (rb - ra) * t)


def _smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    # polynomial smooth minimum: C1 fillets instead of creases at limb bases, so the
    # template has no sharp features for the remesher to preserve
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def creature_sdf(p: np.ndarray, limbs: tuple[Limb, ...] = LIMBS) -> np.ndarray:
    """Signed distance-like field of the creature (negative inside).

    Parameters
    ----------
    p : (..., 3) float array
    limbs : tuple of Limb

    Returns
    -------
    (...,) float64 array
    """
    p = np.asarray(p, dtype=np.float64)
    d = _ellipsoid_sdf(p, _BODY_CENTER, _BODY_RADII)
    for limb in limbs:
        a, b = np.array(limb.start), np.array(limb.end)
        dl = _tapered_capsule_sdf(p, a, b, limb.r_start, limb.r_end)
        if limb.knob > 0:
            dl = _smooth_min(dl, np.linalg.norm(p - b, axis=-1) - limb.knob, 0.5 * _SMOOTH_K)
        d = _smooth_min(d, dl, _SMOOTH_K)
    return d


# ---------------------------------------------------------------------------
# marching tetrahedra
# ---------------------------------------------------------------------------

# Kuhn (Freudenthal) split of the unit cube into 6 tetrahedra along the main
# diagonal; it is translation invariant, hence conforming across cells, which makes
# the extracted level set a closed manifold.
_CUBE_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)


def _kuhn_tets() -> np.ndarray:
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        c = np.zeros(3, dtype=np.int64)
        idx = [0]
        for ax in perm:
            c[ax] = 1
            idx.append(int(c[0] * 4 + c[1] * 2 + c[2]))
        tets.append(idx)
    return np.array(tets, dtype=np.int64)


_KUHN = _kuhn_tets()


def marching_tetrahedra(
    field: np.ndarray, origin: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of a sampled scalar field as a triangle mesh.

    Parameters
    ----------
    field : (nx, ny, nz) float array
        Samples on a regular grid, negative inside. Must be positive on the boundary
        of the grid for a closed result.
    origin : (3,) float array
        Position of sample ``[0, 0, 0]``.
    spacing : float
        Grid step.

    Returns
    -------
    verts : (V, 3) float64 array
    faces : (F, 3) int64 array
        Outward-oriented triangles (normals towards positive field values).
    """
    val = np.asarray(field, dtype=np.float64).copy()
    # a sample exactly on the level set would give coincident vertices / non-manifold
    # contacts; nudging it outside keeps every crossing strictly inside an edge
    val[val == 0.0] = 1e-12
    nx, ny, nz = val.shape
    inside = val < 0
    # active cells: corners of mixed sign
    corner_in = [inside[i : nx - 1 + i, j : ny - 1 + j, k : nz - 1 + k] for i, j, k in _CUBE_CORNERS]
    n_in_cell = np.sum(corner_in, axis=0)
    cells = np.argwhere((n_in_cell > 0) & (n_in_cell < 8))
    gid = lambda ijk: (ijk[..., 0] * ny + ijk[..., 1]) * nz + ijk[..., 2]  # noqa: E731
    corners = cells[:, None, :] + _CUBE_CORNERS[None, :, :]  # (C, 8, 3)
    tv = corners[:, _KUHN, :].reshape(-1, 4, 3)  # (6C, 4, 3)
    tg = gid(tv)
    tval = val.ravel()[tg]
    tin = tval < 0
    n_in = tin.sum(axis=1)

    edges_a: list[np.ndarray] = []
    edges_b: list[np.ndarray] = []
    inner_pts: list[np.ndarray] = []
    outer_pts: list[np.ndarray] = []

    # cases 1 and 3: one vertex differs from the other three -> one triangle
    for lone_inside in (True, False):
        sel = np.where(n_in == (1 if lone_inside else 3))[0]
        if len(sel) == 0:
            continue
        mask = tin[sel] if lone_inside else ~tin[sel]
        order = np.argsort(~mask, axis=1, kind="stable")  # lone vertex first
        o = np.take_along_axis(tg[sel], order, axis=1)
        ea = np.repeat(o[:, :1], 3, axis=1)
        eb = o[:, 1:]
        edges_a.append(ea)
        edges_b.append(eb)
        pos = np.take_along_axis(tv[sel], order[:, :, None], axis=1).astype(np.float64)
        c_lone, c_rest = pos[:, 0], pos[:, 1:].mean(axis=1)
        inner_pts.append(c_lone if lone_inside else c_rest)
        outer_pts.append(c_rest if lone_inside else c_lone)
    tri_edges = (np.concatenate(edges_a), np.concatenate(edges_b)) if edges_a else None

    # case 2: two inside, two outside -> quad (i0o0, i0o1, i1o1, i1o0) split in two
    sel = np.where(n_in == 2)[0]
    order = np.argsort(~tin[sel], axis=1, kind="stable")  # inside vertices first
    o = np.take_along_axis(tg[sel], order, axis=1)
    i0, i1, o0, o1 = o[:, 0], o[:, 1], o[:, 2], o[:, 3]
    qa = np.stack([i0, i0, i1, i1], axis=1)
    qb = np.stack([o0, o1, o1, o0], axis=1)
    pos = np.take_along_axis(tv[sel], order[:, :, None], axis=1).astype(np.float64)
    q_in, q_out = pos[:, :2].mean(axis=1), pos[:, 2:].mean(axis=1)

    # unique edge crossings -> vertices
    all_a = np.concatenate([tri_edges[0].ravel() if tri_edges else np.zeros(0, np.int64), qa.ravel()])
    all_b = np.concatenate([tri_edges[1].ravel() if tri_edges else np.zeros(0, np.int64), qb.ravel()])
    lo, hi = np.minimum(all_a, all_b), np.maximum(all_a, all_b)
    n_grid = nx * ny * nz
    key = lo * n_grid + hi
    ukey, inv = np.unique(key, return_inverse=True)
    ua, ub = ukey // n_grid, ukey % n_grid
    va, vb = val.ravel()[ua], val.ravel()[ub]
    t = va / (va - vb)
    pa = np.stack(np.unravel_index(ua, val.shape), axis=1).astype(np.float64)
    pb = np.stack(np.unravel_index(ub, val.shape), axis=1).astype(np.float64)
    verts = np.asarray(origin, dtype=np.float64) + spacing * (pa + t[:, None] * (pb - pa))

    n_tri_edges = tri_edges[0].size if tri_edges else 0
    tri = inv[:n_tri_edges].reshape(-1, 3)
    quad = inv[n_tri_edges:].reshape(-1, 4)
    faces = np.concatenate([tri, quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]], axis=0).astype(np.int64)
    p_in = np.concatenate([np.concatenate(inner_pts) if inner_pts else np.zeros((0, 3)), q_in, q_in])
    p_out = np.concatenate([np.concatenate(outer_pts) if outer_pts else np.zeros((0, 3)), q_out, q_out])
    # Orient each triangle so its normal points from the inside to the outside part of
    # its tet. The test uses the edge *midpoints* (grid units) instead of the
    # interpolated positions: the midpoint surface has the same combinatorics but no
    # degenerate triangles, so the sign is exact, and orientation is combinatorial.
    mid = 0.5 * (pa + pb)
    nrm = np.cross(mid[faces[:, 1]] - mid[faces[:, 0]], mid[faces[:, 2]] - mid[faces[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, p_out - p_in) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return verts, faces


# ---------------------------------------------------------------------------
# template
# ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _template_cached(n_vertices: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    pts = [np.array(limb.end) for limb in LIMBS] + [_BODY_CENTER + s * _BODY_RADII for s in (-1, 1)]
    pad = max(max(limb.r_start, limb.r_end, limb.knob) for limb in LIMBS) + 3 * spacing + _SMOOTH_K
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
# posing
# ---------------------------------------------------------------------------


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)  # C2 quintic: no kink in the bend


def part_labels(verts: np.ndarray, limbs: tuple[Limb, ...] = LIMBS) -> np.ndarray:
    """Body part of each point: 0 = body, ``i + 1`` = limb ``i``.

    The part whose own distance function is smallest (the head counts as part of
    the neck).

    Parameters
    ----------
    verts : (V, 3) float array
    limbs : tuple of Limb

    Returns
    -------
    (V,) int64 array
    """
    p = np.asarray(verts, dtype=np.float64)
    d = [_ellipsoid_sdf(p, _BODY_CENTER, _BODY_RADII)]
    for limb in limbs:
        a, b = np.array(limb.start), np.array(limb.end)
        dl = _tapered_capsule_sdf(p, a, b, limb.r_start, limb.r_end)
        if limb.knob > 0:
            dl = np.minimum(dl, np.linalg.norm(p - b, axis=-1) - limb.knob)
        d.append(dl)
    return np.argmin(np.stack(d, axis=1), axis=1).astype(np.int64)


@dataclass(frozen=True)
class _Joint:
    center: np.ndarray  # (3,) rotation centre on the limb axis
    axis: np.ndarray  # (3,) unit limb direction
    t0: float  # bend ramp along the axis, measured from limb.start
    t1: float
    u: np.ndarray  # (3,) bend axes, perpendicular to `axis`
    v: np.ndarray


def _perp_axes(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(d, ref)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _rig(verts: np.ndarray, labels: np.ndarray, limbs: tuple[Limb, ...]) -> list[_Joint]:
    """Joint of every limb, fitted to the rest-pose vertices.

    The bend ramp starts just past the last point where the limb's region touches
    another part, so the weight is exactly 0 on every part boundary and the
    label-gated weight field is continuous (C2) over the whole surface.
    """
    spacing = float(np.median(cKDTree(verts).query(verts, k=2)[0][:, 1]))
    joints = []
    for i, limb in enumerate(limbs):
        a, b = np.array(limb.start), np.array(limb.end)
        d = (b - a) / np.linalg.norm(b - a)
        mine = labels == i + 1
        if not mine.any() or mine.all():
            raise ValueError(f"limb {limb.name} has no vertices of its own")
        dist, _ = cKDTree(verts[mine]).query(verts[~mine])
        border = np.concatenate([verts[~mine][dist < 2.5 * spacing], verts[mine][
            cKDTree(verts[~mine]).query(verts[mine])[0] < 2.5 * spacing]])
        t0 = float(np.max((border - a) @ d)) + spacing
        # the ramp spans about 1.25 limb diameters: long enough to keep the bend
        # strain low (~ radius * angle / ramp), short enough to stay inside the limb
        t1 = t0 + 2.5 * limb.r_start
        u, v = _perp_axes(d)
        # rotating about the ramp midpoint keeps the axis' own length change second order
        joints.append(_Joint(a + 0.5 * (t0 + t1) * d, d, t0, t1, u, v))
    return joints


def skinning_weights(verts: np.ndarray, limbs: tuple[Limb, ...] = LIMBS) -> np.ndarray:
    """Per-vertex bend weight of every limb in the rest pose.

    ``w[:, i]`` is 0 outside limb ``i``'s region (:func:`part_labels`) and inside it
    rises smoothly (C2 quintic) from 0 to 1 along the limb axis across the joint
    ramp, which starts beyond every point where the limb meets the body, so the
    field is continuous and the supports of different limbs are disjoint.

    Parameters
    ----------
    verts : (V, 3) float array
        Rest-pose (template) positions.
    limbs : tuple of Limb

    Returns
    -------
    (V, L) float64 array in [0, 1]
    """
    v = np.asarray(verts, dtype=np.float64)
    lab = part_labels(v, limbs)
    w = np.zeros((len(v), len(limbs)))
    for i, (limb, j) in enumerate(zip(limbs, _rig(v, lab, limbs))):
        t = (v - np.array(limb.start)) @ j.axis
        w[:, i] = np.where(lab == i + 1, _smoothstep((t - j.t0) / (j.t1 - j.t0)), 0.0)
    return w


def pose(
    verts: np.ndarray,
    angles: np.ndarray,
    limbs: tuple[Limb, ...] = LIMBS,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Bend every limb about its joint (near-isometric articulated deformation).

    Vertex ``x`` with weight ``w`` for limb ``i`` is rotated about the joint centre
    by the axis-angle vector ``w * (angles[i, 0] u_i + angles[i, 1] v_i)``, where
    ``u_i, v_i`` are unit vectors perpendicular to the limb axis. Scaling the angle
    rather than blending matrices keeps the joint region from collapsing, so lengths
    change only in the bend ramp, by about ``radius * angle / ramp length``.

    Parameters
    ----------
    verts : (V, 3) float array
        Rest-pose template positions (the rig is fitted to them).
    angles : (L, 2) float array
        Bend angles in radians per limb about its two perpendicular axes.
    limbs : tuple of Limb
    weights : (V, L) float array, optional
        Precomputed :func:`skinning_weights` of ``verts``.

    Returns
    -------
    (V, 3) float64 array, same vertex order (the connectivity is unchanged)
    """
    v = np.asarray(verts, dtype=np.float64)
    ang = np.asarray(angles, dtype=np.float64).reshape(len(limbs), 2)
    w = skinning_weights(v, limbs) if weights is None else np.asarray(weights, dtype=np.float64)
    joints = _rig(v, part_labels(v, limbs), limbs)
    out = v.copy()
    for i, j in enumerate(joints):
        rotvec = ang[i, 0] * j.u + ang[i, 1] * j.v
        m = w[:, i] > 0
        if not np.any(m) or not np.any(rotvec):
            continue
        # supports are disjoint, so each limb moves only its own vertices
        rot = Rotation.from_rotvec(w[m, i, None] * rotvec[None, :])
        out[m] = j.center + rot.apply(v[m] - j.center)
    return out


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


# ---------------------------------------------------------------------------
# dataset
# ---------------------------------------------------------------------------


def make_shape(
    index: int,
    n_vertices: int = 1000,
    seed: int = 0,
    *,
    n_samples: int = N_SAMPLES,
    rigid: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One dataset shape: posed, rigidly moved, independently remeshed template.

    Parameters
    ----------
    index : int
        Shape number; with ``seed`` it determines the pose and rigid motion.
    n_vertices : int, default 1000
        Target vertex count of the remeshing (result within ~10%).
    seed : int, default 0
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


def write_dataset(out_dir: str | os.PathLike, n_shapes: int = 12, n_vertices: int = 1000, seed: int = 0) -> list[str]:
    """Generate and write ``n_shapes`` shapes named ``shape_000``, ``shape_001``, ...

    Parameters
    ----------
    out_dir : path
    n_shapes : int, default 12
    n_vertices : int, default 1000
    seed : int, default 0

    Returns
    -------
    list of str
        Shape names in order.
    """
    names = []
    for i in range(n_shapes):
        name = f"shape_{i:03d}"
        v, f, c = make_shape(i, n_vertices=n_vertices, seed=seed)
        write_shape(out_dir, name, v, f, c)
        logger.info("synthetic: wrote %s (%d vertices)", name, len(v))
        names.append(name)
    return names
