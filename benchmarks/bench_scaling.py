"""How preprocessing, evaluation and DiffusionNet training grow with vertex count (time, peak memory).

    python benchmarks/bench_scaling.py [--mesh ../shared/data/FAUST/off/tr_reg_000.off] [--sizes 5000 10000 20000]
                                       [--steps prepare eigen operators diffusion_step ...]

Each size is a FAUST mesh remeshed (pymeshlab) to that many vertices; each measurement
runs in a fresh subprocess so its peak RSS (ru_maxrss) is its own. Steps: mesh preparation,
eigenbasis (K=128), SHOT, all-pairs geodesics (the workflow's default method, written to HDF5 as it does),
the evaluation of one pair (fmap, p2p, geodesic error from the stored matrix), DiffusionNet's
operators, and one DiffusionNet training step (the `diffusion` section of config/config.yaml on WKS, a
pair of two copies of the shape: median seconds of 5 steps after 2 warm-up steps): as configured
(`sampled_step`: the coupling term on `coupling_samples` vertices), with the coupling term on every vertex
(`coupled_step`), and without it or the regularised solve (`diffusion_step`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]

STEP = textwrap.dedent("""
    import json, resource, sys, time
    import numpy as np
    step, work, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    from surfmnet.cache import read_h5, write_h5
    t = time.perf_counter()
    if step == "prepare":
        from surfmnet.geometry.mesh import load_mesh, normalise
        from surfmnet.geometry.remesh import remesh
        m = load_mesh(sys.argv[4])
        v, f = remesh(m.verts, m.faces, n)
        v, _, _ = normalise(v, f)
        write_h5(f"{work}/mesh.h5", {"verts": v, "faces": f}, keep_float64=["verts"])
    elif step == "eigen":
        from surfmnet.geometry.spectral import eigenbasis, laplacian
        d, _ = read_h5(f"{work}/mesh.h5", expected_version=None)
        L, M = laplacian(d["verts"], d["faces"])
        evals, evecs = eigenbasis(L, M, 128)
        write_h5(f"{work}/spec.h5", {"mass": M, "evals": evals, "evecs": evecs})
    elif step == "shot":
        from surfmnet.geometry.descriptors import shot
        d, _ = read_h5(f"{work}/mesh.h5", expected_version=None)
        from surfmnet.specs import PreprocessSpec
        desc = shot(d["verts"], d["faces"], radius=PreprocessSpec().shot_radius)
        write_h5(f"{work}/shot.h5", {"shot": desc})
    elif step == "geodesics":
        from surfmnet.geometry.geodesics import geodesic_distances
        from surfmnet.specs import GeodesicsSpec
        d, _ = read_h5(f"{work}/mesh.h5", expected_version=None)
        spec = GeodesicsSpec()
        dist = geodesic_distances(d["verts"], d["faces"], method=spec.method, subdivisions=spec.subdivisions,
                                  radius=spec.radius)
        write_h5(f"{work}/geod.h5", {"dist": dist})
    elif step == "evaluate":
        import torch
        from surfmnet.evaluation.metrics import geodesic_error
        from surfmnet.fmap.convert import p2p_from_fmap
        from surfmnet.fmap.layer import project, solve_fmap
        s, _ = read_h5(f"{work}/spec.h5", expected_version=None)
        f, _ = read_h5(f"{work}/shot.h5", expected_version=None)
        t_ = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))[None]
        A = project(t_(s["evecs"]), t_(s["mass"]), t_(f["shot"]))
        C = solve_fmap(A, A)[0].numpy()
        p2p = p2p_from_fmap(C, s["evecs"], s["evecs"])
        dist = read_h5(f"{work}/geod.h5", ["dist"], expected_version=None)[0]["dist"]
        corres = np.arange(len(p2p))
        geodesic_error(dist, p2p, corres, corres)
    elif step == "operators":
        from surfmnet.cache import write_operators
        from surfmnet.geometry.operators import gradient_operators, tangent_frames
        d, _ = read_h5(f"{work}/mesh.h5", expected_version=None)
        frames = tangent_frames(d["verts"], d["faces"])
        gx, gy = gradient_operators(d["verts"], d["faces"], frames)
        write_operators(f"{work}/ops.h5", gx, gy, frames, {})
    elif step in ("diffusion_step", "coupled_step", "sampled_step"):
        import dataclasses
        import torch
        from surfmnet.cache import read_operators
        from surfmnet.geometry.descriptors import wks
        from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
        from surfmnet.networks.diffusionnet import ShapeOperators, sparse_tensor
        from surfmnet.specs import PreprocessSpec
        torch.set_num_threads(int(sys.argv[5]))
        s, _ = read_h5(f"{work}/spec.h5", expected_version=None)
        gx, gy = read_operators(f"{work}/ops.h5")
        t_ = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))
        ops = ShapeOperators(t_(s["mass"]), t_(s["evals"]), t_(s["evecs"]), sparse_tensor(gx), sparse_tensor(gy))
        feats = t_(wks(s["evals"], s["evecs"], n_energies=PreprocessSpec.wks_energies))
        # the `diffusion` section of config/config.yaml (argv[6]); diffusion_step: the network and E1..E3 only;
        # coupled_step: + the coupling term on every vertex (a V x V soft map); sampled_step: the default
        from surfmnet.methods.train_config import configs_from_run
        from surfmnet.specs import RunSpec
        section = json.loads(sys.argv[6])
        variant = {"diffusion_step": {"fmap_lambda": 0.0, "coupling_weight": 0.0, "coupling_samples": 0},
                   "coupled_step": {"coupling_samples": 0}, "sampled_step": {}}[step]
        cfg, _ = configs_from_run(RunSpec.from_config(section["model"], section["preset"], variant, descriptor="wks",
                                                      device="cpu"))
        cfg = dataclasses.replace(cfg, in_dim=feats.shape[1])
        model = SURFMNet(cfg)
        opt = torch.optim.Adam(model.parameters(), 1e-3)
        batch = {f"{k}_{i}": v for i in "12" for k, v in (("feats", feats[None]), ("evecs", ops.evecs[None]),
                 ("mass", ops.mass[None]), ("evals", ops.evals[None]), ("ops", [ops]))}
        times = []
        for _ in range(7):
            t0 = time.perf_counter()
            out = model.loss(batch, torch.Generator().manual_seed(0))
            opt.zero_grad()
            out["total"].backward()
            opt.step()
            times.append(time.perf_counter() - t0)
        t = time.perf_counter() - float(np.median(times[2:]))
    seconds = time.perf_counter() - t
    print(json.dumps({"seconds": seconds, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
""")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default=str(REPO.parent / "shared" / "data" / "FAUST" / "off" / "tr_reg_000.off"))
    parser.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000])
    all_steps = ["prepare", "eigen", "shot", "geodesics", "evaluate", "operators", "diffusion_step", "coupled_step",
                 "sampled_step"]
    parser.add_argument("--steps", nargs="+", default=all_steps, choices=all_steps,
                        help="what to measure (each needs the steps its inputs come from, e.g. "
                        "diffusion_step: prepare eigen operators)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads of the training step")
    args = parser.parse_args()
    steps = args.steps
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    diffusion = json.dumps({"model": config["diffusion"]["model"],
                            "preset": config["presets"][config["diffusion"]["preset"]]})
    print(f"{'vertices':>9} " + " ".join(f"{s + ' s':>12}{'MB':>7}" for s in steps))
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as work:
            cells = []
            for step in steps:
                proc = subprocess.run([sys.executable, "-c", STEP, step, work, str(n), args.mesh, str(args.threads),
                                       diffusion],
                                      capture_output=True, text=True)
                if proc.returncode:
                    raise SystemExit(f"{step} at {n} vertices failed:\n{proc.stderr[-2000:]}")
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                cells.append(f"{r['seconds']:>12.2f}{r['peak_rss_mb']:>7.0f}")
            print(f"{n:>9} " + " ".join(cells), flush=True)


if __name__ == "__main__":
    main()
