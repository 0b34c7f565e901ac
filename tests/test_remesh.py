"""Tests for surfmnet.geometry.remesh: independent remeshing and ground-truth transfer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from surfmnet.geometry.mesh import surface_area
from surfmnet.geometry.remesh import (
    carry_correspondence,
    closest_surface_points,
    is_closed_manifold,
    remesh,
    target_edge_length,
    transfer_vertex_values,
)

FAUST_OFF = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "FAUST" / "off" / "tr_reg_000.off"
if not FAUST_OFF.exists():  # the checkout may live elsewhere than next to shared/
    FAUST_OFF = Path("/work/shared/data/FAUST/off/tr_reg_000.off")


def _max_edge(v: np.ndarray, f: np.ndarray) -> float:
    return float(np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2).max())


@pytest.fixture(scope="module")
def sphere() -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=5)  # 10242 vertices
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def sphere_remeshed(sphere):
    return remesh(*sphere, target_vertices=1500)


@pytest.fixture(scope="module")
def faust():
    if not FAUST_OFF.exists():
        pytest.skip("shared FAUST data absent")
    m = trimesh.load(FAUST_OFF, process=False)
    v, f = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    return v, f, remesh(v, f, target_vertices=5000)


def _check_remesh_output(v0, f0, v, f, target):
    assert v.dtype == np.float64 and f.dtype == np.int64
    assert v.ndim == 2 and v.shape[1] == 3 and f.shape[1] == 3
    assert abs(len(v) - target) <= 0.1 * target, len(v)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert m.body_count == 1
    assert is_closed_manifold(v, f)
    assert np.array_equal(np.unique(f), np.arange(len(v)))  # no unreferenced vertices
    assert abs(surface_area(v, f) / surface_area(v0, f0) - 1.0) < 0.02


def test_target_edge_length_equilateral():
    # an ideal closed triangulation with F = 2V equilateral triangles
    area = 2 * 1000 * np.sqrt(3) / 4 * 0.1**2
    assert target_edge_length(area, 1000) == pytest.approx(0.1)


def test_remesh_sphere(sphere, sphere_remeshed):
    _check_remesh_output(*sphere, *sphere_remeshed, target=1500)


@pytest.mark.parametrize("target", [300, 4000])
def test_remesh_sphere_other_targets(sphere, target):
    # coarser and finer than the input spacing
    small = trimesh.creation.icosphere(subdivisions=4)
    v0, f0 = np.asarray(small.vertices), np.asarray(small.faces)
    _check_remesh_output(v0, f0, *remesh(v0, f0, target), target=target)


def test_remesh_deterministic(sphere, sphere_remeshed):
    v, f = remesh(*sphere, target_vertices=1500, seed=123)
    assert np.array_equal(v, sphere_remeshed[0]) and np.array_equal(f, sphere_remeshed[1])


def test_remesh_changes_connectivity(sphere, sphere_remeshed):
    v, _ = sphere_remeshed
    assert len(v) != len(sphere[0])
    # vertices are reprojected onto the input surface (unit sphere)
    assert np.abs(np.linalg.norm(v, axis=1) - 1.0).max() < 2e-3


def test_remesh_rejects_bad_input(sphere):
    with pytest.raises(ValueError):
        remesh(sphere[0][:, :2], sphere[1], 100)
    with pytest.raises(ValueError):
        remesh(*sphere, target_vertices=0)


@pytest.mark.shared
def test_remesh_faust(faust):
    v0, f0, (v, f) = faust
    _check_remesh_output(v0, f0, v, f, target=5000)


def test_is_closed_manifold_detects_defects(sphere):
    v, f = sphere
    assert is_closed_manifold(v, f)
    assert not is_closed_manifold(v, f[1:])  # hole
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_closed_manifold(v, flipped)  # inconsistent orientation
    two = np.concatenate([f, f + len(v)])
    assert not is_closed_manifold(np.concatenate([v, v + 3.0]), two)  # two components
    assert not is_closed_manifold(np.concatenate([v, [[9.0, 9.0, 9.0]]]), f)  # unreferenced vertex


# ---------------------------------------------------------------------------
# carry_correspondence
# ---------------------------------------------------------------------------


def _check_carried(v0, f0, v, f):
    corres = np.arange(0, len(v0), 3)
    new = carry_correspondence(v0, f0, corres, v, f)
    assert new.dtype == np.int64 and new.shape == corres.shape
    assert new.min() >= 0 and new.max() < len(v)
    dist = np.linalg.norm(v[new] - v0[corres], axis=1)
    assert dist.max() <= _max_edge(v, f)
    return new


def test_carry_correspondence_sphere(sphere, sphere_remeshed):
    v0, f0 = sphere
    v, f = sphere_remeshed
    new = _check_carried(v0, f0, v, f)
    # on a sphere there are no nearby sheets, so the local search equals the global nearest vertex
    from scipy.spatial import cKDTree

    assert np.array_equal(new, cKDTree(v).query(v0[np.arange(0, len(v0), 3)])[1])


@pytest.mark.shared
def test_carry_correspondence_faust(faust):
    _check_carried(*faust[:2], *faust[2])


def test_carry_correspondence_identity(sphere):
    v, f = sphere
    corres = np.random.default_rng(0).integers(0, len(v), size=500)
    assert np.array_equal(carry_correspondence(v, f, corres, v, f), corres)


def test_carry_correspondence_permutation(sphere):
    # a pure relabelling of the vertices must be undone exactly
    v, f = sphere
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


def test_carry_correspondence_range_check(sphere):
    v, f = sphere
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


def _principal(v):
    c = v - v.mean(axis=0)
    return np.linalg.eigh(c.T @ c)[1][:, -1]


@pytest.fixture(scope="module")
def capsule():
    """An elongated closed surface (principal axis z)."""
    s = trimesh.creation.capsule(height=2.0, radius=0.5, count=[48, 48])
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def test_graded_remesh_is_denser_on_one_half(capsule):
    v0, f0 = capsule
    v, f = remesh(v0, f0, target_vertices=3000, style="graded")
    _check_remesh_output(v0, f0, v, f, 3000)
    height = v @ _principal(v0)
    counts = sorted([(height > np.median(v0 @ _principal(v0))).sum(), (height <= np.median(v0 @ _principal(v0))).sum()])
    assert counts[1] > 2.5 * counts[0], counts  # the two halves have equal areas


def test_anisotropic_remesh_elongates_triangles_along_the_principal_axis(capsule):
    v0, f0 = capsule
    axis = _principal(v0)
    ratios = {}
    for style in ("isotropic", "anisotropic"):
        v, f = remesh(v0, f0, target_vertices=3000, style=style)
        assert is_closed_manifold(v, f) and abs(surface_area(v, f) / surface_area(v0, f0) - 1.0) < 0.02
        edges = v[f] - v[np.roll(f, 1, axis=1)]
        along = np.abs(edges @ axis)
        across = np.linalg.norm(edges - (edges @ axis)[..., None] * axis, axis=-1)
        ratios[style] = along.mean() / across.mean()
    assert ratios["anisotropic"] > 1.5 * ratios["isotropic"], ratios


def test_unknown_remesh_style_is_rejected(sphere):
    with pytest.raises(ValueError, match="style"):
        remesh(*sphere, target_vertices=500, style="wobbly")
