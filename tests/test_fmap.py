"""Tests of surfmnet.fmap: conversions, ICP and ZoomOut (against pyFM), Fmap Basic."""

from __future__ import annotations

import numpy as np
import pytest
import robust_laplacian
import scipy.sparse
import scipy.sparse.linalg as sla
import torch
import trimesh
from pyFM.refine import icp_refine as pyfm_icp
from pyFM.refine import zoomout_refine as pyfm_zoomout
from scipy.spatial import cKDTree

from surfmnet.fmap import fmap_basic, fmap_from_p2p, icp_refine, knn_query, p2p_from_fmap, zoomout

torch.set_num_threads(1)


def deformed_sphere(k: int, subdiv: int = 3):
    """Asymmetrically deformed icosphere and its first k Laplacian eigenpairs (M-orthonormal)."""
    m = trimesh.creation.icosphere(subdivisions=subdiv)
    v = np.asarray(m.vertices, dtype=np.float64)
    x, y, z = v.T
    v = v * np.array([1.0, 0.75, 0.55]) + 0.25 * np.exp(-4 * ((x - 0.6) ** 2 + (y - 0.3) ** 2))[:, None] * v
    v[:, 2] += 0.1 * x * y
    L, M = robust_laplacian.mesh_laplacian(v, np.asarray(m.faces))
    # fixed ARPACK start vector and a sign convention make the basis reproducible run to run
    evals, evecs = sla.eigsh(L, k, M, sigma=-1e-8, v0=np.ones(len(v)))
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    evecs = evecs * np.sign(evecs[np.abs(evecs).argmax(0), np.arange(k)])
    return v, evals, evecs, M.diagonal()


@pytest.fixture(scope="module")
def pair():
    """Shape 2 = vertex permutation of shape 1, eigenvectors with random sign flips.

    Ground truth p2p_21 = perm, C_12 = diag(signs).
    """
    rng = np.random.default_rng(0)
    v, evals, evecs, mass = deformed_sphere(k=40)
    V, K = evecs.shape
    perm = rng.permutation(V)
    signs = rng.choice([-1.0, 1.0], size=K)
    return dict(v=v, evals=evals, evecs_1=evecs, mass_1=mass, evecs_2=evecs[perm] * signs,
                mass_2=mass[perm], perm=perm, signs=signs, rng=rng)


def accuracy(p2p, perm) -> float:
    return float(np.mean(p2p == perm))


def noisy_map(pair, k: int, sigma: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.diag(pair["signs"][:k]) + sigma * rng.standard_normal((k, k))


# -----------------------------------------------------------------------------


@pytest.mark.parametrize("d", [3, 25])
def test_knn_query_matches_kdtree(d):
    rng = np.random.default_rng(1)
    data, query = rng.standard_normal((500, d)), rng.standard_normal((300, d))
    ref = cKDTree(data).query(query)[1]
    for batch in (None, 7):
        idx = knn_query(data, query, batch=batch)
        assert idx.dtype == np.int64 and idx.shape == (300,)
        np.testing.assert_array_equal(idx, ref)
    with pytest.raises(ValueError):
        knn_query(data, query[:, :-1])


def test_p2p_from_fmap_recovers_permutation(pair):
    C = np.diag(pair["signs"])
    p2p = p2p_from_fmap(C, pair["evecs_1"], pair["evecs_2"])
    np.testing.assert_array_equal(p2p, pair["perm"])
    # also on a truncated basis (first 20 columns of 40-column evecs)
    np.testing.assert_array_equal(p2p_from_fmap(C[:20, :20], pair["evecs_1"], pair["evecs_2"]), pair["perm"])
    with pytest.raises(ValueError):
        p2p_from_fmap(np.eye(50), pair["evecs_1"], pair["evecs_2"])


@pytest.mark.parametrize("mass", ["vector", "sparse", None])
def test_fmap_from_p2p_of_permutation_is_sign_diagonal(pair, mass):
    m2 = {"vector": pair["mass_2"], "sparse": scipy.sparse.diags(pair["mass_2"]), None: None}[mass]
    C = fmap_from_p2p(pair["perm"], pair["evecs_1"], pair["evecs_2"], m2)
    np.testing.assert_allclose(C, np.diag(pair["signs"]), atol=1e-8)
    with pytest.raises(ValueError):
        fmap_from_p2p(pair["perm"][:-1], pair["evecs_1"], pair["evecs_2"])


def test_icp_matches_pyfm_and_improves_noisy_map(pair):
    k = 20
    C0 = noisy_map(pair, k, sigma=0.3, seed=2)
    ev1, ev2, m2 = pair["evecs_1"], pair["evecs_2"], pair["mass_2"]
    # compare also after 1-2 iterations, where the map is still far from the ground truth
    for n in (1, 2, 10):
        ours = icp_refine(C0, ev1, ev2, n_iters=n)
        np.testing.assert_allclose(ours, pyfm_icp(C0, ev1, ev2, nit=n), atol=1e-10)
        assert np.allclose(ours.T @ ours, np.eye(k), atol=1e-10)  # Procrustes output is orthogonal
    # with the mass matrix too (pyFM A2 as a vector)
    np.testing.assert_allclose(icp_refine(C0, ev1, ev2, 2, m2), pyfm_icp(C0, ev1, ev2, A2=m2, nit=2), atol=1e-10)
    acc0 = accuracy(p2p_from_fmap(C0, ev1, ev2), pair["perm"])
    acc1 = accuracy(p2p_from_fmap(ours, ev1, ev2), pair["perm"])
    assert acc0 < 0.2 and acc1 > 0.9, (acc0, acc1)


def test_zoomout_matches_pyfm_and_improves_noisy_map(pair):
    k0 = 8
    C0 = noisy_map(pair, k0, sigma=0.2, seed=3)
    ev1, ev2, m2 = pair["evecs_1"], pair["evecs_2"], pair["mass_2"]
    for k_final, step, mass in [(12, 1, m2), (20, 4, None), (40, 2, m2)]:
        ours = zoomout(C0, ev1, ev2, mass, k_final=k_final, step=step)
        ref = pyfm_zoomout(C0, ev1, ev2, nit=(k_final - k0) // step, step=step, A2=mass)
        assert ours.shape == (k_final, k_final)
        np.testing.assert_allclose(ours, ref, atol=1e-10)
    acc0 = accuracy(p2p_from_fmap(C0, ev1, ev2), pair["perm"])
    acc1 = accuracy(p2p_from_fmap(ours, ev1, ev2), pair["perm"])
    assert acc0 < 0.2 and acc1 > 0.9, (acc0, acc1)
    with pytest.raises(ValueError):
        zoomout(C0, ev1, ev2, k_final=41)


@pytest.mark.parametrize("weights", [(1.0, 1.0, 1.0, 1e-3, 1.0), (1.0, 1e3, 1e3, 1.0, 1e5)])
def test_fmap_basic_recovers_permutation(pair, weights):
    rng = np.random.default_rng(4)
    k = 20
    ev1, ev2 = pair["evecs_1"][:, :k], pair["evecs_2"][:, :k]
    ev = pair["evals"][:k]
    # "good" but noisy descriptors: smooth functions + white noise, permuted consistently
    v = pair["v"]
    base = np.concatenate([v, v**2, np.sin(3 * v), np.cos(2 * v), v[:, [0]] * v[:, [1]]], axis=1)  # (V, 13)
    d1 = base + 0.02 * rng.standard_normal(base.shape)
    d2 = base[pair["perm"]] + 0.02 * rng.standard_normal(base.shape)
    m1, m2 = pair["mass_1"], pair["mass_2"]
    # least squares alone is under-determined (D=13 < K=20), so the structural terms must do the work
    C12, C21 = fmap_basic(d1, d2, ev1, m1, ev, ev2, m2, ev, weights=weights, n_iters=300)
    assert C12.shape == C21.shape == (k, k)
    S = np.diag(pair["signs"][:k])
    assert np.abs(C12 - S).max() < 0.15 and np.abs(C21 - S).max() < 0.15
    acc = accuracy(p2p_from_fmap(C12, ev1, ev2), pair["perm"])
    assert acc > 0.9, acc
    with pytest.raises(ValueError):
        fmap_basic(d1, d2[:, :5], ev1, m1, ev, ev2, m2, ev)
