"""Restarts: the candidates' seeds and the choice, and a screened training that continues the chosen
candidate exactly (the same weights as a plain training of that seed), resumes without screening
again, and rejects a bad setting."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from helpers import quick_config

import surfmnet.methods.training as train_module
from surfmnet.methods import restarts
from surfmnet.methods.checkpoint import load_model
from surfmnet.methods.surfmnet import SurfmnetConfig
from surfmnet.methods.training import train

MODEL = dict(k_eig=30, n_samples=300)
SCHEDULE = dict(n_steps=12, restarts=3, restart_steps=5, checkpoint_every=4)


def test_candidate_seeds_start_with_the_runs_own():
    assert restarts.candidate_seeds(2, 3) == [2, 1002, 2002]
    assert restarts.candidate_seeds(0, 1) == [0]
    with pytest.raises(ValueError, match="restarts"):
        restarts.candidate_seeds(0, 0)


def test_choice_is_the_lowest_finite_score_and_ties_go_to_the_first():
    assert restarts.choose({0: 3.0, 1000: 1.0, 2000: 2.0}) == 1000
    assert restarts.choose({0: 1.0, 1000: 1.0}) == 0
    assert restarts.choose({0: math.nan, 1000: math.inf, 2000: 5.0}) == 2000
    with pytest.raises(FloatingPointError, match="finite"):
        restarts.choose({0: math.nan, 1000: math.inf})


def test_a_record_made_for_other_settings_is_not_used(tmp_path):
    path = tmp_path / "resume.restarts.json"
    restarts.write_record(path, {"key": {"train": {"lr": 1e-3}}, "scores": {"0": 1.0}, "seed": 0, "seconds": 1.0})
    assert restarts.read_record(path, {"train": {"lr": 1e-3}})["seed"] == 0
    assert restarts.read_record(path, {"train": {"lr": 2e-3}}) == {
        "key": {"train": {"lr": 2e-3}}, "scores": {}, "seed": None, "seconds": 0.0}


def test_settings_without_room_for_the_screening_are_refused():
    with pytest.raises(ValueError, match="restart_steps"):
        quick_config(n_steps=10, restarts=2, restart_steps=10)
    with pytest.raises(ValueError, match="restart_steps"):
        quick_config(n_steps=10, restarts=2)
    with pytest.raises(ValueError, match="restarts"):
        quick_config(restarts=0)


def _same_weights(path_a, path_b):
    model_a, _ = load_model(path_a)
    model_b, _ = load_model(path_b)
    for (name, pa), pb in zip(model_a.state_dict().items(), model_b.state_dict().values()):
        assert torch.equal(pa, pb), name


def test_the_lowest_scoring_candidate_goes_on_as_a_plain_training_of_its_seed(dataset, tmp_path, monkeypatch):
    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(4)]
    cfg = SurfmnetConfig(**MODEL)
    real = train_module.validation_loss
    scored = []

    def scores(model, batches, seed):  # the real scores (never negative), but the middle candidate's made -1
        scored.append(real(model, batches, seed))
        return -1.0 if len(scored) == 2 else scored[-1]

    monkeypatch.setattr(train_module, "validation_loss", scores)
    info = train(paths, tmp_path / "m.pt", tmp_path / "m.csv", cfg, quick_config(**SCHEDULE),
                 resume_path=tmp_path / "resume.pt", progress=False)
    assert info["seed"] == 1000 and info["restarts"]["seeds"] == [0, 1000, 2000]
    assert np.isfinite(scored).all() and len(set(scored)) == 3  # each candidate trained its own weights
    record = json.loads((tmp_path / "resume.restarts.json").read_text())
    assert record["seed"] == 1000 and list(record["scores"]) == ["0", "1000", "2000"]
    assert not any((tmp_path / f"resume.restart{r}.pt").exists() for r in range(3))  # dropped after the choice
    for r in range(3):
        assert len(np.genfromtxt(tmp_path / f"m.restart{r}.csv", delimiter=",", names=True)) == 5

    # the same weights and log as a training of seed 1000 that never screened
    monkeypatch.setattr(train_module, "validation_loss", real)
    train(paths, tmp_path / "plain.pt", tmp_path / "plain.csv", cfg, quick_config(n_steps=12, seed=1000,
                                                                                    checkpoint_every=4),
          progress=False)
    _same_weights(tmp_path / "m.pt", tmp_path / "plain.pt")
    log = np.genfromtxt(tmp_path / "m.csv", delimiter=",", names=True)
    plain = np.genfromtxt(tmp_path / "plain.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log["step"], np.arange(1, 13))
    np.testing.assert_array_equal(log["total"], plain["total"])
    assert load_model(tmp_path / "m.pt")[1]["train_config"]["seed"] == 1000


def test_an_interrupted_screened_training_resumes_without_screening_again(dataset, tmp_path, monkeypatch):
    _, caches, _ = dataset
    paths = [caches[f"shape_{i:03d}"] for i in range(4)]
    cfg, schedule = SurfmnetConfig(**MODEL), quick_config(**SCHEDULE)
    train(paths, tmp_path / "a.pt", tmp_path / "a.csv", cfg, schedule, resume_path=tmp_path / "ra.pt", progress=False)

    real_batch, real_score = train_module.sample_batch, train_module.validation_loss
    calls = {"batches": 0, "scores": 0}

    def interrupted(*args, **kwargs):
        calls["batches"] += 1
        if calls["batches"] == 3 * 5 + 5:  # the final run's 5th step (step 10), after its checkpoint of step 8
            raise KeyboardInterrupt
        return real_batch(*args, **kwargs)

    def counted(*args, **kwargs):
        calls["scores"] += 1
        return real_score(*args, **kwargs)

    monkeypatch.setattr(train_module, "sample_batch", interrupted)
    monkeypatch.setattr(train_module, "validation_loss", counted)
    with pytest.raises(KeyboardInterrupt):
        train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, schedule, resume_path=tmp_path / "rb.pt",
              progress=False)
    assert calls["scores"] == 3 and not (tmp_path / "b.pt").exists()
    (tmp_path / "b.csv").unlink()  # Snakemake deletes an interrupted job's outputs
    monkeypatch.setattr(train_module, "sample_batch", real_batch)
    info = train(paths, tmp_path / "b.pt", tmp_path / "b.csv", cfg, schedule, resume_path=tmp_path / "rb.pt",
                 progress=False)
    assert calls["scores"] == 3  # no candidate scored (or trained) again
    assert info["seed"] == load_model(tmp_path / "a.pt")[1]["extra"]["seed"]
    _same_weights(tmp_path / "a.pt", tmp_path / "b.pt")
    np.testing.assert_array_equal(np.genfromtxt(tmp_path / "b.csv", delimiter=",", names=True)["step"],
                                  np.arange(1, 13))


def test_a_monitored_screened_training_writes_one_column_per_header_field(dataset, tmp_path):
    import csv

    _, caches, _ = dataset
    train([caches[f"shape_{i:03d}"] for i in range(3)], tmp_path / "m.pt", tmp_path / "m.csv",
          SurfmnetConfig(**MODEL), quick_config(n_steps=6, restarts=2, restart_steps=2, monitor_every=2),
          progress=False)
    rows = list(csv.reader(open(tmp_path / "m.csv")))
    assert rows[0][-1] == "val_total" and {len(r) for r in rows} == {len(rows[0])}  # the candidate's rows too
    log = np.genfromtxt(tmp_path / "m.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log["step"][np.isfinite(log["val_total"])], [4, 6])  # after the screening


def test_without_a_resume_path_the_candidates_live_in_a_scratch_folder(dataset, tmp_path):
    _, caches, _ = dataset
    info = train([caches[f"shape_{i:03d}"] for i in range(3)], tmp_path / "m.pt", tmp_path / "m.csv",
                 SurfmnetConfig(**MODEL), quick_config(n_steps=6, restarts=2, restart_steps=2), progress=False)
    assert info["seed"] in (0, 1000) and info["steps"] == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "m.pt", "m.restart0.csv", "m.restart1.csv"]
