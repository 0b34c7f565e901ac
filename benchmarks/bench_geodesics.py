"""Bias of each geodesic variant on the errors of point maps: mean geodesic error of sampled
ground-truth points measured with heat / fmm (plain and on midpoint-subdivided meshes), Dijkstra
and exact MMP distances, and each variant's ratio to exact.

    python benchmarks/bench_geodesics.py --mesh-dir results/mesh/faust_remeshed \\
        --maps results/eval/faust_remeshed/surfmnet_sub/maps [--pairs 10] [--points 100] [--seed 0]
    python benchmarks/bench_geodesics.py --mesh-dir results/mesh/faust_remeshed --perturbed 4 \\
        --shapes 'tr_reg_08*' 'tr_reg_09*'

Errors as the evaluation measures them (surfmnet.evaluation.metrics.geodesic_error): template point
i is vertex corres_1[i] on the source and corres_2[i] on the target (the mesh files' ``corres``);
its error is d_2(p2p_12[corres_1[i]], corres_2[i]) / sqrt(area_2). One solve per sampled point,
from its true vertex. ``--perturbed K`` replaces the saved maps by synthetic ones: each true vertex
moved to a uniformly drawn other vertex of its K-ring (within K mesh edges).
"""

from __future__ import annotations

import argparse
import fnmatch
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from surfmnet.cache import read_h5
from surfmnet.geometry.geodesics import distance_function, pair_distances
from surfmnet.geometry.mesh import surface_area
from surfmnet.specs import GeodesicsSpec

#: (label, method, subdivisions)
VARIANTS = (("heat", "heat", 0), ("heat+1", "heat", 1), ("heat+2", "heat", 2), ("fmm", "fmm", 0),
            ("fmm+1", "fmm", 1), ("dijkstra", "dijkstra", 0), ("hybrid", "hybrid", 0), ("hybrid+1", "hybrid", 1),
            ("exact", "exact", 0))
#: the hybrid variants' exact neighbourhood, in units of sqrt(area) (the workflow's default)
HYBRID_RADIUS = GeodesicsSpec().radius


def load_mesh(mesh_dir: Path, shape: str) -> dict[str, np.ndarray]:
    data, _ = read_h5(mesh_dir / f"{shape}.h5", ["verts", "faces", "corres"])
    return {"verts": data["verts"].astype(np.float64), "faces": data["faces"].astype(np.int64),
            "corres": data["corres"].astype(np.int64)}


def ring_perturbed(faces: np.ndarray, n_verts: int, vertices: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Each vertex moved to a uniformly drawn other vertex within ``k`` mesh edges of it."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    adj = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_verts, n_verts))
    adj = ((adj + adj.T) > 0).astype(np.float64)
    reach = sp.csc_matrix((np.ones(len(vertices)), (vertices, np.arange(len(vertices)))), shape=(n_verts, len(vertices)))
    for _ in range(k):
        reach = ((reach + adj @ reach) > 0).astype(np.float64)
    reach = sp.csc_matrix(reach)
    out = np.empty(len(vertices), dtype=np.int64)
    for j, v in enumerate(vertices):
        ring = reach.indices[reach.indptr[j]:reach.indptr[j + 1]]
        ring = ring[ring != v]
        out[j] = rng.choice(ring)
    return out


def sample_pairs(args: argparse.Namespace, shapes: list[str], rng: np.random.Generator) -> list[tuple[str, str]]:
    if args.perturbed is not None:
        ordered = [(a, b) for a in shapes for b in shapes if a != b]
    else:
        ordered = []
        for path in sorted(Path(args.maps).glob("*__*.txt")):
            src, tgt = path.stem.split("__", 1)
            if src in shapes and tgt in shapes:
                ordered.append((src, tgt))
        if not ordered:
            raise SystemExit(f"no maps <source>__<target>.txt in {args.maps} between meshes of {args.mesh_dir} "
                             "(use --perturbed K for synthetic maps)")
    pick = rng.choice(len(ordered), size=min(args.pairs, len(ordered)), replace=False)
    return [ordered[i] for i in sorted(pick)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh-dir", required=True, help="results/mesh/<dataset>: <shape>.h5 with verts, faces, corres")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--maps", help="results/eval/<dataset>/<method>/maps: <source>__<target>.txt")
    source.add_argument("--perturbed", type=int, metavar="K", help="synthetic maps: ground truth moved within its K-ring")
    parser.add_argument("--shapes", nargs="*", default=["*"], help="shape name patterns to keep (fnmatch)")
    parser.add_argument("--pairs", type=int, default=10)
    parser.add_argument("--points", type=int, default=100, help="ground-truth points sampled per pair")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", nargs="*", default=[v[0] for v in VARIANTS], choices=[v[0] for v in VARIANTS])
    args = parser.parse_args()
    if args.perturbed is not None and args.perturbed < 1:
        parser.error("--perturbed K needs K >= 1")
    mesh_dir = Path(args.mesh_dir)
    shapes = sorted(p.stem for p in mesh_dir.glob("*.h5") if any(fnmatch.fnmatch(p.stem, pat) for pat in args.shapes))
    rng = np.random.default_rng(args.seed)
    pairs = sample_pairs(args, shapes, rng)
    if args.perturbed is not None:
        print(f"SYNTHETIC MAPS, NOT REAL ONES: each ground-truth vertex moved to a random other vertex of its "
              f"{args.perturbed}-ring (the source shape only picks the sampled template points)")
    else:
        print(f"maps: {args.maps}")
    print(f"{len(pairs)} pairs x {args.points} points, seed {args.seed}, meshes {mesh_dir} ({len(shapes)} shapes)")

    variants = [v for v in VARIANTS if v[0] in args.variants]
    import potpourri3d  # noqa: F401  (imported before the clock starts)
    errors = {label: [] for label, _, _ in variants}
    solve_s = dict.fromkeys(errors, 0.0)
    setup_s = dict.fromkeys(errors, 0.0)
    n_sources = 0
    meshes: dict[str, dict[str, np.ndarray]] = {}
    for src, tgt in pairs:
        for name in (src, tgt):
            if name not in meshes:
                meshes[name] = load_mesh(mesh_dir, name)
        m1, m2 = meshes[src], meshes[tgt]
        n_common = min(len(m1["corres"]), len(m2["corres"]))  # a truncated .vts: its lines are a prefix
        points = rng.choice(n_common, size=min(args.points, n_common), replace=False)
        true = m2["corres"][points]
        if args.perturbed is not None:
            predicted = ring_perturbed(m2["faces"], len(m2["verts"]), true, args.perturbed, rng)
        else:
            p2p_12 = np.loadtxt(Path(args.maps) / f"{src}__{tgt}.txt", dtype=np.int64, ndmin=1)
            predicted = p2p_12[m1["corres"][points]]
        scale = np.sqrt(surface_area(m2["verts"], m2["faces"]))
        n_sources += len(np.unique(true))
        for label, method, subdivisions in variants:
            t0 = time.perf_counter()
            fn = distance_function(m2["verts"], m2["faces"], method, subdivisions, radius=HYBRID_RADIUS * scale)
            t1 = time.perf_counter()
            errors[label].append(pair_distances(fn, true, predicted) / scale)
            setup_s[label] += t1 - t0
            solve_s[label] += time.perf_counter() - t1
        exact = errors["exact"][-1] if "exact" in errors else None
        line = f"  {src} -> {tgt}" + (f": exact mean error {1e3 * exact.mean():.2f}e-3" if exact is not None else "")
        print(line, flush=True)

    mean = {label: float(np.concatenate(e).mean()) for label, e in errors.items()}
    ref = mean.get("exact")
    if ref is not None:
        e = np.concatenate(errors["exact"])
        q = np.percentile(e, [50, 90, 99])
        print(f"exact errors: median {1e3 * q[0]:.1f}e-3, p90 {1e3 * q[1]:.1f}e-3, p99 {1e3 * q[2]:.1f}e-3, "
              f"max {1e3 * e.max():.1f}e-3; {np.mean(e == 0):.0%} exactly 0")
    print(f"{'variant':<10} {'mean err x1e-3':>15} {'ratio to exact':>15} {'s / source':>11} {'setup s / pair':>15}")
    for label in errors:
        ratio = f"{mean[label] / ref:.4f}" if ref else "-"
        print(f"{label:<10} {1e3 * mean[label]:>15.3f} {ratio:>15} {solve_s[label] / n_sources:>11.4f} "
              f"{setup_s[label] / len(pairs):>15.3f}")


if __name__ == "__main__":
    main()
