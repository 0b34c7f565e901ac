"""How preprocessing and evaluation grow with vertex count (time and peak memory).

    python benchmarks/bench_scaling.py [--mesh ../shared/data/FAUST/off/tr_reg_000.off] [--sizes 5000 10000 20000]

Each size is a FAUST mesh remeshed (pymeshlab) to that many vertices; each measurement
runs in a fresh subprocess so its peak RSS (ru_maxrss) is its own. Steps: mesh preparation,
eigenbasis (K=120), SHOT, all-pairs geodesics (written to HDF5 as the workflow does),
and the evaluation of one pair (fmap, p2p, geodesic error from the stored matrix).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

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
        evals, evecs = eigenbasis(L, M, 120)
        write_h5(f"{work}/spec.h5", {"mass": M, "evecs": evecs})
    elif step == "shot":
        from surfmnet.geometry.descriptors import shot
        d, _ = read_h5(f"{work}/mesh.h5", expected_version=None)
        desc = shot(d["verts"], d["faces"], radius=0.05)
        write_h5(f"{work}/shot.h5", {"shot": desc})
    elif step == "geodesics":
        from surfmnet.geometry.geodesics import geodesic_distances
        d, _ = read_h5(f"{work}/mesh.h5", expected_version=None)
        write_h5(f"{work}/geod.h5", {"dist": geodesic_distances(d["verts"], d["faces"])})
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
    seconds = time.perf_counter() - t
    print(json.dumps({"seconds": seconds, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
""")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default=str(REPO.parent / "shared" / "data" / "FAUST" / "off" / "tr_reg_000.off"))
    parser.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000])
    args = parser.parse_args()
    steps = ["prepare", "eigen", "shot", "geodesics", "evaluate"]
    print(f"{'vertices':>9} " + " ".join(f"{s + ' s':>12}{'MB':>7}" for s in steps))
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as work:
            cells = []
            for step in steps:
                proc = subprocess.run([sys.executable, "-c", STEP, step, work, str(n), args.mesh],
                                      capture_output=True, text=True)
                if proc.returncode:
                    raise SystemExit(f"{step} at {n} vertices failed:\n{proc.stderr[-2000:]}")
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                cells.append(f"{r['seconds']:>12.2f}{r['peak_rss_mb']:>7.0f}")
            print(f"{n:>9} " + " ".join(cells), flush=True)


if __name__ == "__main__":
    main()
