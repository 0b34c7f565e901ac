"""Tests for surfmnet.geometry.descriptors: vertex normals, SHOT (vs a loop reference and PCL), HKS, WKS."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import grid_rectangle

from surfmnet.geometry import descriptors as D

PCL_TOOL = Path(__file__).resolve().parents[1] / "benchmarks" / "bin" / "shot_pcl"


# ----------------------------------------------------------------------------- meshes


def _blob(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere deformed without symmetry, so that every local frame is unambiguous."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(s.vertices, dtype=np.float64)
    x, y, z = v.T
    r = 1.0 + 0.25 * x + 0.15 * y * z + 0.1 * np.sin(3 * x + 2 * y) + 0.05 * z**3
    v = v * r[:, None] * np.array([1.3, 1.0, 0.8])
    return v, np.asarray(s.faces, dtype=np.int64)


def _bowl() -> tuple[np.ndarray, np.ndarray]:
    """Jittered 9 x 9 grid bent into an asymmetric bowl of strong curvature (open boundary)."""
    v, f = grid_rectangle(1.0, 1.0, 8, 8)
    rng = np.random.default_rng(0)
    x, y = v[:, 0], v[:, 1]
    z = (x - 0.5) ** 2 + 0.6 * (y - 0.4) ** 2 + 0.03 * y**3
    return v + np.c_[rng.normal(size=(len(v), 2)) * 0.01, z], f


@pytest.fixture(scope="module")
def blob():
    return _blob(2)


@pytest.fixture(scope="module")
def blob3():
    return _blob(3)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def _row_cos(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


# ----------------------------------------------------------------------------- loop reference


def _sign_pcl(axis: np.ndarray, vij: list[np.ndarray]) -> np.ndarray:
    """PCL shot_lrf.hpp sign disambiguation, literally."""
    n = len(vij)
    plus = sum(1 for v in vij if v @ axis >= 0)
    plus = 2 * plus - n
    if plus == 0:
        points = 5
        median = n // 2
        for i in range(-(points // 2), points // 2 + 1):
            k = min(max(median - i, 0), n - 1)  # clipping only matters below 5 neighbours
            if vij[k] @ axis > 0:
                plus += 1
        if plus < points // 2 + 1:
            axis = -axis
    elif plus < 0:
        axis = -axis
    return axis


def _shot_reference(verts: np.ndarray, normals: np.ndarray, radius: float, n_bins: int = 11) -> np.ndarray:
    """Per-point transcription of PCL's SHOTLocalReferenceFrameEstimation + SHOTEstimation."""
    nr = n_bins - 1
    out = np.zeros((len(verts), 32 * n_bins))
    for p, c in enumerate(verts):
        dists = np.linalg.norm(verts - c, axis=1)
        nb = sorted((j for j in range(len(verts)) if dists[j] <= radius), key=lambda j: (dists[j], j))
        # --- local reference frame
        vij, cov, wsum = [], np.zeros((3, 3)), 0.0
        for j in nb:
            if np.all(verts[j] == c):
                continue
            v = verts[j] - c
            vij.append(v)
            cov += (radius - dists[j]) * np.outer(v, v)
            wsum += radius - dists[j]
        if not vij:
            continue
        if wsum > 0:
            cov /= wsum
        _, evecs = np.linalg.eigh(cov)
        xa = _sign_pcl(evecs[:, 2], vij)
        za = _sign_pcl(evecs[:, 0], vij)
        ya = np.cross(za, xa)
        # --- histogram
        shot = np.zeros(32 * n_bins)
        for j in nb:
            dist = dists[j]
            if dist < 1e-15:
                continue
            cosine = min(max(normals[j] @ za, -1.0), 1.0)
            bin_dist = (1.0 + cosine) * nr / 2
            delta = verts[j] - c
            x, y, z = delta @ xa, delta @ ya, delta @ za
            x = 0.0 if abs(x) < 1e-30 else x
            y = 0.0 if abs(y) < 1e-30 else y
            z = 0.0 if abs(z) < 1e-30 else z
            bit4 = 1 if (y > 0 or (y == 0 and x < 0)) else 0
            bit3 = (1 - bit4) if (x > 0 or (x == 0 and y > 0)) else bit4
            desc = ((bit4 << 3) + (bit3 << 2)) << 1
            if x * y > 0 or x == 0:
                desc += 0 if abs(x) >= abs(y) else 4
            else:
                desc += 4 if abs(x) > abs(y) else 0
            desc += 1 if z > 0 else 0
            desc += 2 if dist > radius / 2 else 0
            step = int(np.floor(bin_dist + 0.5))
            vol = desc * (nr + 1)
            bin_dist -= step
            w = 1 - abs(bin_dist)
            if bin_dist > 0:
                shot[vol + (step + 1) % nr] += bin_dist
            else:
                shot[vol + (step - 1 + nr) % nr] -= bin_dist
            if dist > radius / 2:
                rd = (dist - 3 * radius / 4) / (radius / 2)
                if dist > 3 * radius / 4:
                    w += 1 - rd
                else:
                    w += 1 + rd
                    shot[(desc - 2) * (nr + 1) + step] -= rd
            else:
                rd = (dist - radius / 4) / (radius / 2)
                if dist < radius / 4:
                    w += 1 + rd
                else:
                    w += 1 - rd
                    shot[(desc + 2) * (nr + 1) + step] += rd
            incl = np.arccos(min(max(z / dist, -1.0), 1.0))
            if incl > np.pi / 2 or (abs(incl - np.pi / 2) < 1e-30 and z <= 0):
                idist = (incl - 3 * np.pi / 4) / (np.pi / 2)
                if incl > 3 * np.pi / 4:
                    w += 1 - idist
                else:
                    w += 1 + idist
                    shot[(desc + 1) * (nr + 1) + step] -= idist
            else:
                idist = (incl - np.pi / 4) / (np.pi / 2)
                if incl < np.pi / 4:
                    w += 1 + idist
                else:
                    w += 1 - idist
                    shot[(desc - 1) * (nr + 1) + step] += idist
            if y != 0 or x != 0:
                az = np.arctan2(y, x)
                sel = desc >> 2
                adist = (az - (-7 * np.pi / 8 + np.pi / 4 * sel)) / (np.pi / 4)
                adist = max(-0.5, min(adist, 0.5))
                if adist > 0:
                    w += 1 - adist
                    shot[((desc + 4) % 32) * (nr + 1) + step] += adist
                else:
                    w += 1 + adist
                    shot[((desc - 4 + 32) % 32) * (nr + 1) + step] -= adist
            shot[vol + step] += w
        norm = np.linalg.norm(shot)
        out[p] = shot / norm if norm > 0 else shot
    return out


# ----------------------------------------------------------------------------- normals


def test_vertex_normals_sphere_outward_unit():
    s = trimesh.creation.icosphere(subdivisions=3)
    n = D.vertex_normals(s.vertices, s.faces)
    assert n.shape == (len(s.vertices), 3) and n.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    radial = s.vertices / np.linalg.norm(s.vertices, axis=1, keepdims=True)
    assert np.min(np.sum(n * radial, axis=1)) > 0.999


def test_vertex_normals_area_weighting():
    # Vertex 0 is shared by a big face with normal +z and a small face with normal +x.
    verts = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 4]])
    n = D.vertex_normals(verts, faces)
    expected = np.array([0.01 / 2, 0, 4 / 2])  # area-weighted sum of unit normals
    np.testing.assert_allclose(n[0], expected / np.linalg.norm(expected), atol=1e-12)
    np.testing.assert_allclose(n[1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(n[3], [1, 0, 0], atol=1e-12)


def test_vertex_normals_flat_grid_and_bad_input():
    v, f = grid_rectangle(1.0, 2.0, 4, 6)
    np.testing.assert_allclose(D.vertex_normals(v, f), np.tile([0, 0, 1.0], (len(v), 1)), atol=1e-12)
    with pytest.raises(ValueError, match="verts"):
        D.vertex_normals(v[:, :2], f)
    with pytest.raises(ValueError, match="faces"):
        D.vertex_normals(v, f + len(v))


# ----------------------------------------------------------------------------- SHOT


def test_shot_shape_and_unit_norm(blob3):
    v, f = blob3
    d = D.shot(v, f, radius=0.5)
    assert d.shape == (len(v), 352) and d.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert np.all(d >= -1e-15)  # every vote is non-negative
    assert D.shot(v, f, radius=0.5, n_bins=5).shape == (len(v), 32 * 5)


def _count_sign_ties(verts: np.ndarray, radius: float) -> int:
    """Points whose x or z frame axis is decided by PCL's median tie-break (sign-independent test)."""
    from scipy.spatial import cKDTree

    frames = D.shot_local_reference_frames(verts, verts, radius)
    ties = 0
    for p, nb in enumerate(cKDTree(verts).query_ball_point(verts, radius)):
        d = verts[[j for j in nb if j != p]] - verts[p]
        ties += any(2 * np.sum(d @ frames[p, a] >= 0) == len(d) for a in (0, 2))
    return ties


@pytest.mark.parametrize("radius,n_bins", [(0.7, 11), (0.5, 6)])
def test_shot_matches_loop_reference(blob, radius, n_bins):
    v, f = blob
    n = D.vertex_normals(v, f)
    ours = D.shot(v, f, radius, normals=n, n_bins=n_bins)
    ref = _shot_reference(v, n, radius, n_bins=n_bins)
    np.testing.assert_allclose(ours, ref, atol=1e-8, rtol=0)
    assert _count_sign_ties(v, radius) > 5  # the median tie-break path is exercised


def test_shot_matches_loop_reference_bowl():
    """A jittered curved grid patch: boundary points, many sign ties, and neighbour normals
    with cos in (0.8, 0.9) to the frame's z axis, which hit PCL's cosine-bin wrap-around."""
    v, f = _bowl()
    n = D.vertex_normals(v, f)
    np.testing.assert_allclose(D.shot(v, f, 0.3, normals=n), _shot_reference(v, n, 0.3), atol=1e-8, rtol=0)
    assert _count_sign_ties(v, 0.3) > 5


def test_shot_rigid_motion_invariance(blob3):
    v, f = blob3
    rng = np.random.default_rng(0)
    rot, t = _random_rotation(rng), rng.normal(size=3) * 5
    d0 = D.shot(v, f, 0.5)
    d1 = D.shot(v @ rot.T + t, f, 0.5)
    np.testing.assert_allclose(d1, d0, atol=1e-6)


def test_shot_vertex_permutation(blob3):
    v, f = blob3
    perm = np.random.default_rng(1).permutation(len(v))  # new vertex k is old vertex perm[k]
    inv = np.argsort(perm)
    d0 = D.shot(v, f, 0.5)
    d1 = D.shot(v[perm], inv[f], 0.5)
    np.testing.assert_allclose(d1, d0[perm], atol=1e-10)


def test_shot_noise_stability(blob3):
    v, f = blob3
    radius = 0.5
    noisy = v + np.random.default_rng(2).normal(size=v.shape) * 1e-4 * radius
    cos = _row_cos(D.shot(v, f, radius), D.shot(noisy, f, radius))
    assert np.median(cos) > 0.95
    assert np.mean(cos > 0.9) > 0.9


def test_shot_discriminates_points(blob3):
    v, f = blob3
    d = D.shot(v, f, 0.5)
    rng = np.random.default_rng(3)
    i, j = rng.integers(0, len(v), size=(2, 2000))
    far = np.linalg.norm(v[i] - v[j], axis=1) > 0.5
    cos = _row_cos(d[i[far]], d[j[far]])
    assert np.median(cos) < 0.9
    assert np.mean(cos > 0.999) < 0.01


def test_shot_points_argument_and_isolated_vertex(blob):
    v, f = blob
    # An extra vertex far away: no face, so give normals explicitly; it has no neighbour.
    v2 = np.vstack([v, [100.0, 0, 0]])
    n2 = np.vstack([D.vertex_normals(v, f), [0, 0, 1.0]])
    full = D.shot(v2, f, 0.5, normals=n2)
    assert np.all(full[-1] == 0)
    np.testing.assert_allclose(np.linalg.norm(full[:-1], axis=1), 1.0, atol=1e-12)
    idx = np.array([5, 0, 17])
    np.testing.assert_allclose(D.shot(v2, f, 0.5, normals=n2, points=idx), full[idx], atol=1e-12)
    np.testing.assert_allclose(D.shot(v2, f, 0.5, normals=n2, points=v2[idx]), full[idx], atol=1e-12)


def test_shot_bad_inputs(blob):
    v, f = blob
    for radius in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="radius"):
            D.shot(v, f, radius)
    with pytest.raises(ValueError, match="normals"):
        D.shot(v, f, 0.5, normals=np.ones((3, 3)))
    with pytest.raises(ValueError, match="n_bins"):
        D.shot(v, f, 0.5, n_bins=1)
    with pytest.raises(ValueError, match="points"):
        D.shot(v, f, 0.5, points=np.array([0, len(v)]))
    with pytest.raises(ValueError, match="faces"):
        D.shot(v, f.astype(float), 0.5)


def test_shot_lrf_orthonormal_right_handed(blob3):
    v, _ = blob3
    fr = D.shot_local_reference_frames(v, v, 0.5)
    np.testing.assert_allclose(fr @ fr.transpose(0, 2, 1), np.broadcast_to(np.eye(3), fr.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(fr), 1.0, atol=1e-12)


@pytest.mark.parametrize("mesh,radius", [("blob3", 0.5), ("bowl", 0.3)])
def test_shot_matches_pcl(mesh, radius, tmp_path, request):
    if not PCL_TOOL.exists():
        pytest.skip(f"PCL tool not built ({PCL_TOOL}); run benchmarks/shot_pcl/build.sh")
    v, f = request.getfixturevalue("blob3") if mesh == "blob3" else _bowl()
    # PCL works in float32: feed both sides the same rounded data.
    v32 = v.astype(np.float32).astype(np.float64)
    n32 = D.vertex_normals(v, f).astype(np.float32).astype(np.float64)
    src, dst = tmp_path / "in.bin", tmp_path / "out.bin"
    src.write_bytes(np.uint32(len(v)).tobytes() + np.hstack([v32, n32]).astype("<f4").tobytes())
    subprocess.run([str(PCL_TOOL), str(src), repr(radius), str(dst)], check=True, capture_output=True)
    pcl = np.fromfile(dst, dtype="<f4")[1:].reshape(len(v), 361)[:, :352].astype(np.float64)
    valid = np.all(np.isfinite(pcl), axis=1)  # PCL gives NaN below 5 neighbours
    assert valid.mean() > 0.9
    cos = _row_cos(D.shot(v32, f, radius, normals=n32)[valid], pcl[valid])
    assert np.median(cos) > 0.9999
    assert np.percentile(cos, 5) > 0.999


# ----------------------------------------------------------------------------- HKS / WKS


def _eigs(verts: np.ndarray, faces: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    import robust_laplacian

    from surfmnet.geometry.spectral import eigenbasis

    L, M = robust_laplacian.mesh_laplacian(np.asarray(verts, dtype=np.float64), np.asarray(faces))
    # The project's solver has a deterministic start vector: a random one (eigsh's default)
    # occasionally misses one member of a degenerate sphere band, which breaks isotropy.
    return eigenbasis(L, M.diagonal(), k)


@pytest.fixture(scope="module")
def sphere_spectrum():
    s = trimesh.creation.icosphere(subdivisions=3)
    # 36 = (5 + 1)^2 eigenpairs: complete spherical-harmonic bands l = 0..5, for which the
    # addition theorem makes sum_m Y_lm(x)^2 constant, so HKS/WKS are constant on a sphere.
    return _eigs(s.vertices, s.faces, 36)


@pytest.fixture(scope="module")
def blob_spectrum(blob3):
    return _eigs(*blob3, 30)


def test_hks_wks_shapes_and_finite(blob_spectrum):
    evals, evecs = blob_spectrum
    h = D.hks(evals, evecs, n_times=16)
    w = D.wks(evals, evecs, n_energies=100)
    assert h.shape == (len(evecs), 16) and w.shape == (len(evecs), 100)
    assert h.dtype == np.float64 and w.dtype == np.float64
    assert np.all(np.isfinite(h)) and np.all(np.isfinite(w))
    assert np.all(h > 0) and np.all(w > 0)
    assert D.hks(evals, evecs, times=[0.1, 1.0]).shape == (len(evecs), 2)


def test_hks_wks_sign_flip_invariance(blob_spectrum):
    evals, evecs = blob_spectrum
    flips = np.where(np.random.default_rng(4).random(evecs.shape[1]) < 0.5, -1.0, 1.0)
    np.testing.assert_allclose(D.hks(evals, evecs * flips), D.hks(evals, evecs), atol=1e-12)
    np.testing.assert_allclose(D.wks(evals, evecs * flips), D.wks(evals, evecs), atol=1e-12)


def test_hks_wks_isotropic_on_sphere(sphere_spectrum, blob_spectrum):
    def spread(x):
        return np.max(np.std(x, axis=0) / np.mean(x, axis=0))

    evals, evecs = sphere_spectrum
    assert spread(D.hks(evals, evecs, n_times=16)[:, :1]) < 1e-2
    assert spread(D.wks(evals, evecs, n_energies=20)) < 2e-2
    # The same statistic is large on an anisotropic shape, so it does discriminate.
    assert spread(D.hks(*blob_spectrum, n_times=16)[:, :1]) > 0.05


def test_hks_wks_match_pyfm(blob_spectrum):
    sig = pytest.importorskip("pyFM.signatures")
    evals, evecs = blob_spectrum
    np.testing.assert_allclose(D.hks(evals, evecs, n_times=16), sig.auto_HKS(evals, evecs, 16), rtol=1e-10)
    np.testing.assert_allclose(D.wks(evals, evecs, n_energies=50), sig.auto_WKS(evals, evecs, 50), rtol=1e-10)


def test_hks_small_times_and_scaling(blob_spectrum):
    evals, evecs = blob_spectrum
    # Unscaled HKS at t -> 0 is sum_k phi_k^2; at t -> inf only the constant eigenpair remains.
    np.testing.assert_allclose(D.hks(evals, evecs, times=[1e-12], scaled=False)[:, 0],
                               np.sum(evecs**2, axis=1), rtol=1e-9)
    np.testing.assert_allclose(D.hks(evals, evecs, times=[1e6], scaled=False)[:, 0], evecs[:, 0] ** 2, rtol=1e-6)


def test_spectral_bad_inputs(blob_spectrum):
    evals, evecs = blob_spectrum
    with pytest.raises(ValueError, match="evecs"):
        D.hks(evals, evecs[:, :-1])
    with pytest.raises(ValueError, match="evals"):
        D.wks(evals[:, None], evecs)
    with pytest.raises(ValueError, match="times"):
        D.hks(evals, evecs, times=[-1.0])
    with pytest.raises(ValueError, match="non-zero"):
        D.wks(np.zeros(3), np.ones((5, 3)))
    with pytest.raises(ValueError, match="sigma_factor"):
        D.wks(evals, evecs, sigma_factor=0)
