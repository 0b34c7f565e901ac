"""The synthetic dataset's creature: a body and five limbs as a signed distance function, and its skeleton.

Part labels, skinning weights and posing by limb angles.
Details: ``docs/design/workflow_synthetic.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

__all__ = ["Limb", "LIMBS", "creature_sdf", "part_labels", "skinning_weights", "pose"]


# ---------------------------------------------------------------------------
# creature definition
# ---------------------------------------------------------------------------

BODY_CENTER = np.array([0.0, 0.0, 0.0])
BODY_RADII = np.array([0.9, 0.5, 0.4])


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

SMOOTH_K = 0.12  # fillet size of the smooth union (radius of the limb/body blend)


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
    d = _ellipsoid_sdf(p, BODY_CENTER, BODY_RADII)
    for limb in limbs:
        a, b = np.array(limb.start), np.array(limb.end)
        dl = _tapered_capsule_sdf(p, a, b, limb.r_start, limb.r_end)
        if limb.knob > 0:
            dl = _smooth_min(dl, np.linalg.norm(p - b, axis=-1) - limb.knob, 0.5 * SMOOTH_K)
        d = _smooth_min(d, dl, SMOOTH_K)
    return d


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
    d = [_ellipsoid_sdf(p, BODY_CENTER, BODY_RADII)]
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
