"""Point-to-point maps for test pairs and their geodesic errors.

Details: ``docs/design/evaluation_evaluate.md``.
"""

from __future__ import annotations

import csv
import functools
import json
import logging
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from surfmnet.atomic import atomic_path
from surfmnet.cache import read_cache, read_h5, require_eigenpairs
from surfmnet.errors import InputError
from surfmnet.evaluation.metrics import geodesic_error, summarise_errors
from surfmnet.fmap.convert import fmap_from_p2p, p2p_from_features, p2p_from_fmap
from surfmnet.fmap.layer import FMAP_EPS, project, solve_fmap
from surfmnet.fmap.refine import icp_refine, zoomout
from surfmnet.methods.checkpoint import load_model
from surfmnet.methods.devices import PRECISIONS, describe_device, pick_device, resolve_precision
from surfmnet.methods.fmap_basic import fmap_basic
from surfmnet.methods.names import parse_method
from surfmnet.methods.train_data import ShapeTensors, shape_operators
from surfmnet.methods.tta import adapt, pair_seed
from surfmnet.networks.diffusionnet import ShapeOperators
from surfmnet.specs import POINT_MAPS, EvaluationSpec, RunSpec

logger = logging.getLogger(__name__)

@dataclass
class EvalShape:
    """Evaluation inputs of one shape (numpy, float64 where used in linear algebra)."""

    name: str
    evecs: np.ndarray        # (V, K)
    mass: np.ndarray         # (V,)
    feats: np.ndarray        # (V, D) input descriptors
    corres: np.ndarray | None  # (N,) ground-truth vertex of each template point
    learned: np.ndarray | None = None  # (V, F) network output
    evals: np.ndarray | None = None    # (K,)
    ops: ShapeOperators | None = None  # the diffusion backbone's operators


def load_test_shapes(cache_paths: dict[str, str | os.PathLike], k: int, descriptor: str, in_dim: int | None,
                     operator_paths: dict[str, str | os.PathLike] | None = None,
                     diffusion_k: int = 0) -> dict[str, EvalShape]:
    """Test shapes' inputs; with ``operator_paths``, each shape also gets its DiffusionNet operators."""
    shapes, sources = {}, {}
    for name, path in cache_paths.items():
        # all stored eigenfunctions are kept: ZoomOut grows the basis beyond the model's k
        data, _ = read_cache(path, names=["mass", "evals", "evecs", descriptor], descriptor=descriptor,
                             descriptor_dim=in_dim)
        require_eigenpairs(path, data["evecs"].shape[1], max(k, diffusion_k))
        corres = None
        try:
            corres = read_h5(path, ["corres"])[0]["corres"].astype(np.int64)
        except InputError:
            pass
        shapes[name] = EvalShape(name, data["evecs"].astype(np.float64), data["mass"].astype(np.float64),
                                 data[descriptor].astype(np.float32), corres, evals=data["evals"].astype(np.float64))
        if operator_paths is not None:
            if name not in operator_paths:
                raise ValueError(f"no operators file for test shape {name!r}")
            shapes[name].ops = shape_operators(data, operator_paths[name], diffusion_k, "cpu")
        sources[name] = path
    lengths = {name: len(s.corres) for name, s in shapes.items() if s.corres is not None}
    if len(set(lengths.values())) > 1:
        longest = max(lengths.values())
        for name, n in lengths.items():
            if n < longest:
                logger.warning("%s: ground truth has %d points, other shapes have %d; taking it as truncated, "
                               "pairs with this shape are evaluated on its first %d points", sources[name], n,
                               longest, n)
    return shapes


@torch.no_grad()
def learned_descriptors(model: torch.nn.Module, feats: np.ndarray, device: torch.device,
                        ops: ShapeOperators | None = None) -> np.ndarray:
    """Apply the feature network to every vertex of a shape. (V, D) -> (V, F) float64.

    ``ops``: the shape's operators (the diffusion backbone needs them)."""
    x = torch.as_tensor(feats, dtype=torch.float32, device=device)[None]
    out = model.descriptors(x, [ops.to(device)] if ops is not None else None)
    return out[0].double().cpu().numpy()


def set_inference_precision(model: torch.nn.Module, precision: str) -> None:
    """Run a model's feature network under ``precision`` (``float32``, ``bf16`` autocast, or
    ``auto``: :func:`surfmnet.methods.devices.resolve_precision` on the model's device) at test
    time, as training does: the diffusion backbone's spectral and sparse gradient products stay
    float32 under autocast (:class:`surfmnet.networks.diffusionnet.DiffusionBlock`); its linear
    layers run in bf16."""
    device = next(model.parameters()).device
    model.autocast_dtype = PRECISIONS[resolve_precision(precision, device)]


@torch.no_grad()
def fmap_21_from_descriptors(s1: EvalShape, s2: EvalShape, eps: float, k: int | None = None,
                             model: torch.nn.Module | None = None) -> np.ndarray:
    """Closed-form C_21 (K, K), which maps functions on shape 2 to shape 1, from the learned
    descriptors on all vertices, float64. It is the map p2p_12 is read from.

    ``k`` : basis size (default: every stored eigenfunction). ``model``: solve with its solver
    (regularised by its ``fmap_mask`` when ``fmap_lambda > 0``); default plain least squares with ridge
    ``eps``."""
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)[None]  # noqa: E731
    A_1 = project(t(s1.evecs[:, :k]), t(s1.mass), t(s1.learned))
    A_2 = project(t(s2.evecs[:, :k]), t(s2.mass), t(s2.learned))
    if model is not None and model.config.fmap_lambda > 0:
        _, C_21 = model.solve_maps(A_1, A_2, t(s1.evals[:k]), t(s2.evals[:k]))
        return C_21[0].numpy()
    return solve_fmap(A_2, A_1, eps)[0].numpy()


def network_maps(s1: EvalShape, s2: EvalShape, point_map: str, k: int, solve: Callable[[], np.ndarray],
                 dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """A network's maps of one pair, read from its descriptors (``s1.learned``, ``s2.learned``) as
    ``point_map`` asks (:data:`surfmnet.specs.POINT_MAPS`).

    ``fmap``: C_21 = ``solve()`` (the map solved from the descriptors), p2p_12 by nearest neighbours in
    the spectral embedding. ``features``: p2p_12 by nearest neighbours of the unit-norm descriptors, C_21
    its functional map in the first ``k`` eigenfunctions (where refinement starts). ``induced``: that
    C_21, and p2p_12 read from it as for ``fmap`` (ULRSSM's read-out on near-isometric shapes).

    Returns
    -------
    C_21 : (k, k) float64
        Maps functions on ``s2`` to ``s1``.
    p2p_12 : (V_1,) int64
        Each source vertex's target vertex.
    """
    if point_map not in POINT_MAPS:
        raise ValueError(f"unknown point_map {point_map!r}: one of {POINT_MAPS}")
    if point_map == "fmap":
        C_21 = solve()
        return C_21, p2p_from_fmap(C_21, s2.evecs, s1.evecs, dtype=dtype)
    p2p_12 = p2p_from_features(s2.learned, s1.learned, dtype=dtype)
    C_21 = fmap_from_p2p(p2p_12, s2.evecs[:, :k], s1.evecs[:, :k])
    if point_map == "induced":
        p2p_12 = p2p_from_fmap(C_21, s2.evecs, s1.evecs, dtype=dtype)
    return C_21, p2p_12


def shape_tensors(s: EvalShape, k: int, device: torch.device) -> ShapeTensors:
    """A test shape as the training's float32 inputs on ``device`` (its first ``k`` eigenpairs), for
    test-time adaptation (:func:`surfmnet.methods.tta.adapt`)."""
    to = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)  # noqa: E731
    return ShapeTensors(name=s.name, feats=to(s.feats), evecs=to(s.evecs[:, :k]), mass=to(s.mass),
                        evals=to(s.evals[:k]), ops=s.ops.to(device) if s.ops is not None else None)


def write_map(path: str | os.PathLike, p2p_12: np.ndarray) -> None:
    """One line per source vertex: 0-based target vertex; written atomically."""
    with atomic_path(path) as tmp:
        np.savetxt(tmp, np.asarray(p2p_12, dtype=np.int64), fmt="%d")


def _pairs_by_target(pairs: Iterable[tuple[str, str]]) -> list[tuple[str, str]]:
    return sorted(pairs, key=lambda p: (p[1], p[0]))


def single_threaded_blas(fn):
    """Run ``fn`` with numpy's BLAS on one thread. The evaluation's heavy products run in torch;
    numpy's BLAS threads busy-wait after each of its small calls and take the cores from torch's
    (measured in ``docs/design/evaluation_evaluate.md``)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper


def nn_dtype(spec: EvaluationSpec) -> type:
    """The dtype of the nearest-neighbour searches ``spec.nn_precision`` asks for."""
    return np.float32 if spec.nn_precision == "float32" else np.float64


def refined_map(C_21: np.ndarray, s1: EvalShape, s2: EvalShape, refine: str | None,
                spec: EvaluationSpec, p2p_12: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A functional map refined as a method's suffix asks, and the point map read from it.

    ``C_21`` (K, K) maps functions on ``s2`` to ``s1``; ``refine``: None, ``icp`` (``spec.icp_iters``
    iterations on ``spec.icp_samples`` vertices, in a basis of ``spec.icp_k`` where that exceeds K: the
    map's point map is first read as a functional map of that size) or ``zo`` (ZoomOut up to
    ``spec.zoomout_k``). ``p2p_12``: C_21's own point map where the caller has it (saves reading it again).
    Returns the refined C_21 and p2p_12 (V_1,), each source vertex's target vertex, from nearest
    neighbours in ``spec.nn_precision``. The workflow's evaluation and ``surfmnet match`` call it.
    """
    dtype = nn_dtype(spec)
    if refine == "icp":
        k_icp = min(spec.icp_k or C_21.shape[0], s1.evecs.shape[1], s2.evecs.shape[1])
        if k_icp > C_21.shape[0]:  # lifted: the map's point map read in the larger basis
            if p2p_12 is None:
                p2p_12 = p2p_from_fmap(C_21, s2.evecs, s1.evecs, dtype=dtype)
            C_21 = fmap_from_p2p(p2p_12, s2.evecs[:, :k_icp], s1.evecs[:, :k_icp])
        C_21 = icp_refine(C_21, s2.evecs, s1.evecs, n_iters=spec.icp_iters, dtype=dtype,
                          n_samples=spec.icp_samples, seed=spec.seed)
    elif refine == "zo":
        k_final = min(spec.zoomout_k or s1.evecs.shape[1], s1.evecs.shape[1], s2.evecs.shape[1])
        C_21 = zoomout(C_21, s2.evecs, s1.evecs, mass_2=s1.mass, k_final=max(k_final, C_21.shape[0]),
                       step=spec.zoomout_step)
    elif refine is not None:
        raise ValueError(f"unknown refinement {refine!r}: icp, zo or none")
    return C_21, p2p_from_fmap(C_21, s2.evecs, s1.evecs, dtype=dtype)


@single_threaded_blas
def evaluate_method(method: str, model_path: str | os.PathLike | None, cache_paths: dict[str, str | os.PathLike],
                    geodesic_paths: dict[str, str | os.PathLike], pairs: Sequence[tuple[str, str]],
                    out_dir: str | os.PathLike, spec: EvaluationSpec | None = None, *,
                    descriptor: str = RunSpec.descriptor, device: str = RunSpec.device, progress: bool = True,
                    operator_paths: dict[str, str | os.PathLike] | None = None) -> dict[str, Any]:
    """Maps (and errors where ground truth exists) of one method on the test pairs.

    Parameters
    ----------
    method : see :func:`parse_method`
    model_path : checkpoint of the method's network (None for ``fmap_basic``)
    spec : how the maps are computed and refined (:class:`surfmnet.specs.EvaluationSpec`; None: its
        defaults, the schema's):
        ``fmap_k`` is the basis size of ``fmap_basic`` and of the ``fmap_ours_opt_*`` optimisation
        (the network's own maps use the checkpoint's K); ``nn_precision`` of the point maps and ICP
        (float64: exact nearest neighbours; see :func:`surfmnet.fmap.convert.knn_query`);
        ``precision`` of the ResMLP feature network (``float32``, ``bf16`` autocast, or ``auto``: bf16
        where the device has it natively, :func:`set_inference_precision`; maps are solved in float64
        either way); ``tta_steps``, ``tta_lr``: test-time adaptation of a ``_tta`` method, Adam steps on
        each pair alone from the trained weights (restored after the pair), seeded by ``seed`` and the
        pair's names (:func:`surfmnet.methods.tta.adapt`), batches as the model's training drew them
    descriptor : input descriptor of ``fmap_basic``; a trained model uses its checkpoint's
    operator_paths : per test shape, its operators file (models with the diffusion backbone)

    Writes into ``out_dir``: ``maps/<src>__<tgt>.txt``, ``pairs.csv`` (per pair:
    mean/p95/max error and seconds: ``seconds_tta`` of the adaptation, ``seconds_test`` of the
    descriptors and map, ``seconds_post`` of the refinement), ``errors.npz`` (all per-point errors,
    per pair offsets) and ``timing.json``. Geodesic matrices are streamed: one target at a time.
    """
    parsed, spec = parse_method(method), spec or EvaluationSpec()
    k_eig, seed = spec.fmap_k, spec.seed
    out_dir = Path(out_dir)
    (out_dir / "maps").mkdir(parents=True, exist_ok=True)
    dev = pick_device(device)
    state: dict[str, Any] = {}
    model = None
    if parsed["model"] is not None:
        if model_path is None:
            raise ValueError(f"method {method!r} needs a trained model")
        model, state = load_model(model_path, device=dev)
        set_inference_precision(model, spec.precision)
        k, eps, in_dim = model.config.k_eig, model.config.fmap_eps, model.config.in_dim
        descriptor = state["train_config"].get("descriptor", descriptor)  # what the network was trained on
    else:
        k, eps, in_dim = k_eig, FMAP_EPS, None
    if parsed["optimise"]:
        k = k_eig  # the optimisation needs no trained basis size: any K works on per-vertex descriptors
    diffusion = model is not None and model.config.backbone == "diffusion"
    # the optimisation methods' maps are solved, not read from the network
    point_map = spec.point_map(model.config.backbone) if model is not None and not parsed["optimise"] else "fmap"
    if diffusion and operator_paths is None:
        raise ValueError(f"method {method!r}: its model has the diffusion backbone and needs operator files")
    shapes = load_test_shapes(cache_paths, k, descriptor, in_dim, operator_paths if diffusion else None,
                              model.config.diffusion_k if diffusion else 0)

    tta: dict[str, Any] | None = None
    if parsed["tta"]:
        if model is None or parsed["optimise"]:
            raise ValueError(f"method {method!r}: test-time adaptation needs a network whose map is read from its "
                             "descriptors")
        trained = state.get("train_config", {})
        # batches as the model's training drew them (whole shapes for the diffusion backbone)
        tta = {"steps": spec.tta_steps, "lr": spec.tta_lr, "batch_size": int(trained["batch_size"]),
               "n_samples": int(trained["n_samples"]),
               "rotate": trained.get("descriptor", descriptor) == "xyz"}
        tensors = {name: shape_tensors(s, model.config.k_eig, dev) for name, s in shapes.items()}

    t0 = time.perf_counter()
    if tta is None:  # the adapted network's descriptors are computed per pair
        for s in shapes.values():
            s.learned = (learned_descriptors(model, s.feats, dev, s.ops) if model is not None
                         else s.feats.astype(np.float64))
    descriptor_seconds = (time.perf_counter() - t0) / max(len(shapes), 1)
    rng = np.random.default_rng(seed)

    def functional_maps(s1: EvalShape, s2: EvalShape) -> np.ndarray:
        """C_21 (maps functions on the target to the source), used for p2p_12."""
        if not parsed["optimise"]:
            return fmap_21_from_descriptors(s1, s2, eps, k, model)
        n_desc = s1.learned.shape[1]
        channels = np.sort(rng.choice(n_desc, size=max(1, n_desc // 5), replace=False))
        _, C_21 = fmap_basic(s1.learned, s2.learned, s1.evecs[:, :k], s1.mass, s1.evals[:k], s2.evecs[:, :k],
                             s2.mass, s2.evals[:k], n_iters=spec.fmap_basic_iters, e4_channels=channels, eps=eps)
        return C_21

    rows, all_errors, offsets = [], [], [0]
    evaluated_pairs: list[tuple[str, str]] = []
    current_target, dist = None, None
    iterator = _pairs_by_target(pairs)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=method, unit="pair", mininterval=2.0)
    tta_seconds_all: list[float] = []
    pair_descriptor_seconds: list[float] = []  # _tta: both shapes' descriptors, from each pair's adapted network
    for src, tgt in iterator:
        s1, s2 = shapes[src], shapes[tgt]
        tta_seconds = 0.0
        if tta is None:
            t = time.perf_counter()
            C_21, p2p_12 = network_maps(s1, s2, point_map, k, functools.partial(functional_maps, s1, s2), nn_dtype(spec))
            test_seconds = 2 * descriptor_seconds
        else:
            t = time.perf_counter()
            with adapt(model, [tensors[src], tensors[tgt]], tta["steps"], tta["lr"], pair_seed(seed, src, tgt),
                       batch_size=tta["batch_size"], n_samples=tta["n_samples"], rotate=tta["rotate"]):
                tta_seconds = time.perf_counter() - t
                t = time.perf_counter()
                s1 = replace(s1, learned=learned_descriptors(model, s1.feats, dev, s1.ops))
                s2 = replace(s2, learned=learned_descriptors(model, s2.feats, dev, s2.ops))
                pair_descriptor_seconds.append(time.perf_counter() - t)
                C_21, p2p_12 = network_maps(s1, s2, point_map, k, functools.partial(functional_maps, s1, s2), nn_dtype(spec))
            test_seconds = 0.0
            tta_seconds_all.append(tta_seconds)
        test_seconds += time.perf_counter() - t
        post_seconds = 0.0
        if parsed["refine"] is not None:
            t = time.perf_counter()
            C_21, p2p_12 = refined_map(C_21, s1, s2, parsed["refine"], spec, p2p_12)
            post_seconds = time.perf_counter() - t
        write_map(out_dir / "maps" / f"{src}__{tgt}.txt", p2p_12)
        row: dict[str, Any] = {"source": src, "target": tgt, "seconds_tta": tta_seconds, "seconds_test": test_seconds,
                               "seconds_post": post_seconds}
        if s1.corres is not None and s2.corres is not None and tgt in geodesic_paths:
            if current_target != tgt:
                dist = read_h5(geodesic_paths[tgt], ["dist"])[0]["dist"]
                current_target = tgt
            n_common = min(len(s1.corres), len(s2.corres))  # a truncated .vts: its lines are a prefix
            errors = geodesic_error(dist, p2p_12, s1.corres[:n_common], s2.corres[:n_common],
                                    area_2=float(s2.mass.sum()))
            row.update(summarise_errors(errors))
            all_errors.append(errors.astype(np.float32))
            offsets.append(offsets[-1] + len(errors))
            evaluated_pairs.append((src, tgt))
        rows.append(row)

    short = {n: len(s.corres) for n, s in shapes.items() if s.corres is not None}
    notes = [f"{n}: ground truth truncated to {k} of {max(short.values())} points; its pairs use those points"
             for n, k in short.items() if k < max(short.values())]
    fields = ["source", "target", "mean", "p95", "max", "seconds_tta", "seconds_test", "seconds_post"]
    with open(out_dir / "pairs.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, "") for k in fields})
    np.savez(out_dir / "errors.npz", errors=np.concatenate(all_errors) if all_errors else np.zeros(0, np.float32),
             offsets=np.asarray(offsets, dtype=np.int64),
             pairs=np.asarray([f"{a}__{b}" for a, b in evaluated_pairs], dtype=str))
    timing = {
        "method": method, "device": str(dev), "device_name": describe_device(dev), "n_pairs": len(rows),
        "n_evaluated": len(evaluated_pairs),
        "k_eig": int(k), "nn_precision": spec.nn_precision, "precision": spec.precision, "point_map": point_map,
        "icp_samples": spec.icp_samples,
        "descriptor_seconds_per_shape": float(np.mean(pair_descriptor_seconds)) / 2 if pair_descriptor_seconds
        else descriptor_seconds,
        "test_seconds_per_pair": float(np.mean([r["seconds_test"] for r in rows])) if rows else 0.0,
        "post_seconds_per_pair": float(np.mean([r["seconds_post"] for r in rows])) if rows else 0.0,
        # test-time adaptation (``_tta``), apart from testing: None for the other methods
        "tta": None if tta is None else {key: tta[key] for key in ("steps", "lr", "batch_size", "n_samples")},
        "tta_seconds_per_pair": float(np.mean(tta_seconds_all)) if tta_seconds_all else None,
        "train_info": state.get("extra", {}),
        "warnings": notes,
    }
    with open(out_dir / "timing.json", "w") as fh:
        json.dump(timing, fh, indent=2)
    if all_errors:
        overall = summarise_errors(np.concatenate(all_errors))
        logger.info("%s: %d pairs, mean %.4f, p95 %.4f, max %.4f", method, len(evaluated_pairs), overall["mean"],
                    overall["p95"], overall["max"])
    else:
        logger.warning("%s: no ground truth for the test pairs; maps written, evaluation skipped", method)
    return timing
