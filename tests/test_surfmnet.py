"""Tests of surfmnet.methods.surfmnet: config, loss module, loss conventions, bf16."""

from __future__ import annotations

import json

import pytest
import torch
from helpers import _loss_terms, _training_batch, torch_pair

from surfmnet.fmap.penalties import (
    normalised_evals,
)
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig, SurfmnetLoss

torch.set_num_threads(1)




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


@pytest.mark.parametrize(("activation", "branch_width"), [("elu", 0), ("relu_bn", 0), ("relu_bn", 16)])
def test_adam_steps_lower_total_loss(perm_pair, activation, branch_width):
    torch.manual_seed(0)
    cfg = SurfmnetConfig(in_dim=48, n_blocks=2, k_eig=20, n_samples=400, activation=activation,
                         branch_width=branch_width)
    model = SURFMNet(cfg)
    fc1 = model.net.blocks[0].fc1.weight
    assert fc1.shape == (branch_width or 48, 48)
    fc1_start = fc1.detach().clone()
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
    assert not torch.equal(fc1.detach(), fc1_start)  # the branch's first layer learns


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
    from surfmnet.fmap.convert import p2p_from_fmap

    e1, e2 = perm_pair["evecs_1"][:, :20], perm_pair["evecs_2"][:, :20]
    p32 = p2p_from_fmap(C32[0].double().numpy().T, e2, e1)
    p16 = p2p_from_fmap(C16[0].double().numpy().T, e2, e1)
    assert (p32 == p16).mean() > 0.95



@pytest.mark.parametrize("mask", ["laplacian", "resolvent"])
def test_the_configured_mask_solves_training_and_evaluation_maps(perm_pair, mask):
    import numpy as np

    from surfmnet.evaluation.evaluate import EvalShape, fmap_21_from_descriptors
    from surfmnet.fmap.layer import fmap_mask, project, solve_fmap_masked

    K, lam = 12, 0.05
    model = SURFMNet(SurfmnetConfig(in_dim=48, k_eig=K, n_blocks=1, fmap_lambda=lam, fmap_mask=mask)).double()
    t = torch_pair(perm_pair)
    rng = np.random.default_rng(0)
    learned_1, learned_2 = rng.standard_normal((2, len(perm_pair["mass_1"]), 48))
    A_1 = project(t["evecs_1"][..., :K], t["mass_1"], torch.as_tensor(learned_1)[None])
    A_2 = project(t["evecs_2"][..., :K], t["mass_2"], torch.as_tensor(learned_2)[None])
    e_1, e_2 = t["evals_1"][:, :K], t["evals_2"][:, :K]
    C_12, C_21 = model.solve_maps(A_1, A_2, t["evals_1"], t["evals_2"])
    torch.testing.assert_close(C_12, solve_fmap_masked(A_1, A_2, fmap_mask(mask, e_1, e_2), lam))
    torch.testing.assert_close(C_21, solve_fmap_masked(A_2, A_1, fmap_mask(mask, e_2, e_1), lam))
    other = "resolvent" if mask == "laplacian" else "laplacian"
    assert not torch.allclose(C_12, solve_fmap_masked(A_1, A_2, fmap_mask(other, e_1, e_2), lam))
    # evaluation solves the test maps with the checkpoint's mask
    shapes = [EvalShape(f"s{i}", perm_pair[f"evecs_{i}"], perm_pair[f"mass_{i}"], None, None, learned,
                        perm_pair[f"evals_{i}"]) for i, learned in ((1, learned_1), (2, learned_2))]
    np.testing.assert_allclose(fmap_21_from_descriptors(*shapes, 1e-6, K, model), C_21[0].numpy(), atol=1e-10)
    assert SurfmnetConfig.from_dict(model.config.to_dict()).fmap_mask == mask
    with pytest.raises(ValueError, match="fmap_mask"):
        SurfmnetConfig(fmap_mask="resolvant")
