"""The studies' model runs: every snapshot of a training evaluated, and a model's loss per pair.

Their tables and plots: :mod:`surfmnet.evaluation.studies`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from surfmnet.evaluation.studies import _NO_STATS, correlation_report, eval_stats
from surfmnet.specs import EvaluationSpec, RunSpec


def pair_losses(model_path: str | os.PathLike, caches: Mapping[str, str | os.PathLike],
                pairs: Sequence[tuple[str, str]], descriptor: str = RunSpec.descriptor, seed: int = 0) -> list[float]:
    """The unsupervised loss (weighted E1..E4) of a trained model on each pair, at full resolution.

    Needs no ground truth, so it is what a user has to judge a map by; the correlation study
    checks how well it ranks pairs by their true error.
    """
    import torch

    from surfmnet.methods.checkpoint import load_model
    from surfmnet.methods.train_data import load_shapes

    model, _ = load_model(model_path)
    names = sorted({s for pair in pairs for s in pair})
    shapes = dict(zip(names, load_shapes([caches[n] for n in names], model.config.k_eig, descriptor,
                                         model.config.in_dim, torch.device("cpu"))))
    generator = torch.Generator().manual_seed(seed)
    losses = []
    with torch.no_grad():
        for src, tgt in pairs:
            batch = {}
            for side, name in (("1", src), ("2", tgt)):
                shape = shapes[name]
                for key in ("feats", "evecs", "mass", "evals"):
                    batch[f"{key}_{side}"] = getattr(shape, key)[None]
            losses.append(float(model.loss(batch, generator=generator)["total"]))
    return losses


def evaluate_snapshots(out_json: str | os.PathLike, snapshot_dir: str | os.PathLike, final_model: str | os.PathLike,
                       caches: Mapping[str, str | os.PathLike], geodesics: Mapping[str, str | os.PathLike],
                       pairs: Sequence[tuple[str, str]], work_dir: str | os.PathLike,
                       spec: EvaluationSpec | None = None, descriptor: str = RunSpec.descriptor,
                       device: str = RunSpec.device, operator_paths: Mapping[str, str | os.PathLike] | None = None,
                       ) -> list[dict[str, Any]]:
    """Evaluate every snapshot of a training run, and its final model, on ``pairs``.

    Writes ``out_json``: one row per snapshot, ``{"step", "seconds", "mean", "p95", "max", "eval"}``
    (``eval``: its evaluation folder under ``work_dir``), the final model last. ``spec``: the
    evaluation record of every snapshot (None: its defaults, the schema's). ``operator_paths``: per
    evaluated shape, its DiffusionNet operators (a run with the diffusion backbone).
    """
    from surfmnet.evaluation.evaluate import evaluate_method
    from surfmnet.methods.checkpoint import load_checkpoint

    work_dir = Path(work_dir)
    final = Path(final_model)
    final_state = load_checkpoint(final)
    snapshots = [(p, load_checkpoint(p)) for p in sorted(Path(snapshot_dir).glob("step_*.pt"))]
    # a snapshot at the final step is the final model itself, evaluated last
    checkpoints = [(p, s) for p, s in snapshots if int(s["step"]) != int(final_state["step"])]
    checkpoints.append((final, final_state))
    rows = []
    for ckpt, state in checkpoints:
        step = int(state["step"])
        folder = work_dir / ("final" if ckpt == final else f"step_{step:06d}")
        evaluate_method("surfmnet_sub", ckpt, caches, geodesics, pairs, folder, spec, descriptor=descriptor,
                        progress=False, device=device,
                        operator_paths=dict(operator_paths) if operator_paths is not None else None)
        stats = eval_stats(folder, default=_NO_STATS)
        rows.append({"step": step, "seconds": float((state.get("extra") or {}).get("seconds", float("nan"))),
                     **stats, "eval": str(folder)})
    Path(out_json).write_text(json.dumps(rows, indent=2))
    return rows


def correlation_study(out_png: str | os.PathLike, out_json: str | os.PathLike, curve_json: str | os.PathLike,
                      train_log: str | os.PathLike, final_model: str | os.PathLike,
                      caches: Mapping[str, str | os.PathLike], pairs: Sequence[tuple[str, str]], dataset: str,
                      descriptor: str = RunSpec.descriptor, seed: int = 0) -> dict[str, Any]:
    """Loss against error from a run's evaluated snapshots (:func:`evaluate_snapshots`), plus the final
    model's loss per validation pair (:func:`pair_losses`) against that pair's error."""
    evals = {int(p["step"]): p["eval"] for p in json.loads(Path(curve_json).read_text())}
    losses = pair_losses(final_model, caches, pairs, descriptor=descriptor, seed=seed)
    return correlation_report(out_png, out_json, train_log, evals, dataset,
                              pair_loss=dict(zip(map(tuple, pairs), losses)))
