"""Tests of surfmnet.model: functional-map layer, penalties, network, end-to-end training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import robust_laplacian
import scipy.sparse.linalg as sla
import torch
import trimesh

from surfmnet.model import (
    DescriptorNet,
    ResidualBlock,
    SURFMNet,
    SurfmnetConfig,
    SurfmnetLoss,
    bijectivity_loss,
    descriptor_commutativity_loss,
    laplacian_commutativity_loss,
    multiplication_operators,
    normalise_channels,
    normalised_evals,
    orthogonality_loss,
    project,
    solve_fmap,
    subsample_vertices,
)

torch.set_num_threads(1)


# -----------------------------------------------------------------------------
# fixtures


def deformed_sphere(k: int = 30, subdiv: int = 3):
    """Asymmetrically deformed icosphere (no eigenvalue multiplicities) and its spectrum.

    Returns vertices (V, 3), faces, evals (k,), evecs (V, k) with evecs^T M evecs = I, mass (V,).
    """
    m = trimesh.creation.icosphere(subdivisions=subdiv)
    v = np.asarray(m.vertices, dtype=np.float64)
    x, y, z = v.T
    # anisotropic scaling + an off-axis bump breaks all symmetries of the sphere
    v = v * np.array([1.0, 0.75, 0.55]) + 0.25 * np.exp(-4 * ((x - 0.6) ** 2 + (y - 0.3) ** 2))[:, None] * v
    v[:, 2] += 0.1 * x * y
    f = np.asarray(m.faces)
    L, M = robust_laplacian.mesh_laplacian(v, f)
    # fixed ARPACK start vector and a sign convention make the basis reproducible run to run
    evals, evecs = sla.eigsh(L, k, M, sigma=-1e-8, v0=np.ones(len(v)))
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    evecs = evecs * np.sign(evecs[np.abs(evecs).argmax(0), np.arange(k)])
    return v, f, evals, evecs, M.diagonal()


@pytest.fixture(scope="module")
def perm_pair():
    """Shape 1 and shape 2 = a vertex permutation of shape 1 with eigenvector sign flips.

    Ground truth: p2p_21 = perm and C_12 = C_21 = diag(signs).
    """
    rng = np.random.default_rng(0)
    v, f, evals, evecs, mass = deformed_sphere()
    V, K = evecs.shape
    perm = rng.permutation(V)
    signs = rng.choice([-1.0, 1.0], size=K)
    # smooth-ish and random descriptors: coordinates, products, plus noise channels
    feats = np.concatenate([v, v**2, v[:, [0]] * v[:, [1]], rng.standard_normal((V, 41))], axis=1)  # (V, 48)
    return dict(
        evecs_1=evecs, mass_1=mass, evals_1=evals, feats_1=feats,
        evecs_2=evecs[perm] * signs, mass_2=mass[perm], evals_2=evals.copy(), feats_2=feats[perm],
        perm=perm, signs=signs,
    )


def torch_pair(p, dtype=torch.float64):
    return {k: torch.as_tensor(p[k], dtype=dtype)[None] for k in
            ("evecs_1", "mass_1", "evals_1", "feats_1", "evecs_2", "mass_2", "evals_2", "feats_2")}


# -----------------------------------------------------------------------------
# functional-map layer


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


# -----------------------------------------------------------------------------
# penalties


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


# -----------------------------------------------------------------------------
# network, config, loss module


@pytest.mark.parametrize("activation", ["elu", "relu_bn"])
@pytest.mark.parametrize("train", [True, False])
def test_descriptor_net_vertex_order_equivariant(activation, train):
    torch.manual_seed(0)
    cfg = SurfmnetConfig(in_dim=16, n_blocks=3, activation=activation)
    net = DescriptorNet(cfg).double().train(train)
    x = torch.randn(2, 50, 16, dtype=torch.float64)
    perm = torch.randperm(50)
    y = net(x)
    assert y.shape == x.shape and torch.isfinite(y).all()
    torch.testing.assert_close(net(x[:, perm]), y[:, perm], rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError):
        net(torch.randn(2, 50, 15, dtype=torch.float64))


def test_residual_block_structure():
    blk = ResidualBlock(8, "relu_bn")
    assert isinstance(blk.act, torch.nn.ReLU) and len(list(blk.norm1.parameters())) == 2
    blk = ResidualBlock(8, "elu")
    assert isinstance(blk.act, torch.nn.ELU) and isinstance(blk.norm1, torch.nn.Identity)
    with pytest.raises(ValueError):
        ResidualBlock(8, "tanh")


def test_config_round_trip_and_validation():
    cfg = SurfmnetConfig(in_dim=10, activation="relu_bn", enabled=(True, False, True, False), weights=(1, 2, 3, 4))
    d = json.loads(json.dumps(cfg.to_dict()))  # checkpoints store it as JSON-like data
    assert SurfmnetConfig.from_dict(d) == cfg
    assert SurfmnetConfig.from_dict(SurfmnetConfig().to_dict()) == SurfmnetConfig()
    assert SurfmnetConfig().n_e4_channels == 70
    for bad in (dict(activation="tanh"), dict(weights=(1, 2, 3)), dict(e4_fraction=0.0), dict(fmap_eps=-1)):
        with pytest.raises(ValueError):
            SurfmnetConfig(**bad)
    with pytest.raises(ValueError):
        SurfmnetConfig.from_dict({**SurfmnetConfig().to_dict(), "typo": 1})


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


def test_loss_module_enabled_subsets(perm_pair):
    t = torch_pair(perm_pair)
    g = torch.Generator().manual_seed(8)
    K = 30
    C12 = torch.randn(1, K, K, generator=g, dtype=torch.float64)
    C21 = torch.randn(1, K, K, generator=g, dtype=torch.float64)
    kw = dict(evals_1=t["evals_1"], evals_2=t["evals_2"], evecs_1=t["evecs_1"], mass_1=t["mass_1"],
              feats_1=t["feats_1"], evecs_2=t["evecs_2"], mass_2=t["mass_2"], feats_2=t["feats_2"],
              channels=torch.tensor([0, 5, 7]))
    w = (2.0, 3.0, 5.0, 7.0)
    full = SurfmnetLoss(SurfmnetConfig(weights=w))(C12, C21, **kw)
    for mask in [(True, False, False, False), (False, True, True, False), (False, False, False, True)]:
        # inputs of disabled terms are not needed
        needed = {k: v for k, v in kw.items() if (mask[2] and k.startswith("evals")) or (mask[3] and not k.startswith("evals"))}
        out = SurfmnetLoss(SurfmnetConfig(weights=w, enabled=mask))(C12, C21, **needed)
        names = [n for n, on in zip(("E1", "E2", "E3", "E4"), mask) if on]
        assert set(out) == set(names) | {f"{n}_weighted" for n in names} | {"total"}
        for n in names:
            torch.testing.assert_close(out[n], full[n])
        expected = sum(wi * full[n] for wi, n, on in zip(w, ("E1", "E2", "E3", "E4"), mask) if on)
        torch.testing.assert_close(out["total"], expected)
    with pytest.raises(ValueError):
        SurfmnetLoss(SurfmnetConfig(enabled=(False,) * 4))
    with pytest.raises(ValueError):
        SurfmnetLoss(SurfmnetConfig())(C12, C21)  # E3/E4 inputs missing


# -----------------------------------------------------------------------------
# end to end


def _training_batch(perm_pair, n_samples: int, seed: int, B: int = 2):
    """One batch of B copies of the permuted pair, vertices sampled independently per shape."""
    t = torch_pair(perm_pair, torch.float32)
    g = torch.Generator().manual_seed(seed)
    out = {}
    for s in ("1", "2"):
        P, m, F = (t[f"{n}_{s}"].expand(B, *t[f"{n}_{s}"].shape[1:]) for n in ("evecs", "mass", "feats"))
        out[f"evecs_{s}"], out[f"mass_{s}"], out[f"feats_{s}"] = subsample_vertices(n_samples, P, m, F, g)
        out[f"evals_{s}"] = t[f"evals_{s}"].expand(B, -1)
    return out


def test_forward_shapes_and_truncation(perm_pair):
    torch.manual_seed(0)
    cfg = SurfmnetConfig(in_dim=48, n_blocks=2, k_eig=20)
    model = SURFMNet(cfg)
    b = _training_batch(perm_pair, 200, seed=0)
    C12, C21, T1, T2 = model(b["feats_1"], b["evecs_1"], b["mass_1"], b["feats_2"], b["evecs_2"], b["mass_2"])
    assert C12.shape == C21.shape == (2, 20, 20) and T1.shape == T2.shape == (2, 200, 48)
    with pytest.raises(ValueError):
        SURFMNet(SurfmnetConfig(in_dim=48, k_eig=40))(
            b["feats_1"], b["evecs_1"], b["mass_1"], b["feats_2"], b["evecs_2"], b["mass_2"])
    ch = model.sample_channels(4, torch.Generator().manual_seed(0))
    assert ch.shape == (4, 9) and all(len(set(r.tolist())) == 9 for r in ch)


@pytest.mark.parametrize("activation", ["elu", "relu_bn"])
def test_adam_steps_lower_total_loss(perm_pair, activation):
    torch.manual_seed(0)
    cfg = SurfmnetConfig(in_dim=48, n_blocks=2, k_eig=20, n_samples=400, activation=activation)
    model = SURFMNet(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    fixed = _training_batch(perm_pair, cfg.n_samples, seed=123)

    def eval_loss():
        with torch.no_grad():
            return model.loss(fixed, torch.Generator().manual_seed(0))

    before = eval_loss()
    for step in range(15):
        out = model.loss(_training_batch(perm_pair, cfg.n_samples, seed=step), torch.Generator().manual_seed(step))
        assert torch.isfinite(out["total"])
        opt.zero_grad()
        out["total"].backward()
        opt.step()
    after = eval_loss()
    assert set(before) >= {"E1", "E2", "E3", "E4", "total"}
    assert float(after["total"]) < 0.9 * float(before["total"])


# -----------------------------------------------------------------------------
# loss conventions and initialisation (the training study's options)


def _loss_terms(cfg, batch, seed=0):
    torch.manual_seed(0)
    model = SURFMNet(cfg).double()
    with torch.no_grad():
        return model.loss(batch, torch.Generator().manual_seed(seed))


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


def test_authors_e4_scale_is_full_e4_times_sample_fraction_squared(perm_pair):
    b = {k: v.double() for k, v in _training_batch(perm_pair, 300, seed=3).items()}
    V = perm_pair["evecs_1"].shape[0]
    b["sample_fraction_1"] = b["sample_fraction_2"] = torch.full((2,), 300 / V, dtype=torch.float64)
    only_e4 = dict(in_dim=48, n_blocks=1, k_eig=20, enabled=(False, False, False, True), e4_fraction=1.0)
    full = _loss_terms(SurfmnetConfig(**only_e4), b)
    authors = _loss_terms(SurfmnetConfig(**only_e4, e4_scale="authors"), b)
    torch.testing.assert_close(authors["E4"], full["E4"] * (300 / V) ** 2)


def test_normalised_eigenvalues_make_e3_independent_of_the_shapes_scale(perm_pair):
    b = {k: v.double() for k, v in _training_batch(perm_pair, 400, seed=4).items()}
    scaled = dict(b, evals_1=7.0 * b["evals_1"], evals_2=7.0 * b["evals_2"])
    cfg = dict(in_dim=48, n_blocks=1, k_eig=20, enabled=(False, False, True, False))
    raw, raw_scaled = _loss_terms(SurfmnetConfig(**cfg), b), _loss_terms(SurfmnetConfig(**cfg), scaled)
    torch.testing.assert_close(raw_scaled["E3"], 49.0 * raw["E3"])
    norm = _loss_terms(SurfmnetConfig(**cfg, e3_evals="normalised"), b)
    norm_scaled = _loss_terms(SurfmnetConfig(**cfg, e3_evals="normalised"), scaled)
    torch.testing.assert_close(norm_scaled["E3"], norm["E3"])
    ev = normalised_evals(b["evals_1"][:, :20])
    assert torch.all(ev[:, -1] == 1.0) and torch.all(ev <= 1.0)


@pytest.mark.parametrize("activation", ["elu", "relu_bn"])
def test_identity_init_reproduces_the_raw_descriptors_map_and_still_learns(perm_pair, activation):
    torch.manual_seed(0)
    t = torch_pair(perm_pair, torch.float32)
    feats = [t["feats_1"].abs(), t["feats_2"].abs()]  # SHOT-like: non-negative
    net = DescriptorNet(SurfmnetConfig(in_dim=48, n_blocks=3, activation=activation, zero_init=True))
    out = net(feats[0])
    assert torch.equal(out, feats[0])  # exactly the input
    C_raw = solve_fmap(project(t["evecs_1"], t["mass_1"], feats[0]), project(t["evecs_2"], t["mass_2"], feats[1]))
    C_net = solve_fmap(project(t["evecs_1"], t["mass_1"], out), project(t["evecs_2"], t["mass_2"], net(feats[1])))
    assert torch.equal(C_net, C_raw)
    # the zero branch still gets gradients (it is not a dead start)
    net(feats[0]).square().sum().backward()
    grads = [p.grad for name, p in net.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0]
    assert grads, "no parameter receives a gradient"


def test_bf16_autocast_gives_the_same_map_as_float32(perm_pair):
    torch.manual_seed(0)
    t = torch_pair(perm_pair, torch.float32)
    model = SURFMNet(SurfmnetConfig(in_dim=48, n_blocks=2, k_eig=20))
    with torch.no_grad():
        args = (t["feats_1"].abs(), t["evecs_1"], t["mass_1"], t["feats_2"].abs(), t["evecs_2"], t["mass_2"])
        C32 = model(*args)[0]
        model.autocast_dtype = torch.bfloat16
        C16, _, T16, _ = model(*args)
    assert T16.dtype == torch.float32  # the map layer sees float32
    rel = float((C16 - C32).norm() / C32.norm())
    assert rel < 0.05, rel
    # the point map read from it is the same on (almost) every vertex
    from surfmnet.fmap import p2p_from_fmap

    e1, e2 = perm_pair["evecs_1"][:, :20], perm_pair["evecs_2"][:, :20]
    p32 = p2p_from_fmap(C32[0].double().numpy().T, e2, e1)
    p16 = p2p_from_fmap(C16[0].double().numpy().T, e2, e1)
    assert (p32 == p16).mean() > 0.95
