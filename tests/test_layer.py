"""Tests of surfmnet.fmap.layer: projection, the least-squares map, vertex sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import torch_pair

from surfmnet.fmap.layer import project, solve_fmap, subsample_vertices

torch.set_num_threads(1)




def test_project_matches_dense_pseudoinverse(perm_pair):
    t = torch_pair(perm_pair)
    A = project(t["evecs_1"], t["mass_1"], t["feats_1"])[0].numpy()
    ref = perm_pair["evecs_1"].T @ np.diag(perm_pair["mass_1"]) @ perm_pair["feats_1"]
    np.testing.assert_allclose(A, ref, rtol=1e-10, atol=1e-12)
    # mass-orthonormal basis => Phi^+ Phi = I
    P = perm_pair["evecs_1"]
    np.testing.assert_allclose(P.T @ (perm_pair["mass_1"][:, None] * P), np.eye(P.shape[1]), atol=1e-8)


@pytest.mark.parametrize("eps", [0.0, 1e-3])
def test_solve_fmap_gradcheck(eps):
    g = torch.Generator().manual_seed(0)
    A_1 = torch.randn(2, 4, 7, generator=g, dtype=torch.float64, requires_grad=True)
    A_2 = torch.randn(2, 3, 7, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: solve_fmap(a, b, eps), (A_1, A_2))


def test_solve_fmap_matches_normal_equations():
    g = torch.Generator().manual_seed(1)
    A_1 = torch.randn(3, 5, 12, generator=g, dtype=torch.float64)
    A_2 = torch.randn(3, 6, 12, generator=g, dtype=torch.float64)
    eps = 1e-2
    C = solve_fmap(A_1, A_2, eps)
    assert C.shape == (3, 6, 5)
    lam = eps * A_1.square().sum((1, 2)) / 5
    G = A_1 @ A_1.transpose(1, 2) + lam[:, None, None] * torch.eye(5, dtype=torch.float64)
    ref = torch.linalg.solve(G, A_1 @ A_2.transpose(1, 2)).transpose(1, 2)  # ridge normal equations
    torch.testing.assert_close(C, ref, rtol=1e-10, atol=1e-12)


def test_solve_fmap_recovers_known_map():
    g = torch.Generator().manual_seed(2)
    A_1 = torch.randn(4, 20, 60, generator=g, dtype=torch.float64)
    C_true = torch.randn(4, 15, 20, generator=g, dtype=torch.float64)
    A_2 = C_true @ A_1
    assert (solve_fmap(A_1, A_2, eps=0.0) - C_true).abs().max() < 1e-8
    assert (solve_fmap(A_1, A_2, eps=1e-14) - C_true).abs().max() < 1e-8
    # the default ridge biases a well-conditioned problem only by O(eps)
    assert (solve_fmap(A_1, A_2) - C_true).abs().max() < 1e-4
    C32 = solve_fmap(A_1.float(), A_2.float())
    assert (C32.double() - C_true).abs().max() < 1e-3


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_solve_fmap_ill_conditioned_no_nan(dtype):
    g = torch.Generator().manual_seed(3)
    K, D = 12, 30
    U, _ = torch.linalg.qr(torch.randn(K, K, generator=g, dtype=torch.float64))
    W, _ = torch.linalg.qr(torch.randn(D, K, generator=g, dtype=torch.float64))
    s = torch.logspace(0, -16, K, dtype=torch.float64)
    s[-3:] = 0.0  # exactly rank deficient as well
    A_1 = (U @ torch.diag(s) @ W.T)[None].to(dtype).requires_grad_(True)
    A_2 = torch.randn(1, K, D, generator=g, dtype=torch.float64).to(dtype)
    C = solve_fmap(A_1, A_2)
    assert torch.isfinite(C).all()
    C.square().sum().backward()
    assert torch.isfinite(A_1.grad).all()
    # equals the float64 ridge solution (normal equations in float64 as reference) ...
    a1, a2 = A_1.detach().double()[0].numpy(), A_2.double()[0].numpy()
    lam = 1e-6 * np.sum(a1**2) / K
    ref = np.linalg.solve(a1 @ a1.T + lam * np.eye(K), a1 @ a2.T).T
    c = C.detach().double()[0].numpy()
    tol = 1e-2 if dtype == torch.float32 else 1e-8
    assert np.linalg.norm(c - ref) <= tol * np.linalg.norm(ref)
    # ... and fits as well as the truncated-SVD solution on the well-conditioned directions
    u, sv, vt = np.linalg.svd(a1, full_matrices=False)
    keep = sv > 1e-2
    trunc = a2 @ vt[keep].T @ np.diag(1 / sv[keep]) @ u[:, keep].T
    r = np.linalg.norm(c @ a1 - a2)
    r_trunc = np.linalg.norm(trunc @ a1 - a2)
    assert r <= np.sqrt(r_trunc**2 + lam * np.sum(trunc**2)) * (1 + tol)
    # all-zero descriptors: zero map, not NaN
    Z = solve_fmap(torch.zeros(1, K, D, dtype=dtype), A_2)
    assert torch.isfinite(Z).all() and Z.abs().max() == 0


def test_solve_fmap_shape_errors():
    with pytest.raises(ValueError):
        solve_fmap(torch.randn(1, 4, 5), torch.randn(1, 4, 6))
    with pytest.raises(ValueError):
        solve_fmap(torch.randn(4, 5), torch.randn(4, 5))
    with pytest.raises(ValueError):
        solve_fmap(torch.randn(1, 6, 5), torch.randn(1, 6, 5), eps=0.0)  # D < K without ridge


def test_permutation_gives_sign_diagonal_map(perm_pair):
    t = torch_pair(perm_pair)
    A_1 = project(t["evecs_1"], t["mass_1"], t["feats_1"])
    A_2 = project(t["evecs_2"], t["mass_2"], t["feats_2"])
    S = torch.diag(torch.as_tensor(perm_pair["signs"]))
    torch.testing.assert_close(solve_fmap(A_1, A_2, 0.0)[0], S, atol=1e-8, rtol=0)
    torch.testing.assert_close(solve_fmap(A_2, A_1, 0.0)[0], S, atol=1e-8, rtol=0)


def test_subsample_vertices_mass_rescaling(perm_pair):
    t = torch_pair(perm_pair)
    g = torch.Generator().manual_seed(7)
    P, m, F = (x.expand(64, *x.shape[1:]) for x in (t["evecs_1"][..., :6], t["mass_1"], t["feats_1"]))
    Ps, ms, Fs = subsample_vertices(300, P, m, F, g)
    assert Ps.shape == (64, 300, 6) and ms.shape == (64, 300) and Fs.shape == (64, 300, 48)
    # each item: distinct vertices, consistent rows across the three tensors
    row = (P[0][:, None, :] - Ps[0][None]).abs().sum(-1).argmin(0)
    assert len(set(row.tolist())) == 300
    torch.testing.assert_close(Fs[0], F[0][row])
    # unbiased: E[Phi_s^T diag(mass_s) Phi_s] = I
    G = (Ps * ms[..., None]).transpose(1, 2) @ Ps  # (64, 6, 6)
    assert (G.mean(0) - torch.eye(6, dtype=G.dtype)).abs().max() < 0.1
    assert (G[0] - torch.eye(6, dtype=G.dtype)).abs().max() < 0.5



def _spectra(seed=0, B=2, K1=6, K2=5, D=20):
    g = torch.Generator().manual_seed(seed)
    A_1 = torch.randn(B, K1, D, generator=g, dtype=torch.float64)
    A_2 = torch.randn(B, K2, D, generator=g, dtype=torch.float64)
    e_1 = torch.sort(torch.rand(B, K1, generator=g, dtype=torch.float64) * 10).values
    e_2 = torch.sort(torch.rand(B, K2, generator=g, dtype=torch.float64) * 10).values
    return A_1, A_2, e_1, e_2


def _laplacian_solve(A_1, A_2, e_1, e_2, lam):
    from surfmnet.fmap.layer import laplacian_mask, solve_fmap_masked

    return solve_fmap_masked(A_1, A_2, laplacian_mask(e_1, e_2), lam)


def test_laplacian_regularised_solve_matches_a_direct_solve_and_tends_to_least_squares():
    A_1, A_2, e_1, e_2 = _spectra()
    lam = 0.3
    C = _laplacian_solve(A_1, A_2, e_1, e_2, lam)
    assert C.shape == (2, 5, 6)
    # the same objective minimised by a generic solver: stack each row's ridge-weighted system
    for b in range(2):
        l1, l2 = e_1[b] / e_1[b, -1], e_2[b] / e_2[b, -1]
        scale = float(A_1[b].square().sum() / 6)
        for i in range(5):
            weights = (lam * scale * (l1 - l2[i]) ** 2).sqrt()
            M = torch.cat([A_1[b].T, torch.diag(weights)])
            rhs = torch.cat([A_2[b, i], torch.zeros(6, dtype=torch.float64)])
            row = torch.linalg.lstsq(M, rhs[:, None]).solution[:, 0]
            assert torch.allclose(C[b, i], row, atol=1e-10)
    # a vanishing weight gives plain least squares; scaling the features does not change the map
    assert torch.allclose(_laplacian_solve(A_1, A_2, e_1, e_2, 1e-12), solve_fmap(A_1, A_2, 0.0), atol=1e-8)
    assert torch.allclose(_laplacian_solve(7 * A_1, 7 * A_2, e_1, e_2, lam), C, atol=1e-10)
    # a heavy weight pushes C towards the entries where eigenvalues agree
    far = (e_1[:, None, :] / e_1[:, None, -1:] - e_2[:, :, None] / e_2[:, -1:, None]).abs() > 0.3
    heavy = _laplacian_solve(A_1, A_2, e_1, e_2, 1e4)
    assert heavy[far].abs().max() < 0.05 * C[far].abs().max()


def _resolvent_mask_numpy(evals_1, evals_2, gamma=0.5):
    """ULRSSM's resolvent mask of one pair, entry by entry: D[i, j] for row i of shape 2, column j of shape 1."""
    evals_1, evals_2 = np.asarray(evals_1, dtype=np.float64), np.asarray(evals_2, dtype=np.float64)
    scaling = max(evals_1.max(), evals_2.max())
    D = np.empty((len(evals_2), len(evals_1)))
    for i, lam_2 in enumerate(evals_2):
        for j, lam_1 in enumerate(evals_1):
            e1, e2 = (lam_1 / scaling) ** gamma, (lam_2 / scaling) ** gamma
            D[i, j] = (e2 / (e2**2 + 1) - e1 / (e1**2 + 1)) ** 2 + (1 / (e2**2 + 1) - 1 / (e1**2 + 1)) ** 2
    return D


def test_resolvent_mask_is_ulrssms_formula():
    from surfmnet.fmap.layer import fmap_mask, resolvent_mask

    _, _, e_1, e_2 = _spectra()
    e_1[:, 0] = 0.0  # the constant function's eigenvalue
    D = resolvent_mask(e_1, e_2)
    assert D.shape == (2, 5, 6)
    for b in range(2):
        np.testing.assert_allclose(D[b].numpy(), _resolvent_mask_numpy(e_1[b], e_2[b]), rtol=1e-12, atol=1e-15)
    # the largest eigenvalue is one shape's: the other is not rescaled to its own maximum
    assert not np.allclose(D[0].numpy(), _resolvent_mask_numpy(e_1[0] / e_1[0].max(), e_2[0] / e_2[0].max()))
    assert torch.equal(fmap_mask("resolvent", e_1, e_2), D)
    # gamma enters as ULRSSM's exponent
    np.testing.assert_allclose(resolvent_mask(e_1, e_2, gamma=1.0)[1].numpy(),
                               _resolvent_mask_numpy(e_1[1], e_2[1], gamma=1.0), rtol=1e-12, atol=1e-15)


def test_masks_vanish_on_the_diagonal_of_equal_spectra_and_resolvent_is_scale_free():
    from surfmnet.fmap.layer import laplacian_mask, resolvent_mask

    _, _, e_1, _ = _spectra(K1=7)
    for mask in (laplacian_mask, resolvent_mask):
        D = mask(e_1, e_1.clone())
        assert torch.diagonal(D, dim1=1, dim2=2).abs().max() < 1e-15
        assert D.min() >= 0 and D.max() > 1e-3
    _, _, e_1, e_2 = _spectra(seed=3)
    torch.testing.assert_close(resolvent_mask(37.5 * e_1, 37.5 * e_2), resolvent_mask(e_1, e_2), rtol=1e-12, atol=1e-15)
    # a factor on one shape only is a different pair of spectra
    assert not torch.allclose(resolvent_mask(2 * e_1, e_2), resolvent_mask(e_1, e_2))


def test_resolvent_regularised_solve_is_the_per_row_system():
    from surfmnet.fmap.layer import resolvent_mask, solve_fmap_masked

    A_1, A_2, e_1, e_2 = _spectra(seed=1)
    lam = 0.7
    C = solve_fmap_masked(A_1, A_2, resolvent_mask(e_1, e_2), lam)
    assert C.shape == (2, 5, 6)
    for b in range(2):
        a_1, a_2 = A_1[b].numpy(), A_2[b].numpy()
        D = _resolvent_mask_numpy(e_1[b], e_2[b])
        lam_rel = lam * np.sum(a_1**2) / a_1.shape[0]  # fmap_lambda is relative to ||A_1||_F^2 / K1
        for i in range(5):
            row = np.linalg.solve(a_1 @ a_1.T + lam_rel * np.diag(D[i]), a_1 @ a_2[i])
            np.testing.assert_allclose(C[b, i].numpy(), row, rtol=1e-10, atol=1e-12)


def test_masked_solve_rejects_a_mask_of_the_wrong_layout():
    from surfmnet.fmap.layer import fmap_mask, laplacian_mask, solve_fmap_masked

    A_1, A_2, e_1, e_2 = _spectra()
    with pytest.raises(ValueError, match="mask must be"):
        solve_fmap_masked(A_1, A_2, laplacian_mask(e_2, e_1), 0.1)  # (B, K1, K2): the transpose
    with pytest.raises(ValueError, match="lam must be > 0"):
        solve_fmap_masked(A_1, A_2, laplacian_mask(e_1, e_2), 0.0)
    with pytest.raises(ValueError, match="unknown fmap mask"):
        fmap_mask("heat", e_1, e_2)
