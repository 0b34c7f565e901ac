"""Point-map read-outs: a model's maps on validation pairs read from its descriptors each way of
``evaluate.point_map`` (fmap, features, induced), with the error and testing seconds of each.

    python benchmarks/bench_point_map.py --model results/studies/faust_remeshed/diffusion/cosine_900/model.pt \\
        --dataset faust_remeshed --shapes tr_reg_070 ... tr_reg_079 [--read-outs fmap features induced]

Every unordered pair of ``--shapes`` (the validation range: never test shapes when choosing), the
workflow's caches, operators and geodesics under ``--results``; the method is ``diffusion_sub`` or
``surfmnet_sub`` by the checkpoint's backbone.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

from bench_icp_basis import score  # the sibling script (this folder is on the path when run as a script)

from surfmnet.methods.checkpoint import load_model
from surfmnet.specs import POINT_MAPS, EvaluationSpec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--shapes", nargs="+", required=True)
    parser.add_argument("--results", type=Path, default=Path("results"))
    parser.add_argument("--read-outs", nargs="+", choices=list(POINT_MAPS), default=list(POINT_MAPS))
    args = parser.parse_args()
    backbone = load_model(args.model)[0].config.backbone
    method = "diffusion_sub" if backbone == "diffusion" else "surfmnet_sub"
    print(f"{args.model} ({backbone}): {len(args.shapes)} shapes, errors x 1e-3 (mean / 95th), testing s per pair")
    with tempfile.TemporaryDirectory() as tmp:
        for read_out in args.read_outs:
            spec = replace(EvaluationSpec(), **{f"point_map_{backbone}": read_out})
            mean, p95, seconds = score(method, args.model, args.shapes, args.results, args.dataset, spec,
                                       Path(tmp) / read_out, seconds="seconds_test", diffusion=backbone == "diffusion")
            print(f"  {read_out:9s} {mean:7.2f} / {p95:6.1f}   {seconds:.3f} s", flush=True)


if __name__ == "__main__":
    main()
