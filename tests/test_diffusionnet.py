"""DiffusionNet backbone: invariances, gradient check, discretisation agnosticism, training."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from surfmnet.geometry.descriptors import wks
from surfmnet.geometry.mesh import normalise
from surfmnet.geometry.operators import gradient_operators
from surfmnet.geometry.spectral import eigenbasis, laplacian
from surfmnet.networks.diffusionnet import (
    DiffusionNet,
    LearnedTimeDiffusion,
    ShapeOperators,
    SpatialGradientFeatures,
    heat_diffusion,
    sparse_product,
    sparse_tensor,
)

K = 40


def _operators(verts, faces, k=K, frames=None):
    """WKS input and operators of a mesh, float64 (the network is run in double here)."""
    L, mass = laplacian(verts, faces)
    evals, evecs = eigenbasis(L, mass, k)
    grad_x, grad_y = gradient_operators(verts, faces, frames)
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    ops = ShapeOperators(t(mass), t(evals), t(evecs), sparse_tensor(grad_x).double(), sparse_tensor(grad_y).double())
    return t(wks(evals, evecs, n_energies=16)), ops


@pytest.fixture(scope="module")
def creature():
    from surfmnet.workflow.synthetic import make_shape

    verts, faces, corres = make_shape(1, n_vertices=700, seed=0)
    verts, _, _ = normalise(verts, faces)
    return verts, faces, corres


def _net(in_dim=16, seed=0):
    torch.manual_seed(seed)
    net = DiffusionNet(in_dim, width=32, out_dim=24, n_blocks=2, dropout=0.0).double()
    with torch.no_grad():  # non-trivial diffusion times, so the spectral path matters
        for block in net.blocks:
            block.diffusion.time.uniform_(0.0, 0.05)
    return net.eval()


def test_rigid_motion_leaves_wks_features_unchanged(creature):
    verts, faces, _ = creature
    net = _net()
    x, ops = _operators(verts, faces)
    rotation = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))[0]
    rotation *= np.linalg.det(rotation)  # a proper rotation
    x_moved, ops_moved = _operators(verts @ rotation.T + np.array([1.0, -2.0, 0.5]), faces)
    with torch.no_grad():
        out, out_moved = net(x, ops), net(x_moved, ops_moved)
    # the frames differ between the two (they come from a global axis): only the
    # complex-linear gradient features make this hold
    assert torch.allclose(out, out_moved, atol=1e-6 * out.abs().max())


def test_vertex_order_permutes_the_features(creature):
    verts, faces, _ = creature
    net = _net()
    perm = np.random.default_rng(4).permutation(len(verts))
    x, ops = _operators(verts, faces)
    x_p, ops_p = _operators(verts[perm], np.argsort(perm)[faces])
    with torch.no_grad():
        out, out_p = net(x, ops), net(x_p, ops_p)
    assert torch.allclose(out_p, out[perm], atol=1e-6 * out.abs().max())


def test_gradient_features_do_not_depend_on_the_tangent_frames():
    features = SpatialGradientFeatures(5).double()
    g_re, g_im = torch.randn(30, 5, dtype=torch.float64), torch.randn(30, 5, dtype=torch.float64)
    theta = torch.rand(30, 1, dtype=torch.float64) * 6.3  # rotate each vertex's frame by its own angle
    rotated = (torch.cos(theta) * g_re - torch.sin(theta) * g_im, torch.sin(theta) * g_re + torch.cos(theta) * g_im)
    with torch.no_grad():
        assert torch.allclose(features(g_re, g_im), features(*rotated), atol=1e-12)


def test_learned_diffusion_gradcheck(creature):
    verts, faces, _ = creature
    _, ops = _operators(verts, faces, k=12)
    x = torch.randn(len(verts), 3, dtype=torch.float64, requires_grad=True)
    times = torch.tensor([0.01, 0.05, 0.2], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda inp, t: heat_diffusion(inp, t, ops), (x, times), eps=1e-6, atol=1e-6)
    # the module diffuses with its (clamped) times
    diffusion = LearnedTimeDiffusion(3).double()
    with torch.no_grad():
        diffusion.time.copy_(times)
    assert torch.allclose(diffusion(x, ops), heat_diffusion(x, times, ops))


def test_sparse_product_is_torch_sparse_mm_with_its_gradient(creature):
    verts, faces, _ = creature
    _, ops = _operators(verts, faces, k=12)
    x = torch.randn(len(verts), 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda inp: sparse_product(ops.grad_x, ops.grad_x_t, inp), (x,), eps=1e-6,
                                    atol=1e-6)
    # float32, as in training: the same values and input gradient, to the bit
    grad_x = sparse_tensor(gradient_operators(verts, faces)[0])
    grad_x_t = ShapeOperators(*(t.float() for t in (ops.mass, ops.evals, ops.evecs)), grad_x, grad_x).grad_x_t
    x32 = torch.randn(len(verts), 5, requires_grad=True)
    weights = torch.randn(len(verts), 5)
    results = []
    for product in (lambda inp: torch.sparse.mm(grad_x, inp), lambda inp: sparse_product(grad_x, grad_x_t, inp)):
        x32.grad = None
        y = product(x32)
        (y * weights).sum().backward()
        results.append((y.detach(), x32.grad.clone()))
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])
    # the gradient is the transpose's product; the operator itself would give another (the check can fail)
    assert torch.allclose(torch.sparse.mm(grad_x_t, weights), results[1][1])
    assert not torch.allclose(torch.sparse.mm(grad_x, weights), results[1][1])


def test_network_gradients_are_those_of_torch_sparse_mm(creature, monkeypatch):
    verts, faces, _ = creature
    x, ops = _operators(verts, faces)
    grads = []
    for patched in (False, True):
        if patched:
            import surfmnet.networks.diffusionnet as module

            monkeypatch.setattr(module, "sparse_product", lambda A, A_t, inp: torch.sparse.mm(A, inp))
        net = _net()
        net(x, ops).square().sum().backward()
        grads.append([p.grad.clone() for p in net.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*grads))


def _fresh_net(in_dim=16, seed=0):
    """A network as constructed: every diffusion time at 0."""
    torch.manual_seed(seed)
    return DiffusionNet(in_dim, width=8, out_dim=6, n_blocks=2, dropout=0.0).double()


def test_diffusion_times_get_a_gradient_at_initialisation(creature):
    verts, faces, _ = creature
    x, ops = _operators(verts, faces)
    net = _fresh_net()
    assert all(bool((block.diffusion.time == 0).all()) for block in net.blocks)
    target = torch.randn(len(verts), 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    (net(x, ops) - target).square().sum().backward()
    for block in net.blocks:
        assert block.diffusion.time.grad is not None
        assert bool((block.diffusion.time.grad != 0).all()), block.diffusion.time.grad


def test_diffusion_times_move_under_adam(creature):
    """A student from zero times fits a teacher that diffuses: its times leave their floor."""
    verts, faces, _ = creature
    x, ops = _operators(verts, faces)
    teacher, student = _fresh_net(), _fresh_net()
    with torch.no_grad():
        for block in teacher.blocks:
            block.diffusion.time.fill_(0.05)
        target = teacher(x, ops)
    optimiser = torch.optim.Adam(student.parameters(), lr=1e-2)
    for _ in range(5):
        optimiser.zero_grad()
        (student(x, ops) - target).square().sum().backward()
        optimiser.step()
    for block in student.blocks:
        assert float(block.diffusion.time.detach().max()) > 1e-3, block.diffusion.time


def test_clamped_times_survive_a_state_dict_round_trip(creature):
    verts, faces, _ = creature
    x, ops = _operators(verts, faces)
    net = _fresh_net()
    with torch.no_grad():
        net.blocks[0].diffusion.time.copy_(torch.linspace(-0.1, 0.1, 8, dtype=torch.float64))
        out = net(x, ops)  # clamps the negative times to the floor
    assert float(net.blocks[0].diffusion.time.detach().min()) == LearnedTimeDiffusion.MIN_TIME
    copy = _fresh_net(seed=1)
    copy.load_state_dict(net.state_dict())
    assert set(net.state_dict()) == set(copy.state_dict())
    with torch.no_grad():
        assert torch.equal(copy(x, ops), out)


def test_bf16_autocast_trains_and_agrees_with_float32(creature):
    """Under bf16 autocast (``precision: bf16``) a step runs forward and backward, the output is
    float32's up to bf16 rounding, and every gradient points where float32's does."""
    verts, faces, _ = creature
    x, ops = _operators(verts, faces)
    ops32 = ShapeOperators(*(t.float() for t in (ops.mass, ops.evals, ops.evecs, ops.grad_x, ops.grad_y)))
    net = _net().float().train()
    target = torch.randn(len(verts), 24, generator=torch.Generator().manual_seed(2))
    results = []
    for dtype in (None, torch.bfloat16):
        net.zero_grad()
        with torch.autocast("cpu", dtype=dtype or torch.bfloat16, enabled=dtype is not None):
            out = net(x.float(), ops32)
        assert out.dtype == (torch.bfloat16 if dtype else torch.float32)
        (out.float() - target).square().mean().backward()
        results.append((out.detach().float(), {n: p.grad.clone() for n, p in net.named_parameters()}))
    (out_32, grads_32), (out_16, grads_16) = results
    assert float((out_16 - out_32).norm() / out_32.norm()) < 0.03
    for name, grad in grads_32.items():
        assert float(grad.norm()) > 0, name
        cosine = torch.nn.functional.cosine_similarity(grads_16[name].flatten(), grad.flatten(), dim=0)
        assert float(cosine) > 0.95, (name, float(cosine))


def test_dropout_is_random_in_training_only_and_zero_changes_nothing(creature):
    verts, faces, _ = creature
    x, ops = _operators(verts, faces)
    torch.manual_seed(0)
    net = DiffusionNet(16, width=8, out_dim=6, n_blocks=2, dropout=0.5).double()
    assert [m.p for m in net.modules() if isinstance(m, torch.nn.Dropout)] == [0.5] * 4
    with torch.no_grad():
        net.train()
        assert not torch.allclose(net(x, ops), net(x, ops))
        net.eval()
        assert torch.equal(net(x, ops), net(x, ops))
        zero = DiffusionNet(16, width=8, out_dim=6, n_blocks=2, dropout=0.0).double().train()
        assert torch.equal(zero(x, ops), zero(x, ops))  # p = 0: training mode draws nothing


def test_dropout_and_fmap_mask_travel_from_the_workflow_to_the_network():
    from surfmnet.methods.surfmnet import SURFMNet
    from surfmnet.methods.train_config import configs_from_run
    from surfmnet.specs import RunSpec

    preset = {"batch_size": 1, "n_steps": 1, "lr": 1e-3, "n_samples": 0}
    model = {**DIFFUSION, "dropout": 0.2, "fmap_mask": "resolvent"}
    del model["n_samples"]
    config, _ = configs_from_run(RunSpec.from_config(model, preset))
    assert config.dropout == 0.2 and config.fmap_mask == "resolvent"
    net = SURFMNet(config).net
    assert {m.p for m in net.modules() if isinstance(m, torch.nn.Dropout)} == {0.2}
    config, _ = configs_from_run(RunSpec.from_config(model, {**preset, "dropout": 0.0, "fmap_mask": "laplacian"}))
    assert config.dropout == 0.0 and config.fmap_mask == "laplacian"
    with pytest.raises(ValueError, match="dropout"):
        configs_from_run(RunSpec.from_config({**model, "dropout": 1.0}, preset))


def test_long_diffusion_tends_to_the_mean(creature):
    verts, faces, _ = creature
    _, ops = _operators(verts, faces, k=12)
    diffusion = LearnedTimeDiffusion(1).double()
    with torch.no_grad():
        diffusion.time.fill_(1e4)
    x = torch.as_tensor(verts[:, :1], dtype=torch.float64)
    mean = (ops.mass[:, None] * x).sum() / ops.mass.sum()
    assert torch.allclose(diffusion(x, ops), mean.expand_as(x), atol=1e-8)


def test_two_resolutions_give_agreeing_features():
    """The same creature remeshed at two densities: features agree at corresponding points, and the
    network adds no disagreement of its own to that of its (intrinsic) input."""
    from surfmnet.workflow.synthetic import make_shape

    net = _net()
    inputs, outputs, corres = [], [], []
    for n_vertices in (600, 1500):
        verts, faces, c = make_shape(2, n_vertices=n_vertices, seed=0, rigid=False)
        verts, _, _ = normalise(verts, faces)
        x, ops = _operators(verts, faces)
        with torch.no_grad():
            outputs.append(net(x, ops).numpy())
        inputs.append(x.numpy())
        corres.append(c)
    shuffle = np.random.default_rng(0).permutation(len(corres[1]))

    def disagreement(features):
        a, b = features[0][corres[0]], features[1][corres[1]]
        return np.linalg.norm(a - b, axis=1).mean() / np.linalg.norm(a - b[shuffle], axis=1).mean()

    assert disagreement(outputs) < 0.3
    assert disagreement(outputs) < 1.2 * disagreement(inputs)


# ----------------------------------------------------------------------------- training


DIFFUSION = dict(backbone="diffusion", n_blocks=2, width=32, out_dim=32, diffusion_k=40, k_eig=20, n_samples=0,
                 enabled=(True, True, True, False), e3_evals="normalised", weights=(1e3, 1e3, 1e3, 1e5))
TEST = ("shape_004", "shape_005")


@pytest.fixture(scope="module")
def operators(dataset, tmp_path_factory):
    from surfmnet.workflow.stages import build_operators

    root, caches, _ = dataset
    out = tmp_path_factory.mktemp("operators")
    paths = {}
    for name, cache in caches.items():
        paths[name] = out / f"{name}.h5"
        build_operators(cache, paths[name])
    return paths


def test_short_training_lowers_the_geodesic_error(dataset, operators, tmp_path):
    from helpers import quick_config

    from surfmnet.evaluation.evaluate import evaluate_method
    from surfmnet.methods.checkpoint import load_model, save_checkpoint
    from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
    from surfmnet.methods.training import train

    root, caches, geodesics = dataset
    names = [f"shape_{i:03d}" for i in range(4)]
    schedule = quick_config(n_steps=80, batch_size=1, n_samples=0, descriptor="wks", lr=2e-3)
    train([caches[n] for n in names], tmp_path / "m.pt", tmp_path / "log.csv", SurfmnetConfig(**DIFFUSION), schedule,
          progress=False, operator_paths=[operators[n] for n in names])
    model, state = load_model(tmp_path / "m.pt")
    assert model.config.backbone == "diffusion" and state["train_config"]["descriptor"] == "wks"
    torch.manual_seed(0)
    untrained = SURFMNet(SurfmnetConfig(**{**DIFFUSION, "in_dim": model.config.in_dim}))
    save_checkpoint(tmp_path / "untrained.pt", untrained, None, 0, schedule)
    errors = {}
    for tag in ("untrained", "m"):
        evaluate_method("diffusion_sub", tmp_path / f"{tag}.pt", {n: caches[n] for n in TEST}, geodesics, [TEST],
                        tmp_path / f"eval_{tag}", progress=False, operator_paths=operators)
        errors[tag] = np.load(tmp_path / f"eval_{tag}" / "errors.npz")["errors"].mean()
    assert errors["m"] < 0.8 * errors["untrained"], errors


def test_monitored_diffusion_training_reuses_the_training_shapes_operators(dataset, operators, tmp_path,
                                                                           monkeypatch):
    import shutil

    from helpers import quick_config

    import surfmnet.methods.train_data as data_module
    from surfmnet.methods.surfmnet import SurfmnetConfig
    from surfmnet.methods.training import train

    root, caches, _ = dataset
    names = [f"shape_{i:03d}" for i in range(3)]
    read = []
    real_read = data_module.read_operators
    monkeypatch.setattr(data_module, "read_operators",
                        lambda path, **kw: read.append(Path(path).stem) or real_read(path, **kw))
    schedule = quick_config(n_steps=2, batch_size=1, n_samples=0, descriptor="wks", monitor_every=1)
    kw = dict(progress=False, operator_paths=[operators[n] for n in names])
    monitored = ["shape_002", "shape_003"]
    train([caches[n] for n in names], tmp_path / "a.pt", tmp_path / "a.csv", SurfmnetConfig(**DIFFUSION), schedule,
          monitor_paths=[caches[n] for n in monitored], monitor_operator_paths=[operators[n] for n in monitored], **kw)
    assert read == names + ["shape_003"]  # shape_002's operators come from the training shapes
    copies = {}
    for n in monitored:  # the same files elsewhere: read afresh, the same validation loss
        copies[n] = (tmp_path / f"{n}_cache.h5", tmp_path / f"{n}_ops.h5")
        shutil.copy(caches[n], copies[n][0])
        shutil.copy(operators[n], copies[n][1])
    train([caches[n] for n in names], tmp_path / "b.pt", tmp_path / "b.csv", SurfmnetConfig(**DIFFUSION), schedule,
          monitor_paths=[copies[n][0] for n in monitored], monitor_operator_paths=[copies[n][1] for n in monitored],
          **kw)
    a, b = (np.genfromtxt(tmp_path / f"{x}.csv", delimiter=",", names=True) for x in "ab")
    assert np.isfinite(a["val_total"]).sum() == 2
    np.testing.assert_array_equal(a["val_total"], b["val_total"])


def test_diffusion_model_needs_its_operators(dataset, tmp_path):
    from surfmnet.evaluation.evaluate import evaluate_method
    from surfmnet.methods.checkpoint import save_checkpoint
    from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
    from surfmnet.methods.train_config import TrainConfig

    root, caches, geodesics = dataset
    save_checkpoint(tmp_path / "m.pt", SURFMNet(SurfmnetConfig(**{**DIFFUSION, "in_dim": 100})), None, 0,
                    TrainConfig(descriptor="wks", n_samples=0))
    with pytest.raises(ValueError, match="operator"):
        evaluate_method("diffusion_sub", tmp_path / "m.pt", {n: caches[n] for n in TEST}, geodesics, [TEST],
                        tmp_path / "eval", progress=False)
    with pytest.raises(ValueError, match="whole shapes"):
        SurfmnetConfig(**{**DIFFUSION, "n_samples": 500})


@pytest.fixture(scope="module")
def coupling_pair(dataset, operators):
    """Two synthetic shapes as the diffusion backbone's training inputs (K = 20, WKS, 40 diffusion eigenpairs)."""
    from surfmnet.methods.train_data import load_shapes

    root, caches, _ = dataset
    names = ["shape_000", "shape_001"]
    return load_shapes([caches[n] for n in names], 20, "wks", 100, torch.device("cpu"),
                       [operators[n] for n in names], 40)


def test_sampled_coupling_is_the_full_term_when_every_vertex_is_drawn(coupling_pair):
    from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
    from surfmnet.methods.train_data import sample_batch

    shapes = coupling_pair
    V = min(len(s.mass) for s in shapes)
    losses = {}
    for samples in (0, V, V // 2):
        torch.manual_seed(0)
        model = SURFMNet(SurfmnetConfig(**{**DIFFUSION, "in_dim": 100, "coupling_weight": 1.0,
                                           "coupling_samples": samples}))
        batch = sample_batch(shapes, 1, 0, torch.Generator().manual_seed(1))
        with torch.no_grad():
            losses[samples] = float(model.loss(batch, torch.Generator().manual_seed(2))["coupling"])
    # drawing V of V vertices is a permutation: the same term (the shapes differ in size by a few
    # vertices, so only the smaller one is complete)
    assert losses[V] == pytest.approx(losses[0], rel=0.2)
    assert np.isfinite(losses[V // 2]) and losses[V // 2] > 0


def test_sampled_coupling_draws_vertices_and_passes_gradients(coupling_pair):
    """coupling_samples < V: the term changes with the draw, stays near the full term on average,
    and its gradient reaches the network."""
    from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
    from surfmnet.methods.train_data import sample_batch

    shapes = coupling_pair
    V = min(len(s.mass) for s in shapes)
    models = {}
    for samples in (0, V // 3):
        torch.manual_seed(0)
        models[samples] = SURFMNet(SurfmnetConfig(**{**DIFFUSION, "in_dim": 100, "coupling_weight": 1.0,
                                                     "coupling_samples": samples}))
    batch = sample_batch(shapes, 1, 0, torch.Generator().manual_seed(1))
    with torch.no_grad():
        full = float(models[0].loss(batch, torch.Generator().manual_seed(2))["coupling"])
        sampled = [float(models[V // 3].loss(batch, torch.Generator().manual_seed(seed))["coupling"])
                   for seed in range(12)]
    assert len(set(sampled)) == len(sampled)  # every draw a different subset
    # an estimate of the full term (the softmax over a third of the vertices biases it a little)
    assert np.mean(sampled) == pytest.approx(full, rel=0.1)
    assert not any(value == full for value in sampled)
    model = models[V // 3]
    model.zero_grad()
    model.loss(batch, torch.Generator().manual_seed(3))["coupling"].backward()
    grads = [p.grad for p in model.net.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0

