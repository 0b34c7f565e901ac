"""Laplace–Beltrami eigenbasis against analytic spectra."""

import numpy as np
import pytest
from conftest import grid_rectangle

from surfmnet.geometry.spectral import eigenbasis, laplacian


def test_sphere_eigenvalues_and_multiplicities(sphere):
    verts, faces = sphere
    L, mass = laplacian(verts, faces)
    evals, _ = eigenbasis(L, mass, 25)
    # unit sphere: lambda = l (l + 1) with multiplicity 2l + 1, l = 0..4 -> 25 eigenvalues
    expected = np.concatenate([np.full(2 * deg + 1, deg * (deg + 1.0)) for deg in range(5)])
    assert abs(evals[0]) < 1e-8
    np.testing.assert_allclose(evals[1:], expected[1:], rtol=0.01)
    # multiplicities: the spectral gaps fall exactly between the analytic groups
    gaps = np.diff(evals)
    big = np.flatnonzero(gaps > 0.5) + 1
    np.testing.assert_array_equal(big, np.cumsum([2 * deg + 1 for deg in range(4)]))


def test_rectangle_neumann_eigenvalues():
    a, b = 1.0, 0.7
    verts, faces = grid_rectangle(a, b, 60, 42)
    L, mass = laplacian(verts, faces)
    evals, _ = eigenbasis(L, mass, 15)
    m, n = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    expected = np.sort((np.pi**2 * ((m / a) ** 2 + (n / b) ** 2)).ravel())[:15]
    np.testing.assert_allclose(evals[1:], expected[1:], rtol=0.01)


@pytest.mark.parametrize("kind", ["cotan", "robust"])
def test_eigenvectors_are_mass_orthonormal_and_ascending(sphere, kind):
    verts, faces = sphere
    L, mass = laplacian(verts, faces, kind=kind)
    evals, evecs = eigenbasis(L, mass, 30)
    gram = evecs.T @ (mass[:, None] * evecs)
    np.testing.assert_allclose(gram, np.eye(30), atol=1e-10)
    assert np.all(np.diff(evals) >= -1e-10)
    # each eigenpair satisfies the generalised equation
    residual = L @ evecs - (mass[:, None] * evecs) * evals
    assert np.abs(residual).max() < 1e-6 * max(1.0, evals.max())


def test_cotan_and_robust_agree_on_a_good_mesh(sphere):
    verts, faces = sphere
    e1, _ = eigenbasis(*laplacian(verts, faces, "cotan"), 10)
    e2, _ = eigenbasis(*laplacian(verts, faces, "robust"), 10)
    np.testing.assert_allclose(e1[1:], e2[1:], rtol=0.02)


def test_laplacian_rows_sum_to_zero_and_mass_is_area(sphere):
    from surfmnet.geometry.mesh import surface_area

    verts, faces = sphere
    L, mass = laplacian(verts, faces)
    assert np.abs(np.asarray(L.sum(axis=1))).max() < 1e-10
    assert abs(mass.sum() - surface_area(verts, faces)) < 1e-10
    assert abs(L - L.T).max() < 1e-12


def test_eigenbasis_invariant_to_vertex_order(sphere):
    rng = np.random.default_rng(0)
    verts, faces = sphere
    verts = verts * np.array([1.0, 1.3, 0.8])  # break multiplicities so eigenvectors are unique up to sign
    perm = rng.permutation(len(verts))
    inv = np.argsort(perm)
    e1, v1 = eigenbasis(*laplacian(verts, faces), 8)
    e2, v2 = eigenbasis(*laplacian(verts[perm], inv[faces]), 8)
    np.testing.assert_allclose(e1, e2, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.abs(v1[perm]), np.abs(v2), atol=1e-6)


def test_too_many_eigenpairs_is_a_clear_error(sphere):
    verts, faces = sphere
    L, mass = laplacian(verts, faces)
    with pytest.raises(ValueError, match="vertices"):
        eigenbasis(L, mass, len(verts))


def test_auto_laplacian_is_cotan_on_manifold_meshes_and_robust_elsewhere(sphere, caplog):
    from helpers import with_fin

    from surfmnet.geometry.spectral import resolve_laplacian

    verts, faces = sphere
    assert resolve_laplacian("auto", faces, "ball.off") == "cotan"
    assert resolve_laplacian("cotan", with_fin(verts, faces)[1]) == "cotan"  # as asked
    with caplog.at_level("WARNING"):
        assert resolve_laplacian("auto", with_fin(verts, faces)[1], "finned.off") == "robust"
    assert "finned.off" in caplog.text and "robust" in caplog.text
    with pytest.raises(ValueError, match="unknown Laplacian"):
        resolve_laplacian("belt", faces)


def test_workflow_preprocesses_a_non_manifold_mesh_with_auto_and_refuses_it_with_cotan(tmp_path, caplog):
    from conftest import write_off
    from helpers import with_fin

    from surfmnet.errors import InputError
    from surfmnet.workflow.stages import compute_spectral, prepare_mesh
    from surfmnet.workflow.synthetic import make_shape

    verts, faces, _ = make_shape(0, n_vertices=400, seed=0)
    path = write_off(tmp_path / "finned.off", *with_fin(verts, faces))
    with pytest.raises(InputError, match="finned.off.*non-manifold"):
        prepare_mesh(path, tmp_path / "cotan.mesh.h5", dataset="d", shape="finned", laplacian="cotan")
    with caplog.at_level("WARNING"):
        prepare_mesh(path, tmp_path / "auto.mesh.h5", dataset="d", shape="finned", laplacian="auto")
        compute_spectral(tmp_path / "auto.mesh.h5", tmp_path / "auto.spectral.h5", k=20, laplacian="auto")
    assert "finned.off" in caplog.text and "robust" in caplog.text
    from surfmnet.cache import read_h5

    spectral, attrs = read_h5(tmp_path / "auto.spectral.h5", ["evals"])
    assert attrs["params"] == {"k": 20, "laplacian": "auto", "laplacian_used": "robust"}
    assert abs(spectral["evals"][0]) < 1e-6 and np.all(np.diff(spectral["evals"]) >= -1e-9)
    # a manifold mesh: auto is cotan, the same spectrum
    plain = write_off(tmp_path / "plain.off", verts, faces)
    for kind in ("cotan", "auto"):
        prepare_mesh(plain, tmp_path / f"{kind}.mesh.h5", dataset="d", shape="plain", laplacian=kind)
        compute_spectral(tmp_path / f"{kind}.mesh.h5", tmp_path / f"{kind}.spectral.h5", k=20, laplacian=kind)
    evals = [read_h5(tmp_path / f"{kind}.spectral.h5", ["evals"])[0]["evals"] for kind in ("cotan", "auto")]
    np.testing.assert_array_equal(*evals)

