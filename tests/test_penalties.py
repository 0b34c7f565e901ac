"""Tests of surfmnet.fmap.penalties: E1..E4 against dense formulas, gradients, invariances."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import torch_pair

from surfmnet.fmap.penalties import (
    bijectivity_loss,
    descriptor_commutativity_loss,
    laplacian_commutativity_loss,
    multiplication_operators,
    normalise_channels,
    orthogonality_loss,
)

torch.set_num_threads(1)




def test_penalties_gradcheck():
    g = torch.Generator().manual_seed(4)
    B, V1, V2, K1, K2, D = 2, 9, 8, 3, 4, 5
    r = lambda *s: torch.randn(*s, generator=g, dtype=torch.float64)  # noqa: E731
    C_12 = r(B, K2, K1).requires_grad_(True)
    C_21 = r(B, K1, K2).requires_grad_(True)
    ev1, ev2 = r(B, K1).abs(), r(B, K2).abs()
    P1, P2 = r(B, V1, K1), r(B, V2, K2)
    m1, m2 = r(B, V1).abs() + 0.1, r(B, V2).abs() + 0.1
    F1 = r(B, V1, D).requires_grad_(True)
    F2 = r(B, V2, D).requires_grad_(True)
    ch = torch.tensor([[0, 3], [4, 1]])
    assert torch.autograd.gradcheck(bijectivity_loss, (C_12, C_21))
    assert torch.autograd.gradcheck(orthogonality_loss, (C_12, C_21))
    assert torch.autograd.gradcheck(lambda a, b: laplacian_commutativity_loss(a, b, ev1, ev2), (C_12, C_21))
    assert torch.autograd.gradcheck(
        lambda a, b, f, h: descriptor_commutativity_loss(a, b, P1, m1, f, P2, m2, h, ch, chunk=1), (C_12, C_21, F1, F2)
    )


def test_penalties_match_dense_formulas():
    """Independent check against the paper's formulas with explicit diagonal matrices."""
    rng = np.random.default_rng(5)
    V1, V2, K1, K2, D = 11, 13, 4, 5, 6
    C12, C21 = rng.standard_normal((K2, K1)), rng.standard_normal((K1, K2))
    l1, l2 = np.sort(rng.random(K1)), np.sort(rng.random(K2))
    P1, P2 = rng.standard_normal((V1, K1)), rng.standard_normal((V2, K2))
    m1, m2 = rng.random(V1) + 0.1, rng.random(V2) + 0.1
    F1, F2 = rng.standard_normal((V1, D)), rng.standard_normal((V2, D))
    ch = [1, 4, 5]
    fro = lambda X: float(np.sum(X**2))  # noqa: E731
    e1 = fro(C12 @ C21 - np.eye(K2)) + fro(C21 @ C12 - np.eye(K1))
    e2 = fro(C12.T @ C12 - np.eye(K1)) + fro(C21.T @ C21 - np.eye(K2))
    e3 = fro(C12 @ np.diag(l1) - np.diag(l2) @ C12) + fro(C21 @ np.diag(l2) - np.diag(l1) @ C21)
    e4 = 0.0
    for c in ch:
        Mf = P1.T @ np.diag(m1) @ np.diag(F1[:, c]) @ P1
        Mg = P2.T @ np.diag(m2) @ np.diag(F2[:, c]) @ P2
        e4 += fro(C12 @ Mf - Mg @ C12) + fro(C21 @ Mg - Mf @ C21)
    T = lambda x: torch.as_tensor(x)[None]  # noqa: E731
    c12, c21 = T(C12), T(C21)
    assert np.isclose(float(bijectivity_loss(c12, c21)), e1, rtol=1e-12)
    assert np.isclose(float(orthogonality_loss(c12, c21)), e2, rtol=1e-12)
    assert np.isclose(float(laplacian_commutativity_loss(c12, c21, T(l1), T(l2))), e3, rtol=1e-12)
    for chunk in (1, 2, 16):
        got = descriptor_commutativity_loss(c12, c21, T(P1), T(m1), T(F1), T(P2), T(m2), T(F2), torch.tensor(ch), chunk)
        assert np.isclose(float(got), e4, rtol=1e-12)
    M = multiplication_operators(T(P1), T(m1), T(F1), torch.tensor(ch))
    assert M.shape == (1, 3, K1, K1)


def test_penalties_vanish_on_isometry_and_not_on_random(perm_pair):
    t = torch_pair(perm_pair)
    S = torch.diag(torch.as_tensor(perm_pair["signs"]))[None]
    g = torch.Generator().manual_seed(6)
    R12 = torch.randn(S.shape, generator=g, dtype=torch.float64) / S.shape[-1] ** 0.5
    R21 = torch.randn(S.shape, generator=g, dtype=torch.float64) / S.shape[-1] ** 0.5
    spectral = (t["evecs_1"], t["mass_1"], t["feats_1"], t["evecs_2"], t["mass_2"], t["feats_2"])

    def all_terms(C12, C21):
        return [
            float(bijectivity_loss(C12, C21)),
            float(orthogonality_loss(C12, C21)),
            float(laplacian_commutativity_loss(C12, C21, t["evals_1"], t["evals_2"])),
            float(descriptor_commutativity_loss(C12, C21, *spectral)),
        ]

    true, rand = all_terms(S, S), all_terms(R12, R21)
    for e_true, e_rand in zip(true, rand):
        assert e_rand > 1e-2
        assert e_true <= 1e-10 * e_rand


def test_penalty_shape_errors():
    C = torch.randn(1, 3, 3)
    with pytest.raises(ValueError):
        bijectivity_loss(C, torch.randn(1, 3, 4))
    with pytest.raises(ValueError):
        laplacian_commutativity_loss(C, C, torch.randn(1, 4), torch.randn(1, 3))
    with pytest.raises(ValueError):
        descriptor_commutativity_loss(C, C, torch.randn(1, 5, 3), torch.rand(1, 5), torch.randn(1, 5, 2),
                                      torch.randn(1, 6, 3), torch.rand(1, 6), torch.randn(1, 6, 2), torch.tensor([2]))


def test_normalised_e4_is_invariant_to_the_descriptor_scale_and_plain_e4_is_not(perm_pair):
    t = torch_pair(perm_pair)
    C12 = torch.eye(30, dtype=torch.float64)[None] + 0.1 * torch.randn(1, 30, 30, dtype=torch.float64,
                                                                        generator=torch.Generator().manual_seed(0))
    C21 = C12.transpose(1, 2).clone()
    args = (t["evecs_1"], t["mass_1"], t["evecs_2"], t["mass_2"])

    def e4(scale, normalise):
        f1, f2 = scale * t["feats_1"], scale * t["feats_2"]
        if normalise:
            f1, f2 = normalise_channels(f1, t["mass_1"]), normalise_channels(f2, t["mass_2"])
        return descriptor_commutativity_loss(C12, C21, args[0], args[1], f1, args[2], args[3], f2)

    torch.testing.assert_close(e4(0.1, True), e4(1.0, True))
    torch.testing.assert_close(e4(0.1, False), 0.01 * e4(1.0, False))  # degree 2: shrinking lowers it
    # unit mass-weighted norm per channel
    n = normalise_channels(t["feats_1"], t["mass_1"])
    torch.testing.assert_close((t["mass_1"][..., None] * n.square()).sum(1), torch.ones(1, 48, dtype=torch.float64))



def test_coupling_vanishes_at_the_map_its_features_induce():
    from surfmnet.fmap.penalties import coupling_loss

    g = torch.Generator().manual_seed(0)
    V, K = 40, 6
    evecs_1 = torch.linalg.qr(torch.randn(V, K, generator=g, dtype=torch.float64))[0][None]
    mass = torch.ones(1, V, dtype=torch.float64)
    perm = torch.randperm(V, generator=g)
    evecs_2 = evecs_1[:, perm]  # shape 2 = shape 1 with its vertices permuted
    feats_1 = torch.eye(V, dtype=torch.float64)[None]  # distinct unit features per vertex
    feats_2 = feats_1[:, perm]
    C_true = torch.eye(K, dtype=torch.float64)[None]  # identical bases in permuted order
    tight = coupling_loss(C_true, C_true, feats_1, feats_2, evecs_1, mass, evecs_2, mass, tau=0.01)
    assert float(tight) < 1e-12
    wrong = -C_true
    assert float(coupling_loss(wrong, wrong, feats_1, feats_2, evecs_1, mass, evecs_2, mass, tau=0.01)) > 1.0
    # padding (zero mass) vertices take no part
    pad = lambda t: torch.nn.functional.pad(t, (0, 0, 0, 5))  # noqa: E731
    padded = coupling_loss(C_true, C_true, pad(feats_1), pad(feats_2), pad(evecs_1),
                           torch.nn.functional.pad(mass, (0, 5)), pad(evecs_2), torch.nn.functional.pad(mass, (0, 5)),
                           tau=0.01)
    assert float(padded) < 1e-12


def test_coupling_tells_a_map_from_its_transpose():
    """Shape 2's basis is shape 1's (vertices permuted) rotated by a non-symmetric orthogonal R:
    ``Phi_2 = P Phi_1 R``. A function ``Phi_1 a`` on shape 1 is ``P Phi_1 a = Phi_2 R^T a`` on
    shape 2, so C_12 = R^T and C_21 = R (``docs/design/conventions.md``: C_12 maps shape 1's
    coefficients to shape 2's)."""
    from surfmnet.fmap.penalties import coupling_loss

    g = torch.Generator().manual_seed(1)
    V, K = 40, 6
    evecs_1 = torch.linalg.qr(torch.randn(V, K, generator=g, dtype=torch.float64))[0][None]
    R = torch.linalg.qr(torch.randn(K, K, generator=g, dtype=torch.float64))[0]
    assert (R - R.T).abs().max() > 0.5  # far from symmetric
    mass = torch.ones(1, V, dtype=torch.float64)
    perm = torch.randperm(V, generator=g)
    evecs_2 = evecs_1[:, perm] @ R
    feats_1 = torch.eye(V, dtype=torch.float64)[None]
    feats_2 = feats_1[:, perm]
    C_12, C_21 = R.T[None], R[None]
    assert float(coupling_loss(C_12, C_21, feats_1, feats_2, evecs_1, mass, evecs_2, mass, tau=0.01)) < 1e-12
    swapped = coupling_loss(C_21, C_12, feats_1, feats_2, evecs_1, mass, evecs_2, mass, tau=0.01)
    assert float(swapped) > 1.0
    # each direction on its own: only C_12 transposed is also wrong
    assert float(coupling_loss(C_21, C_21, feats_1, feats_2, evecs_1, mass, evecs_2, mass, tau=0.01)) > 0.5

