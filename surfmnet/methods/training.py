"""Unsupervised SURFMNet training on a collection of per-shape caches: the run's set-up, the
resumable optimisation loop shared with FMNet, and ``train``.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from surfmnet.cache import read_cache
from surfmnet.methods import restarts
from surfmnet.methods.checkpoint import resume_from, save_checkpoint
from surfmnet.methods.devices import PRECISIONS, describe_device, pick_device, resolve_precision
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.methods.train_config import TrainConfig, learning_rate
from surfmnet.methods.train_data import ShapeTensors, load_shapes, sample_batch, shape_key
from surfmnet.methods.train_monitor import (
    MONITOR_SEED_OFFSET,
    ValidationMonitor,
    monitor_batches,
    term_gradient_norms,
    validation_loss,
)

logger = logging.getLogger(__name__)


def log_rows_up_to(log_csv: Path, step: int) -> list[list[str]]:
    """The rows of an existing log up to ``step`` (rows after the checkpoint are redone)."""
    if not log_csv.exists():
        return []
    with open(log_csv) as fh:
        rows = list(csv.reader(fh))[1:]
    return [r for r in rows if r and int(r[0]) <= step]


def setup_training(cache_paths: Sequence[str | os.PathLike], model_config: SurfmnetConfig,
                   train_config: TrainConfig, operator_paths: Sequence[str | os.PathLike] | None = None,
                   shapes: list[ShapeTensors] | None = None,
                   ) -> tuple[SURFMNet, list[ShapeTensors], torch.optim.Optimizer, torch.Generator, torch.device]:
    """Seeded model, shapes, optimizer and random stream for a training run on ``cache_paths``
    (and, for the diffusion backbone, their ``operator_paths``).

    The network keeps the caches' descriptor width (352 for SHOT with 11 bins, ``n_energies``
    for WKS, ...) and ``train_config.n_samples``; the rest of ``model_config`` is used as given.
    """
    if len(cache_paths) < 2:
        raise ValueError(f"training needs at least two shapes, got {len(cache_paths)}")
    device = pick_device(train_config.device)
    torch.manual_seed(train_config.seed)
    np.random.seed(train_config.seed)
    width = read_cache(cache_paths[0], names=[train_config.descriptor])[0][train_config.descriptor].shape[1]
    model_config = SurfmnetConfig.from_dict({**model_config.to_dict(), "n_samples": train_config.n_samples,
                                             "in_dim": int(width)})
    diffusion = model_config.backbone == "diffusion"
    if diffusion and operator_paths is None:
        raise ValueError("the diffusion backbone needs each shape's operators (the operators rule)")
    model = SURFMNet(model_config).to(device)
    if shapes is None:
        shapes = load_shapes(cache_paths, model_config.k_eig, train_config.descriptor, model_config.in_dim, device,
                             operator_paths=operator_paths if diffusion else None,
                             diffusion_k=model_config.diffusion_k if diffusion else 0)
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.lr)
    generator = torch.Generator().manual_seed(train_config.seed)
    return model, shapes, optimizer, generator, device


def run_steps(step_loss: Callable[[int], dict[str, torch.Tensor]], model: SURFMNet, optimizer: torch.optim.Optimizer,
              generator: torch.Generator, train_config: TrainConfig, log_csv: str | os.PathLike,
              columns: Sequence[str], objective: str, resume_path: str | os.PathLike | None = None,
              checkpoint_extra: dict[str, Any] | None = None, progress: bool = True, desc: str = "train",
              snapshot_dir: str | os.PathLike | None = None, snapshot_every: int = 0,
              snapshot_seconds: float = 0.0, monitor: ValidationMonitor | None = None,
              last_step: int | None = None) -> tuple[dict[str, float], int, int]:
    """The resumable optimisation loop shared by SURFMNet and FMNet training.

    Each step's learning rate follows :func:`learning_rate` (of the step: a resumed run follows
    the schedule; the schedule runs to ``n_steps`` even when ``max_seconds`` ends the run first).

    Parameters
    ----------
    step_loss : callable
        ``step_loss(step)`` draws a batch from ``generator`` and returns named scalar tensors, among
        them ``objective``.
    columns : names of ``step_loss``'s outputs logged per step (``log_csv``: step, seconds, *columns);
        a column a step does not return (e.g. gradient norms, every N steps) is left empty
    objective : the output minimised
    resume_path : rolling checkpoint, written every ``checkpoint_every`` steps; if present and
        compatible (same configs and ``checkpoint_extra``), the loop resumes from it
    snapshot_dir, snapshot_every : also keep ``snapshot_dir/step_<n>.pt`` every ``snapshot_every`` steps
    snapshot_seconds : also keep a snapshot each time this many more seconds of training have passed
        (convergence against wall-clock time); each snapshot's ``extra`` holds its ``seconds``
    monitor : validation loss every ``monitor.every`` steps (column ``val_total``, empty on other
        steps), the best weights, and early stopping (:class:`ValidationMonitor`); updated in place
    last_step : stop after this step (a checkpoint is written there) instead of ``n_steps``; the
        learning-rate schedule still runs to ``n_steps`` (a restart candidate's screening)

    Returns
    -------
    last : dict name -> float, the last step's logged values
    start : the step the loop resumed from (0: from scratch)
    end : the last step run (``n_steps`` or ``last_step``, or earlier when the wall-clock budget or
        the monitor's patience ran out)

    Notes
    -----
    The log's columns are step, seconds, ``columns``, ``lr`` (the step's learning rate; only with
    a schedule or a warm-up, where it varies) and, with a ``monitor``, ``val_total``.
    """
    log_csv = Path(log_csv)
    start, saved = 0, {}
    resume = Path(resume_path) if resume_path else None
    if resume is not None and resume.exists():
        start, saved = resume_from(resume, model, optimizer, generator, train_config,
                                   expected_extra=checkpoint_extra)
    # the whole log so far, carried by each rolling checkpoint (older checkpoints: the file's rows)
    rows = [list(r) for r in saved.get("rows", [])] or (log_rows_up_to(log_csv, start) if start else [])
    elapsed = float(saved.get("elapsed", 0.0))
    if monitor is not None and saved.get("monitor"):
        monitor.restore(saved["monitor"])
    # the learning rate is logged when it varies (a schedule or a warm-up): default logs keep their columns
    log_lr = train_config.lr_schedule != "constant" or train_config.warmup_steps > 0
    header = ["step", "seconds", *columns, *(["lr"] if log_lr else []), *(["val_total"] if monitor is not None else [])]
    # a screened candidate's rows (no monitor) lack the trailing val_total: empty there, as between evaluations
    rows = [row + [""] * (len(header) - len(row)) for row in rows]
    log_csv.parent.mkdir(parents=True, exist_ok=True)
    with open(log_csv, "w", newline="") as fh:
        csv.writer(fh).writerows([header, *rows])

    final = train_config.n_steps if last_step is None else min(last_step, train_config.n_steps)
    logger.info("%s: steps %d..%d", desc, start + 1, final)
    model.train()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=final, initial=min(start, final), desc=desc, unit="step", mininterval=2.0)
    t0 = time.perf_counter() - elapsed  # seconds in the log count the whole training, across resumes
    last: dict[str, float] = {}
    step = start
    next_snapshot = snapshot_seconds + elapsed if snapshot_seconds else float("inf")
    with open(log_csv, "a", newline="") as fh:
        writer = csv.writer(fh)
        for step in range(start + 1, final + 1):
            lr = learning_rate(step, train_config.n_steps, train_config.lr, train_config.lr_schedule,
                               train_config.warmup_steps, train_config.lr_min_fraction)
            for group in optimizer.param_groups:
                group["lr"] = lr
            out = step_loss(step)
            optimizer.zero_grad(set_to_none=True)
            out[objective].backward()
            optimizer.step()
            last = {k: float(out[k].detach()) for k in columns if k in out}
            if not np.isfinite(last[objective]):
                raise FloatingPointError(f"{desc} diverged at step {step}: loss {last}")
            stop = False
            val = ""
            if monitor is not None and monitor.due(step, train_config.n_steps):
                value = float(monitor.evaluate())
                model.train()
                stop = monitor.update(step, value, model)
                val = f"{value:.6g}"
            rows.append([str(step), f"{time.perf_counter() - t0:.3f}",
                         *(f"{last[k]:.6g}" if k in last else "" for k in columns),
                         *([f"{lr:.6g}"] if log_lr else []), *([val] if monitor is not None else [])])
            writer.writerow(rows[-1])
            if step % 10 == 0:
                fh.flush()  # the log is readable while training runs
            if bar is not None:
                bar.update(1)
                bar.set_postfix({k: f"{v:.3g}" for k, v in last.items()}, refresh=False)
            if resume is not None and (step % train_config.checkpoint_every == 0 or step == final):
                fh.flush()
                log_state: dict[str, Any] = {"rows": rows, "elapsed": time.perf_counter() - t0}
                if monitor is not None:
                    log_state["monitor"] = monitor.state()
                save_checkpoint(resume, model, optimizer, step, train_config, generator, extra=checkpoint_extra,
                                training_log=log_state)
            now = time.perf_counter() - t0
            by_steps = snapshot_every and step % snapshot_every == 0
            by_time = snapshot_seconds and now >= next_snapshot
            if snapshot_dir is not None and (by_steps or by_time):
                save_checkpoint(Path(snapshot_dir) / f"step_{step:06d}.pt", model, None, step, train_config,
                                extra={"seconds": now})
                while snapshot_seconds and next_snapshot <= now:
                    next_snapshot += snapshot_seconds
            if train_config.max_seconds is not None and time.perf_counter() - t0 >= train_config.max_seconds:
                logger.info("%s: wall-clock budget of %.0f s reached at step %d", desc, train_config.max_seconds,
                            step)
                break
            if stop:
                logger.info("%s: no validation improvement in %d evaluations, stopping at step %d (best: step %d)",
                            desc, monitor.patience, step, monitor.best_step)
                break
    if bar is not None:
        bar.close()
    return last, start, step


@dataclass
class PreparedRun:
    """A seeded run ready for :func:`run_steps`: its model, data, optimiser, stream and step."""

    model: SURFMNet
    shapes: list[ShapeTensors]
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    device: torch.device
    precision: str
    terms: list[str]  # the enabled loss terms (E1..E4, coupling)
    columns: list[str]  # the per-step log's columns
    rotate: bool  # an extrinsic input (xyz) is randomly rotated in training
    step_loss: Callable[[int], dict[str, torch.Tensor]]


def prepare_run(cache_paths: Sequence[str | os.PathLike], model_config: SurfmnetConfig, train_config: TrainConfig,
                operator_paths: Sequence[str | os.PathLike] | None = None,
                shapes: list[ShapeTensors] | None = None) -> PreparedRun:
    """:func:`setup_training` and the step that draws a batch and returns the loss terms (with the
    gradient norms every ``grad_norm_every`` steps); ``shapes`` reuses shapes loaded for the same
    caches (a restart candidate)."""
    model, shapes, optimizer, generator, device = setup_training(cache_paths, model_config, train_config,
                                                                 operator_paths, shapes=shapes)
    precision = resolve_precision(train_config.precision, device)
    model.autocast_dtype = PRECISIONS[precision]
    terms = [f"E{i + 1}" for i, on in enumerate(model.config.enabled) if on]
    if model.config.coupling_weight > 0:
        terms.append("coupling")
    rotate = train_config.descriptor == "xyz"  # an extrinsic input learns rotation invariance from data
    weighted = [f"{t}_weighted" for t in terms]
    grad_columns = [f"grad_{t}" for t in terms] if train_config.grad_norm_every else []

    def step_loss(step: int) -> dict[str, torch.Tensor]:
        batch = sample_batch(shapes, train_config.batch_size, train_config.n_samples, generator, rotate=rotate)
        out = model.loss(batch, generator=generator)
        if train_config.grad_norm_every and (step % train_config.grad_norm_every == 0 or step == 1):
            out.update(term_gradient_norms(model.net, out, terms))
        return out

    return PreparedRun(model, shapes, optimizer, generator, device, precision, terms,
                       ["total", *terms, *weighted, *grad_columns], rotate, step_loss)


def screen_restarts(cache_paths: Sequence[str | os.PathLike], model_config: SurfmnetConfig,
                    train_config: TrainConfig, resume_path: str | os.PathLike, log_csv: str | os.PathLike,
                    operator_paths: Sequence[str | os.PathLike] | None = None,
                    progress: bool = True) -> tuple[dict[str, Any], list[ShapeTensors] | None]:
    """Train each candidate seed of ``train_config.restarts`` for ``restart_steps`` steps, score
    it by its unsupervised loss on fixed pairs of the training shapes (no ground truth; the same
    pairs and vertex samples for every candidate), and make the lowest one's checkpoint the run's
    rolling checkpoint ``resume_path``, from which :func:`train` goes on.

    Each candidate logs to ``<log stem>.restart<r>.csv`` (kept) and checkpoints to
    ``<resume stem>.restart<r>.pt`` (dropped after the choice). The record
    ``<resume stem>.restarts.json`` (:func:`~surfmnet.methods.restarts.read_record`) holds the
    scores as they come and then the choice, so an interrupted screening resumes with the
    candidate it was on, and a resumed training does not screen again.

    Returns
    -------
    record : ``scores`` (seed -> score), ``seed`` (the chosen one), ``seconds``
    shapes : the training shapes as loaded for the candidates, for the run that goes on (None when no
        candidate trained in this call)
    """
    resume_path = Path(resume_path)
    key = {"model": model_config.to_dict(),
           "train": {k: v for k, v in dataclasses.asdict(train_config).items() if k != "device"}}
    record_path = restarts.record_file(resume_path)
    record = restarts.read_record(record_path, key)
    if record["seed"] is not None:
        return record, None
    seeds = restarts.candidate_seeds(train_config.seed, train_config.restarts)
    shapes = None
    for index, seed in enumerate(seeds):
        if str(seed) in record["scores"]:
            continue
        t0 = time.perf_counter()
        candidate = dataclasses.replace(train_config, seed=seed)
        run = prepare_run(cache_paths, model_config, candidate, operator_paths, shapes=shapes)
        shapes = run.shapes
        run_steps(run.step_loss, run.model, run.optimizer, run.generator, candidate,
                  restarts.candidate_file(log_csv, index), run.columns, "total",
                  resume_path=restarts.candidate_file(resume_path, index), progress=progress,
                  desc=f"restart {index + 1}/{len(seeds)} (seed {seed})", last_step=train_config.restart_steps)
        score_seed = train_config.seed + restarts.SCORE_SEED_OFFSET
        batches = monitor_batches(run.shapes, train_config.batch_size, train_config.n_samples, score_seed,
                                  rotate=run.rotate)
        record["scores"][str(seed)] = validation_loss(run.model, batches, score_seed)
        record["seconds"] += time.perf_counter() - t0
        restarts.write_record(record_path, record)
        logger.info("restart %d/%d (seed %d): loss %.6g on %d fixed training pairs after %d steps", index + 1,
                    len(seeds), seed, record["scores"][str(seed)], sum(len(b["mass_1"]) for b in batches),
                    train_config.restart_steps)
    chosen = restarts.choose({int(seed): value for seed, value in record["scores"].items()})
    files = [restarts.candidate_file(resume_path, index) for index in range(len(seeds))]
    restarts.hand_over(files[seeds.index(chosen)], resume_path, [f for s, f in zip(seeds, files) if s != chosen])
    record["seed"] = chosen
    restarts.write_record(record_path, record)
    logger.info("restarts: seed %d goes on to step %d", chosen, train_config.n_steps)
    return record, shapes


def train(cache_paths: Sequence[str | os.PathLike], model_out: str | os.PathLike, log_csv: str | os.PathLike,
          model_config: SurfmnetConfig, train_config: TrainConfig, resume_path: str | os.PathLike | None = None,
          progress: bool = True, snapshot_dir: str | os.PathLike | None = None,
          snapshot_every: int = 0, snapshot_seconds: float = 0.0,
          operator_paths: Sequence[str | os.PathLike] | None = None,
          monitor_paths: Sequence[str | os.PathLike] | None = None,
          monitor_operator_paths: Sequence[str | os.PathLike] | None = None) -> dict[str, Any]:
    """Train SURFMNet (either backbone) without ground truth and write the final checkpoint.

    With ``train_config.monitor_every > 0``, the model's own unsupervised loss on fixed pairs of
    the ``monitor_paths`` shapes (else of the training shapes; :func:`monitor_batches`) is evaluated every ``monitor_every``
    steps, and the written model is the one with the lowest such loss (not the last), whether the
    run ends at ``n_steps``, at ``max_seconds`` or when ``patience`` runs out. With
    ``train_config.restarts > 1``, :func:`screen_restarts` first picks the seed that goes on.

    Parameters
    ----------
    cache_paths : per-shape caches to optimise on (at least two)
    model_out : final checkpoint
    log_csv : one row per step: step, seconds, total, each enabled raw term, each weighted term,
        every ``train_config.grad_norm_every`` steps each weighted term's gradient norm, with a
        schedule or warm-up the learning rate ``lr``, and with monitoring ``val_total`` (empty
        between evaluations); with restarts, the chosen candidate's steps first
    resume_path : rolling checkpoint; if present and compatible, training resumes from it (with
        restarts and no ``resume_path``, the candidates' checkpoints live in a temporary folder)
    snapshot_dir, snapshot_every, snapshot_seconds : also keep ``snapshot_dir/step_<n>.pt`` every
        ``snapshot_every`` steps (the loss/error correlation study) or every ``snapshot_seconds`` of
        training (the training study's convergence curves)
    operator_paths : the diffusion backbone's operator files, one per cache
    monitor_paths : caches of the validation shapes (at least two; None or empty: monitoring watches fixed
        pairs of the training shapes)
    monitor_operator_paths : their operator files (the diffusion backbone)

    Returns
    -------
    dict with ``seconds``, ``seconds_per_step`` (of the steps this call ran after any screening),
    ``steps`` (steps run), ``final`` (last terms), ``device``; with monitoring also ``best_step``,
    ``best_val_total`` and ``stopped_early`` (patience ran out); with restarts ``seed`` (the chosen
    one) and ``restarts`` (seeds, scores, steps and the screening's seconds). It is also the
    written checkpoint's ``extra``; that checkpoint's ``step`` is ``best_step`` with monitoring
    (the step of its weights), else the last step.
    """
    screening, shapes = None, None
    with tempfile.TemporaryDirectory(prefix="surfmnet-restarts-") as scratch:
        if train_config.restarts > 1:
            resume_path = resume_path if resume_path is not None else Path(scratch) / "resume.pt"
            screening, shapes = screen_restarts(cache_paths, model_config, train_config, resume_path, log_csv,
                                        operator_paths, progress)
            train_config = dataclasses.replace(train_config, seed=int(screening["seed"]))
        info = _train_run(cache_paths, model_out, log_csv, model_config, train_config, resume_path, progress,
                          snapshot_dir, snapshot_every, snapshot_seconds, operator_paths, monitor_paths,
                          monitor_operator_paths, screening, shapes)
    return info


def _train_run(cache_paths, model_out, log_csv, model_config, train_config, resume_path, progress, snapshot_dir,
               snapshot_every, snapshot_seconds, operator_paths, monitor_paths, monitor_operator_paths,
               screening, shapes) -> dict[str, Any]:
    run = prepare_run(cache_paths, model_config, train_config, operator_paths, shapes=shapes)
    model, shapes, device = run.model, run.shapes, run.device
    logger.info("training on %d shapes, %s, device %s, %s", len(shapes), train_config.preset, device, run.precision)

    monitor = None
    if train_config.monitor_every:
        if monitor_paths is not None and len(monitor_paths) == 1:
            raise ValueError(f"monitor_every = {train_config.monitor_every} needs at least two validation shapes "
                             f"(monitor_paths), got 1")
        if not monitor_paths:  # no validation shapes: fixed pairs of the training shapes (no ground truth)
            val_shapes, what = shapes, "training"
        else:
            if diffusion := model.config.backbone == "diffusion":
                if monitor_operator_paths is None:
                    raise ValueError("the diffusion backbone needs the validation shapes' operators "
                                     "(monitor_operator_paths)")
            train_ops = operator_paths if diffusion else [None] * len(cache_paths)
            loaded = {shape_key(c, o): s for c, o, s in zip(cache_paths, train_ops, shapes, strict=True)}  # reused, not re-read
            val_shapes = load_shapes(monitor_paths, model.config.k_eig, train_config.descriptor, model.config.in_dim,
                                     device, operator_paths=monitor_operator_paths if diffusion else None,
                                     diffusion_k=model.config.diffusion_k if diffusion else 0, loaded=loaded)
            what = "validation"
        batches = monitor_batches(val_shapes, train_config.batch_size, train_config.n_samples,
                                  train_config.seed + MONITOR_SEED_OFFSET, rotate=run.rotate)
        monitor = ValidationMonitor(lambda: validation_loss(model, batches, train_config.seed + MONITOR_SEED_OFFSET),
                                    train_config.monitor_every, train_config.patience)
        logger.info("monitoring the loss on %d %s pairs of %d shapes every %d steps",
                    sum(len(b["mass_1"]) for b in batches), what, len(val_shapes), train_config.monitor_every)

    t0 = time.perf_counter()
    last, start, end = run_steps(run.step_loss, model, run.optimizer, run.generator, train_config, log_csv,
                                 run.columns, "total", resume_path=resume_path,
                                 progress=progress, desc="train", snapshot_dir=snapshot_dir,
                                 snapshot_every=snapshot_every, snapshot_seconds=snapshot_seconds, monitor=monitor)
    seconds = time.perf_counter() - t0
    done = end - start
    info = {"seconds": seconds, "seconds_per_step": seconds / max(done, 1), "steps": end, "final": last,
            "device": str(device), "device_name": describe_device(device), "precision": run.precision,
            "n_shapes": len(shapes), "shapes": [s.name for s in shapes],
            "preprocess": shapes[0].params, "descriptor": train_config.descriptor,
            "train_vertices": train_config.train_vertices}
    if screening is not None:
        info.update(seed=train_config.seed, restarts={
            "seeds": [int(s) for s in screening["scores"]], "scores": list(screening["scores"].values()),
            "steps": train_config.restart_steps, "seconds": screening["seconds"]})
    saved_step = end
    if monitor is not None and monitor.best_state is not None:
        model.load_state_dict(monitor.best_state)  # the best model by validation loss, not the last
        info.update(best_step=monitor.best_step, best_val_total=monitor.best_value, stopped_early=monitor.stopped)
        saved_step = monitor.best_step
        logger.info("best validation loss %.6g at step %d of %d", monitor.best_value, monitor.best_step, end)
    save_checkpoint(model_out, model, None, saved_step, train_config, extra=info)
    logger.info("trained %d steps in %.1fs (%.3fs/step), final %s", done, seconds, info["seconds_per_step"], last)
    return info
