"""Tests for surfmnet.workflow.synthetic: the self-contained dataset with exact ground truth."""

from __future__ import annotations

import numpy as np
import potpourri3d as pp3d
import pytest
import robust_laplacian
import scipy.sparse.linalg as sla
import trimesh
from helpers import max_edge_length
from scipy.spatial import cKDTree

from surfmnet.geometry.mesh import surface_area
from surfmnet.geometry.remesh import is_closed_manifold
from surfmnet.workflow import creature
from surfmnet.workflow import synthetic as syn

N_VERTS = 1000


@pytest.fixture(scope="module")
def shape0():
    return syn.make_shape(0, n_vertices=N_VERTS, seed=0)


# ---------------------------------------------------------------------------
# template
# ---------------------------------------------------------------------------


def test_template_topology(creature_template):
    v, f = creature_template
    assert v.dtype == np.float64 and f.dtype == np.int64
    assert 2500 <= len(v) <= 3500
    m = trimesh.Trimesh(v, f, process=False)
    assert is_closed_manifold(v, f)
    assert m.body_count == 1 and m.is_watertight
    assert m.euler_number == 2  # genus 0
    assert m.volume > 0


def test_template_cached_copies(creature_template):
    v, f = syn.make_template()
    v[0] += 1.0  # callers get copies: mutating must not corrupt the cache
    assert np.array_equal(syn.make_template()[0], creature_template[0])


def test_template_laplacian_spectrum_simple(creature_template):
    # intrinsic symmetries show up as repeated eigenvalues of the Laplace-Beltrami operator
    v, f = creature_template
    lap, mass = robust_laplacian.mesh_laplacian(v, f)
    ev = np.sort(sla.eigsh(lap, k=16, M=mass, sigma=-1e-8, which="LM")[0])
    assert abs(ev[0]) < 1e-8 and ev[1] > 1e-3  # one component
    gaps = np.diff(ev[1:]) / ev[2:]
    assert gaps.min() > 0.01, gaps


def test_template_has_no_mirror_symmetry(creature_template):
    # every reflection through the centroid maps a good part of the surface far from itself;
    # a symmetric body (ellipsoid) scores ~0.01 on this measure
    v, f = creature_template
    c = v.mean(axis=0)
    x = v - c
    tree = cKDTree(v)
    n = 200
    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    dirs = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
    scores = [np.quantile(tree.query(x - 2 * (x @ d)[:, None] * d + c)[0], 0.9) for d in dirs]
    assert min(scores) / np.sqrt(surface_area(v, f)) > 0.04


def test_template_samples(creature_template, creature_samples):
    assert creature_samples.dtype == np.int64 and creature_samples.shape == (syn.N_SAMPLES,)
    assert len(np.unique(creature_samples)) == len(creature_samples)
    assert creature_samples.min() >= 0 and creature_samples.max() < len(creature_template[0])
    assert np.array_equal(creature_samples, syn.template_samples())


# ---------------------------------------------------------------------------
# pose draws
# ---------------------------------------------------------------------------


def test_sample_angles(creature_template):
    a = syn.sample_angles(3, seed=1)
    assert a.shape == (len(creature.LIMBS), 2) and a.dtype == np.float64
    assert np.array_equal(a, syn.sample_angles(3, seed=1))
    assert not np.allclose(a, syn.sample_angles(4, seed=1))
    assert not np.allclose(a, syn.sample_angles(3, seed=2))
    amp = np.array([limb.max_angle for limb in creature.LIMBS])[:, None]
    assert np.all(np.abs(a) <= amp)


def test_random_rigid_motion():
    r, t = syn.random_rigid_motion(2)
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    r2, t2 = syn.random_rigid_motion(2)
    assert np.array_equal(r, r2) and np.array_equal(t, t2)
    assert not np.allclose(r, syn.random_rigid_motion(3)[0])


# ---------------------------------------------------------------------------
# shapes and files
# ---------------------------------------------------------------------------


def test_make_shape_outputs(shape0):
    v, f, c = shape0
    assert v.dtype == np.float64 and f.dtype == np.int64 and c.dtype == np.int64
    assert abs(len(v) - N_VERTS) <= 0.1 * N_VERTS
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.body_count == 1 and is_closed_manifold(v, f)
    assert c.shape == (syn.N_SAMPLES,)
    assert c.min() >= 0 and c.max() < len(v)


def test_make_shape_deterministic(shape0):
    v, f, c = syn.make_shape(0, n_vertices=N_VERTS, seed=0)
    assert np.array_equal(v, shape0[0]) and np.array_equal(f, shape0[1]) and np.array_equal(c, shape0[2])


def test_make_shape_differs_by_index_and_seed(shape0):
    for other in (syn.make_shape(1, n_vertices=N_VERTS, seed=0), syn.make_shape(0, n_vertices=N_VERTS, seed=1)):
        assert len(other[0]) != len(shape0[0]) or not np.allclose(other[0], shape0[0])
        # intrinsic comparison (rigid motion removed): the pose itself differs
        a, b = shape0[0][shape0[2]], other[0][other[2]]
        da = np.linalg.norm(a[:100, None] - a[None, :100], axis=2)
        db = np.linalg.norm(b[:100, None] - b[None, :100], axis=2)
        assert np.abs(da - db).max() > 0.1


def test_make_shape_ground_truth(creature_template, creature_samples, shape0):
    # the carried index lands within one edge length of where the template sample went
    v, f, c = shape0
    tv, _ = creature_template
    posed = creature.pose(tv, syn.sample_angles(0, 0))
    r, t = syn.random_rigid_motion(0, 0)
    posed = posed @ r.T + t
    dist = np.linalg.norm(v[c] - posed[creature_samples], axis=1)
    max_edge = max_edge_length(v, f)
    assert dist.max() <= max_edge
    assert dist.mean() < 0.5 * max_edge


def test_ground_truth_consistent_across_shapes(shape0):
    # same line in two shapes = same template point: geodesic distances between
    # corresponding points agree (near-isometry), unlike for a shuffled assignment
    v1, f1, c1 = syn.make_shape(2, n_vertices=N_VERTS, seed=0)
    v0, f0, c0 = shape0
    src = np.arange(0, 40, 4)
    g0 = pp3d.MeshHeatMethodDistanceSolver(v0, f0)
    g1 = pp3d.MeshHeatMethodDistanceSolver(v1, f1)
    d0 = np.stack([g0.compute_distance(c0[i])[c0] for i in src])
    d1 = np.stack([g1.compute_distance(c1[i])[c1] for i in src])
    shuffled = np.stack([g1.compute_distance(c1[i])[np.roll(c1, 37)] for i in src])
    scale = np.sqrt(surface_area(v0, f0))
    err = np.mean(np.abs(d0 - d1)) / scale
    assert err < 0.03  # measured 0.014
    assert np.mean(np.abs(d0 - shuffled)) / scale > 5 * err  # measured 0.22


def test_write_shape_roundtrip(tmp_path, shape0):
    v, f, c = shape0
    syn.write_shape(tmp_path, "shape_xyz", v, f, c)
    off, vts = tmp_path / "off" / "shape_xyz.off", tmp_path / "corres" / "shape_xyz.vts"
    m = trimesh.load(off, process=False)
    assert np.allclose(m.vertices, v, atol=0, rtol=0) and np.array_equal(m.faces, f)
    lines = vts.read_text().splitlines()
    assert len(lines) == len(c)
    idx = np.array([int(x) for x in lines])
    assert idx.min() >= 1 and idx.max() <= len(v)  # 1-based
    assert np.array_equal(idx - 1, c)
    assert (off.stat().st_mode & 0o777) == 0o644
    # overwrite in place leaves no temporary files behind
    syn.write_shape(tmp_path, "shape_xyz", v, f, c)
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["shape_xyz.off", "shape_xyz.vts"]


def test_write_shape_rejects_bad_corres(tmp_path, shape0):
    v, f, _ = shape0
    with pytest.raises(ValueError):
        syn.write_shape(tmp_path, "bad", v, f, np.array([len(v)]))
    assert not (tmp_path / "corres" / "bad.vts").exists()


def test_written_shapes_read_back(tmp_path):
    names = ["shape_000", "shape_001"]
    for i, name in enumerate(names):
        syn.write_shape(tmp_path, name, *syn.make_shape(i, n_vertices=400, seed=3))
    for name in names:
        m = trimesh.load(tmp_path / "off" / f"{name}.off", process=False)
        assert m.is_watertight and abs(len(m.vertices) - 400) <= 40
        idx = np.loadtxt(tmp_path / "corres" / f"{name}.vts", dtype=np.int64)
        assert idx.shape == (syn.N_SAMPLES,) and idx.min() >= 1 and idx.max() <= len(m.vertices)
    v, f, c = syn.make_shape(1, n_vertices=400, seed=3)
    assert np.array_equal(np.loadtxt(tmp_path / "corres" / "shape_001.vts", dtype=np.int64) - 1, c)
