"""Tests of surfmnet.evaluation.evaluate: the test-time precision of the feature network (both backbones), the
`_tta` methods' per-pair adaptation (restored weights, per-pair seeds, zero steps = the plain maps), and the
read-outs of a network's point map."""

import pytest
import torch

from surfmnet.evaluation.evaluate import set_inference_precision
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.specs import EvaluationSpec


def test_inference_precision_applies_to_both_backbones():
    resmlp = SURFMNet(SurfmnetConfig(in_dim=8, n_blocks=1, k_eig=10))
    set_inference_precision(resmlp, "bf16")
    assert resmlp.autocast_dtype == torch.bfloat16
    set_inference_precision(resmlp, "float32")
    assert resmlp.autocast_dtype is None
    diffusion = SURFMNet(SurfmnetConfig(backbone="diffusion", in_dim=8, n_blocks=1, k_eig=10, width=8, out_dim=8,
                                        diffusion_k=10, n_samples=0))
    set_inference_precision(diffusion, "bf16")  # its linear layers; the spectral and sparse products stay float32
    assert diffusion.autocast_dtype == torch.bfloat16
    set_inference_precision(diffusion, "float32")
    assert diffusion.autocast_dtype is None
    with pytest.raises(ValueError, match="precision"):
        set_inference_precision(resmlp, "fp8")


TTA_PAIRS = [("shape_003", "shape_005"), ("shape_004", "shape_005")]


@pytest.fixture(scope="module")
def tta_model(dataset, tmp_path_factory):
    """A (randomly initialised) ResMLP checkpoint on the synthetic dataset's SHOT."""
    from helpers import quick_config

    from surfmnet.methods.checkpoint import save_checkpoint

    path = tmp_path_factory.mktemp("tta") / "m.pt"
    torch.manual_seed(0)
    save_checkpoint(path, SURFMNet(SurfmnetConfig(k_eig=20, n_samples=200, n_blocks=1, in_dim=352)), None, 0,
                    quick_config(batch_size=1, n_samples=200))
    return path


def _evaluate(method, model, dataset, pairs, out, operator_paths=None, **spec):
    from surfmnet.evaluation.evaluate import evaluate_method

    _, caches, geodesics = dataset
    names = sorted({s for pair in pairs for s in pair})
    timing = evaluate_method(method, model, {n: caches[n] for n in names}, geodesics, pairs, out,
                             EvaluationSpec(**spec), progress=False, operator_paths=operator_paths)
    return timing, {f"{a}__{b}": (out / "maps" / f"{a}__{b}.txt").read_text() for a, b in pairs}


def test_zero_adaptation_steps_give_exactly_the_plain_maps(dataset, tta_model, tmp_path):
    _, plain = _evaluate("surfmnet_sub", tta_model, dataset, TTA_PAIRS, tmp_path / "plain")
    timing, adapted = _evaluate("surfmnet_sub_tta", tta_model, dataset, TTA_PAIRS, tmp_path / "tta", tta_steps=0)
    assert adapted == plain
    assert timing["tta"]["steps"] == 0 and timing["tta_seconds_per_pair"] is not None


def test_each_pair_adapts_from_the_trained_weights_whatever_came_before(dataset, tta_model, tmp_path):
    import csv
    import json

    kw = dict(tta_steps=2, tta_lr=1e-2, seed=3)
    timing, both = _evaluate("surfmnet_sub_tta", tta_model, dataset, TTA_PAIRS, tmp_path / "both", **kw)
    # pairs run sorted by target: shape_004's ran second above, after shape_003's adaptation; alone it runs first
    pair = TTA_PAIRS[1]
    _, alone = _evaluate("surfmnet_sub_tta", tta_model, dataset, [pair], tmp_path / "alone", **kw)
    assert alone == {k: v for k, v in both.items() if k == "__".join(pair)}
    _, plain = _evaluate("surfmnet_sub", tta_model, dataset, TTA_PAIRS, tmp_path / "plain")
    assert both != plain  # the adaptation did change the maps
    assert timing["tta"] == {"steps": 2, "lr": 1e-2, "batch_size": 1, "n_samples": 200}
    assert timing["tta_seconds_per_pair"] > 0
    assert json.loads((tmp_path / "plain" / "timing.json").read_text())["tta_seconds_per_pair"] is None
    with open(tmp_path / "both" / "pairs.csv") as fh:
        assert all(float(row["seconds_tta"]) > 0 for row in csv.DictReader(fh))


def test_the_diffusion_backbone_adapts_on_whole_shapes(dataset, tmp_path):
    from helpers import quick_config

    from surfmnet.methods.checkpoint import save_checkpoint
    from surfmnet.workflow.stages import build_operators

    _, caches, _ = dataset
    pairs = [("shape_004", "shape_005")]
    operators = {n: tmp_path / f"{n}.ops.h5" for n in pairs[0]}
    for name, path in operators.items():
        build_operators(caches[name], path)
    torch.manual_seed(0)
    config = SurfmnetConfig(backbone="diffusion", n_blocks=1, width=8, out_dim=8, diffusion_k=20, k_eig=20,
                            n_samples=0, in_dim=100, enabled=(True, True, True, False))
    save_checkpoint(tmp_path / "m.pt", SURFMNet(config), None, 0,
                    quick_config(batch_size=1, n_samples=0, descriptor="wks"))
    kw = dict(operator_paths=operators)
    _, plain = _evaluate("diffusion_sub", tmp_path / "m.pt", dataset, pairs, tmp_path / "plain", **kw)
    _, zero = _evaluate("diffusion_sub_tta", tmp_path / "m.pt", dataset, pairs, tmp_path / "zero", tta_steps=0, **kw)
    timing, _ = _evaluate("diffusion_sub_tta", tmp_path / "m.pt", dataset, pairs, tmp_path / "tta", tta_steps=1, **kw)
    assert zero == plain and timing["tta"]["n_samples"] == 0


def test_icp_in_a_larger_basis_reads_the_map_there_first(perm_pair):
    """``icp_k`` above the map's K: the point map of the small C_21 is read as a functional map in icp_k
    eigenfunctions (C_21 = Phi_1^+ Phi_2[p2p_12]) and ICP runs there, so an exact small map of a permuted
    copy becomes the exact full one, diag(signs); at or below the map's K, icp_k changes nothing."""
    import numpy as np

    from surfmnet.evaluation.evaluate import EvalShape, refined_map
    from surfmnet.fmap.convert import p2p_from_fmap
    from surfmnet.fmap.refine import icp_refine

    p = perm_pair
    s1 = EvalShape("s1", p["evecs_1"], p["mass_1"], p["feats_1"], None)
    s2 = EvalShape("s2", p["evecs_2"], p["mass_2"], p["feats_2"], None)
    p2p_12_true = np.argsort(p["perm"])  # shape 2's vertex j is shape 1's perm[j]
    k0, k = 8, p["evecs_1"].shape[1]
    rng = np.random.default_rng(1)
    C0 = np.diag(p["signs"][:k0]) + 0.35 * rng.standard_normal((k0, k0))  # C_21: a noisy small map
    small = EvaluationSpec(icp_samples=None, icp_k=None)  # ICP at the map's K
    C_small, p2p_small = refined_map(C0, s1, s2, "icp", small)
    np.testing.assert_allclose(C_small, icp_refine(C0, s2.evecs, s1.evecs, n_iters=small.icp_iters))
    for same in (k0, k0 - 2):  # icp_k at or below the map's K: as without it
        C_same, p2p_same = refined_map(C0, s1, s2, "icp", EvaluationSpec(icp_samples=None, icp_k=same))
        np.testing.assert_array_equal(C_same, C_small)
        np.testing.assert_array_equal(p2p_same, p2p_small)
    # no iterations: the lifted map itself, against a least-squares solve written out here
    C_lift, _ = refined_map(C0, s1, s2, "icp", EvaluationSpec(icp_samples=None, icp_k=k, icp_iters=0))
    p2p_0 = p2p_from_fmap(C0, s2.evecs, s1.evecs)
    expected = np.linalg.lstsq(s1.evecs[:, :k], s2.evecs[p2p_0, :k], rcond=None)[0]
    assert C_lift.shape == (k, k)
    np.testing.assert_allclose(C_lift, expected, atol=1e-8)
    # an exact small map of the permuted copy: the full-size map comes out exact
    C_full, p2p_full = refined_map(np.diag(p["signs"][:k0]), s1, s2, "icp",
                                   EvaluationSpec(icp_samples=None, icp_k=k))
    np.testing.assert_array_equal(p2p_full, p2p_12_true)
    np.testing.assert_allclose(C_full, np.diag(p["signs"]), atol=1e-6)


def test_each_point_map_read_out_recovers_a_permuted_copy(perm_pair):
    """Shape 2 is shape 1 with its vertices permuted and its eigenvectors' signs flipped, and the same descriptors:
    ``features`` and ``induced`` both give the true map, ``induced`` through C_21 = diag(signs); ``fmap`` takes
    the solved map it is handed (here the true one), and the other two never call the solve."""
    import numpy as np

    from surfmnet.evaluation.evaluate import EvalShape, network_maps

    p = perm_pair
    s1 = EvalShape("s1", p["evecs_1"], p["mass_1"], p["feats_1"], None, learned=p["feats_1"])
    s2 = EvalShape("s2", p["evecs_2"], p["mass_2"], p["feats_2"], None, learned=p["feats_2"])
    p2p_12_true = np.argsort(p["perm"])
    k = 12

    def refuse():
        raise AssertionError("the solve is the fmap read-out's alone")

    for point_map in ("features", "induced"):
        C_21, p2p_12 = network_maps(s1, s2, point_map, k, refuse)
        np.testing.assert_array_equal(p2p_12, p2p_12_true)
        np.testing.assert_allclose(C_21, np.diag(p["signs"][:k]), atol=1e-8)
    C_21, p2p_12 = network_maps(s1, s2, "fmap", k, lambda: np.diag(p["signs"][:k]))
    np.testing.assert_array_equal(p2p_12, p2p_12_true)
    with pytest.raises(ValueError, match="point_map"):
        network_maps(s1, s2, "soft", k, refuse)


def test_the_induced_read_out_band_limits_a_noisy_feature_map():
    """Smooth descriptors (coordinates and their products) with noise on shape 2, a permuted copy of shape 1,
    scatter the features' map; its functional map in 12 eigenfunctions, read back, is nearly the true map."""
    import numpy as np
    from helpers import deformed_sphere

    from surfmnet.evaluation.evaluate import EvalShape, network_maps

    rng = np.random.default_rng(0)
    v, _, _, evecs, mass = deformed_sphere()
    perm = rng.permutation(len(v))  # shape 2's vertex j is shape 1's perm[j]
    feats = np.concatenate([v, v**2, v[:, [0]] * v[:, [1]]], axis=1)
    noisy = feats[perm] + 0.4 * rng.standard_normal((len(v), feats.shape[1])) * feats.std(axis=0)
    s1 = EvalShape("s1", evecs, mass, feats, None, learned=feats)
    s2 = EvalShape("s2", evecs[perm], mass[perm], noisy, None, learned=noisy)
    truth, verts_2 = np.argsort(perm), v[perm]
    error = lambda p2p: np.linalg.norm(verts_2[p2p] - verts_2[truth], axis=1).mean()  # noqa: E731
    _, p2p_features = network_maps(s1, s2, "features", 12, None)
    _, p2p_induced = network_maps(s1, s2, "induced", 12, None)
    assert np.mean(p2p_features == truth) < 0.5  # the noise does scatter it
    assert error(p2p_induced) < 0.1 * error(p2p_features)


def test_the_evaluation_reads_each_backbones_point_map_as_its_spec_says(dataset, tta_model, tmp_path):
    """The ResMLP model's maps follow ``point_map_resmlp`` (``features``: the cosine nearest neighbours of its
    descriptors, computed here directly), not ``point_map_diffusion``; the read-out is recorded."""
    import numpy as np

    from surfmnet.evaluation.evaluate import learned_descriptors, load_test_shapes
    from surfmnet.fmap.convert import p2p_from_features
    from surfmnet.methods.checkpoint import load_model

    pair = TTA_PAIRS[0]
    timing_plain, plain = _evaluate("surfmnet_sub", tta_model, dataset, [pair], tmp_path / "plain")
    _, other = _evaluate("surfmnet_sub", tta_model, dataset, [pair], tmp_path / "other", point_map_diffusion="features")
    timing, read = _evaluate("surfmnet_sub", tta_model, dataset, [pair], tmp_path / "features",
                             point_map_resmlp="features")
    assert other == plain and read != plain
    assert (timing_plain["point_map"], timing["point_map"]) == ("fmap", "features")
    _, caches, _ = dataset
    model, _ = load_model(tta_model)
    shapes = load_test_shapes({n: caches[n] for n in pair}, model.config.k_eig, "shot", model.config.in_dim)
    learned = {n: learned_descriptors(model, s.feats, torch.device("cpu")) for n, s in shapes.items()}
    expected = p2p_from_features(learned[pair[1]], learned[pair[0]], dtype=np.float32)
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "features" / "maps" / f"{pair[0]}__{pair[1]}.txt"), expected)
