"""Tests of surfmnet.methods.fmap_basic: the no-learning baseline recovers a permutation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import accuracy

from surfmnet.fmap.convert import p2p_from_fmap
from surfmnet.methods.fmap_basic import fmap_basic

torch.set_num_threads(1)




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

