"""Testing and ICP time per pair on real caches: map extraction (nearest neighbours in the spectral
embedding) and 10 ICP iterations, for both nearest-neighbour precisions, with each ICP iteration
fitted on every vertex (pyFM's algorithm) and on ``--icp-samples`` of them (the workflow's default).

    python benchmarks/bench_evaluate.py results/cache/faust_remeshed/tr_reg_080.h5 \
        results/cache/faust_remeshed/tr_reg_081.h5 [--k 30] [--iters 10] [--repeats 3] [--icp-samples 1000] \
        [--model results/models/faust_remeshed/diffusion_sub.pt --operators \
         results/operators/faust_remeshed/tr_reg_080.h5 results/operators/faust_remeshed/tr_reg_081.h5]

The functional map is the least-squares map of the raw SHOT descriptors (what an untrained
identity-initialised network gives), so the timings are those of a real pair.

With ``--model CHECKPOINT`` (and, for the diffusion backbone, ``--operators SRC_OPS TGT_OPS``) it
also times that network's descriptors per shape under float32 and bf16 autocast
(``evaluate.precision``), and a whole pair tested from scratch: both shapes' descriptors, the
closed-form map and its extraction.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from surfmnet.cache import read_cache
from surfmnet.fmap.convert import p2p_from_fmap
from surfmnet.fmap.layer import project, solve_fmap
from surfmnet.fmap.refine import icp_refine
from surfmnet.specs import EvaluationSpec


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source")
    parser.add_argument("target")
    parser.add_argument("--k", type=int, default=30)
    parser.add_argument("--iters", type=int, default=EvaluationSpec.icp_iters)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--icp-samples", type=int, default=EvaluationSpec.icp_samples)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--model", help="a trained checkpoint: also time its feature network per shape")
    parser.add_argument("--operators", nargs=2, metavar=("SRC_OPS", "TGT_OPS"),
                        help="the two shapes' operator files (a diffusion-backbone --model)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.model:
        with threadpool_limits(1, user_api="blas"):
            time_network(args)
    # every stored eigenfunction, as the evaluation keeps them (ZoomOut needs them): the maps use the first K
    s1, _ = read_cache(args.source, names=["mass", "evals", "evecs", "shot"])
    s2, _ = read_cache(args.target, names=["mass", "evals", "evecs", "shot"])
    for s in (s1, s2):
        s["evecs"] = s["evecs"].astype(np.float64)
    t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))[None]  # noqa: E731
    C_21 = solve_fmap(project(t(s2["evecs"][:, :args.k]), t(s2["mass"]), t(s2["shot"])),
                      project(t(s1["evecs"][:, :args.k]), t(s1["mass"]), t(s1["shot"])))[0].numpy()
    print(f"threads {torch.get_num_threads()}, V = {len(s1['mass'])} / {len(s2['mass'])}, K = {args.k} "
          f"(of {s1['evecs'].shape[1]} stored)")
    for blas_threads in (None, 1):
        # None: numpy's BLAS at its default threads; 1: what the evaluation runs with (evaluate_method)
        with threadpool_limits(blas_threads, user_api="blas"):
            label = "numpy BLAS threads: " + ("default" if blas_threads is None else str(blas_threads))
            for dtype in (np.float64, np.float32):
                extract = best_time(lambda: p2p_from_fmap(C_21, s2["evecs"], s1["evecs"], dtype=dtype), args.repeats)
                for samples in (None, args.icp_samples):
                    icp = best_time(lambda: icp_refine(C_21, s2["evecs"], s1["evecs"], n_iters=args.iters,
                                                       dtype=dtype, n_samples=samples), args.repeats)
                    fitted = "every vertex" if samples is None else f"{samples} vertices"
                    print(f"{label}; nearest neighbours in {np.dtype(dtype).name}: map extraction {extract:.3f} s, "
                          f"ICP ({args.iters} iterations at most, fitted on {fitted}) {icp:.3f} s, "
                          f"extraction + ICP + final extraction {2 * extract + icp:.3f} s per pair")


def time_network(args) -> None:
    """The --model network's descriptors per shape and a whole pair, under each test-time precision."""
    from surfmnet.evaluation.evaluate import (
        fmap_21_from_descriptors,
        learned_descriptors,
        load_test_shapes,
        set_inference_precision,
    )
    from surfmnet.methods.checkpoint import load_model

    model, state = load_model(args.model)
    model.eval()
    diffusion = model.config.backbone == "diffusion"
    if diffusion and not args.operators:
        raise SystemExit(f"{args.model}: a diffusion-backbone model needs --operators SRC_OPS TGT_OPS")
    names = {"source": args.source, "target": args.target}
    shapes = load_test_shapes(names, model.config.k_eig, state["train_config"]["descriptor"], model.config.in_dim,
                              dict(zip(names, args.operators)) if diffusion else None,
                              model.config.diffusion_k if diffusion else 0)
    s1, s2 = shapes["source"], shapes["target"]
    cpu = torch.device("cpu")
    for precision in ("float32", "bf16"):
        set_inference_precision(model, precision)
        with torch.no_grad():
            desc = best_time(lambda: learned_descriptors(model, s1.feats, cpu, s1.ops), args.repeats)

            def pair():
                s1.learned = learned_descriptors(model, s1.feats, cpu, s1.ops)
                s2.learned = learned_descriptors(model, s2.feats, cpu, s2.ops)
                C_21 = fmap_21_from_descriptors(s1, s2, model.config.fmap_eps, model.config.k_eig, model)
                return p2p_from_fmap(C_21, s2.evecs, s1.evecs, dtype=np.float32)

            whole = best_time(pair, args.repeats)
        print(f"{model.config.backbone} network ({args.model}), {precision}: descriptors {desc:.3f} s per shape; "
              f"a pair from scratch (both shapes' descriptors, map, float32 extraction) {whole:.3f} s")


if __name__ == "__main__":
    main()
