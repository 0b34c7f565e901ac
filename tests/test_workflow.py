"""The Snakemake workflow: lint, dry runs, parameter-change reruns, and real runs on the
project's synthetic dataset (preprocessing only, then end to end)."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def small_config(**overrides) -> dict:
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config["datasets"]["synthetic"]["generator"] = {"n_shapes": 5, "n_vertices": 500, "seed": 0}
    config["datasets"]["synthetic"]["split"] = {"train": [0, 3], "test": [3, 5]}
    config["preprocess"]["k_eig"] = 40
    config["model"]["k_eig"] = 30
    config["train"]["preset"] = "smoke"
    config["datasets"]["synthetic"]["preset"] = "smoke"
    config["presets"]["smoke"] = {"batch_size": 2, "n_steps": 20, "lr": 1e-3, "n_samples": 300, "checkpoint_every": 10}
    config["evaluate"]["methods"] = ["surfmnet_sub", "surfmnet_sub_icp", "surfmnet_all", "surfmnet_all_zo",
                                     "fmap_basic", "fmap_ours_opt_all", "diffusion_sub_icp"]
    config["presets"]["smoke_diffusion"] = {"batch_size": 1, "n_steps": 20, "lr": 1e-3, "n_samples": 0,
                                            "checkpoint_every": 10}
    # the small shapes have fewer vertices than the default train_vertices: no decimated copies to plan
    config["diffusion"] = {**config["diffusion"], "preset": "smoke_diffusion", "train_vertices": None,
                           "model": {**config["diffusion"]["model"], "width": 32, "out_dim": 32, "n_blocks": 2,
                                     "diffusion_k": 40, "k_eig": 20}}
    config["evaluate"]["fmap_basic_iters"] = 10
    config["evaluate"]["fmap_k"] = None  # the preset's K: the small caches hold 40 eigenfunctions
    for key, value in overrides.items():
        config[key] = value
    return config


def make_project(tmp_path: Path, config: dict | None = None, with_package: bool = False) -> Path:
    """A working copy of the workflow with its own config, data and results folders (and, with
    ``with_package``, its own copy of the package, which the workflow then runs and hashes)."""
    shutil.copytree(REPO / "workflow", tmp_path / "workflow")
    if with_package:
        shutil.copytree(REPO / "surfmnet", tmp_path / "surfmnet", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "config.yaml").write_text(yaml.safe_dump(config or small_config()))
    (tmp_path / "data").mkdir()
    return tmp_path


def write_spheres(project: Path, folder: str, n: int, stem: str = "blob{i}") -> None:
    """``n`` icospheres as the meshes of ``data/<folder>/off/``, named by ``stem`` (formatted with ``i``)."""
    import trimesh

    off = project / "data" / folder / "off"
    off.mkdir(parents=True)
    for i in range(n):
        trimesh.creation.icosphere(2).export(off / f"{stem.format(i=i)}.off")


def snakemake(project: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    # the timeout guards against a hang, not a slow run: the studies' run took over 900 s on a loaded host
    proc = subprocess.run([*SNAKEMAKE, "--cores", "2", *args], cwd=project, capture_output=True, text=True,
                          timeout=3600)
    if check and proc.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


def planned_jobs(project: Path, *targets: str) -> dict[str, int]:
    """Job counts per rule from a dry run."""
    out = snakemake(project, "-n", *targets, "--quiet", "rules").stdout
    counts = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit() and parts[0] not in ("total", "job"):
            counts[parts[0]] = int(parts[1])
    return counts


def test_lint_is_clean(tmp_path):
    project = make_project(tmp_path)
    proc = snakemake(project, "--lint", check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Lints for" not in proc.stdout + proc.stderr


def test_dry_run_plans_every_stage(tmp_path):
    project = make_project(tmp_path)
    jobs = planned_jobs(project)
    assert jobs["synthetic_shape"] == 5 and jobs["prepare_mesh"] == 5 and jobs["spectral"] == 5
    assert jobs["cache"] == 5 and jobs["geodesics"] == 2  # test shapes only
    assert jobs["train"] == 2 and jobs["evaluate"] == 7 and jobs["report"] == 1 and jobs["train_diffusion"] == 1


def test_bad_config_is_rejected_with_a_clear_message(tmp_path):
    config = small_config()
    config["model"]["activation"] = "tanh"
    project = make_project(tmp_path, config)
    proc = snakemake(project, "-n", check=False)
    assert proc.returncode != 0
    assert "activation" in proc.stdout + proc.stderr


def test_unregistered_dataset_folder_gets_defaults(tmp_path):
    import trimesh

    project = make_project(tmp_path)
    (project / "data" / "mine" / "off").mkdir(parents=True)
    for i in range(3):
        s = trimesh.creation.icosphere(2)
        s.export(project / "data" / "mine" / "off" / f"blob{i}.off")
    jobs = planned_jobs(project, "results/mine")
    # no ground truth: no geodesics; train split = all shapes, so only the `all` model
    assert "geodesics" not in jobs and jobs["train"] == 1 and jobs["evaluate"] == 4


@pytest.mark.slow
def test_preprocessing_then_full_run_on_synthetic_data(tmp_path):
    def seeded_config():
        config = small_config()
        config["train"]["seeds"] = [0, 1]
        return config

    project = make_project(tmp_path, seeded_config(), with_package=True)
    snakemake(project, "results/cache/synthetic.done")
    caches = sorted((project / "results" / "cache" / "synthetic").glob("*.h5"))
    assert len(caches) == 5
    with h5py.File(caches[0]) as fh:
        for name, width in [("verts", 3), ("faces", 3), ("evecs", 40), ("shot", 352)]:
            assert fh[name].shape[1] == width
        assert fh["mass"].shape == (fh["verts"].shape[0],) and fh["evals"].shape == (40,)
        assert fh["wks"].shape[0] == fh["verts"].shape[0]
        assert fh.attrs["format_version"] == 1 and len(fh.attrs["source_sha256"]) == 64
        assert abs(fh["mass"][()].sum() - 1.0) < 1e-4
        np.testing.assert_allclose(np.linalg.norm(fh["shot"][()], axis=1), 1.0, atol=1e-4)
    # nothing left to do for the preprocessing target
    assert "Nothing to be done" in snakemake(project, "-n", "results/cache/synthetic.done").stdout

    # a descriptor parameter re-runs exactly the cache rule (not meshes or eigenbases)
    config = seeded_config()
    config["datasets"]["synthetic"]["preprocess"]["shot"]["radius"] = 0.2  # the dataset's own override
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    assert planned_jobs(project, "results/cache/synthetic.done") == {"cache": 5, "dataset_cache": 1}
    # an eigenbasis parameter re-runs spectral and cache
    config["datasets"]["synthetic"]["preprocess"]["shot"]["radius"] = 0.12
    config["preprocess"]["k_eig"] = 35
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    assert planned_jobs(project, "results/cache/synthetic.done") == {"spectral": 5, "cache": 5, "dataset_cache": 1}
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(seeded_config()))
    # editing a descriptor function re-runs exactly the cache rule; editing the eigen-solver, spectral too
    descriptors = project / "surfmnet" / "geometry" / "descriptors.py"
    original = descriptors.read_text()
    assert "def shot(" in original
    descriptors.write_text(original.replace("def shot(", "def shot(  # edited\n", 1))
    assert planned_jobs(project, "results/cache/synthetic.done") == {"cache": 5, "dataset_cache": 1}
    descriptors.write_text(original)
    spectral = project / "surfmnet" / "geometry" / "spectral.py"
    original = spectral.read_text()
    spectral.write_text(original.replace("def eigenbasis(", "def eigenbasis(  # edited\n", 1))
    assert planned_jobs(project, "results/cache/synthetic.done") == {"spectral": 5, "cache": 5, "dataset_cache": 1}
    spectral.write_text(original)
    assert "Nothing to be done" in snakemake(project, "-n", "results/cache/synthetic.done").stdout

    snakemake(project, "results/synthetic")
    out = project / "results" / "synthetic"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dataset"] == "synthetic" and summary["device"] == "cpu"
    assert set(summary["methods"]) == set(small_config()["evaluate"]["methods"])
    for method, stats in summary["methods"].items():
        assert stats["n_pairs"] == 1 and 0 <= stats["mean"] <= stats["p95"] <= stats["max"]
        # one model per seed for the methods that train; the statistics are means over the seeds
        seeds = [0] if method == "fmap_basic" else [0, 1]
        assert sorted(int(k) for k in stats["seeds"]) == seeds and stats["n_seeds"] == len(seeds)
        per_seed = [stats["seeds"][str(k)]["mean"] for k in seeds]
        assert np.isclose(stats["mean"], np.mean(per_seed))
        assert np.isclose(stats["mean_std"], np.std(per_seed, ddof=1) if len(seeds) > 1 else 0.0)
    assert (project / "results" / "models" / "synthetic" / "seed1" / "surfmnet_all.pt").is_file()
    rows = (out / "errors.csv").read_text().splitlines()
    assert rows[0].startswith("method,seed,") and any(r.startswith("surfmnet_sub,1,") for r in rows)
    assert "±" in (out / "table.md").read_text()
    for name in ("errors.csv", "curves.csv", "curves.png", "table.md", "runtime.md", "training_surfmnet_sub.png",
                 "training_diffusion_sub.png"):
        assert (out / name).is_file(), name
    # the training log carries each weighted term and, every `grad_norm_every` steps, its gradient norm
    log = (project / "results" / "models" / "synthetic" / "seed0" / "surfmnet_sub.csv").read_text().splitlines()
    assert log[0].startswith("step,seconds,total,E1,E2,E3,E4,E1_weighted") and "grad_E4" in log[0]
    assert log[1].split(",")[-1] != ""  # step 1 has its gradient norms
    # the result folder links the maps, it does not copy them
    assert (out / "maps" / "surfmnet_all").is_symlink()
    map_file = out / "maps" / "surfmnet_all" / "shape_003__shape_004.txt"
    p2p = np.loadtxt(map_file, dtype=np.int64)
    with h5py.File(project / "results" / "cache" / "synthetic" / "shape_003.h5") as fh:
        assert len(p2p) == fh["verts"].shape[0]
    with h5py.File(project / "results" / "cache" / "synthetic" / "shape_004.h5") as fh:
        assert p2p.min() >= 0 and p2p.max() < fh["verts"].shape[0]
    assert "Nothing to be done" in snakemake(project, "-n", "results/synthetic").stdout


def test_bad_mesh_fails_its_job_with_a_named_error_and_no_output(tmp_path):
    project = make_project(tmp_path)
    folder = project / "data" / "broken" / "off"
    folder.mkdir(parents=True)
    (folder / "bad.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n")
    proc = snakemake(project, "results/mesh/broken/bad.h5", check=False)
    assert proc.returncode != 0
    log = (project / "logs" / "broken" / "prepare_mesh" / "bad.log").read_text()
    assert "bad.off: vertex 1 has a NaN or infinite coordinate" in log
    assert "Traceback" not in log
    assert not (project / "results" / "mesh" / "broken" / "bad.h5").exists()


def test_a_non_manifold_mesh_is_preprocessed_by_default_with_a_warning_naming_it(tmp_path):
    """`preprocess.laplacian: auto` (the default): a mesh with an edge of three faces gets the robust Laplacian
    and its hybrid geodesics, where `cotan` would refuse it."""
    from conftest import write_off
    from helpers import with_fin

    from surfmnet.cache import read_h5
    from surfmnet.workflow.synthetic import make_shape

    project = make_project(tmp_path)
    (project / "data" / "finned" / "off").mkdir(parents=True)
    verts, faces, _ = make_shape(0, n_vertices=400, seed=0)
    write_off(project / "data" / "finned" / "off" / "fin.off", *with_fin(verts, faces))
    snakemake(project, "results/cache/finned/fin.h5", "results/geodesics/finned/fin.h5")
    log = (project / "logs" / "finned" / "spectral" / "fin.log").read_text()
    assert "fin.off: non-manifold" in log and "robust Laplacian" in log
    assert read_h5(project / "results" / "spectral" / "finned" / "fin.h5", [])[1]["params"]["laplacian_used"] == "robust"
    dist = read_h5(project / "results" / "geodesics" / "finned" / "fin.h5", ["dist"])[0]["dist"]
    assert dist.shape == (len(verts) + 1,) * 2 and np.all(np.isfinite(dist))


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGINT"])
def test_interrupted_run_resumes_without_redoing_finished_jobs(tmp_path, sig):
    import os
    import signal
    import time

    # 10 shapes on one core: after 3 caches land, 7 remain, each a job of a second or more (a Python
    # process start), far more than can finish between the check and the signal however loaded the
    # machine is
    config = small_config()
    config["datasets"]["synthetic"]["generator"]["n_shapes"] = 10
    config["datasets"]["synthetic"]["split"] = {"train": [0, 8], "test": [8, 10]}
    project = make_project(tmp_path, config)
    caches = project / "results" / "cache" / "synthetic"
    proc = subprocess.Popen([*SNAKEMAKE, "--cores", "1", "results/cache/synthetic.done"], cwd=project,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    while len(list(caches.glob("*.h5"))) < 2 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    while len(list(caches.glob("*.h5"))) < 3 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, getattr(signal, sig))
    proc.wait(timeout=120)
    existing = sorted((p.stat().st_mtime_ns, p) for p in caches.glob("*.h5"))
    # SIGKILL stops the run where it is; after SIGINT Snakemake shuts down on its own schedule and has
    # been seen (on a loaded machine) to finish the remaining jobs first: what must hold either way is
    # that nothing finished is redone and no file is half-written
    assert 3 <= len(existing) < 10 if sig == "SIGKILL" else 3 <= len(existing) <= 10
    # a job whose file landed just before the signal may not yet be recorded as finished by Snakemake
    # and is rightly redone: at most the newest (one core), 2 allowed; every older job must be kept
    finished = {p: m for m, p in existing[:-2]}
    for h5 in (project / "results").rglob("*.h5"):  # atomic writes: no half-written file anywhere
        with h5py.File(h5) as fh:
            assert fh.attrs["format_version"] == 1
    if sig == "SIGKILL":  # a killed Snakemake cannot release its lock
        snakemake(project, "--unlock")
    snakemake(project, "results/cache/synthetic.done")
    for path, mtime in finished.items():
        assert path.stat().st_mtime_ns == mtime, f"{path.name} was redone"
    assert len(list(caches.glob("*.h5"))) == 10
    assert "Nothing to be done" in snakemake(project, "-n", "results/cache/synthetic.done").stdout


@pytest.mark.slow
def test_studies_run_on_synthetic_data(tmp_path):
    config = small_config()
    # the studies train on `train` alone and select on validation pairs
    config["datasets"]["synthetic"]["generator"]["n_shapes"] = 7
    config["datasets"]["synthetic"]["split"] = {"train": [0, 3], "val": [3, 5], "test": [5, 7]}
    config["studies"] = {"n_pairs": None, "preset": None, "k_values": [10, 20], "correlation": {"snapshot_every": 5},
                         "texture": {"n_pairs": 1, "methods": ["surfmnet_sub", "surfmnet_all_zo"]}}
    config["studies"]["training"] = {"seconds": 3, "n_pairs": 1, "snapshots": 2, "preset": None,
                                     "variants": {"plain": {}, "identity_start": {"zero_init": True}}}
    cosine = {"n_steps": 10, "lr_schedule": "cosine", "warmup_steps": 2, "monitor_every": 5}
    config["studies"]["schedule"] = {"preset": None, "snapshot_every": 5, "variants": {
        "as_preset": {}, "cosine_monitored": cosine, "cosine_monitored_seed1": {**cosine, "seed": 1}}}
    config["studies"]["diffusion"] = {"n_steps": 4, "snapshot_every": 2, "variants": {
        "as_default": {}, "dropout_resolvent": {"dropout": 0.5, "fmap_mask": "resolvent", "snapshot_every": 3}}}
    config["presets"]["smoke"]["n_steps"] = 15
    project = make_project(tmp_path, config)
    studies = project / "results" / "studies" / "synthetic"
    targets = [str(studies.relative_to(project) / t) for t in
               ("ablation.md", "k_sensitivity.png", "correlation.png", "texture", "training.md", "schedule.md",
                "diffusion.md")]
    snakemake(project, *targets)
    ablation = (studies / "ablation.md").read_text()
    assert ablation.count("\n| E") == 9 and "| E1+E2+E3+E4 |" in ablation and "0.044" in ablation
    assert "Schedule: preset `smoke`: 15 steps x 2 pairs x 300 vertices, K = 30, 1 validation pairs." in ablation
    assert "rank correlation of our ordering with the paper's" in ablation and (studies / "ablation.png").exists()
    assert "| Mean at step 7 |" in ablation and "ordering at step 7 with the final one:" in ablation
    assert (studies / "k_sensitivity.csv").read_text().splitlines()[0] == "k,mean,p95,max"
    corr = json.loads((studies / "correlation.json").read_text())
    assert corr["steps"] == [5, 10, 15] and -1 <= corr["pearson_r"] <= 1
    training = (studies / "training.md").read_text()
    assert "| `plain` |" in training and "| `identity_start` |" in training and "3 s per variant" in training
    assert (studies / "training.png").is_file()
    assert (studies / "training.csv").read_text().splitlines()[0].startswith("variant,rank,mean")
    curve = json.loads((studies / "training" / "plain" / "curve.json").read_text())
    assert curve and all(0 <= p["mean"] < 1 for p in curve)  # snapshots by time: how many depends on load
    assert curve[-1]["step"] == 15 or curve[-1]["seconds"] >= 3  # the schedule or the budget ended it
    pictures = list((studies / "texture").glob("*.png"))
    assert [p.name for p in pictures] == ["shape_005__shape_006.png"]  # texture pictures show test pairs
    # the schedule study: each variant its own steps, snapshots by steps, the monitored one logs val_total
    schedule = (studies / "schedule.md").read_text()
    assert "# Schedule study: synthetic" in schedule and "each variant's own steps" in schedule
    rows = {r["variant"]: r for r in csv.DictReader(open(studies / "schedule.csv"))}
    assert set(rows) == {"as_preset", "cosine_monitored", "cosine_monitored_seed1"}
    assert rows["as_preset"]["steps"] == "15"
    # a variant's own seed trains it; the two seeds of one variant are summarised together
    from surfmnet.methods.checkpoint import load_checkpoint

    seeds = [load_checkpoint(studies / "schedule" / v / "model.pt")["train_config"]["seed"]
             for v in ("cosine_monitored", "cosine_monitored_seed1")]
    assert seeds == [0, 1] and "| `cosine_monitored` | 0, 1 | **" in schedule
    assert rows["cosine_monitored"]["steps"] == "10" and int(rows["cosine_monitored"]["model_step"]) in (5, 10)
    steps = [p["step"] for p in json.loads((studies / "schedule" / "as_preset" / "curve.json").read_text())]
    assert steps == [5, 10, 15]
    log = (studies / "schedule" / "cosine_monitored" / "train.csv").read_text().splitlines()
    assert log[0].endswith("val_total") and log[5].split(",")[-1] != ""  # the validation loss at step 5
    # the diffusion study: DiffusionNet variants at equal steps (the preset's budget does not apply)
    diffusion = (studies / "diffusion.md").read_text()
    assert "# Diffusion study: synthetic" in diffusion and "`diffusion_sub`, no refinement" in diffusion
    assert "preset `smoke_diffusion`" in diffusion and "K = 20, 4 steps), 4 steps per variant" in diffusion
    rows = {r["variant"]: r for r in csv.DictReader(open(studies / "diffusion.csv"))}
    assert set(rows) == {"as_default", "dropout_resolvent"} and {r["steps"] for r in rows.values()} == {"4"}
    def steps_of(variant):
        return [p["step"] for p in json.loads((studies / "diffusion" / variant / "curve.json").read_text())]

    assert steps_of("as_default") == [2, 4] and steps_of("dropout_resolvent") == [3, 4]  # its own snapshot_every
    trained = load_checkpoint(studies / "diffusion" / "dropout_resolvent" / "model.pt")["model_config"]
    assert (trained["backbone"], trained["dropout"], trained["fmap_mask"]) == ("diffusion", 0.5, "resolvent")

    # the captioned report of the studies (the command the README gives)
    snakemake(project, "--report", "report.html", *targets)
    html = (project / "report.html").read_text(errors="replace")
    assert "ablation.png" in html and "k_sensitivity.png" in html and "correlation.png" in html


def planned_inputs(proc_stdout: str) -> dict[str, list[str]]:
    """Every input file of the planned jobs of each rule, from a dry run's output."""
    out, rule = {}, None
    for line in proc_stdout.splitlines():
        if line.startswith(("rule ", "localrule ")):
            rule = line.split()[1].rstrip(":")
        elif line.strip().startswith("input:") and rule:
            out.setdefault(rule, []).extend(f.strip() for f in line.split(":", 1)[1].split(","))
    return out


def test_studies_select_on_validation_pairs_and_never_read_a_test_shape(tmp_path):
    config = small_config()
    config["datasets"]["synthetic"]["generator"]["n_shapes"] = 7
    config["datasets"]["synthetic"]["split"] = {"train": [0, 3], "val": [3, 5], "test": [5, 7]}
    config["studies"]["k_values"] = [10, 20]
    project = make_project(tmp_path, config)
    targets = [f"results/studies/synthetic/{t}" for t in ("ablation.md", "k_sensitivity.png", "correlation.png",
                                                          "training.md")]
    inputs = planned_inputs(snakemake(project, "-n", *targets).stdout)
    study_rules = {"train_variant", "evaluate_variant", "evaluate_snapshots", "correlation_study"}
    assert study_rules <= set(inputs)
    for rule in study_rules:
        files = inputs[rule]
        assert not [f for f in files if "shape_005" in f or "shape_006" in f], rule  # test shapes
    assert any("geodesics/synthetic/shape_003.h5" in f for f in inputs["evaluate_variant"])  # a validation shape
    # the variants train on `train` alone; the final `sub` model on train + val
    assert not [f for f in inputs["train_variant"] if "shape_003" in f or "shape_004" in f]
    final = planned_inputs(snakemake(project, "-n", "results/models/synthetic/seed0/surfmnet_sub.pt").stdout)
    assert sum("cache/synthetic/shape_00" in f for f in final["train"]) == 5
    # the supervised baseline's table model too: the published train split, with its ground truth
    fmnet = planned_inputs(snakemake(project, "-n", "results/models/synthetic/seed0/fmnet.pt").stdout)["train_fmnet"]
    for part in ("cache", "geodesics"):
        assert sorted(f for f in fmnet if f"{part}/synthetic/" in f) == \
            [f"results/{part}/synthetic/shape_{i:03d}.h5" for i in range(5)], part


def test_a_monitoring_preset_reads_the_validation_caches_and_others_do_not(tmp_path):
    config = small_config()
    config["datasets"]["synthetic"]["generator"]["n_shapes"] = 7
    config["datasets"]["synthetic"]["split"] = {"train": [0, 3], "val": [3, 5], "test": [5, 7]}
    target = "results/models/synthetic/seed0/surfmnet_all.pt"
    project = make_project(tmp_path, config)
    plain = planned_inputs(snakemake(project, "-n", target).stdout)["train"]
    config["presets"]["smoke"]["monitor_every"] = 5
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    monitored = planned_inputs(snakemake(project, "-n", target).stdout)["train"]
    assert sorted(monitored) == sorted([*plain, "results/cache/synthetic/shape_003.h5",
                                        "results/cache/synthetic/shape_004.h5"])
    # without a validation split a table's model monitors the shapes it trains on (no extra input)
    del config["datasets"]["synthetic"]["split"]["val"]
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    assert sorted(planned_inputs(snakemake(project, "-n", target).stdout)["train"]) == sorted(plain)


def test_a_datasets_diffusion_preset_replaces_the_global_one_for_its_diffusion_networks_only(tmp_path):
    """`datasets.<d>.diffusion_preset` schedules that dataset's DiffusionNet trainings: here a preset whose K
    (60) exceeds the 40 stored eigenpairs, so planning them fails naming it; another dataset keeps
    `diffusion.preset`, and the dataset's SURFMNet networks keep its `preset`."""
    config = small_config()
    config["datasets"]["twin"] = {**config["datasets"]["synthetic"], "path": "data/synthetic"}
    config["presets"]["smoke_diffusion_k60"] = {**config["presets"]["smoke_diffusion"], "k_eig": 60}
    config["datasets"]["synthetic"]["diffusion_preset"] = "smoke_diffusion_k60"
    project = make_project(tmp_path, config)
    proc = snakemake(project, "-n", "results/models/synthetic/seed0/diffusion_sub.pt", check=False)
    assert proc.returncode != 0 and "smoke_diffusion_k60" in proc.stdout + proc.stderr
    for target in ("results/models/synthetic/seed0/surfmnet_sub.pt", "results/models/twin/seed0/diffusion_sub.pt"):
        assert snakemake(project, "-n", target, check=False).returncode == 0, target
    config["datasets"]["synthetic"]["diffusion_preset"] = "nope"
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    proc = snakemake(project, "-n", check=False)
    assert proc.returncode != 0 and "datasets.synthetic.diffusion_preset" in proc.stdout + proc.stderr


def test_a_models_from_dataset_takes_the_presets_of_the_dataset_that_trained_its_networks(tmp_path):
    """A `models_from` dataset resolves `preset` from the dataset whose networks it evaluates, not from its own
    entry: `fmap_basic` (no network; K = the preset's when `evaluate.fmap_k` is unset) on it plans with the
    source's K, so a source preset whose K (60) exceeds the 40 stored eigenpairs fails naming that preset."""
    config = small_config()
    twin = {k: v for k, v in config["datasets"]["synthetic"].items() if k != "preset"}
    config["datasets"]["twin"] = {**twin, "path": "data/synthetic", "models_from": "synthetic", "split": {"test": [3, 5]}}
    config["presets"]["smoke_k60"] = {**config["presets"]["smoke"], "k_eig": 60}
    config["presets"]["smoke_k20"] = {**config["presets"]["smoke"], "k_eig": 20}
    for source_preset, plans in (("smoke_k20", True), ("smoke_k60", False)):
        config["datasets"]["synthetic"]["preset"] = source_preset
        project = make_project(tmp_path / source_preset, config)
        proc = snakemake(project, "-n", "results/eval/twin/seed0/fmap_basic", check=False)
        assert (proc.returncode == 0) == plans, proc.stdout + proc.stderr
        if not plans:
            assert "smoke_k60" in proc.stdout + proc.stderr


def test_studies_without_a_validation_split_name_the_key(tmp_path):
    project = make_project(tmp_path)  # small_config: train and test only
    proc = snakemake(project, "-n", "results/studies/synthetic/ablation.md", check=False)
    assert proc.returncode != 0 and "datasets.synthetic.split.val" in proc.stdout + proc.stderr


def test_overlapping_split_ranges_are_rejected(tmp_path):
    config = small_config()
    config["datasets"]["synthetic"]["split"] = {"train": [0, 3], "val": [2, 4], "test": [4, 5]}
    project = make_project(tmp_path, config)
    proc = snakemake(project, "-n", check=False)
    assert proc.returncode != 0 and "overlap" in proc.stdout + proc.stderr and "'synthetic'" in proc.stdout + proc.stderr


def test_cross_dataset_setting_trains_on_the_other_dataset(tmp_path):
    config = small_config()
    config["datasets"]["cross"] = {"path": "data/mine", "train_from": "synthetic", "ground_truth": "none"}
    project = make_project(tmp_path, config)
    write_spheres(project, "mine", 3)
    out = snakemake(project, "-n", "results/models/cross/seed0/surfmnet_sub.pt").stdout
    assert "results/cache/synthetic/shape_000.h5" in out and "results/cache/cross/blob0.h5" not in out


def test_a_cross_dataset_setting_over_another_folder_reuses_its_preprocessing(tmp_path):
    config = small_config()
    config["datasets"]["blobs"] = {"ground_truth": "identity", "split": {"train": [0, 2], "test": [2, 4]}}
    config["datasets"]["blobs_again"] = {"path": "data/blobs", "ground_truth": "identity", "models_from": "blobs",
                                         "split": {"test": [2, 4]}}
    config["datasets"]["blobs_finer"] = {**config["datasets"]["blobs_again"],
                                         "preprocess": {"geodesics": {"radius": 0.2}}}
    project = make_project(tmp_path, config)
    write_spheres(project, "blobs", 4)
    out = snakemake(project, "-n", "results/eval/blobs_again/seed0/surfmnet_all").stdout
    inputs = planned_inputs(out)
    assert "results/cache/blobs/blob2.h5" in inputs["evaluate"] and "results/geodesics/blobs/blob3.h5" in inputs["evaluate"]
    assert "results/mesh/blobs_again/" not in out and "results/cache/blobs_again/" not in out
    # another preprocessing setting is not the same files: that dataset builds its own
    out = snakemake(project, "-n", "results/eval/blobs_finer/seed0/surfmnet_all").stdout
    assert "results/geodesics/blobs_finer/blob3.h5" in planned_inputs(out)["evaluate"]


def test_a_study_of_a_train_from_dataset_trains_on_the_coarse_copies_and_scores_its_own_validation_pairs(tmp_path):
    config = small_config()
    split = {"train": [0, 3], "val": [3, 5], "test": [5, 6]}
    config["datasets"]["blobs"] = {"ground_truth": "identity", "split": split}
    config["datasets"]["blobs_coarse"] = {"path": "data/blobs", "ground_truth": "none", "split": split,
                                          "remesh": {"target_vertices": 100, "style": "decimated"}}
    config["datasets"]["blobs_trained_coarse"] = {"path": "data/blobs", "ground_truth": "identity", "split": split,
                                                  "train_from": "blobs_coarse"}
    project = make_project(tmp_path, config)
    write_spheres(project, "blobs", 6)
    out = snakemake(project, "-n", "results/studies/blobs_trained_coarse/diffusion/preset_900/curve.json").stdout
    inputs = planned_inputs(out)
    trained = inputs["train_variant"]
    # trains on the coarse train shapes and monitors the coarse validation shapes (preset_900 monitors)
    assert {f"results/{kind}/blobs_coarse/blob{i}.h5" for kind in ("cache", "operators") for i in range(5)} \
        <= set(trained)
    assert not [f for f in trained if "/blobs/" in f or "blobs_trained_coarse" in f]
    # scored on the full-resolution validation pairs, read from the files of the dataset over the same folder
    scored = inputs["evaluate_snapshots"]
    assert {"results/cache/blobs/blob3.h5", "results/geodesics/blobs/blob4.h5"} <= set(scored)
    assert not [f for f in scored if "blobs_coarse" in f]
    assert "blob5" not in out  # never a test shape


def planned_resources(proc_stdout: str) -> dict[str, dict[str, str]]:
    """The resources of the first planned job of each rule, from a dry run's output, with its
    ``threads`` (a dry run prints them only above one)."""
    out, rule = {}, None
    for line in proc_stdout.splitlines():
        if line.startswith(("rule ", "localrule ")):
            rule = line.split()[1].rstrip(":")
            threads = "1"
        elif line.strip().startswith("threads:") and rule and rule not in out:
            threads = line.split(":", 1)[1].strip()
        elif line.strip().startswith("resources:") and rule and rule not in out:
            out[rule] = dict(item.strip().split("=", 1) for item in line.split(":", 1)[1].split(",") if "=" in item)
            out[rule]["threads"] = threads
    return out


def test_documented_cluster_command_applies_the_cluster_profile(tmp_path):
    """`snakemake --profile workflow/profiles/slurm ...` (README) plans with the profile's resources,
    not the rules' local defaults, though the default workflow profile is loaded as well, and groups
    the per-shape preprocessing jobs."""
    project = make_project(tmp_path)
    proc = subprocess.run([*SNAKEMAKE, "--profile", "workflow/profiles/slurm", "-n", "results/synthetic"],
                          cwd=project, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    cluster = planned_resources(proc.stdout)
    assert cluster["train"]["mem_mb"] == "16000" and cluster["train"]["runtime"] == "240"
    assert cluster["train"]["gpu"] == "1" and cluster["train"]["threads"] == "4"
    assert cluster["evaluate"]["mem_mb"] == "8000" and cluster["geodesics"]["mem_mb"] == "4000"
    # the per-shape preprocessing of up to 50 shapes is one cluster job: here all 5 shapes
    assert proc.stdout.count("Group job preprocess") == 1
    local = planned_resources(snakemake(project, "-n", "results/synthetic").stdout)
    assert local["train"]["mem_mb"] == "4000" and "gpu" not in local["train"]
    # locally one thread per training, so that two trainings share two cores side by side
    assert local["train"]["threads"] == "1" and local["evaluate"]["threads"] == "2"


def test_config_defaults_come_from_the_schema_and_mistakes_name_the_key(tmp_path):
    config = small_config()
    del config["evaluate"]["icp_iters"]  # a default from the schema
    del config["studies"]
    project = make_project(tmp_path, config)
    assert planned_jobs(project)["evaluate"] == 7
    for key, value, expected in [
        ("train", {"preset": "nope"}, "train.preset"),
        ("evaluate", {"methods": ["surfmnet_sub", "magic"]}, "evaluate.methods[1]"),
        ("evaluate", {"fmap_k": 500}, "evaluate.fmap_k"),
        ("datasets", {"synthetic": {**config["datasets"]["synthetic"], "preprocess": {"shot": {"raduis": 0.1}}}},
         "'raduis' was unexpected"),
    ]:
        bad = small_config()
        bad[key] = {**bad[key], **value}
        if key == "evaluate" and "fmap_k" in value:
            bad["evaluate"]["methods"] = ["fmap_basic"]
        (project / "config" / "config.yaml").write_text(yaml.safe_dump(bad))
        proc = snakemake(project, "-n", check=False)
        assert proc.returncode != 0 and expected in proc.stdout + proc.stderr, (expected, proc.stderr[-1500:])


def test_a_datasets_preprocess_override_is_checked_and_gets_no_defaults():
    """`datasets.<d>.preprocess` takes the keys of `preprocess` (a typo is named), and validation
    fills in no defaults there: the override keeps only what it sets, merged over the global section."""
    from snakemake.exceptions import WorkflowError
    from snakemake.utils import validate

    from surfmnet.workflow.datasets import merge

    schema = str(REPO / "workflow" / "schemas" / "config.schema.yaml")
    config = small_config()
    config["preprocess"] = {"k_eig": 200}
    config["datasets"]["synthetic"]["preprocess"] = {"shot": {"radius": 0.1}}
    validate(config, schema)
    assert config["datasets"]["synthetic"]["preprocess"] == {"shot": {"radius": 0.1}}
    merged = merge(config["preprocess"], config["datasets"]["synthetic"]["preprocess"])
    assert merged["k_eig"] == 200 and merged["shot"] == {"radius": 0.1, "n_bins": 11}
    for typo, key in [({"k_eigs": 100}, "k_eigs"), ({"shot": {"raduis": 0.1}}, "raduis"),
                      ({"geodesics": {"method": "dijkstraa"}}, "dijkstraa")]:
        config = small_config()
        config["datasets"]["synthetic"]["preprocess"] = typo
        with pytest.raises(WorkflowError, match=key):
            validate(config, schema)


def test_presets_study_variants_and_diffusion_model_share_the_field_schemas():
    """A preset, a study variant and `diffusion.model` take the model and schedule fields of `$defs` (a typo or
    a bad value is named); a preset gets the schedule defaults, a variant none (it overrides its preset)."""
    from snakemake.exceptions import WorkflowError
    from snakemake.utils import validate

    schema = str(REPO / "workflow" / "schemas" / "config.schema.yaml")
    config = small_config()
    config["studies"] = {"schedule": {"variants": {"short": {"n_steps": 5, "k_eig": 20}}}}
    validate(config, schema)
    assert config["studies"]["schedule"]["variants"]["short"] == {"n_steps": 5, "k_eig": 20}
    assert config["presets"]["smoke"]["lr_schedule"] == "constant" and config["presets"]["smoke"]["patience"] == 0
    for section, bad, key in [
        ("variant", {"n_stpes": 5}, "n_stpes"),
        ("variant", {"lr_schedule": "linear"}, "linear"),
        ("preset", {"k_eigs": 20}, "k_eigs"),
        ("diffusion", {"widht": 64}, "widht"),
    ]:
        config = small_config()
        if section == "variant":
            config["studies"] = {"schedule": {"variants": {"v": bad}}}
        elif section == "preset":
            config["presets"]["smoke"].update(bad)
        else:
            config["diffusion"] = {"model": bad}
        with pytest.raises(WorkflowError, match=key):
            validate(config, schema)


#: the shipped config's deliberate departures from the schema's defaults (every other value it restates is the default)
SHIPPED_OVERRIDES = {
    "default_datasets": "the main job's dataset",
    "studies.texture.methods": "the figure shows more methods than the study's minimum",
    "studies.remeshing.datasets": "the meshings built from ../shared/data/FAUST",
    "studies.training.preset": "the training study's base preset",
}


def test_the_shipped_config_restates_schema_defaults_unchanged():
    """config/config.yaml spells out many defaults for its readers; each must be the schema's value, or a
    default could differ between a run with the shipped config and one with a user's shorter config."""
    from helpers import schema_defaults

    defaults = schema_defaults()
    shipped = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    differ = []

    def walk(value, default, path):
        if isinstance(value, dict) and isinstance(default, dict):
            for key in value.keys() & default.keys():
                walk(value[key], default[key], f"{path}.{key}" if path else key)
        elif value != default:
            differ.append(path)

    walk(shipped, defaults, "")
    assert sorted(differ) == sorted(SHIPPED_OVERRIDES)


def test_shipped_presets_are_step_bound():
    """No shipped preset ends on wall-clock time, so a seed trains the same model on a fast or a loaded machine
    (the training study's `seconds` budget is a study of time, set apart from the presets)."""
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    capped = {name: p["max_seconds"] for name, p in config["presets"].items() if p.get("max_seconds") is not None}
    assert capped == {}
    assert not [key for key in config["train"] if "seconds" in key]  # nor the FMNet baseline's schedule


def test_report_of_methods_without_training_needs_only_the_test_shapes(tmp_path):
    config = small_config()
    config["evaluate"]["methods"] = ["fmap_basic"]
    project = make_project(tmp_path, config)
    jobs = planned_jobs(project, "results/synthetic")
    assert "train" not in jobs and jobs["cache"] == 2 and jobs["evaluate"] == 1 and jobs["report"] == 1


def test_diffusion_methods_plan_operators_only_where_needed(tmp_path):
    config = small_config()
    config["evaluate"]["methods"] = ["diffusion_sub", "diffusion_all_icp", "fmap_basic"]
    config["diffusion"] = {"descriptor": "wks", "preset": "smoke", "train_vertices": None,
                           "model": {"backbone": "diffusion", "n_blocks": 2, "diffusion_k": 40, "k_eig": 20}}
    config["presets"]["smoke"]["n_samples"] = 0
    project = make_project(tmp_path, config)
    jobs = planned_jobs(project, "results/synthetic")
    # every shape is a training shape of diffusion_all; no SURFMNet model is trained
    assert jobs["operators"] == 5 and jobs["train_diffusion"] == 2 and "train" not in jobs
    assert jobs["evaluate"] == 3
    # the resmlp methods need no operators
    config["evaluate"]["methods"] = ["surfmnet_sub"]
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    assert "operators" not in planned_jobs(project, "results/synthetic")
    # a diffusion basis larger than what preprocessing stores is named, only where it is needed
    config["evaluate"]["methods"] = ["diffusion_sub"]
    config["diffusion"]["model"]["diffusion_k"] = 128
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    proc = snakemake(project, "-n", "results/synthetic", check=False)
    assert proc.returncode != 0 and "diffusion.model.diffusion_k" in proc.stdout + proc.stderr


def test_diffusion_train_vertices_trains_and_monitors_on_decimated_copies_and_evaluates_on_the_shapes(tmp_path):
    config = small_config()
    config["datasets"]["synthetic"]["generator"]["n_shapes"] = 7
    config["datasets"]["synthetic"]["split"] = {"train": [0, 3], "val": [3, 5], "test": [5, 7]}
    config["evaluate"]["methods"] = ["diffusion_sub", "surfmnet_sub"]
    config["presets"]["smoke_diffusion"]["monitor_every"] = 5
    config["diffusion"]["train_vertices"] = 300
    project = make_project(tmp_path, config)
    out = snakemake(project, "-n", "results/synthetic").stdout
    inputs = planned_inputs(out)
    copies = {f"results/{kind}/synthetic.decimated300/shape_00{i}.h5" for kind in ("cache", "operators")
              for i in range(5)}  # sub: train + val; the monitor: val
    assert copies <= set(inputs["train_diffusion"])
    assert not [f for f in inputs["train_diffusion"] if "/synthetic/" in f]
    assert not [f for f in inputs["train"] if "decimated" in f]  # SURFMNet trains on the shapes as they are
    assert not [f for f in inputs["evaluate"] if "decimated" in f]
    assert "shape_005" not in " ".join(f for f in out.splitlines() if "decimated300" in f)  # no test shape
    assert "results/mesh/synthetic.decimated300/shape_000.h5" in out  # each copy is preprocessed as a shape
    # a diffusion study variant sets its own, or null (the shapes as they are), or inherits the section's
    config["studies"]["diffusion"]["variants"] = {"coarse": {"train_vertices": 200},
                                                  "full": {"train_vertices": None}, "plain": {}}
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    out = snakemake(project, "-n", "results/studies/synthetic/diffusion/coarse/curve.json").stdout
    trained = planned_inputs(out)["train_variant"]
    assert "results/cache/synthetic.decimated200/shape_000.h5" in trained
    assert not [f for f in trained if "/synthetic/" in f or "decimated300" in f]
    out = snakemake(project, "-n", "results/studies/synthetic/diffusion/full/curve.json").stdout
    trained = planned_inputs(out)["train_variant"]
    assert "results/cache/synthetic/shape_000.h5" in trained and not [f for f in trained if "decimated" in f]
    out = snakemake(project, "-n", "results/studies/synthetic/diffusion/plain/curve.json").stdout
    assert "results/cache/synthetic.decimated300/shape_000.h5" in planned_inputs(out)["train_variant"]


def test_protocol_and_remeshing_studies_plan(tmp_path):
    config = small_config()
    config["evaluate"]["methods"] = ["surfmnet_sub"]
    config["studies"]["protocols"] = {"methods": ["surfmnet_sub"]}
    config["datasets"]["synthetic_graded"] = {"path": "data/other", "models_from": "synthetic",
                                              "ground_truth": "none", "remesh": {"target_vertices": 400,
                                                                                  "style": "graded"},
                                              "split": {"test": [3, 5]}}
    config["studies"]["remeshing"] = {"datasets": ["synthetic_graded"], "methods": ["surfmnet_sub"]}
    project = make_project(tmp_path, config)
    write_spheres(project, "other", 5, stem="shape_{i:03d}")
    jobs = planned_jobs(project, "results/studies/synthetic/protocols.md")
    assert jobs["geodesics_dijkstra"] == 2 and jobs["evaluate_ordered_pairs"] == 1 and jobs["protocol_study"] == 1
    out = snakemake(project, "-n", "results/studies/synthetic/remeshing.md").stdout
    jobs = planned_jobs(project, "results/studies/synthetic/remeshing.md")
    # one model (trained on synthetic), evaluated on both datasets; the remeshed copy trains nothing
    assert jobs["train"] == 1 and jobs["evaluate"] == 2 and jobs["remeshing_study"] == 1
    assert "results/models/synthetic_graded" not in out and "results/cache/synthetic_graded/shape_003.h5" in out


def test_tta_methods_reuse_the_trained_networks_and_bad_bases_are_named(tmp_path):
    config = small_config()
    config["evaluate"]["methods"] = ["surfmnet_sub", "surfmnet_sub_tta", "surfmnet_sub_tta_icp"]
    project = make_project(tmp_path, config, with_package=True)
    jobs = planned_jobs(project, "results/synthetic")
    assert jobs["train"] == 1 and jobs["evaluate"] == 3  # the adaptation trains no model of its own
    config["evaluate"]["methods"] = ["surfmnet_sub", "fmnet_tta"]
    (project / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    proc = snakemake(project, "-n", "results/synthetic", check=False)
    assert proc.returncode != 0 and "evaluate.methods[1]" in proc.stderr + proc.stdout
    assert "fmnet cannot take _tta" in proc.stderr + proc.stdout
