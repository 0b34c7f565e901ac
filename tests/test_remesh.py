"""Tests for surfmnet.geometry.remesh: independent remeshing (isotropic, graded, anisotropic)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from surfmnet.geometry.mesh import surface_area
from surfmnet.geometry.remesh import (
    is_closed_manifold,
    remesh,
    target_edge_length,
)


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


def test_remesh_sphere(fine_sphere, fine_sphere_remeshed):
    _check_remesh_output(*fine_sphere, *fine_sphere_remeshed, target=1500)


@pytest.mark.parametrize("target", [300, 4000])
def test_remesh_sphere_other_targets(fine_sphere, target):
    # coarser and finer than the input spacing
    small = trimesh.creation.icosphere(subdivisions=4)
    v0, f0 = np.asarray(small.vertices), np.asarray(small.faces)
    _check_remesh_output(v0, f0, *remesh(v0, f0, target), target=target)


def test_remesh_deterministic(fine_sphere, fine_sphere_remeshed):
    v, f = remesh(*fine_sphere, target_vertices=1500, seed=123)
    assert np.array_equal(v, fine_sphere_remeshed[0]) and np.array_equal(f, fine_sphere_remeshed[1])


def test_remesh_changes_connectivity(fine_sphere, fine_sphere_remeshed):
    v, _ = fine_sphere_remeshed
    assert len(v) != len(fine_sphere[0])
    # vertices are reprojected onto the input surface (unit sphere)
    assert np.abs(np.linalg.norm(v, axis=1) - 1.0).max() < 2e-3


def test_remesh_rejects_bad_input(fine_sphere):
    with pytest.raises(ValueError):
        remesh(fine_sphere[0][:, :2], fine_sphere[1], 100)
    with pytest.raises(ValueError):
        remesh(*fine_sphere, target_vertices=0)


@pytest.mark.shared
def test_remesh_faust(faust_remeshed_here):
    v0, f0, (v, f) = faust_remeshed_here
    _check_remesh_output(v0, f0, v, f, target=5000)


def test_is_closed_manifold_detects_defects(fine_sphere):
    v, f = fine_sphere
    assert is_closed_manifold(v, f)
    assert not is_closed_manifold(v, f[1:])  # hole
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_closed_manifold(v, flipped)  # inconsistent orientation
    two = np.concatenate([f, f + len(v)])
    assert not is_closed_manifold(np.concatenate([v, v + 3.0]), two)  # two components
    assert not is_closed_manifold(np.concatenate([v, [[9.0, 9.0, 9.0]]]), f)  # unreferenced vertex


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


def test_unknown_remesh_style_is_rejected(fine_sphere):
    with pytest.raises(ValueError, match="style"):
        remesh(*fine_sphere, target_vertices=500, style="wobbly")
