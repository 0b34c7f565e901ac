"""Time surfmnet.geometry.descriptors (vertex_normals, shot, hks, wks) on FAUST_r shapes.

Example::

    python benchmarks/bench_descriptors.py --n-shapes 5

Each shape is centred and scaled to unit area (SHOT radius is therefore relative to
sqrt(area), as in the pipeline). The Laplace-Beltrami eigenbasis needed by HKS/WKS is
computed once per shape and reported separately ("eig"), it is not a descriptor cost.
Each timing is the best of ``--repeats`` runs, after one warm-up run on the first shape.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from surfmnet.geometry.descriptors import hks, shot, vertex_normals, wks  # noqa: E402
from surfmnet.geometry.mesh import normalise, read_mesh_arrays  # noqa: E402
from surfmnet.geometry.spectral import eigenbasis, laplacian  # noqa: E402
from surfmnet.specs import PreprocessSpec  # noqa: E402


def best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def unit_grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit square split into n x n cells, two triangles each: (n+1)^2 vertices, area 1."""
    xs = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    verts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return verts, faces


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-dir", type=Path, default=Path("/work/shared/data/FAUST_r"))
    ap.add_argument("--n-shapes", type=int, default=5)
    ap.add_argument("--radius", type=float, default=PreprocessSpec.shot_radius, help="SHOT radius (unit-area shapes)")
    ap.add_argument("--k", type=int, default=100, help="eigenpairs for HKS/WKS")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--grid", action="store_true",
                    help="also time SHOT on a flat 71 x 71 grid of unit area (5041 vertices, ~40 neighbours)")
    args = ap.parse_args(argv)

    files = sorted((args.data_dir / "off").glob("*.off"))[: args.n_shapes]
    if not files:
        print(f"no .off files under {args.data_dir / 'off'}", file=sys.stderr)
        return 1
    cols = ("normals", "shot", "hks", "wks")
    print(f"radius {args.radius}, k {args.k}, best of {args.repeats}")
    print(f"{'shape':<14}{'V':>6}{'nbrs':>7}{'eig':>8}" + "".join(f"{c:>9}" for c in cols))
    rows = []
    for n, path in enumerate(files):
        verts, faces = read_mesh_arrays(path)
        verts, _, _ = normalise(verts, faces)
        t0 = time.perf_counter()
        L, mass = laplacian(verts, faces)
        evals, evecs = eigenbasis(L, mass, args.k)
        t_eig = time.perf_counter() - t0
        if n == 0:  # warm-up: first-call costs (imports, page faults) are not steady state
            shot(verts, faces, args.radius)
        nbrs = np.mean(cKDTree(verts).query_ball_point(verts, args.radius, return_length=True))
        t = {
            "normals": best_time(lambda: vertex_normals(verts, faces), args.repeats),
            "shot": best_time(lambda: shot(verts, faces, args.radius), args.repeats),
            "hks": best_time(lambda: hks(evals, evecs, n_times=PreprocessSpec.hks_times), args.repeats),
            "wks": best_time(lambda: wks(evals, evecs, n_energies=PreprocessSpec.wks_energies), args.repeats),
        }
        rows.append(t)
        print(f"{path.stem:<14}{len(verts):>6}{nbrs:>7.1f}{t_eig:>8.2f}" + "".join(f"{t[c]:>9.4f}" for c in cols),
              flush=True)
    if args.grid:
        verts, faces = unit_grid(70)
        shot(verts, faces, args.radius)
        nbrs = np.mean(cKDTree(verts).query_ball_point(verts, args.radius, return_length=True))
        t_shot = best_time(lambda: shot(verts, faces, args.radius), args.repeats)
        print(f"{'grid71x71':<14}{len(verts):>6}{nbrs:>7.1f}{'':>8}{'':>9}{t_shot:>9.4f}")
    print(f"{'mean':<14}{'':>6}{'':>7}{'':>8}" + "".join(f"{np.mean([r[c] for r in rows]):>9.4f}" for c in cols))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
