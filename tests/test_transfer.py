"""Tests for surfmnet.geometry.transfer: closest surface points and ground truth carried through a remeshing."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from helpers import max_edge_length

from surfmnet.geometry.transfer import carry_correspondence, closest_surface_points, transfer_vertex_values

# ---------------------------------------------------------------------------
# carry_correspondence
# ---------------------------------------------------------------------------


def _check_carried(v0, f0, v, f):
    corres = np.arange(0, len(v0), 3)
    new = carry_correspondence(v0, f0, corres, v, f)
    assert new.dtype == np.int64 and new.shape == corres.shape
    assert new.min() >= 0 and new.max() < len(v)
    dist = np.linalg.norm(v[new] - v0[corres], axis=1)
    assert dist.max() <= max_edge_length(v, f)
    return new


def test_carry_correspondence_sphere(fine_sphere, fine_sphere_remeshed):
    v0, f0 = fine_sphere
    v, f = fine_sphere_remeshed
    new = _check_carried(v0, f0, v, f)
    # on a sphere there are no nearby sheets, so the local search equals the global nearest vertex
    from scipy.spatial import cKDTree

    assert np.array_equal(new, cKDTree(v).query(v0[np.arange(0, len(v0), 3)])[1])


@pytest.mark.shared
def test_carry_correspondence_faust(faust_remeshed_here):
    _check_carried(*faust_remeshed_here[:2], *faust_remeshed_here[2])


def test_carry_correspondence_identity(fine_sphere):
    v, f = fine_sphere
    corres = np.random.default_rng(0).integers(0, len(v), size=500)
    assert np.array_equal(carry_correspondence(v, f, corres, v, f), corres)


def test_carry_correspondence_permutation(fine_sphere):
    # a pure relabelling of the vertices must be undone exactly
    v, f = fine_sphere
    perm = np.random.default_rng(1).permutation(len(v))  # new vertex k = old vertex perm[k]
    inv = np.argsort(perm)
    corres = np.arange(0, len(v), 7)
    new = carry_correspondence(v, f, corres, v[perm], inv[f])
    assert np.array_equal(perm[new], corres)


def test_carry_correspondence_avoids_nearby_sheet():
    # two parallel sheets closer than an edge length: the globally nearest vertex
    # of a point on the upper sheet lies on the lower sheet; the result must not.
    box_top = trimesh.creation.box(extents=(2.0, 2.0, 0.05))
    box_top = box_top.subdivide().subdivide().subdivide()
    v0, f0 = np.asarray(box_top.vertices), np.asarray(box_top.faces)
    # interior of the top face (near the rim the top and bottom are joined by the
    # side walls, so a bottom vertex is legitimately in the local patch there)
    top = np.where((v0[:, 2] > 0) & (np.abs(v0[:, :2]).max(axis=1) < 0.5))[0]
    assert len(top) > 5
    # new mesh: the same box with the top face vertices shifted sideways by half
    # a spacing, so the top points' nearest new vertex can be on the bottom face
    v = v0.copy()
    v[v[:, 2] > 0, :2] += 0.06
    new = carry_correspondence(v0, f0, top, v, f0)
    assert np.all(v[new, 2] > 0)


def test_carry_correspondence_range_check(fine_sphere):
    v, f = fine_sphere
    with pytest.raises(ValueError):
        carry_correspondence(v, f, np.array([len(v)]), v, f)


# ---------------------------------------------------------------------------
# closest_surface_points / transfer_vertex_values
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def torus():
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=48, minor_sections=24)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def test_closest_surface_points_on_surface(torus):
    v, f = torus
    mesh = trimesh.Trimesh(v, f, process=False)
    pts, _ = trimesh.sample.sample_surface(mesh, 2000, seed=0)
    tri, bary = closest_surface_points(v, f, pts)
    assert tri.dtype == np.int64 and tri.shape == (2000,)
    assert bary.shape == (2000, 3) and bary.dtype == np.float64
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1.0)
    rec = transfer_vertex_values(f, tri, bary, v)
    assert np.abs(rec - pts).max() < 1e-10


def test_closest_surface_points_matches_brute_force(torus):
    v, f = torus
    mesh = trimesh.Trimesh(v, f, process=False)
    rng = np.random.default_rng(2)
    q = rng.uniform(-1.6, 1.6, size=(300, 3)) * [1, 1, 0.5]
    tri, bary = closest_surface_points(v, f, q)
    pts = transfer_vertex_values(f, tri, bary, v)
    _, ref_dist, _ = trimesh.proximity.closest_point_naive(mesh, q)
    assert np.allclose(np.linalg.norm(pts - q, axis=1), ref_dist, atol=1e-9)


def test_closest_surface_points_vertices_exact(torus):
    v, f = torus
    tri, bary = closest_surface_points(v, f, v)
    assert np.abs(transfer_vertex_values(f, tri, bary, v) - v).max() < 1e-12
    # each vertex lands on a triangle that contains it
    assert np.all(np.any(f[tri] == np.arange(len(v))[:, None], axis=1))


def test_closest_surface_points_ignores_unreferenced_vertices(torus):
    # a stray vertex next to the query must not hide the real surface
    v, f = torus
    q = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    v_extra = np.concatenate([v, q + 1e-3])
    tri, bary = closest_surface_points(v_extra, f, q)
    d = np.linalg.norm(transfer_vertex_values(f, tri, bary, v_extra) - q, axis=1)
    _, ref, _ = trimesh.proximity.closest_point_naive(trimesh.Trimesh(v, f, process=False), q)
    assert np.allclose(d, ref, atol=1e-9)


def test_transfer_vertex_values_linear_and_shapes(torus):
    v, f = torus
    rng = np.random.default_rng(3)
    tri = rng.integers(0, len(f), size=100)
    bary = rng.dirichlet(np.ones(3), size=100)
    pts = transfer_vertex_values(f, tri, bary, v)
    # an affine per-vertex field is reproduced exactly by barycentric interpolation
    a, b = rng.normal(size=(3, 2)), rng.normal(size=2)
    uv = transfer_vertex_values(f, tri, bary, v @ a + b)
    assert uv.shape == (100, 2)
    assert np.allclose(uv, pts @ a + b)
    scal = transfer_vertex_values(f, tri, bary, v[:, 0])
    assert scal.shape == (100,) and np.allclose(scal, pts[:, 0])
