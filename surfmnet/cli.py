"""Command line: ``surfmnet match A.off B.off --model CKPT -o map.txt``.

Matches a user's own pair of meshes with a trained model, preprocessing both on the
fly with the parameters the model was trained with (recorded in its checkpoint).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
import time

import numpy as np

from surfmnet.errors import InputError
from surfmnet.specs import POINT_MAPS, EvaluationSpec, PreprocessSpec, RunSpec

logger = logging.getLogger(__name__)


def _match(args: argparse.Namespace) -> int:
    from surfmnet.evaluation.evaluate import single_threaded_blas

    return single_threaded_blas(_match_pair)(args)


def _match_pair(args: argparse.Namespace) -> int:
    import torch

    from surfmnet.cache import centred_xyz
    from surfmnet.evaluation.evaluate import (
        EvalShape,
        fmap_21_from_descriptors,
        learned_descriptors,
        network_maps,
        nn_dtype,
        refined_map,
        set_inference_precision,
        write_map,
    )
    from surfmnet.geometry.mesh import topology_mismatch
    from surfmnet.geometry.operators import gradient_operators
    from surfmnet.methods.checkpoint import load_model
    from surfmnet.methods.devices import pick_device
    from surfmnet.methods.train_data import operators_from_arrays
    from surfmnet.workflow.stages import preprocess_in_memory

    device = pick_device(args.device)
    model, state = load_model(args.model, device=device)
    # the workflow's evaluation settings (EvaluationSpec's defaults are the schema's), as asked
    evaluation = EvaluationSpec(icp_iters=args.icp, icp_samples=args.icp_samples or None, icp_k=args.icp_k or None,
                                precision=args.precision)
    set_inference_precision(model, evaluation.precision)
    extra = state.get("extra", {})
    pre = extra.get("preprocess", {})
    descriptor = extra.get("descriptor", "shot")
    cfg = model.config
    shapes = []
    t0 = time.perf_counter()
    diffusion = cfg.backbone == "diffusion"
    trained = PreprocessSpec.from_params(pre)  # what the model's training caches were computed with
    # the training caches' basis size: WKS/HKS depend on it, and the diffusion backbone needs its own K
    k = max(cfg.k_eig, trained.k if "k" in pre else cfg.k_eig, cfg.diffusion_k if diffusion else 0)
    spec = dataclasses.replace(trained, k=k, laplacian=match_laplacian(args.laplacian, trained.laplacian))
    faces = []
    for path in (args.source, args.target):
        data = preprocess_in_memory(path, spec)
        faces.append(data["faces"])
        if descriptor == "xyz":
            data["xyz"] = centred_xyz(data["verts"], data["mass"])
        feats = data[descriptor].astype(np.float32)
        if feats.shape[1] != cfg.in_dim:
            raise InputError(args.model, f"model expects {descriptor} width {cfg.in_dim}, the mesh gives {feats.shape[1]}")
        # the model's basis: ICP and the point map read it (as the workflow's evaluation does)
        s = EvalShape(str(path), data["evecs"][:, :cfg.k_eig], data["mass"], feats, None, evals=data["evals"])
        ops = None
        if diffusion:
            ops = operators_from_arrays(data, *gradient_operators(data["verts"], data["faces"]), cfg.diffusion_k)
        s.learned = learned_descriptors(model, feats, device, ops)
        shapes.append(s)
    logger.info("preprocessed both shapes in %.2fs", time.perf_counter() - t0)
    mismatch = topology_mismatch(str(args.source), faces[0], str(args.target), faces[1])
    if mismatch:
        logger.warning(mismatch)
    s1, s2 = shapes
    point_map = args.point_map or evaluation.point_map(cfg.backbone)
    with torch.no_grad():
        C_21, p2p_12 = network_maps(s1, s2, point_map, cfg.k_eig,
                                    lambda: fmap_21_from_descriptors(s1, s2, cfg.fmap_eps, cfg.k_eig, model),
                                    nn_dtype(evaluation))
    if args.icp:
        _, p2p_12 = refined_map(C_21, s1, s2, "icp", evaluation, p2p_12)
    write_map(args.output, p2p_12)
    logger.info("wrote %s: %d source vertices -> target vertices (total %.2fs)", args.output, len(p2p_12),
                time.perf_counter() - t0)
    return 0


def match_laplacian(requested: str, trained: str) -> str:
    """The ``preprocess.laplacian`` choice ``surfmnet match`` preprocesses with: ``auto`` keeps a
    model trained on the robust Laplacian on it, and otherwise means cotan where a mesh is
    manifold and robust where not; ``cotan`` and ``robust`` are taken as asked."""
    if requested == "auto" and trained == "robust":
        return "robust"
    return requested


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="surfmnet", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("match", help="point-to-point map between two meshes with a trained model")
    m.add_argument("source", help="source mesh (.off/.ply/.obj)")
    m.add_argument("target", help="target mesh (.off/.ply/.obj)")
    m.add_argument("--model", required=True, help="trained checkpoint, e.g. results/models/<d>/seed0/surfmnet_all.pt")
    m.add_argument("-o", "--output", required=True, help="map file: one line per source vertex, 0-based target vertex")
    m.add_argument("--icp", type=int, default=0, metavar="N", help="refine with N iterations of spectral ICP")
    m.add_argument("--icp-k", type=int, default=EvaluationSpec.icp_k or 0, metavar="K",
                   help="basis ICP refines in where the model's K is smaller (0: the model's K; default: the "
                        "workflow's, %(default)s)")
    m.add_argument("--icp-samples", type=int, default=EvaluationSpec.icp_samples or 0, metavar="N",
                   help="vertices each ICP iteration fits its map on (0: all; default: the workflow's, %(default)s)")
    m.add_argument("--point-map", choices=list(POINT_MAPS), default=None,
                   help="how the point map is read from the network's descriptors (default: the workflow's for the "
                        "model's backbone; config/README.md, evaluate.point_map)")
    m.add_argument("--precision", default=EvaluationSpec.precision, choices=["auto", "float32", "bf16"],
                   help="the feature network's precision (bf16: autocast; auto, the workflow's default: bf16 "
                        "where the CPU or GPU computes it natively, else float32)")
    m.add_argument("--laplacian", default=PreprocessSpec.laplacian, choices=["cotan", "robust", "auto"],
                   help="auto (default): cotan where a mesh is manifold, the robust Laplacian where not (with a "
                        "warning), robust throughout for a model trained on it; cotan refuses non-manifold meshes")
    m.add_argument("--device", default=RunSpec.device, choices=["auto", "cpu", "cuda"])
    m.set_defaults(func=_match)
    return parser


def main(argv: list[str] | None = None) -> int:
    # before torch loads OpenMP: idle threads sleep rather than spin (see docs/design/workflow_stages.md)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except InputError as err:
        print(f"surfmnet: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
