"""The accuracy floor of a K-function basis: the geodesic error of point maps read from ground-truth
functional maps, for several K, on a dataset's test pairs.

    python benchmarks/bench_basis_floor.py results/cache/faust_remeshed results/geodesics/faust_remeshed \
        [--shapes tr_reg_080 ... ] [--k 30 50 80 120] [--every 5]

A functional map C_21 in K functions, even the best one for the ground-truth correspondence (the
least-squares fit on corresponding points), turns into a point map by nearest neighbours in the
spectral embedding with some error: no method that reads its point map from a K x K map (without
refinement) can be more accurate on average. Units: sqrt(area), as the evaluation.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from surfmnet.cache import read_cache, read_h5
from surfmnet.evaluation.metrics import geodesic_error
from surfmnet.fmap.convert import p2p_from_fmap


def ground_truth_fmap_21(evecs_1: np.ndarray, evecs_2: np.ndarray, corres_1: np.ndarray,
                         corres_2: np.ndarray) -> np.ndarray:
    """(K, K) C_21 with evecs_2 @ C_21.T closest to evecs_1 on corresponding points (least squares)."""
    return np.linalg.lstsq(evecs_2[corres_2], evecs_1[corres_1], rcond=None)[0].T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("caches", help="folder of per-shape caches (with ground truth)")
    parser.add_argument("geodesics", help="folder of per-shape geodesic matrices")
    parser.add_argument("--shapes", nargs="+", help="test shapes (default: every shape with a geodesic matrix)")
    parser.add_argument("--k", type=int, nargs="+", default=[30, 50, 80, 120])
    parser.add_argument("--every", type=int, default=5, help="take every n-th unordered pair")
    args = parser.parse_args()
    names = args.shapes or sorted(p.stem for p in Path(args.geodesics).glob("*.h5"))
    k_max = max(args.k)
    shapes = {}
    for n in names:
        data, _ = read_cache(Path(args.caches) / f"{n}.h5", names=["mass", "evals", "evecs", "corres"], k=k_max)
        shapes[n] = (data["evecs"].astype(np.float64), float(data["mass"].sum()), data["corres"].astype(np.int64))
    pairs = list(itertools.combinations(names, 2))[:: args.every]
    errors: dict[int, list[float]] = {k: [] for k in args.k}
    for a, b in pairs:
        (ev1, _, c1), (ev2, area2, c2) = shapes[a], shapes[b]
        n = min(len(c1), len(c2))  # a truncated .vts: its lines are a prefix
        dist = read_h5(Path(args.geodesics) / f"{b}.h5", ["dist"])[0]["dist"]
        for k in args.k:
            C_21 = ground_truth_fmap_21(ev1[:, :k], ev2[:, :k], c1[:n], c2[:n])
            p2p_12 = p2p_from_fmap(C_21, ev2, ev1)
            errors[k].append(float(geodesic_error(dist, p2p_12, c1[:n], c2[:n], area_2=area2).mean()))
    print(f"{len(pairs)} pairs of {len(names)} shapes: mean geodesic error of the ground-truth map read in K functions")
    for k in args.k:
        print(f"K = {k:4d}: {1e3 * np.mean(errors[k]):6.1f} x 1e-3")


if __name__ == "__main__":
    main()
