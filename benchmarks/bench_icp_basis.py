"""ICP's basis: a model's maps on validation pairs refined by ICP at the map's own K and in larger bases
(``evaluate.icp_k``), with the error and refinement seconds of each.

    python benchmarks/bench_icp_basis.py --model results/studies/faust_remeshed/schedule/as_preset/model.pt \\
        --dataset faust_remeshed --shapes tr_reg_070 ... tr_reg_079 [--icp-k 0 45 60 80 120] [--zoomout]

Every unordered pair of ``--shapes`` (the validation range: never test shapes when choosing), the
workflow's caches and geodesics under ``--results``; ``--icp-k 0`` is ICP at the map's K.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import tempfile
from pathlib import Path

import numpy as np

from surfmnet.evaluation.evaluate import evaluate_method
from surfmnet.specs import EvaluationSpec


def score(method: str, model: str, shapes: list[str], results: Path, dataset: str, spec: EvaluationSpec,
          out: Path, seconds: str = "seconds_post", diffusion: bool = False) -> tuple[float, float, float]:
    """Mean and 95th percentile error (x 1e-3) on every unordered pair of ``shapes``, and the mean of the
    ``seconds`` column of ``pairs.csv`` (refinement seconds by default) per pair. ``diffusion``: the model
    has the diffusion backbone (the shapes' operators are read too). ``bench_point_map.py`` uses it."""
    caches = {s: results / "cache" / dataset / f"{s}.h5" for s in shapes}
    geodesics = {s: results / "geodesics" / dataset / f"{s}.h5" for s in shapes}
    operators = {s: results / "operators" / dataset / f"{s}.h5" for s in shapes} if diffusion else None
    evaluate_method(method, model, caches, geodesics, list(itertools.combinations(sorted(shapes), 2)), out, spec,
                    progress=False, device="cpu", operator_paths=operators)
    errors = np.load(out / "errors.npz")["errors"]
    with open(out / "pairs.csv") as fh:
        per_pair = np.mean([float(r[seconds]) for r in csv.DictReader(fh)])
    return 1e3 * float(errors.mean()), 1e3 * float(np.percentile(errors, 95)), float(per_pair)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--shapes", nargs="+", required=True)
    parser.add_argument("--results", type=Path, default=Path("results"))
    parser.add_argument("--icp-k", type=int, nargs="+", default=[0, 45, 60, 80, 120])
    parser.add_argument("--zoomout", action="store_true", help="also ZoomOut (evaluate.zoomout's defaults)")
    args = parser.parse_args()
    base = args.model
    runs = [("none", "surfmnet_sub", EvaluationSpec())]
    runs += [(f"icp_k={k or 'K'}", "surfmnet_sub_icp", EvaluationSpec(icp_k=k or None)) for k in args.icp_k]
    runs += [("zoomout", "surfmnet_sub_zo", EvaluationSpec())] if args.zoomout else []
    print(f"{base}: {len(args.shapes)} shapes, errors x 1e-3 (mean / 95th), refinement s per pair")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, method, spec) in enumerate(runs):
            mean, p95, post = score(method, args.model, args.shapes, args.results, args.dataset, spec, Path(tmp) / str(i))
            print(f"  {label:12s} {mean:7.2f} / {p95:6.1f}   {post:.3f} s", flush=True)


if __name__ == "__main__":
    main()
