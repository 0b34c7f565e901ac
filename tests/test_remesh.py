"""Tests for surfmnet.geometry.remesh: independent remeshing (isotropic, graded, anisotropic, marching, shuffled)
and decimation."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from surfmnet.geometry.mesh import half_edges, surface_area
from surfmnet.geometry.remesh import (
    MARCHING_CELL,
    MARCHING_OFFSET,
    close_small_holes,
    is_closed_manifold,
    remesh,
    shuffle_vertices,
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


def _capsule_distance(v, half_height=1.0, radius=0.5):
    """Signed distance to the capsule of ``capsule()`` (axis z, centred), analytic."""
    z = np.clip(v[:, 2], -half_height, half_height)
    return np.linalg.norm(v - np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1), axis=1) - radius


def _quality(v, f):
    e = np.linalg.norm(v[np.roll(f, -1, axis=1)] - v[f], axis=-1)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    return 4.0 * np.sqrt(3.0) * area / (e**2).sum(axis=1)  # 1 for an equilateral triangle


def test_marching_remesh_is_a_closed_manifold_on_the_surface_with_slivers(capsule):
    v0, f0 = capsule
    assert np.abs(_capsule_distance(v0)).max() < 2e-3  # the fixture is the analytic capsule
    v, f = remesh(v0, f0, target_vertices=3000, style="marching")
    assert is_closed_manifold(v, f) and abs(len(v) - 3000) <= 0.1 * 3000, len(v)
    cell = MARCHING_CELL * target_edge_length(surface_area(v0, f0), len(v))
    d = _capsule_distance(v)
    # on the level set MARCHING_OFFSET cells outside, up to the linear interpolation's error
    assert abs(np.median(d) - MARCHING_OFFSET * cell) < 0.15 * cell, (np.median(d), cell)
    assert np.abs(d).max() < cell
    iso = remesh(v0, f0, target_vertices=3000, style="isotropic")
    # slivers: isotropic remeshing leaves none below quality 0.1 (its worst triangle measured 0.64 here)
    assert (_quality(v, f) < 0.1).mean() > 0.002 and (_quality(*iso) < 0.1).mean() == 0.0


def test_shuffled_remesh_is_the_isotropic_mesh_in_a_seeded_order(fine_sphere):
    vi, fi = remesh(*fine_sphere, target_vertices=500)
    vs, fs = remesh(*fine_sphere, target_vertices=500, style="shuffled", seed=1)
    assert not np.array_equal(vs, vi)
    # the same points, and the same triangles once each vertex is looked up by its position
    order_i, order_s = np.lexsort(vi.T), np.lexsort(vs.T)
    assert np.array_equal(vi[order_i], vs[order_s])
    to_iso = np.empty(len(vs), dtype=np.int64)
    to_iso[order_s] = order_i
    assert {tuple(sorted(t)) for t in to_iso[fs].tolist()} == {tuple(sorted(t)) for t in fi.tolist()}
    assert np.array_equal(remesh(*fine_sphere, target_vertices=500, style="shuffled", seed=1)[0], vs)
    assert not np.array_equal(remesh(*fine_sphere, target_vertices=500, style="shuffled", seed=2)[0], vs)


@pytest.mark.parametrize("genus", [0, 1])
def test_decimated_keeps_a_subset_of_the_vertices_at_the_exact_count_and_the_topology(fine_sphere, genus):
    if genus:
        torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=80, minor_sections=40)
        v0, f0 = np.asarray(torus.vertices, dtype=np.float64), np.asarray(torus.faces, dtype=np.int64)
    else:
        v0, f0 = fine_sphere
    v, f = remesh(v0, f0, target_vertices=800, style="decimated")
    assert len(v) == 800 and is_closed_manifold(v, f)
    assert trimesh.Trimesh(v, f, process=False).euler_number == 2 - 2 * genus
    # each kept vertex is one of the input's, exactly
    _, index = np.unique(np.vstack([v0, v]), axis=0, return_inverse=True)
    assert set(index[len(v0):].tolist()) <= set(index[: len(v0)].tolist())
    assert abs(surface_area(v, f) / surface_area(v0, f0) - 1.0) < 0.02


def test_shuffle_vertices_keeps_the_triangles():
    v = np.arange(12, dtype=np.float64).reshape(4, 3)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    vs, fs = shuffle_vertices(v, f, seed=0)
    assert np.array_equal(vs[fs], v[f])  # every triangle has the same corner positions


def _boundary_edge_count(f):
    return int((np.unique(np.sort(half_edges(f), axis=1), axis=0, return_counts=True)[1] == 1).sum())


def _punched(v, f, centre, radius):
    """The mesh without the faces whose centroid lies within ``radius`` of ``centre``."""
    keep = np.linalg.norm(v[f].mean(axis=1) - centre, axis=1) > radius
    return v, f[keep]


def test_close_small_holes_closes_small_holes_and_leaves_large_ones(capsule):
    v0, f0 = capsule
    v, f = _punched(v0, f0, v0[np.argmax(v0[:, 0])], 0.08)  # a small hole on the side
    small = _boundary_edge_count(f)
    assert 3 <= small <= 40 and not is_closed_manifold(v, f)
    vc, fc = close_small_holes(v, f, max_hole=small + 1)
    assert is_closed_manifold(vc, fc) and _boundary_edge_count(fc) == 0
    assert abs(surface_area(vc, fc) / surface_area(v0, f0) - 1.0) < 0.01  # the hole's patch is nearly flat
    # a hole of max_hole boundary edges or more is left open
    vo, fo = close_small_holes(v, f, max_hole=small)
    assert _boundary_edge_count(fo) == small and not is_closed_manifold(vo, fo)


def test_the_default_style_is_the_schema_default():
    """A dataset's ``remesh`` entry without a style and a direct ``remesh()`` call remesh alike."""
    import inspect

    from helpers import schema_defaults

    from surfmnet.geometry.remesh import REMESH_STYLES

    config = schema_defaults({"datasets": {"d": {"remesh": {"target_vertices": 500}}}})
    assert config["datasets"]["d"]["remesh"]["style"] == inspect.signature(remesh).parameters["style"].default
    assert set(REMESH_STYLES) == set(_schema_style_enum())


def _schema_style_enum() -> list[str]:
    from pathlib import Path

    import yaml

    schema = yaml.safe_load((Path(__file__).resolve().parents[1] / "workflow/schemas/config.schema.yaml").read_text())
    entry = schema["properties"]["datasets"]["additionalProperties"]
    return entry["properties"]["remesh"]["properties"]["style"]["enum"]
