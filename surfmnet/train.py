"""Unsupervised SURFMNet training on a collection of per-shape caches.

Each step draws ``batch_size`` random pairs of distinct shapes, ``n_samples`` random
vertices independently on each shape, and minimises the weighted structural
penalties of the two functional maps (no ground truth is ever read). Checkpoints
carry the model config and the training state, so an interrupted run resumes from
its last checkpoint with the same random streams.
"""

from __future__ import annotations

import csv
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from .cache import read_cache
from .mesh import InputError
from .model import SURFMNet, SurfmnetConfig, subsample_vertices

logger = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1


@dataclass
class TrainConfig:
    """Training schedule (a preset of ``config.yaml``) and reproducibility settings."""

    batch_size: int = 4
    n_steps: int = 500
    lr: float = 1e-3
    n_samples: int = 1500
    checkpoint_every: int = 100
    seed: int = 0
    descriptor: str = "shot"
    device: str = "auto"
    preset: str = "custom"


@dataclass
class ShapeTensors:
    """One shape's inputs on the training device. feats (V,D), evecs (V,K), mass (V,), evals (K,)."""

    name: str
    feats: torch.Tensor
    evecs: torch.Tensor
    mass: torch.Tensor
    evals: torch.Tensor
    params: dict = field(default_factory=dict)  # preprocessing parameters of the cache


def configs_from_workflow(model: dict[str, Any], preset: dict[str, Any], seed: int, descriptor: str, device: str,
                          overrides: dict[str, Any] | None = None) -> tuple[SurfmnetConfig, TrainConfig]:
    """Model and training configs from the workflow's ``model`` section and a ``presets`` entry.

    A preset may override ``k_eig`` and ``activation``; ``overrides`` (studies) may override
    any model field (e.g. ``enabled`` for the ablation, ``k_eig`` for the K sensitivity).
    """
    fields = {"n_blocks": model["n_blocks"], "activation": preset.get("activation", model["activation"]),
              "k_eig": preset.get("k_eig", model["k_eig"]), "weights": tuple(model["weights"]),
              "enabled": tuple(model["enabled"]), "e4_fraction": model["e4_fraction"],
              "n_samples": preset["n_samples"]}
    fields.update(overrides or {})
    train_config = TrainConfig(batch_size=preset["batch_size"], n_steps=preset["n_steps"], lr=preset["lr"],
                               n_samples=preset["n_samples"], checkpoint_every=preset.get("checkpoint_every", 100),
                               seed=seed, descriptor=descriptor, device=device, preset=preset.get("name", "custom"))
    return SurfmnetConfig(**fields), train_config


def pick_device(requested: str = "auto") -> torch.device:
    """``auto``: CUDA when available, else CPU."""
    if requested == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if requested == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("device 'cuda' requested but torch.cuda.is_available() is False")
    return torch.device(requested)


def describe_device(device: torch.device) -> str:
    """Human-readable device: GPU name, or CPU model and the threads torch uses."""
    if device.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(device)})"
    model = ""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), "")
    except OSError:
        pass
    import platform

    return f"cpu ({model or platform.processor() or 'unknown'}, {torch.get_num_threads()} threads)"


def load_shapes(cache_paths: Sequence[str | os.PathLike], k: int, descriptor: str, in_dim: int,
                device: torch.device) -> list[ShapeTensors]:
    """Read caches and move the training inputs to ``device`` as float32."""
    shapes = []
    for path in cache_paths:
        data, attrs = read_cache(path, names=["mass", "evals", "evecs", descriptor], k=k,
                                 descriptor=descriptor, descriptor_dim=in_dim)
        to = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)  # noqa: E731
        shapes.append(ShapeTensors(name=str(attrs.get("shape", Path(path).stem)), feats=to(data[descriptor]),
                                   evecs=to(data["evecs"]), mass=to(data["mass"]), evals=to(data["evals"]),
                                   params=dict(attrs.get("params", {}))))
    return shapes


def sample_batch(shapes: Sequence[ShapeTensors], batch_size: int, n_samples: int,
                 generator: torch.Generator) -> dict[str, torch.Tensor]:
    """A batch of random pairs of distinct shapes with independently sub-sampled vertices.

    Returns feats_i (B,n,D), evecs_i (B,n,K), mass_i (B,n) (rescaled, see
    :func:`surfmnet.model.subsample_vertices`), evals_i (B,K) for i = 1, 2.
    """
    n_shapes = len(shapes)
    n = min(n_samples, min(len(s.mass) for s in shapes))
    first = torch.randint(n_shapes, (batch_size,), generator=generator)
    # a uniform draw among the other shapes: offset in 1..n-1
    second = (first + torch.randint(1, n_shapes, (batch_size,), generator=generator)) % n_shapes
    batch: dict[str, list[torch.Tensor]] = {}
    for side, picks in (("1", first), ("2", second)):
        for key in ("feats", "evecs", "mass", "evals"):
            batch[f"{key}_{side}"] = []
        for i in picks.tolist():
            s = shapes[i]
            evecs, mass, feats = subsample_vertices(n, s.evecs[None], s.mass[None], s.feats[None],
                                                    generator=generator if s.evecs.device.type == "cpu" else None)
            batch[f"feats_{side}"].append(feats[0])
            batch[f"evecs_{side}"].append(evecs[0])
            batch[f"mass_{side}"].append(mass[0])
            batch[f"evals_{side}"].append(s.evals)
    return {k: torch.stack(v) for k, v in batch.items()}


def save_checkpoint(path: str | os.PathLike, model: SURFMNet, optimizer: torch.optim.Optimizer | None,
                    step: int, train_config: TrainConfig, generator: torch.Generator | None = None,
                    extra: dict[str, Any] | None = None, training_log: dict[str, Any] | None = None) -> None:
    """Atomically write a checkpoint that carries its configs (loadable with ``weights_only=True``).

    ``training_log`` (rolling checkpoints): ``{"rows": [[step, seconds, ...], ...], "elapsed": s}``,
    the log up to ``step``, so a resumed run rebuilds its log even when the file is gone
    (Snakemake deletes the outputs of an interrupted job, the log among them).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "checkpoint_version": CHECKPOINT_VERSION,
        "model_config": model.config.to_dict(),
        "train_config": asdict(train_config),
        "state_dict": model.state_dict(),
        "step": step,
        "extra": extra or {},
    }
    if training_log is not None:
        state["training_log"] = training_log
    if optimizer is not None:
        state["optimizer"] = optimizer.state_dict()
    if generator is not None:
        state["generator"] = generator.get_state()
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint safely (``weights_only=True``) and check its version."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "checkpoint does not exist (train a model first)")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # unpickling errors come in many types
        raise InputError(path, f"not a loadable surfmnet checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(state, dict) or state.get("checkpoint_version") != CHECKPOINT_VERSION:
        raise InputError(path, f"checkpoint version {state.get('checkpoint_version') if isinstance(state, dict) else '?'} "
                         f"is not the supported {CHECKPOINT_VERSION}")
    return state


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[SURFMNet, dict[str, Any]]:
    """Model in eval mode plus the checkpoint dict (configs, step, extra)."""
    state = load_checkpoint(path, map_location=device)
    try:
        model = SURFMNet(SurfmnetConfig.from_dict(state["model_config"]))
        model.load_state_dict(state["state_dict"])
    except (ValueError, RuntimeError, KeyError) as err:
        raise InputError(path, f"checkpoint does not match this version of the model ({err})") from None
    model.to(device).eval()
    return model, state


def resume_from(path: Path, model: SURFMNet, optimizer: torch.optim.Optimizer, generator: torch.Generator,
                train_config: TrainConfig, expected_extra: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
    """Load a compatible rolling checkpoint into model, optimizer and generator.

    Returns its step and its ``training_log`` (see :func:`save_checkpoint`; empty in older
    checkpoints), or ``(0, {})`` (start from scratch, with a warning) when the checkpoint was
    written with another model or training config, or lacks the ``expected_extra`` entries
    (e.g. another method).
    """
    state = load_checkpoint(path)
    extra = state.get("extra") or {}
    if any(extra.get(k) != v for k, v in (expected_extra or {}).items()):
        logger.warning("resume checkpoint %s is from another method (%s); starting from scratch", path, extra)
        return 0, {}
    if state["model_config"] != model.config.to_dict():
        logger.warning("resume checkpoint %s has another model config; starting from scratch", path)
        return 0, {}
    saved = {k: v for k, v in dict(state["train_config"]).items() if k != "device"}
    if saved != {k: v for k, v in asdict(train_config).items() if k != "device"}:
        logger.warning("resume checkpoint %s has another training config; starting from scratch", path)
        return 0, {}
    model.load_state_dict(state["state_dict"])
    optimizer.load_state_dict(state["optimizer"])
    generator.set_state(state["generator"])
    logger.info("resuming from %s at step %d", path, state["step"])
    return int(state["step"]), dict(state.get("training_log") or {})


def log_rows_up_to(log_csv: Path, step: int) -> list[list[str]]:
    """The rows of an existing log up to ``step`` (rows after the checkpoint are redone)."""
    if not log_csv.exists():
        return []
    with open(log_csv) as fh:
        rows = list(csv.reader(fh))[1:]
    return [r for r in rows if r and int(r[0]) <= step]


def setup_training(cache_paths: Sequence[str | os.PathLike], model_config: SurfmnetConfig,
                   train_config: TrainConfig) -> tuple[SURFMNet, list[ShapeTensors], torch.optim.Optimizer,
                                                       torch.Generator, torch.device]:
    """Seeded model, shapes, optimizer and random stream for a training run on ``cache_paths``.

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
    model = SURFMNet(model_config).to(device)
    shapes = load_shapes(cache_paths, model_config.k_eig, train_config.descriptor, model_config.in_dim, device)
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.lr)
    generator = torch.Generator().manual_seed(train_config.seed)
    return model, shapes, optimizer, generator, device


def run_steps(step_loss: Callable[[], dict[str, torch.Tensor]], model: SURFMNet, optimizer: torch.optim.Optimizer,
              generator: torch.Generator, train_config: TrainConfig, log_csv: str | os.PathLike,
              columns: Sequence[str], objective: str, resume_path: str | os.PathLike | None = None,
              checkpoint_extra: dict[str, Any] | None = None, progress: bool = True, desc: str = "train",
              snapshot_dir: str | os.PathLike | None = None, snapshot_every: int = 0) -> tuple[dict[str, float], int]:
    """The resumable optimisation loop shared by SURFMNet and FMNet training.

    Parameters
    ----------
    step_loss : callable
        Draws a batch from ``generator`` and returns named scalar tensors, among them ``objective``.
    columns : names of ``step_loss``'s outputs logged per step (``log_csv``: step, seconds, *columns)
    objective : the output minimised
    resume_path : rolling checkpoint, written every ``checkpoint_every`` steps; if present and
        compatible (same configs and ``checkpoint_extra``), the loop resumes from it
    snapshot_dir, snapshot_every : also keep ``snapshot_dir/step_<n>.pt`` every ``snapshot_every`` steps

    Returns
    -------
    last : dict name -> float, the last step's logged values
    start : the step the loop resumed from (0: from scratch)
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
    log_csv.parent.mkdir(parents=True, exist_ok=True)
    with open(log_csv, "w", newline="") as fh:
        csv.writer(fh).writerows([["step", "seconds", *columns], *rows])

    logger.info("%s: steps %d..%d", desc, start + 1, train_config.n_steps)
    model.train()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=train_config.n_steps, initial=start, desc=desc, unit="step", mininterval=2.0)
    t0 = time.perf_counter() - elapsed  # seconds in the log count the whole training, across resumes
    last: dict[str, float] = {}
    with open(log_csv, "a", newline="") as fh:
        writer = csv.writer(fh)
        for step in range(start + 1, train_config.n_steps + 1):
            out = step_loss()
            optimizer.zero_grad(set_to_none=True)
            out[objective].backward()
            optimizer.step()
            last = {k: float(out[k].detach()) for k in columns}
            if not np.isfinite(last[objective]):
                raise FloatingPointError(f"{desc} diverged at step {step}: loss {last}")
            rows.append([str(step), f"{time.perf_counter() - t0:.3f}", *(f"{last[k]:.6g}" for k in columns)])
            writer.writerow(rows[-1])
            if step % 10 == 0:
                fh.flush()  # the log is readable while training runs
            if bar is not None:
                bar.update(1)
                bar.set_postfix({k: f"{v:.3g}" for k, v in last.items()}, refresh=False)
            if resume is not None and (step % train_config.checkpoint_every == 0 or step == train_config.n_steps):
                fh.flush()
                save_checkpoint(resume, model, optimizer, step, train_config, generator, extra=checkpoint_extra,
                                training_log={"rows": rows, "elapsed": time.perf_counter() - t0})
            if snapshot_dir is not None and snapshot_every and step % snapshot_every == 0:
                save_checkpoint(Path(snapshot_dir) / f"step_{step:06d}.pt", model, None, step, train_config)
    if bar is not None:
        bar.close()
    return last, start


def train(cache_paths: Sequence[str | os.PathLike], model_out: str | os.PathLike, log_csv: str | os.PathLike,
          model_config: SurfmnetConfig, train_config: TrainConfig, resume_path: str | os.PathLike | None = None,
          progress: bool = True, snapshot_dir: str | os.PathLike | None = None,
          snapshot_every: int = 0) -> dict[str, Any]:
    """Train SURFMNet without ground truth and write the final checkpoint.

    Parameters
    ----------
    cache_paths : per-shape caches to optimise on (at least two)
    model_out : final checkpoint
    log_csv : one row per step: step, seconds, total and each enabled raw term
    resume_path : rolling checkpoint; if present and compatible, training resumes from it
    snapshot_dir, snapshot_every : also keep ``snapshot_dir/step_<n>.pt`` every ``snapshot_every``
        steps (for the loss/error correlation study)

    Returns
    -------
    dict with ``seconds``, ``seconds_per_step``, ``final`` (last terms), ``device``.
    """
    model, shapes, optimizer, generator, device = setup_training(cache_paths, model_config, train_config)
    terms = [f"E{i + 1}" for i, on in enumerate(model.config.enabled) if on]
    logger.info("training on %d shapes, %s, device %s", len(shapes), train_config.preset, device)

    def step_loss() -> dict[str, torch.Tensor]:
        batch = sample_batch(shapes, train_config.batch_size, train_config.n_samples, generator)
        return model.loss(batch, generator=generator)

    t0 = time.perf_counter()
    last, start = run_steps(step_loss, model, optimizer, generator, train_config, log_csv, ["total", *terms],
                            "total", resume_path=resume_path, progress=progress, desc="train",
                            snapshot_dir=snapshot_dir, snapshot_every=snapshot_every)
    seconds = time.perf_counter() - t0
    done = train_config.n_steps - start
    info = {"seconds": seconds, "seconds_per_step": seconds / max(done, 1), "final": last, "device": str(device),
            "device_name": describe_device(device),
            "n_shapes": len(shapes), "shapes": [s.name for s in shapes],
            "preprocess": shapes[0].params, "descriptor": train_config.descriptor}
    save_checkpoint(model_out, model, None, train_config.n_steps, train_config, extra=info)
    logger.info("trained %d steps in %.1fs (%.3fs/step), final %s", done, seconds, info["seconds_per_step"], last)
    return info
