"""Supervised FMNet baseline: the soft error (analytic values, exact map, gradients), batches
sampled in correspondence, and a short training run that lowers the loss, loads for
evaluation and resumes exactly after an interruption."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import torch

import surfmnet.methods.fmnet as sup
from surfmnet.cache import read_h5, write_h5
from surfmnet.errors import InputError
from surfmnet.geometry.mesh import normalise
from surfmnet.geometry.spectral import eigenbasis, laplacian
from surfmnet.methods.checkpoint import load_model
from surfmnet.methods.fmnet import (
    GeodesicStore,
    load_corres,
    sample_supervised_batch,
    soft_correspondence,
    soft_error_loss,
    train_fmnet,
)
from surfmnet.methods.surfmnet import SurfmnetConfig
from surfmnet.methods.train_config import TrainConfig
from surfmnet.methods.train_data import load_shapes

N_SHAPES, K_CACHE = 4, 24


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny problems: one intra-op thread. On a loaded 2-core machine two spinning threads made
    a training step ~35x slower (0.04 s -> 1.5 s); the previous setting is restored after each test."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def deformed_sphere(subdivisions: int, amount: float) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere with an asymmetric (no reflective/rotational symmetry) smooth deformation, unit area."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(s.vertices, dtype=np.float64)
    x, y, z = v.T
    v = np.stack([1.4 * x + amount * y * y, 1.0 * y + 0.3 * amount * x * z, 0.7 * z + 0.25 * np.maximum(x, 0) ** 2],
                 axis=1)
    faces = np.asarray(s.faces, dtype=np.int64)
    return normalise(v, faces)[0], faces


def rigid(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    return Q, rng.normal(scale=0.1, size=3)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Four deformed, vertex-permuted, rigidly moved copies of one icosphere(3) (642 vertices).

    Template point i is base vertex i; shape s stores base vertex ``perm_s[j]`` as its vertex j,
    so ``corres_s = argsort(perm_s)``.
    """
    from surfmnet.geometry.descriptors import shot, vertex_normals
    from surfmnet.geometry.geodesics import geodesic_distances

    root = tmp_path_factory.mktemp("fmnet")
    caches, geodesics, perms = [], [], []
    for i in range(N_SHAPES):
        name = f"s{i}"
        verts, faces = deformed_sphere(3, 0.3 + 0.05 * i)
        perm = np.random.default_rng(i).permutation(len(verts))
        inv = np.argsort(perm)
        Q, t = rigid(100 + i)
        verts, faces = verts[perm] @ Q.T + t, inv[faces]
        L, mass = laplacian(verts, faces)
        evals, evecs = eigenbasis(L, mass, K_CACHE)
        desc = shot(verts, faces, radius=0.15, normals=vertex_normals(verts, faces))
        caches.append(root / f"{name}.h5")
        write_h5(caches[-1], {"verts": verts, "faces": faces.astype(np.int32), "mass": mass, "evals": evals,
                              "evecs": evecs, "shot": desc, "corres": inv.astype(np.int64)},
                 {"format_version": 1, "shape": name})
        geodesics.append(root / f"{name}.geod.h5")
        write_h5(geodesics[-1], {"dist": geodesic_distances(verts, faces, method="heat")}, {"format_version": 1, "shape": name})
        perms.append(perm)
    return caches, geodesics, perms


# ----------------------------------------------------------------------------- soft error


def test_soft_error_matches_hand_computed_values_and_the_authors_formula():
    # evecs_1 = I, C = I: P = evecs_2^T, written out explicitly
    P0 = np.array([[1.0, -2.0, 1.0], [0.0, 3.0, 1.0]])  # (n1=2, n2=3)
    D = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 1.5], [2.0, 1.5, 0.0]])  # (n2, n2), among target samples
    gt = np.array([0, 2])
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)[None]  # noqa: E731
    args = (t(np.eye(2)), t(np.eye(2)), t(P0.T), t(D), torch.as_tensor(gt)[None])
    # l1: rows |P| / sum = [1,2,1]/4 and [0,3,1]/4 against D[0] = [0,1,2] and D[2] = [2,1.5,0]
    assert soft_error_loss(*args, mode="l1").item() == pytest.approx(((0 + 2 + 2) / 4 + (0 + 4.5 + 0) / 4) / 2)
    # fmnet: rows P^2 / sum = [1,4,1]/6 and [0,9,1]/10 against squared distances
    expected = ((0 + 4 + 4) / 6 + (0 + 9 * 2.25 + 0) / 10) / 2
    assert soft_error_loss(*args).item() == pytest.approx(expected)
    # ... which is twice the authors' l2_loss(D * l2_normalize(|P|)) / (n B)
    P_norm = np.abs(P0) / np.linalg.norm(P0, axis=1, keepdims=True)
    tf_loss = 0.5 * np.sum((D[gt] * P_norm) ** 2) / 2
    assert soft_error_loss(*args).item() == pytest.approx(2 * tf_loss)
    # gt_2=None takes dist_2 rows as already aligned with the source samples
    assert soft_error_loss(args[0], args[1], args[2], t(D[gt])).item() == pytest.approx(expected)
    Q = soft_correspondence(args[0], args[1], args[2], mode="l1")[0].numpy()
    np.testing.assert_allclose(Q, np.abs(P0) / np.abs(P0).sum(1, keepdims=True))
    with pytest.raises(ValueError, match="mode"):
        soft_error_loss(*args, mode="softmax")
    with pytest.raises(ValueError, match="gt_2"):
        soft_error_loss(*args[:4], torch.tensor([[0, 3]]))


def _full_basis(verts, faces):
    L, mass = laplacian(verts, faces)
    evals, evecs = scipy.linalg.eigh(L.toarray(), np.diag(mass))  # all V eigenpairs, M-orthonormal
    return evecs, mass


def test_exact_map_has_zero_soft_error_and_beats_random_maps():
    from surfmnet.geometry.geodesics import geodesic_distances

    verts, faces = deformed_sphere(1, 0.3)  # 42 vertices: full eigenbasis
    perm = np.random.default_rng(0).permutation(len(verts))
    inv = np.argsort(perm)
    Q, t = rigid(1)
    verts_2, faces_2 = verts[perm] @ Q.T + t, inv[faces]
    phi_1, m_1 = _full_basis(verts, faces)
    phi_2, m_2 = _full_basis(verts_2, faces_2)
    dist_2 = geodesic_distances(verts_2, faces_2, method="heat")
    gt = inv  # vertex i of shape 1 is vertex inv[i] of shape 2
    T = lambda a: torch.as_tensor(a, dtype=torch.float64)[None]  # noqa: E731
    # pull-back of the map: (f o pi)(j) = f(perm[j]); C_12 = Phi_2^+ Pi Phi_1
    C_exact = phi_2.T @ (m_2[:, None] * phi_1[perm])
    for mode in ("fmnet", "l1"):
        loss = soft_error_loss(T(C_exact), T(phi_1), T(phi_2), T(dist_2), torch.as_tensor(gt)[None], mode=mode)
        assert loss.item() < 1e-6, mode
    P = soft_correspondence(T(C_exact), T(phi_1), T(phi_2))[0].numpy()
    np.testing.assert_array_equal(P.argmax(1), gt)

    # truncated basis K = 12: the true map is far better than random maps
    K = 12
    C_true = C_exact[:K, :K]
    rng = np.random.default_rng(0)
    args = (T(phi_1[:, :K]), T(phi_2[:, :K]), T(dist_2), torch.as_tensor(gt)[None])
    true_loss = soft_error_loss(T(C_true), *args).item()
    random_loss = min(soft_error_loss(T(rng.normal(size=(K, K))), *args).item() for _ in range(5))
    assert true_loss < 0.3 * random_loss, (true_loss, random_loss)


@pytest.mark.parametrize("mode", ["fmnet", "l1"])
def test_soft_error_gradcheck(mode):
    g = torch.Generator().manual_seed(0)
    B, n1, n2, K1, K2 = 2, 5, 6, 3, 4
    C = torch.randn(B, K2, K1, generator=g, dtype=torch.float64, requires_grad=True)
    e1 = torch.randn(B, n1, K1, generator=g, dtype=torch.float64, requires_grad=True)
    e2 = torch.randn(B, n2, K2, generator=g, dtype=torch.float64, requires_grad=True)
    D = torch.rand(B, n2, n2, generator=g, dtype=torch.float64)
    gt = torch.randint(n2, (B, n1), generator=g)
    assert torch.autograd.gradcheck(lambda c, a, b: soft_error_loss(c, a, b, D, gt, mode=mode), (C, e1, e2))


# ----------------------------------------------------------------------------- data


def test_geodesic_store_reads_unsorted_repeated_rows(dataset, tmp_path):
    caches, geodesics, perms = dataset
    full = [read_h5(p, ["dist"])[0]["dist"] for p in geodesics[:2]]
    rows, cols = np.array([5, 3, 5, 600, 0]), np.array([7, 7, 1])
    for budget in (0, 1 << 30):  # rows from disk / whole matrices cached
        store = GeodesicStore(geodesics[:2], n_vertices=[642, 642], cache_bytes=budget)
        for i in range(2):
            np.testing.assert_array_equal(store.block(i, rows, cols), full[i][np.ix_(rows, cols)])
        assert len(store._cache) == (2 if budget else 0)
    with pytest.raises(InputError, match="642x642 but its shape has 100"):
        GeodesicStore(geodesics[:1], n_vertices=[100])
    with pytest.raises(InputError, match="does not exist"):
        GeodesicStore([tmp_path / "nope.h5"])
    with pytest.raises(ValueError, match="rows"):
        GeodesicStore(geodesics[:1]).block(0, np.array([642]), cols)


def test_batches_are_sampled_in_correspondence(dataset):
    caches, geodesics, perms = dataset
    shapes = load_shapes(caches, 20, "shot", 352, torch.device("cpu"))
    corres = load_corres(caches)
    store = GeodesicStore(geodesics)
    batch = sample_supervised_batch(shapes, corres, store, 3, 50, torch.Generator().manual_seed(0))
    assert batch["feats_1"].shape == (3, 50, 352) and batch["evecs_2"].shape == (3, 50, 20)
    assert batch["dist_2"].shape == (3, 50, 50) and batch["gt_2"].shape == (3, 50)
    assert torch.all(batch["index_1"] != batch["index_2"])
    for b in range(3):
        a, c = int(batch["index_1"][b]), int(batch["index_2"][b])
        # recover the sampled vertices from their eigenvector rows, map both to base vertices: equal
        v1 = [int(torch.nonzero((shapes[a].evecs == e).all(1))[0]) for e in batch["evecs_1"][b]]
        v2 = [int(torch.nonzero((shapes[c].evecs == e).all(1))[0]) for e in batch["evecs_2"][b]]
        np.testing.assert_array_equal(perms[a][v1], perms[c][v2])
        torch.testing.assert_close(batch["feats_1"][b], shapes[a].feats[v1])
        np.testing.assert_allclose(batch["dist_2"][b].numpy(), store.block(c, v2, v2))
        assert np.all(np.diag(batch["dist_2"][b].numpy()) == 0)
        np.testing.assert_allclose(batch["mass_2"][b].numpy(), shapes[c].mass[v2].numpy() * 642 / 50, rtol=1e-6)


def test_missing_ground_truth_is_named(dataset, tmp_path):
    caches, geodesics, perms = dataset
    data, attrs = read_h5(caches[0])
    del data["corres"]
    write_h5(tmp_path / "nogt.h5", data, attrs)
    with pytest.raises(InputError, match="nogt.h5: cache has no ground truth"):
        load_corres([tmp_path / "nogt.h5"])


# ----------------------------------------------------------------------------- training

MODEL = dict(k_eig=20, n_blocks=3)


def quick(**kw) -> TrainConfig:
    base = dict(batch_size=2, n_steps=30, lr=1e-3, n_samples=200, checkpoint_every=5, seed=0, preset="test",
                device="cpu")
    base.update(kw)
    return TrainConfig(**base)


def test_training_lowers_loss_and_checkpoint_loads_for_evaluation(dataset, tmp_path):
    caches, geodesics, perms = dataset
    names = {f"s{i}": p for i, p in enumerate(geodesics)}  # geodesics may also be keyed by shape name
    info = train_fmnet(caches, names, tmp_path / "m.pt", tmp_path / "log.csv", SurfmnetConfig(**MODEL),
                       quick(lr=3e-3), progress=False)
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    assert list(log.dtype.names) == ["step", "seconds", "loss", "error"] and len(log) == 30
    # the soft error has a floor (~0.045 here: the K=20 soft map of the true C is spread out),
    # the hard error of its argmax does not
    assert log["loss"][-5:].mean() < 0.85 * log["loss"][:5].mean(), log["loss"]
    assert log["error"][-5:].mean() < 0.6 * log["error"][:5].mean(), log["error"]
    assert info["method"] == "fmnet" and info["device"] == "cpu"
    model, state = load_model(tmp_path / "m.pt")
    assert state["extra"]["method"] == "fmnet" and state["step"] == 30
    out = model.net(load_shapes(caches[:1], 20, "shot", 352, torch.device("cpu"))[0].feats[None])
    assert out.shape == (1, 642, 352) and torch.isfinite(out).all()


def test_interrupted_training_resumes_exactly(dataset, tmp_path, monkeypatch):
    caches, geodesics, perms = dataset
    cfg, tc = SurfmnetConfig(**MODEL), quick(n_steps=14)
    train_fmnet(caches, geodesics, tmp_path / "a.pt", tmp_path / "a.csv", cfg, tc, progress=False)

    real = sup.sample_supervised_batch
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt  # Ctrl-C during step 8: the checkpoint of step 5 survives
        return real(*args, **kwargs)

    monkeypatch.setattr(sup, "sample_supervised_batch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train_fmnet(caches, geodesics, tmp_path / "b.pt", tmp_path / "b.csv", cfg, tc,
                    resume_path=tmp_path / "resume.pt", progress=False)
    assert not (tmp_path / "b.pt").exists() and (tmp_path / "resume.pt").exists()
    monkeypatch.setattr(sup, "sample_supervised_batch", real)
    train_fmnet(caches, geodesics, tmp_path / "b.pt", tmp_path / "b.csv", cfg, tc,
                resume_path=tmp_path / "resume.pt", progress=False)

    model_a, _ = load_model(tmp_path / "a.pt")
    model_b, _ = load_model(tmp_path / "b.pt")
    for (name, pa), pb in zip(model_a.state_dict().items(), model_b.state_dict().values()):
        assert torch.equal(pa, pb), name
    log_a = np.genfromtxt(tmp_path / "a.csv", delimiter=",", names=True)
    log_b = np.genfromtxt(tmp_path / "b.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log_b["step"], np.arange(1, 15))  # no step lost or logged twice
    np.testing.assert_array_equal(log_a["loss"], log_b["loss"])
