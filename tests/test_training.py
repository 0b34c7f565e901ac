"""Training on the synthetic dataset: the loss and the geodesic error go down, runs are
reproducible, interrupted training resumes exactly; the logged learning rate and the
validation monitor (best model, early stopping)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import quick_config

from surfmnet.errors import InputError
from surfmnet.evaluation.evaluate import evaluate_method
from surfmnet.methods.checkpoint import load_model, save_checkpoint
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.methods.training import train
from surfmnet.specs import EvaluationSpec

N_SHAPES, TEST = 6, ("shape_004", "shape_005")

MODEL = dict(k_eig=30, n_samples=300)







def test_training_lowers_loss_and_geodesic_error(dataset, tmp_path):
    root, caches, geodesics = dataset
    train_paths = [caches[f"shape_{i:03d}"] for i in range(4)]
    info = train(train_paths, tmp_path / "m.pt", tmp_path / "log.csv", SurfmnetConfig(**MODEL),
                 quick_config(n_steps=60), progress=False)
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    assert len(log) == 60 and set(log.dtype.names) >= {"E1", "E2", "E3", "E4", "total"}
    assert log["total"][-10:].mean() < 0.7 * log["total"][:5].mean()
    assert info["device"] == "cpu"

    untrained = SURFMNet(SurfmnetConfig(**MODEL))
    save_checkpoint(tmp_path / "untrained.pt", untrained, None, 0, quick_config())
    test_caches = {n: caches[n] for n in TEST}
    errors = {}
    for tag in ("untrained", "m"):
        evaluate_method("surfmnet_sub", tmp_path / f"{tag}.pt", test_caches, geodesics, [TEST],
                        tmp_path / f"eval_{tag}", progress=False)
        errors[tag] = np.load(tmp_path / f"eval_{tag}" / "errors.npz")["errors"].mean()
    assert errors["m"] < 0.8 * errors["untrained"], errors


def test_same_seed_gives_identical_maps_and_interrupted_training_resumes_exactly(dataset, tmp_path, monkeypatch):
    root, caches, geodesics = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(4)]
    cfg = SurfmnetConfig(**MODEL)
    train(paths, tmp_path / "a.pt", tmp_path / "a.csv", cfg, quick_config(n_steps=25), progress=False)

    import surfmnet.methods.training as train_module

    real = train_module.sample_batch
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 17:
            raise KeyboardInterrupt  # like Ctrl-C in the middle of step 17
        return real(*args, **kwargs)

    monkeypatch.setattr(train_module, "sample_batch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, quick_config(n_steps=25),
              resume_path=tmp_path / "resume.pt", progress=False)
    assert not (tmp_path / "b.pt").exists() and (tmp_path / "resume.pt").exists()
    (tmp_path / "b.csv").unlink()  # Snakemake deletes an interrupted job's outputs, the log among them
    monkeypatch.setattr(train_module, "sample_batch", real)
    train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, quick_config(n_steps=25),
          resume_path=tmp_path / "resume.pt", progress=False)

    model_a, _ = load_model(tmp_path / "a.pt")
    model_b, _ = load_model(tmp_path / "b.pt")
    for (name, pa), pb in zip(model_a.state_dict().items(), model_b.state_dict().values()):
        assert torch.equal(pa, pb), name
    log = np.genfromtxt(tmp_path / "b.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log["step"], np.arange(1, 26))  # no step lost or logged twice
    assert np.all(np.diff(log["seconds"]) >= 0)  # one clock across the interruption
    log_a = np.genfromtxt(tmp_path / "a.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log["total"], log_a["total"])

    for tag in ("a", "b"):
        evaluate_method("surfmnet_all", tmp_path / f"{tag}.pt", {n: caches[n] for n in TEST}, geodesics, [TEST],
                        tmp_path / f"eval_{tag}", progress=False)
    map_a = (tmp_path / "eval_a" / "maps" / f"{TEST[0]}__{TEST[1]}.txt").read_text()
    assert map_a == (tmp_path / "eval_b" / "maps" / f"{TEST[0]}__{TEST[1]}.txt").read_text()


def test_incompatible_inputs_are_named(dataset, tmp_path):
    root, caches, geodesics = dataset
    (tmp_path / "junk.pt").write_bytes(b"garbage")
    with pytest.raises(InputError, match="junk.pt"):
        load_model(tmp_path / "junk.pt")
    with pytest.raises(InputError, match="does not exist"):
        load_model(tmp_path / "missing.pt")
    with pytest.raises(InputError, match="eigenfunctions but 60"):
        train([caches["shape_000"], caches["shape_001"]], tmp_path / "m.pt", tmp_path / "l.csv",
              SurfmnetConfig(k_eig=60), quick_config(n_steps=1), progress=False)


def test_pair_loss_vanishes_on_a_shape_matched_to_itself(dataset, tmp_path):
    from surfmnet.evaluation.study_runs import pair_losses

    _, caches, _ = dataset
    model = SURFMNet(SurfmnetConfig(**MODEL, in_dim=352))
    save_checkpoint(tmp_path / "m.pt", model, None, 0, quick_config())
    same, other = pair_losses(tmp_path / "m.pt", caches, [("shape_000", "shape_000"), ("shape_000", "shape_003")])
    # identical descriptors on both sides: C_12 = C_21 = I up to the solver's ridge, so E1..E4 ~ 0
    assert same < 1e-3 * other and other > 0


def test_optimised_maps_use_their_own_basis_size(dataset, tmp_path):
    import json

    _, caches, geodesics = dataset
    model = SURFMNet(SurfmnetConfig(**MODEL, in_dim=352))
    save_checkpoint(tmp_path / "m.pt", model, None, 0, quick_config())
    test_caches = {n: caches[n] for n in TEST}
    for method, k, expected in [("surfmnet_sub", 20, 30), ("fmap_ours_opt_sub", 20, 20), ("fmap_basic", 25, 25)]:
        out = tmp_path / method
        evaluate_method(method, None if method == "fmap_basic" else tmp_path / "m.pt", test_caches, geodesics,
                        [TEST], out, EvaluationSpec(fmap_k=k, fmap_basic_iters=3), progress=False)
        assert json.loads((out / "timing.json").read_text())["k_eig"] == expected, method



def test_auto_precision_training_records_the_resolved_precision(dataset, tmp_path, monkeypatch):
    import surfmnet.methods.devices as devices

    root, caches, geodesics = dataset
    monkeypatch.setattr(devices, "native_bf16", lambda device, cpuinfo=None: False)
    info = train([caches[f"shape_{i:03d}"] for i in range(3)], tmp_path / "m.pt", tmp_path / "log.csv",
                 SurfmnetConfig(**MODEL), quick_config(n_steps=2, precision="auto"), progress=False)
    assert info["precision"] == "float32"  # auto without native bf16
    assert load_model(tmp_path / "m.pt")[1]["extra"]["precision"] == "float32"


def test_cosine_schedule_logs_a_decreasing_learning_rate(dataset, tmp_path):
    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(3)]
    train(paths, tmp_path / "m.pt", tmp_path / "log.csv", SurfmnetConfig(**MODEL),
          quick_config(n_steps=6, lr_schedule="cosine", lr_min_fraction=0.1), progress=False)
    lr = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)["lr"]
    assert len(lr) == 6 and np.all(np.diff(lr) < 0)
    assert lr[-1] == pytest.approx(1e-4) and lr[0] > 0.9e-3
    train(paths, tmp_path / "c.pt", tmp_path / "c.csv", SurfmnetConfig(**MODEL), quick_config(n_steps=3),
          progress=False)
    assert "lr" not in np.genfromtxt(tmp_path / "c.csv", delimiter=",", names=True).dtype.names  # default columns


MONITOR = [f"shape_{i:03d}" for i in (3, 4, 5)]


def test_monitor_logs_the_validation_loss_and_keeps_the_best_model(dataset, tmp_path, monkeypatch):
    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(3)]
    monitor = [caches[n] for n in MONITOR]
    cfg = SurfmnetConfig(**MODEL)
    info = train(paths, tmp_path / "m.pt", tmp_path / "log.csv", cfg, quick_config(n_steps=12, monitor_every=3),
                 progress=False, monitor_paths=monitor, snapshot_dir=tmp_path / "snap", snapshot_every=3)
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    evaluated = np.isfinite(log["val_total"])
    np.testing.assert_array_equal(log["step"][evaluated], [3, 6, 9, 12])  # empty on the other steps
    best = int(log["step"][evaluated][np.argmin(log["val_total"][evaluated])])
    model, state = load_model(tmp_path / "m.pt")
    assert info["best_step"] == state["extra"]["best_step"] == best == state["step"]
    assert state["extra"]["best_val_total"] == pytest.approx(np.nanmin(log["val_total"]), rel=1e-5)
    snapshot, _ = load_model(tmp_path / "snap" / f"step_{best:06d}.pt")
    for (name, pa), pb in zip(model.state_dict().items(), snapshot.state_dict().values()):
        assert torch.equal(pa, pb), name  # the written model is the best one, not the last
    from matplotlib.figure import Figure

    from surfmnet.evaluation.report import plot_training_balance

    drawn = {}
    monkeypatch.setattr(Figure, "savefig", lambda fig, path: drawn.update(fig=fig))
    assert plot_training_balance(tmp_path / "balance.png", tmp_path / "log.csv", "m")
    val_line = [ln for ln in drawn["fig"].axes[0].lines if ln.get_label() == "validation loss"]
    assert len(val_line) == 1 and val_line[0].get_linestyle() == "--"
    np.testing.assert_array_equal(val_line[0].get_xdata(), [3, 6, 9, 12])
    # the monitor draws nothing from the training stream: the same losses as an unmonitored run
    train(paths, tmp_path / "u.pt", tmp_path / "u.csv", cfg, quick_config(n_steps=12), progress=False)
    unmonitored = np.genfromtxt(tmp_path / "u.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log["total"], unmonitored["total"])
    assert "val_total" not in unmonitored.dtype.names and "best_step" not in load_model(tmp_path / "u.pt")[1]["extra"]
    with pytest.raises(ValueError, match="two validation shapes"):
        train(paths, tmp_path / "x.pt", tmp_path / "x.csv", cfg, quick_config(n_steps=2, monitor_every=1),
              progress=False, monitor_paths=monitor[:1])


def test_without_validation_shapes_the_monitor_watches_the_training_shapes(dataset, tmp_path):
    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(3)]
    cfg, schedule = SurfmnetConfig(**MODEL), quick_config(n_steps=6, monitor_every=2)
    info = train(paths, tmp_path / "a.pt", tmp_path / "a.csv", cfg, schedule, progress=False)
    train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, schedule, progress=False, monitor_paths=paths)
    a, b = (np.genfromtxt(tmp_path / f"{x}.csv", delimiter=",", names=True) for x in "ab")
    assert np.isfinite(a["val_total"]).sum() == 3 and info["best_step"] in (2, 4, 6)
    # the same as naming the training shapes as the validation shapes
    np.testing.assert_array_equal(a["val_total"], b["val_total"])


def test_validation_shapes_among_the_training_shapes_are_not_read_again(dataset, tmp_path, monkeypatch):
    import shutil

    import surfmnet.methods.train_data as data_module

    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(3)]
    monitor = [paths[2], caches[MONITOR[0]], paths[1]]  # two of three are training shapes
    read = []
    real_read = data_module.read_cache
    monkeypatch.setattr(data_module, "read_cache", lambda path, **kw: read.append(Path(path)) or real_read(path, **kw))
    cfg, schedule = SurfmnetConfig(**MODEL), quick_config(n_steps=4, monitor_every=2)
    train(paths, tmp_path / "a.pt", tmp_path / "a.csv", cfg, schedule, progress=False, monitor_paths=monitor)
    assert read == [Path(p) for p in paths] + [Path(caches[MONITOR[0]])]  # only the one new shape is read
    # the reused shapes give the validation loss of freshly read copies of the same caches
    copies = []
    for index, path in enumerate(monitor):
        copies.append(tmp_path / f"copy_{index}.h5")
        shutil.copy(path, copies[-1])
    train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, schedule, progress=False, monitor_paths=copies)
    a, b = (np.genfromtxt(tmp_path / f"{x}.csv", delimiter=",", names=True) for x in "ab")
    assert np.isfinite(a["val_total"]).sum() == 2
    np.testing.assert_array_equal(a["val_total"], b["val_total"])


def test_patience_stops_training_when_the_validation_loss_gets_worse(dataset, tmp_path, monkeypatch):
    import surfmnet.methods.training as train_module

    _, caches, _ = dataset
    values = iter([3.0, 2.0, 2.5, 1.0])  # improves, improves, gets worse (patience 1: stop)
    monkeypatch.setattr(train_module, "validation_loss", lambda model, batches, seed: next(values))
    info = train([caches[f"shape_{i:03d}"] for i in range(3)], tmp_path / "m.pt", tmp_path / "log.csv",
                 SurfmnetConfig(**MODEL), quick_config(n_steps=40, monitor_every=2, patience=1), progress=False,
                 monitor_paths=[caches[n] for n in MONITOR])
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    assert info["steps"] == 6 and len(log) == 6 and info["stopped_early"]
    assert info["best_step"] == 4 and info["best_val_total"] == 2.0
    assert load_model(tmp_path / "m.pt")[1]["step"] == 4


def test_monitored_training_resumes_exactly(dataset, tmp_path, monkeypatch):
    import surfmnet.methods.training as train_module

    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(3)]
    kw = dict(progress=False, monitor_paths=[caches[n] for n in MONITOR])
    cfg, schedule = SurfmnetConfig(**MODEL), quick_config(n_steps=25, monitor_every=4, lr_schedule="cosine",
                                                          warmup_steps=5)
    info_a = train(paths, tmp_path / "a.pt", tmp_path / "a.csv", cfg, schedule, **kw)

    real = train_module.sample_batch
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 17:
            raise KeyboardInterrupt  # in the middle of step 17, after the checkpoint of step 10
        return real(*args, **kwargs)

    monkeypatch.setattr(train_module, "sample_batch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, schedule, resume_path=tmp_path / "resume.pt", **kw)
    (tmp_path / "b.csv").unlink()
    monkeypatch.setattr(train_module, "sample_batch", real)
    info_b = train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, schedule, resume_path=tmp_path / "resume.pt",
                   **kw)

    assert info_a["best_step"] == info_b["best_step"] and info_a["best_val_total"] == info_b["best_val_total"]
    model_a, _ = load_model(tmp_path / "a.pt")
    model_b, _ = load_model(tmp_path / "b.pt")
    for (name, pa), pb in zip(model_a.state_dict().items(), model_b.state_dict().values()):
        assert torch.equal(pa, pb), name
    log_a, log_b = (np.genfromtxt(tmp_path / f"{t}.csv", delimiter=",", names=True) for t in ("a", "b"))
    for column in ("step", "total", "lr", "val_total"):
        np.testing.assert_array_equal(log_a[column], log_b[column])
