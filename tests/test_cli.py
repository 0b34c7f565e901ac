"""Tests of surfmnet.cli: `surfmnet match` on a user's pair, and its errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from helpers import quick_config

from surfmnet.methods.surfmnet import SurfmnetConfig
from surfmnet.methods.training import train

N_SHAPES, TEST = 6, ("shape_004", "shape_005")

MODEL = dict(k_eig=30, n_samples=300)





def test_cli_match(dataset, tmp_path):
    root, caches, geodesics = dataset
    train([caches["shape_000"], caches["shape_001"]], tmp_path / "m.pt", tmp_path / "l.csv",
          SurfmnetConfig(**MODEL), quick_config(n_steps=3), progress=False)
    src, tgt = root / "data" / "off" / "shape_004.off", root / "data" / "off" / "shape_005.off"
    out = tmp_path / "map.txt"
    proc = subprocess.run([sys.executable, "-m", "surfmnet.cli", "match", str(src), str(tgt), "--model",
                           str(tmp_path / "m.pt"), "-o", str(out), "--icp", "3"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "differ in topology" not in proc.stderr  # both are spheres
    p2p = np.loadtxt(out, dtype=np.int64)
    n_src = int(src.read_text().split("\n")[1].split()[0])
    n_tgt = int(tgt.read_text().split("\n")[1].split()[0])
    assert len(p2p) == n_src and 0 <= p2p.min() and p2p.max() < n_tgt
    # the features' read-out: the cosine nearest neighbours of the network's descriptors (no ICP here)
    for point_map in ("fmap", "features"):
        done = subprocess.run([sys.executable, "-m", "surfmnet.cli", "match", str(src), str(tgt), "--model",
                               str(tmp_path / "m.pt"), "-o", str(tmp_path / f"{point_map}.txt"), "--point-map",
                               point_map], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    read = {m: np.loadtxt(tmp_path / f"{m}.txt", dtype=np.int64) for m in ("fmap", "features")}
    assert len(read["features"]) == n_src and not np.array_equal(read["features"], read["fmap"])
    bad = subprocess.run([sys.executable, "-m", "surfmnet.cli", "match", str(src), str(tmp_path / "nope.off"),
                          "--model", str(tmp_path / "m.pt"), "-o", str(out)], capture_output=True, text=True)
    assert bad.returncode == 1 and "nope.off: file does not exist" in bad.stderr and "Traceback" not in bad.stderr



def test_cli_match_with_a_diffusion_model_agrees_with_the_workflow(dataset, tmp_path):
    from surfmnet.evaluation.evaluate import evaluate_method
    from surfmnet.workflow.stages import build_operators

    root, caches, geodesics = dataset
    ops = {}
    for name in ("shape_000", "shape_001", *TEST):
        ops[name] = tmp_path / f"{name}.ops.h5"
        build_operators(caches[name], ops[name])
    model = SurfmnetConfig(backbone="diffusion", n_blocks=2, width=16, out_dim=16, diffusion_k=40, k_eig=20,
                           n_samples=0, fmap_lambda=0.01, enabled=(True, True, True, False))
    train([caches["shape_000"], caches["shape_001"]], tmp_path / "m.pt", tmp_path / "l.csv", model,
          quick_config(n_steps=3, batch_size=1, n_samples=0, descriptor="wks"), progress=False,
          operator_paths=[ops["shape_000"], ops["shape_001"]])
    src, tgt = root / "data" / "off" / f"{TEST[0]}.off", root / "data" / "off" / f"{TEST[1]}.off"
    out = tmp_path / "map.txt"
    proc = subprocess.run([sys.executable, "-m", "surfmnet.cli", "match", str(src), str(tgt), "--model",
                           str(tmp_path / "m.pt"), "-o", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    evaluate_method("diffusion_sub", tmp_path / "m.pt", {n: caches[n] for n in TEST}, geodesics, [TEST],
                    tmp_path / "eval", progress=False, operator_paths=ops)
    workflow_map = np.loadtxt(tmp_path / "eval" / "maps" / f"{TEST[0]}__{TEST[1]}.txt", dtype=np.int64)
    # the same preprocessing and network on the fly: the same map up to float noise
    assert np.mean(np.loadtxt(out, dtype=np.int64) == workflow_map) > 0.95


def test_cli_matches_a_non_manifold_mesh_with_the_auto_laplacian(dataset, tmp_path):
    from conftest import write_off
    from helpers import with_fin

    from surfmnet.cli import match_laplacian
    from surfmnet.geometry.mesh import read_mesh_arrays

    root, caches, _ = dataset
    train([caches["shape_000"], caches["shape_001"]], tmp_path / "m.pt", tmp_path / "l.csv",
          SurfmnetConfig(**MODEL), quick_config(n_steps=3), progress=False)
    src = write_off(tmp_path / "finned.off", *with_fin(*read_mesh_arrays(root / "data" / "off" / f"{TEST[0]}.off")))
    tgt = root / "data" / "off" / f"{TEST[1]}.off"
    out = tmp_path / "map.txt"
    command = [sys.executable, "-m", "surfmnet.cli", "match", str(src), str(tgt), "--model", str(tmp_path / "m.pt"),
               "-o", str(out)]
    for extra in ([], ["--laplacian", "auto"]):  # auto is the default
        out.unlink(missing_ok=True)
        proc = subprocess.run(command + extra, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert "finned.off" in proc.stderr and "robust Laplacian" in proc.stderr  # the warning
        p2p = np.loadtxt(out, dtype=np.int64)
        assert len(p2p) == len(read_mesh_arrays(src)[0]) and p2p.max() < len(read_mesh_arrays(tgt)[0])
    refused = subprocess.run(command + ["--laplacian", "cotan"], capture_output=True, text=True)
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert "finned.off" in refused.stderr and "non-manifold" in refused.stderr and "--laplacian" in refused.stderr
    # auto keeps a model trained on the robust Laplacian on it; explicit choices are taken as asked
    assert match_laplacian("auto", "robust") == "robust" and match_laplacian("auto", "cotan") == "auto"
    assert match_laplacian("cotan", "robust") == "cotan" and match_laplacian("robust", "cotan") == "robust"


def test_cli_match_warns_when_the_shapes_differ_in_topology(dataset, tmp_path):
    """A target with a hole (one face removed: a disc, not a sphere) is matched, with a warning naming both."""
    from conftest import write_off

    from surfmnet.geometry.mesh import read_mesh_arrays

    root, caches, _ = dataset
    train([caches["shape_000"], caches["shape_001"]], tmp_path / "m.pt", tmp_path / "l.csv",
          SurfmnetConfig(**MODEL), quick_config(n_steps=3), progress=False)
    src = root / "data" / "off" / f"{TEST[0]}.off"
    verts, faces = read_mesh_arrays(root / "data" / "off" / f"{TEST[1]}.off")
    tgt = write_off(tmp_path / "holed.off", verts, faces[1:])
    out = tmp_path / "map.txt"
    proc = subprocess.run([sys.executable, "-m", "surfmnet.cli", "match", str(src), str(tgt), "--model",
                           str(tmp_path / "m.pt"), "-o", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f"{src} has genus 0 and 0 boundary loops, {tgt} genus 0 and 1 boundary loops" in proc.stderr
    p2p = np.loadtxt(out, dtype=np.int64)
    assert len(p2p) == len(read_mesh_arrays(src)[0]) and p2p.max() < len(verts)
