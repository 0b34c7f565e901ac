"""Tests of surfmnet.fmap.refine: ICP and ZoomOut against pyFM."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import accuracy, noisy_map
from pyFM.refine import icp_refine as pyfm_icp
from pyFM.refine import zoomout_refine as pyfm_zoomout

from surfmnet.fmap.convert import p2p_from_fmap
from surfmnet.fmap.refine import icp_refine, zoomout

torch.set_num_threads(1)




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


def test_icp_on_sampled_vertices_agrees_with_full_icp(pair):
    k = 20
    C0 = noisy_map(pair, k, sigma=0.3, seed=2)
    ev1, ev2 = pair["evecs_1"], pair["evecs_2"]
    full = icp_refine(C0, ev1, ev2, n_iters=10)
    n = ev2.shape[0] // 3
    sampled = icp_refine(C0, ev1, ev2, n_iters=10, n_samples=n, seed=1)
    assert np.allclose(sampled.T @ sampled, np.eye(k), atol=1e-10)
    # fitted on a third of the vertices, the refined map still recovers the ground truth
    assert accuracy(p2p_from_fmap(sampled, ev1, ev2), pair["perm"]) > 0.9
    assert np.abs(sampled - full).max() < 0.1
    # as many samples as vertices (or more) is the full algorithm
    np.testing.assert_allclose(icp_refine(C0, ev1, ev2, n_iters=3, n_samples=ev2.shape[0]),
                               icp_refine(C0, ev1, ev2, n_iters=3), atol=1e-12)
    with pytest.raises(ValueError, match="underdetermined"):
        icp_refine(C0, ev1, ev2, 10, n_samples=k - 1)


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

