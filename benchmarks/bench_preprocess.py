"""Per-shape preprocessing timings on FAUST_r (or any folder of meshes).

    python benchmarks/bench_preprocess.py --n-shapes 5 [--data ../shared/data/FAUST_r] [--geodesics 2]

Prints seconds per shape for each step (load+normalise, Laplacian+eigenbasis K=120,
SHOT, WKS+HKS, all-pairs geodesics with the workflow's method, `preprocess.geodesics`'s defaults
(`--geodesics-method` for another) and the means. Goals per 5k-vertex shape on a 2-core machine:
eigenbasis <= 1.5 s, SHOT <= 0.5 s.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from surfmnet.geometry.descriptors import hks, shot, vertex_normals, wks
from surfmnet.geometry.geodesics import GEODESIC_METHODS, geodesic_distances
from surfmnet.geometry.mesh import find_mesh_files, load_mesh, normalise
from surfmnet.geometry.spectral import eigenbasis, laplacian
from surfmnet.specs import GeodesicsSpec, PreprocessSpec

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "FAUST_r"))
    parser.add_argument("--n-shapes", type=int, default=5)
    parser.add_argument("--k", type=int, default=120)
    parser.add_argument("--radius", type=float, default=PreprocessSpec().shot_radius, help="SHOT radius / sqrt(area)")
    parser.add_argument("--geodesics-method", default=GeodesicsSpec().method, choices=GEODESIC_METHODS)
    parser.add_argument("--geodesics", type=int, default=2, help="number of shapes to time all-pairs geodesics on")
    args = parser.parse_args()
    files = list(find_mesh_files(args.data).items())[: args.n_shapes]
    if not files:
        raise SystemExit(f"no meshes under {args.data}/off")
    # warm-up (numba JIT compilation is a one-off cost per process, reported separately)
    m = load_mesh(files[0][1])
    v, _, _ = normalise(m.verts, m.faces)
    t = time.perf_counter()
    shot(v[:500], m.faces[np.all(m.faces < 500, axis=1)], radius=args.radius)
    print(f"SHOT warm-up (JIT compile if any): {time.perf_counter() - t:.2f}s")
    header = f"{'shape':<14}{'V':>6}{'load':>8}{'eig':>8}{'SHOT':>8}{'WKS+HKS':>9}{'geod':>8}"
    print(header)
    rows = []
    for i, (name, path) in enumerate(files):
        t0 = time.perf_counter()
        mesh = load_mesh(path)
        verts, _, _ = normalise(mesh.verts, mesh.faces)
        t1 = time.perf_counter()
        L, mass = laplacian(verts, mesh.faces)
        evals, evecs = eigenbasis(L, mass, args.k)
        t2 = time.perf_counter()
        desc = shot(verts, mesh.faces, radius=args.radius, normals=vertex_normals(verts, mesh.faces))
        t3 = time.perf_counter()
        wks(evals, evecs)
        hks(evals, evecs)
        t4 = time.perf_counter()
        geod = float("nan")
        if i < args.geodesics:
            geodesic_distances(verts, mesh.faces, method=args.geodesics_method, radius=GeodesicsSpec().radius)
            geod = time.perf_counter() - t4
        row = [t1 - t0, t2 - t1, t3 - t2, t4 - t3, geod]
        rows.append(row)
        print(f"{name:<14}{len(verts):>6}" + "".join(f"{x:>8.2f}" if j != 3 else f"{x:>9.2f}" for j, x in enumerate(row)))
        assert desc.shape[1] == 352
    mean = np.nanmean(np.array(rows), axis=0)
    print(f"{'mean':<14}{'':>6}" + "".join(f"{x:>8.2f}" if j != 3 else f"{x:>9.2f}" for j, x in enumerate(mean)))
    print(f"total per shape (without geodesics): {mean[:4].sum():.2f}s")


if __name__ == "__main__":
    main()
