"""Tests of surfmnet.fmap.convert: nearest neighbours, p2p <-> functional maps."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
import torch
from scipy.spatial import cKDTree

from surfmnet.fmap.convert import fmap_from_p2p, knn_query, p2p_from_features, p2p_from_fmap

torch.set_num_threads(1)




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



@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_knn_query_returns_first_of_exact_ties(dtype):
    rng = np.random.default_rng(3)
    data = rng.standard_normal((40, 12))
    data[[5, 17, 30]] = data[9]  # rows 5, 9, 17, 30 are the same point
    for batch in (None, 1):
        np.testing.assert_array_equal(knn_query(data, data[[9, 9]], batch=batch, dtype=dtype), [5, 5])


def test_float32_nearest_neighbours_agree_with_exact_ones_but_on_near_ties():
    rng = np.random.default_rng(2)
    data, query = rng.standard_normal((2000, 30)), rng.standard_normal((500, 30))
    exact = knn_query(data, query)
    fast = knn_query(data, query, dtype=np.float32)
    d2 = ((query[:, None, :] - data[None]) ** 2).sum(-1)
    best = np.sort(d2, axis=1)[:, :2]
    clear = best[:, 1] - best[:, 0] > 1e-4 * best[:, 0]  # not a near-tie
    assert clear.mean() > 0.95
    np.testing.assert_array_equal(fast[clear], exact[clear])


def test_p2p_from_features_matches_by_angle_not_length():
    """Shape 2's descriptors are shape 1's, permuted and each scaled by its own positive factor: the cosine
    read-out recovers the permutation; plain Euclidean nearest neighbours, on the same descriptors, do not."""
    rng = np.random.default_rng(4)
    feats_1 = rng.standard_normal((300, 12))
    perm = rng.permutation(300)
    feats_2 = feats_1[perm] * rng.uniform(0.1, 10.0, size=(300, 1))
    np.testing.assert_array_equal(p2p_from_features(feats_1, feats_2), perm)
    np.testing.assert_array_equal(p2p_from_features(feats_1, feats_2, dtype=np.float32), perm)
    assert np.mean(knn_query(feats_1, feats_2) == perm) < 0.9  # the scaling does fool a length-aware match
    with pytest.raises(ValueError, match="share D"):
        p2p_from_features(feats_1, feats_2[:, :-1])
