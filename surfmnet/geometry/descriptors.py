"""Hand-crafted point descriptors: vertex normals, SHOT, HKS and WKS.

Details: ``docs/design/geometry_descriptors.md``.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from surfmnet.geometry.checks import check_faces, check_verts
from surfmnet.specs import PreprocessSpec

logger = logging.getLogger(__name__)

__all__ = ["vertex_normals", "shot", "hks", "wks", "shot_local_reference_frames"]

#: PCL ``areEquals`` epsilon: neighbours closer than this do not vote in the histogram.
_ZERO_DISTANCE = 1e-15
#: PCL zeroes local coordinates below this magnitude "to avoid numerical problems".
_TINY_COORD = 1e-30
#: Eigenvalues at or below this fraction of the largest one are treated as zero.
_ZERO_EIG_RTOL = 1e-8

_N_SECTORS = 32  # 8 azimuth x 2 elevation x 2 radial
_RAD_45 = np.pi / 4
_RAD_90 = np.pi / 2
_RAD_135 = 3 * np.pi / 4
_RAD_PI_7_8 = 7 * np.pi / 8


# ----------------------------------------------------------------------------- validation


def _check_radius(radius: float) -> float:
    radius = float(radius)
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"radius must be a positive finite number, got {radius}")
    return radius


def _check_spectrum(evals: np.ndarray, evecs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    evals = np.asarray(evals, dtype=np.float64)
    evecs = np.asarray(evecs, dtype=np.float64)
    if evals.ndim != 1:
        raise ValueError(f"evals must have shape (K,), got {evals.shape}")
    if evecs.ndim != 2 or evecs.shape[1] != evals.shape[0]:
        raise ValueError(f"evecs must have shape (V, K) with K = {evals.shape[0]}, got {evecs.shape}")
    if not (np.all(np.isfinite(evals)) and np.all(np.isfinite(evecs))):
        raise ValueError("evals and evecs must be finite")
    return evals, evecs


def _nonzero_eigenpairs(evals: np.ndarray, evecs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop the (numerically) zero eigenvalues: constant functions carry no shape information.

    The threshold is relative to the largest eigenvalue because eigenvalues scale with
    1 / area. ``abs`` absorbs the tiny negative values eigensolvers return for lambda_0.
    """
    lam = np.abs(evals)
    keep = lam > _ZERO_EIG_RTOL * lam.max() if lam.size else np.zeros(0, dtype=bool)
    if not np.any(keep):
        raise ValueError("need at least one non-zero eigenvalue")
    return lam[keep], evecs[:, keep]


# ----------------------------------------------------------------------------- normals


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, unit length.

    Each vertex gets the sum of the normals of its incident faces weighted by face area
    (the un-normalised cross product is twice the area times the unit normal).

    Parameters
    ----------
    verts : (V, 3) float array
    faces : (F, 3) int array, consistently oriented

    Returns
    -------
    normals : (V, 3) float64
        Unit normals; a zero row for vertices not referenced by any non-degenerate face.
    """
    verts = check_verts(verts)
    faces = check_faces(faces, len(verts))
    v0, v1, v2 = (verts[faces[:, k]] for k in range(3))
    face_n = np.cross(v1 - v0, v2 - v0)  # (F, 3), |.| = 2 * area
    normals = np.zeros_like(verts)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_n)
    norm = np.linalg.norm(normals, axis=1)
    bad = norm == 0
    if np.any(bad):
        logger.warning("%d vertices have no incident non-degenerate face; their normal is zero", int(bad.sum()))
    return normals / np.where(bad, 1.0, norm)[:, None]


# ----------------------------------------------------------------------------- SHOT


def _radius_pairs(support: np.ndarray, queries: np.ndarray, radius: float) -> tuple[np.ndarray, ...]:
    """All (query, support) pairs within ``radius``, the query itself included.

    Returns
    -------
    qi, sj : (N,) int64 query and support indices, sorted by ``qi`` (then ``sj``)
    dist : (N,) float64 Euclidean distances
    """
    pairs = cKDTree(queries).sparse_distance_matrix(cKDTree(support), radius, output_type="ndarray")
    qi, sj, dist = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64), pairs["v"]
    # Grouping by query is not needed by the bincount-based code below, but a fixed order
    # makes floating-point sums, hence results, independent of the kd-tree's internals.
    order = np.argsort(qi * len(support) + sj)  # unique keys: (qi, sj) lexicographic
    qi, sj, dist = qi[order], sj[order], dist[order]
    return qi, sj, dist


def _disambiguate_signs(
    axis: np.ndarray, delta: np.ndarray, dist: np.ndarray, qi: np.ndarray, sj: np.ndarray, n_valid: np.ndarray
) -> np.ndarray:
    """PCL's sign rule: make ``axis`` point towards the majority of the neighbours.

    ``2 * #{delta . axis >= 0} - n`` decides; on an exact tie PCL counts, among the 5
    neighbours around the median of the distance-sorted neighbourhood, those with
    ``delta . axis > 0`` and flips the axis unless they are at least 3.

    Parameters
    ----------
    axis : (P, 3) candidate axes (eigenvectors)
    delta, dist, qi, sj : (N, 3), (N,), (N,), (N,) valid pairs only (no zero offsets)
    n_valid : (P,) number of valid pairs per query

    Returns
    -------
    (P,) float64 array of +1 / -1 factors.
    """
    n_q = len(axis)
    dots = np.einsum("ni,ni->n", delta, axis[qi])
    plus = np.bincount(qi, weights=(dots >= 0).astype(np.float64), minlength=n_q).astype(np.int64)
    score = 2 * plus - n_valid
    sign = np.where(score < 0, -1.0, 1.0)
    tied = np.flatnonzero((score == 0) & (n_valid > 0))
    if tied.size:
        # PCL walks its neighbours in increasing distance (FLANN sorted results); sort the
        # pairs of the tied queries only, with the support index as a deterministic tie key.
        mask = np.isin(qi, tied)
        t_qi, t_dist, t_sj = qi[mask], dist[mask], sj[mask]
        order = np.lexsort((t_sj, t_dist, t_qi))
        t_qi, t_dots = t_qi[order], dots[mask][order]
        starts = np.searchsorted(t_qi, tied)
        counts = n_valid[tied]
        median = counts // 2
        window = median[:, None] - np.arange(-2, 3)[None, :]  # rows medianIndex - i, i = -2..2
        # Clipping only matters below 5 neighbours, where PCL gives up on the point.
        window = np.clip(window, 0, counts[:, None] - 1)
        positive = (t_dots[starts[:, None] + window] > 0).sum(axis=1)
        sign[tied] = np.where(positive < 3, -1.0, 1.0)
    return sign


def shot_local_reference_frames(
    support: np.ndarray, queries: np.ndarray, radius: float, pairs: tuple[np.ndarray, ...] | None = None
) -> np.ndarray:
    """SHOT local reference frames (Tombari et al. 2010; PCL ``SHOTLocalReferenceFrameEstimation``).

    The frame is the eigenbasis of ``sum_i (R - d_i) (p_i - p)(p_i - p)^T / sum_i (R - d_i)``
    over the support points ``p_i`` within ``R`` of the query ``p`` (centred at ``p``, not
    at the centroid). x is the largest-eigenvalue eigenvector, z the smallest, both
    oriented towards the majority of the neighbours, and ``y = z x x``.

    Parameters
    ----------
    support : (S, 3) float64 support points
    queries : (P, 3) float64 feature points
    radius : float, > 0
    pairs : optional output of the internal radius search, to avoid repeating it

    Returns
    -------
    frames : (P, 3, 3) float64
        Rows are the x, y, z axes. Queries without any neighbour get the identity.
    """
    if pairs is None:
        support, queries = check_verts(support, "support"), check_verts(queries, "queries")
        radius = _check_radius(radius)
        pairs = _radius_pairs(support, queries, radius)
    qi, sj, dist = pairs
    n_q = len(queries)
    delta = support[sj] - queries[qi]
    # PCL skips support points equal to the query (the query itself, duplicates).
    valid = np.any(delta != 0, axis=1)
    qi, sj, dist, delta = qi[valid], sj[valid], dist[valid], delta[valid]
    n_valid = np.bincount(qi, minlength=n_q)

    w = radius - dist
    cov = np.empty((n_q, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(qi, weights=w * delta[:, a] * delta[:, b], minlength=n_q)
    wsum = np.bincount(qi, weights=w, minlength=n_q)
    # Division does not change eigenvectors; it is kept to stay close to PCL's numbers. A
    # zero weight sum (all neighbours exactly on the sphere) leaves the matrix unscaled.
    cov /= np.where(wsum > 0, wsum, 1.0)[:, None, None]
    _, evecs = np.linalg.eigh(cov)  # ascending eigenvalues, like Eigen's SelfAdjointEigenSolver
    x_axis = evecs[:, :, 2]
    z_axis = evecs[:, :, 0]
    x_axis = x_axis * _disambiguate_signs(x_axis, delta, dist, qi, sj, n_valid)[:, None]
    z_axis = z_axis * _disambiguate_signs(z_axis, delta, dist, qi, sj, n_valid)[:, None]
    frames = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1)
    frames[n_valid == 0] = np.eye(3)
    return frames


def _shot_votes(
    local: np.ndarray, dist: np.ndarray, bin_pos: np.ndarray, radius: float, n_bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Histogram slots and weights of every pair, transcribing PCL's ``interpolateSingleChannel``.

    Parameters
    ----------
    local : (N, 3) offsets in the feature point's frame
    dist : (N,) distances (> 0)
    bin_pos : (N,) continuous cosine-bin coordinate ``(1 + cos) * (n_bins - 1) / 2``
    radius : support radius
    n_bins : slots per sector

    Returns
    -------
    slots : (5, N) int64 in ``[0, 32 * n_bins)``: own bin, then cosine, radial, elevation
        and azimuth neighbours
    weights : (5, N) float64 (zero where PCL casts no vote)
    """
    nr = n_bins - 1  # PCL's nr_shape_bins_
    x, y, z = (np.where(np.abs(local[:, k]) < _TINY_COORD, 0.0, local[:, k]) for k in range(3))

    # Sector index, bit for bit as PCL builds it (8 azimuth sectors via sign/magnitude tests).
    bit4 = (y > 0) | ((y == 0) & (x < 0))
    bit3 = np.where((x > 0) | ((x == 0) & (y > 0)), ~bit4, bit4)
    desc = (bit4.astype(np.int64) << 4) + (bit3.astype(np.int64) << 3)
    same_sign = (x * y > 0) | (x == 0)
    ax, ay = np.abs(x), np.abs(y)
    desc += np.where(same_sign, np.where(ax >= ay, 0, 4), np.where(ax > ay, 4, 0))
    desc += (z > 0).astype(np.int64)
    outer = dist > radius / 2
    desc += np.where(outer, 2, 0)

    step = np.floor(bin_pos + 0.5).astype(np.int64)
    resid = bin_pos - step
    own = 1.0 - np.abs(resid)
    cos_slot = desc * n_bins + np.where(resid > 0, (step + 1) % nr, (step - 1 + nr) % nr)
    cos_w = np.abs(resid)

    # Radial husks: linear between the centres R/4 and 3R/4 of the two shells.
    rd = np.where(outer, (dist - 3 * radius / 4), (dist - radius / 4)) / (radius / 2)
    rad_votes = np.where(outer, dist <= 3 * radius / 4, dist >= radius / 4)
    own += np.where(rad_votes, 1.0 - np.abs(rd), np.where(outer, 1.0 - rd, 1.0 + rd))
    rad_slot = (desc + np.where(outer, -2, 2)) * n_bins + step
    rad_w = np.where(rad_votes, np.abs(rd), 0.0)

    # Elevation: linear between the centres 45 and 135 degrees of the two hemispheres.
    incl = np.arccos(np.clip(z / dist, -1.0, 1.0))
    lower = (incl > _RAD_90) | ((np.abs(incl - _RAD_90) < _TINY_COORD) & (z <= 0))
    idist = np.where(lower, incl - _RAD_135, incl - _RAD_45) / _RAD_90
    inc_votes = np.where(lower, incl <= _RAD_135, incl >= _RAD_45)
    own += np.where(inc_votes, 1.0 - np.abs(idist), np.where(lower, 1.0 - idist, 1.0 + idist))
    inc_slot = (desc + np.where(lower, 1, -1)) * n_bins + step
    inc_w = np.where(inc_votes, np.abs(idist), 0.0)

    # Azimuth: linear between sector centres, circular; undefined on the z axis itself.
    has_az = (x != 0) | (y != 0)
    sel = desc >> 2
    adist = (np.arctan2(y, x) - (-_RAD_PI_7_8 + _RAD_45 * sel)) / _RAD_45
    adist = np.clip(adist, -0.5, 0.5)
    own += np.where(has_az, 1.0 - np.abs(adist), 0.0)
    az_sector = np.where(adist > 0, (desc + 4) % _N_SECTORS, (desc - 4 + _N_SECTORS) % _N_SECTORS)
    az_slot = az_sector * n_bins + step
    az_w = np.where(has_az, np.abs(adist), 0.0)

    own_slot = desc * n_bins + step
    slots = np.stack([own_slot, cos_slot, rad_slot, inc_slot, az_slot])
    weights = np.stack([own, cos_w, rad_w, inc_w, az_w])
    return slots, weights


def _resolve_queries(verts: np.ndarray, points: np.ndarray | None) -> np.ndarray:
    """Feature-point coordinates from ``points`` (None, vertex indices or coordinates)."""
    if points is None:
        return verts
    points = np.asarray(points)
    if points.ndim == 1:
        if points.size and not np.issubdtype(points.dtype, np.integer):
            raise ValueError(f"1-D points must be integer vertex indices, got dtype {points.dtype}")
        idx = points.astype(np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= len(verts)):
            raise ValueError(f"points: vertex indices outside [0, {len(verts)})")
        return verts[idx]
    return check_verts(points, "points")


def shot(
    verts: np.ndarray,
    faces: np.ndarray,
    radius: float,
    normals: np.ndarray | None = None,
    n_bins: int = PreprocessSpec.shot_bins,
    points: np.ndarray | None = None,
) -> np.ndarray:
    """SHOT descriptor (Tombari, Salti, Di Stefano, ECCV 2010), as computed by PCL.

    Support points are the mesh vertices within Euclidean distance ``radius`` of each
    feature point; the local reference frame uses the same radius. Each neighbour votes,
    with PCL's interpolation, into one of 32 spatial sectors (8 azimuth x 2 elevation x
    2 radial, split at ``radius / 2``) and a histogram of the cosine between its normal
    and the frame's z axis; the 32 histograms are concatenated and L2-normalised.

    Parameters
    ----------
    verts : (V, 3) float array
        Mesh vertices, used as support points.
    faces : (F, 3) int array
        Triangles, used for the default normals.
    radius : float
        Support and LRF radius, > 0, in the units of ``verts``.
    normals : (V, 3) float array, optional
        Point normals; default :func:`vertex_normals`.
    n_bins : int
        Histogram slots per sector (PCL: 11, i.e. ``nr_shape_bins_ + 1``), >= 2.
    points : optional
        Feature points: None (every vertex), a (P,) int array of vertex indices, or a
        (P, 3) float array of coordinates.

    Returns
    -------
    desc : (P, 32 * n_bins) float64
        Unit L2 norm per row; a zero row where a feature point has no neighbour other
        than itself.
    """
    verts = check_verts(verts)
    faces = check_faces(faces, len(verts))
    radius = _check_radius(radius)
    if int(n_bins) != n_bins or n_bins < 2:
        raise ValueError(f"n_bins must be an integer >= 2, got {n_bins}")
    n_bins = int(n_bins)
    if normals is None:
        normals = vertex_normals(verts, faces)
    else:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != verts.shape:
            raise ValueError(f"normals must have shape {verts.shape} like verts, got {normals.shape}")
    queries = _resolve_queries(verts, points)
    n_q = len(queries)
    desc_len = _N_SECTORS * n_bins

    pairs = _radius_pairs(verts, queries, radius)
    frames = shot_local_reference_frames(verts, queries, radius, pairs=pairs)
    qi, sj, dist = pairs
    # PCL skips (near-)coincident neighbours and neighbours with non-finite normals.
    keep = (dist >= _ZERO_DISTANCE) & np.all(np.isfinite(normals[sj]), axis=1)
    qi, sj, dist = qi[keep], sj[keep], dist[keep]

    counts = np.bincount(qi, minlength=n_q)
    if np.any(counts < 5):
        # PCL's frame needs 5 neighbours besides the point itself and returns NaN otherwise.
        logger.warning(
            "SHOT radius %.4g: %d of %d points have fewer than 5 neighbours (PCL would return NaN), "
            "%d have none (zero descriptor)", radius, int(np.sum(counts < 5)), n_q, int(np.sum(counts == 0)))

    f = frames[qi]  # (N, 3, 3)
    local = np.einsum("nij,nj->ni", f, verts[sj] - queries[qi])
    cosine = np.clip(np.einsum("ni,ni->n", normals[sj], f[:, 2]), -1.0, 1.0)
    bin_pos = (1.0 + cosine) * (n_bins - 1) / 2

    slots, weights = _shot_votes(local, dist, bin_pos, radius, n_bins)
    flat = (qi[None, :] * desc_len + slots).ravel()
    hist = np.bincount(flat, weights=weights.ravel(), minlength=n_q * desc_len).reshape(n_q, desc_len)
    norm = np.linalg.norm(hist, axis=1)
    return hist / np.where(norm > 0, norm, 1.0)[:, None]


# ----------------------------------------------------------------------------- spectral


def hks(
    evals: np.ndarray, evecs: np.ndarray, n_times: int = PreprocessSpec.hks_times, times: np.ndarray | None = None,
    scaled: bool = True,
) -> np.ndarray:
    """Heat Kernel Signature (Sun, Ovsjanikov, Guibas 2009), as pyFM's ``auto_HKS``.

    ``HKS(x, t) = sum_k exp(-t lambda_k) phi_k(x)^2``, summed over *all* given eigenpairs
    (the constant one included, as in the paper and pyFM). Default times are
    log-spaced between ``4 ln 10 / lambda_max`` and ``4 ln 10 / lambda_min``, with
    ``lambda_min`` the smallest non-zero eigenvalue.

    Parameters
    ----------
    evals : (K,) float array, eigenvalues (~0 first)
    evecs : (V, K) float array, mass-orthonormal eigenvectors
    n_times : int, number of default times (ignored when ``times`` is given)
    times : (T,) float array, optional explicit positive times
    scaled : bool
        Divide each column by ``sum_k exp(-t lambda_k)`` (pyFM's default), which makes
        different times comparable.

    Returns
    -------
    hks : (V, T) float64
    """
    evals, evecs = _check_spectrum(evals, evecs)
    if times is None:
        if int(n_times) != n_times or n_times < 1:
            raise ValueError(f"n_times must be a positive integer, got {n_times}")
        lam, _ = _nonzero_eigenpairs(evals, evecs)
        times = np.geomspace(4 * np.log(10) / lam.max(), 4 * np.log(10) / lam.min(), int(n_times))
    else:
        times = np.asarray(times, dtype=np.float64).ravel()
        if times.size == 0 or np.any(~np.isfinite(times)) or np.any(times <= 0):
            raise ValueError("times must be a non-empty array of positive finite numbers")
    coefs = np.exp(-np.outer(times, np.abs(evals)))  # (T, K)
    out = np.square(evecs) @ coefs.T
    if scaled:
        out /= coefs.sum(axis=1)[None, :]
    return out


def wks(evals: np.ndarray, evecs: np.ndarray, n_energies: int = PreprocessSpec.wks_energies,
        sigma_factor: float = 7.0) -> np.ndarray:
    """Wave Kernel Signature (Aubry, Schlickewei, Cremers 2011), as pyFM's ``auto_WKS``.

    ``WKS(x, e) = sum_k g_e(lambda_k) phi_k(x)^2 / sum_k g_e(lambda_k)`` with log-energy
    Gaussian bands ``g_e(lambda) = exp(-(e - log lambda)^2 / (2 sigma^2))``, over the
    non-zero eigenvalues only. Energies are evenly spaced in
    ``[log lambda_min + 2 sigma, log lambda_max - 2 sigma]``, with
    ``sigma = sigma_factor * (log lambda_max - log lambda_min) / n_energies``.

    Parameters
    ----------
    evals : (K,) float array, eigenvalues (~0 first)
    evecs : (V, K) float array, mass-orthonormal eigenvectors
    n_energies : int, number of energies E
    sigma_factor : float, band width relative to the energy spacing, > 0

    Returns
    -------
    wks : (V, E) float64
    """
    evals, evecs = _check_spectrum(evals, evecs)
    if int(n_energies) != n_energies or n_energies < 1:
        raise ValueError(f"n_energies must be a positive integer, got {n_energies}")
    if not np.isfinite(sigma_factor) or sigma_factor <= 0:
        raise ValueError(f"sigma_factor must be positive, got {sigma_factor}")
    lam, phi = _nonzero_eigenpairs(evals, evecs)
    log_lam = np.log(lam)
    e_min, e_max = log_lam.min(), log_lam.max()
    sigma = sigma_factor * (e_max - e_min) / n_energies
    if sigma == 0:
        raise ValueError("WKS needs at least two distinct non-zero eigenvalues")
    energies = np.linspace(e_min + 2 * sigma, e_max - 2 * sigma, int(n_energies))
    coefs = np.exp(-np.square(energies[:, None] - log_lam[None, :]) / (2 * sigma**2))  # (E, K)
    return (np.square(phi) @ coefs.T) / coefs.sum(axis=1)[None, :]
