"""Unsupervised SURFMNet training on a collection of per-shape caches.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import re
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import torch

from surfmnet.atomic import atomic_path
from surfmnet.cache import read_cache, read_operators
from surfmnet.errors import InputError
from surfmnet.fmap.layer import subsample_vertices
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.networks.diffusionnet import ShapeOperators, sparse_tensor

logger = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1
#: training precision -> autocast dtype of the descriptor network (``auto``: :func:`resolve_precision`)
PRECISIONS = {"float32": None, "bf16": torch.bfloat16}
PRECISION_CHOICES = ("auto", *PRECISIONS)
LR_SCHEDULES = ("constant", "cosine")
#: at most this many validation pairs are monitored (``TrainConfig.monitor_every``)
MONITOR_PAIRS = 16
#: the monitor's vertex samples come from a generator seeded with ``seed + MONITOR_SEED_OFFSET``
MONITOR_SEED_OFFSET = 7919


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
    #: ``float32``, or ``bf16``: the descriptor network under bfloat16 autocast (CPUs with BF16
    #: units, recent GPUs); the map solve and the losses stay in float32; ``auto``: bf16 where the
    #: device computes it natively, else float32 (:func:`resolve_precision`)
    precision: str = "float32"
    #: wall-clock budget: stop after this many seconds even before ``n_steps`` (None: no budget)
    max_seconds: float | None = None
    #: every this many steps, log each weighted term's gradient norm w.r.t. the network (0: never)
    grad_norm_every: int = 0
    #: ``constant``, or ``cosine``: decay to ``lr * lr_min_fraction`` at ``n_steps`` (:func:`learning_rate`)
    lr_schedule: str = "constant"
    #: linear warm-up of the learning rate from ~0 to ``lr`` over this many steps (0: none)
    warmup_steps: int = 0
    #: the cosine schedule's final learning rate, as a fraction of ``lr``
    lr_min_fraction: float = 0.01
    #: every this many steps, the unsupervised loss on fixed validation pairs (0: never; :class:`ValidationMonitor`)
    monitor_every: int = 0
    #: stop after this many validation evaluations without improvement (0: never stop early)
    patience: int = 0

    def __post_init__(self) -> None:
        if self.precision not in PRECISION_CHOICES:
            raise ValueError(f"precision must be one of {PRECISION_CHOICES}, got {self.precision!r}")
        if self.n_samples < 0:
            raise ValueError(f"n_samples must be >= 0 (0: every vertex), got {self.n_samples}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        for name in ("warmup_steps", "monitor_every", "patience"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.lr_min_fraction <= 1.0:
            raise ValueError(f"lr_min_fraction must be in [0, 1], got {self.lr_min_fraction}")


@dataclass
class ShapeTensors:
    """One shape's inputs on the training device. feats (V,D), evecs (V,K), mass (V,), evals (K,)."""

    name: str
    feats: torch.Tensor
    evecs: torch.Tensor
    mass: torch.Tensor
    evals: torch.Tensor
    params: dict = field(default_factory=dict)  # preprocessing parameters of the cache
    ops: ShapeOperators | None = None  # the diffusion backbone's operators


#: model fields a workflow ``model`` section, a preset or a study override may set
MODEL_KEYS = ("backbone", "n_blocks", "activation", "k_eig", "weights", "enabled", "e4_fraction", "e4_scale",
              "e4_normalise", "e3_evals", "zero_init", "width", "out_dim", "diffusion_k", "dropout",
              "fmap_lambda", "fmap_mask", "coupling_weight", "coupling_tau", "coupling_samples")
#: schedule fields of a preset (and of study overrides)
SCHEDULE_KEYS = ("batch_size", "n_steps", "lr", "n_samples", "checkpoint_every", "precision", "max_seconds",
                 "grad_norm_every", "lr_schedule", "warmup_steps", "lr_min_fraction", "monitor_every", "patience")


def configs_from_workflow(model: dict[str, Any], preset: dict[str, Any], seed: int, descriptor: str, device: str,
                          overrides: dict[str, Any] | None = None) -> tuple[SurfmnetConfig, TrainConfig]:
    """Model and training configs from the workflow's ``model`` section and a ``presets`` entry.

    A preset may override any model field (:data:`MODEL_KEYS`, e.g. ``k_eig``); ``overrides``
    (studies) may override any model or schedule field (e.g. ``enabled`` for the ablation,
    ``k_eig`` for the K sensitivity, ``n_samples`` for the training study).
    """
    fields = {name: model[name] for name in MODEL_KEYS if name in model}
    fields.update({name: preset[name] for name in MODEL_KEYS if name in preset})
    fields["n_samples"] = preset["n_samples"]
    overrides = dict(overrides or {})
    fields.update({k: v for k, v in overrides.items() if k in MODEL_KEYS})
    schedule = {k: preset[k] for k in SCHEDULE_KEYS if k in preset}
    schedule.update({k: v for k, v in overrides.items() if k in SCHEDULE_KEYS})
    unknown = set(overrides) - set(MODEL_KEYS) - set(SCHEDULE_KEYS)
    if unknown:
        raise ValueError(f"unknown training overrides {sorted(unknown)}")
    train_config = TrainConfig(**schedule, seed=seed, descriptor=descriptor, device=device,
                               preset=preset.get("name", "custom"))
    return SurfmnetConfig(**fields), train_config


def learning_rate(step: int, n_steps: int, lr: float, schedule: str = "constant", warmup_steps: int = 0,
                  min_fraction: float = 0.01) -> float:
    """The learning rate of optimisation step ``step`` (1..n_steps; 0: before the first).

    Linear warm-up ``lr * step / warmup_steps`` up to ``step = warmup_steps``, then ``lr``
    (``constant``) or a half cosine from ``lr`` down to ``lr * min_fraction`` at ``n_steps``
    (``cosine``). Without warm-up, ``constant`` is ``lr`` at every step.

    Parameters
    ----------
    step : int
        The step the rate is for; the schedule is a function of the step alone, so a resumed run
        follows it.
    n_steps : int
        The schedule's last step (``TrainConfig.n_steps``, also when a wall-clock budget ends the
        run earlier).
    lr, schedule, warmup_steps, min_fraction
        As :class:`TrainConfig`'s ``lr``, ``lr_schedule``, ``warmup_steps``, ``lr_min_fraction``.

    Returns
    -------
    float
    """
    if schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")
    if warmup_steps and step < warmup_steps:
        return lr * max(step, 0) / warmup_steps
    if schedule == "constant":
        return lr
    progress = min(max((step - warmup_steps) / max(n_steps - warmup_steps, 1), 0.0), 1.0)
    return lr * (min_fraction + (1.0 - min_fraction) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def pick_device(requested: str = "auto") -> torch.device:
    """``auto``: CUDA when available, else CPU."""
    if requested == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if requested == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("device 'cuda' requested but torch.cuda.is_available() is False")
    return torch.device(requested)


def native_bf16(device: torch.device, cpuinfo: str | None = None) -> bool:
    """Whether ``device`` computes bfloat16 matrix products in hardware: a CUDA GPU that supports
    bf16, or a CPU with AVX512-BF16 or AMX-BF16 (``cpuinfo``: the text of ``/proc/cpuinfo``, read
    when None). Elsewhere bf16 is emulated, many times slower than float32."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    return re.search(r"\b(avx512_bf16|amx_bf16)\b", cpuinfo) is not None


def resolve_precision(requested: str, device: torch.device) -> str:
    """``auto`` -> ``bf16`` where :func:`native_bf16`, else ``float32``; other values unchanged."""
    if requested not in PRECISION_CHOICES:
        raise ValueError(f"precision must be one of {PRECISION_CHOICES}, got {requested!r}")
    if requested != "auto":
        return requested
    return "bf16" if native_bf16(device) else "float32"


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
                device: torch.device, operator_paths: Sequence[str | os.PathLike] | None = None,
                diffusion_k: int = 0) -> list[ShapeTensors]:
    """Read caches and move the training inputs to ``device`` as float32.

    With ``operator_paths`` (one per cache, the diffusion backbone), each shape also gets its
    :class:`ShapeOperators` with ``diffusion_k`` eigenpairs.
    """
    if operator_paths is not None and len(operator_paths) != len(cache_paths):
        raise ValueError(f"{len(operator_paths)} operator files for {len(cache_paths)} caches")
    shapes = []
    for index, path in enumerate(cache_paths):
        data, attrs = read_cache(path, names=["mass", "evals", "evecs", descriptor], k=max(k, diffusion_k),
                                 descriptor=descriptor, descriptor_dim=in_dim)
        to = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)  # noqa: E731
        shape = ShapeTensors(name=str(attrs.get("shape", Path(path).stem)), feats=to(data[descriptor]),
                             evecs=to(data["evecs"]), mass=to(data["mass"]), evals=to(data["evals"]),
                             params=dict(attrs.get("params", {})))
        if operator_paths is not None:
            shape.ops = shape_operators(data, operator_paths[index], diffusion_k, device)
        shapes.append(shape)
    return shapes


def shape_operators(data: dict[str, np.ndarray], operator_path: str | os.PathLike, diffusion_k: int,
                    device: torch.device | str) -> ShapeOperators:
    """The diffusion backbone's operators from a cache's arrays and its operators file."""
    grad_x, grad_y = read_operators(operator_path, n_verts=len(data["mass"]))
    return operators_from_arrays(data, grad_x, grad_y, diffusion_k, device)


def operators_from_arrays(data: dict[str, np.ndarray], grad_x, grad_y, diffusion_k: int,
                          device: torch.device | str = "cpu") -> ShapeOperators:
    """:class:`ShapeOperators` (float32) from ``mass``, ``evals``, ``evecs`` and scipy gradient operators."""
    to = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)  # noqa: E731
    return ShapeOperators(mass=to(data["mass"]), evals=to(data["evals"][:diffusion_k]),
                          evecs=to(data["evecs"][:, :diffusion_k]), grad_x=sparse_tensor(grad_x, device),
                          grad_y=sparse_tensor(grad_y, device))


def random_rotations(n: int, generator: torch.Generator) -> torch.Tensor:
    """(n, 3, 3) rotations drawn uniformly from SO(3) (QR of Gaussian matrices, signs fixed)."""
    q, r = torch.linalg.qr(torch.randn(n, 3, 3, generator=generator, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r, dim1=1, dim2=2))[:, None, :]
    q[torch.linalg.det(q) < 0, :, 0] *= -1  # reflections -> rotations
    return q


def sample_batch(shapes: Sequence[ShapeTensors], batch_size: int, n_samples: int,
                 generator: torch.Generator, rotate: bool = False) -> dict[str, Any]:
    """A batch of random pairs of distinct shapes with independently sub-sampled vertices.

    ``n_samples`` vertices of each shape (capped by the smallest shape), or, with
    ``n_samples = 0``, every vertex of each shape: shapes with fewer vertices than the
    largest of the batch are padded with zero-mass rows, which no projection, operator or
    norm sees.

    Returns feats_i (B,n,D), evecs_i (B,n,K), mass_i (B,n) (rescaled, see
    :func:`surfmnet.fmap.layer.subsample_vertices`), evals_i (B,K) and sample_fraction_i (B,)
    (n / V, 1 for whole shapes) for i = 1, 2; and ``ops_i`` (lists of B :class:`ShapeOperators`)
    when the shapes carry operators. ``rotate``: each shape's (xyz) descriptors are rotated by a
    random rotation (augmentation of an extrinsic input).
    """
    n_shapes = len(shapes)
    n = min(n_samples, min(len(s.mass) for s in shapes)) if n_samples else 0
    first = torch.randint(n_shapes, (batch_size,), generator=generator)
    # a uniform draw among the other shapes: offset in 1..n-1
    second = (first + torch.randint(1, n_shapes, (batch_size,), generator=generator)) % n_shapes
    return pair_batch(shapes, first.tolist(), second.tolist(), n, generator, rotate=rotate)


def pair_batch(shapes: Sequence[ShapeTensors], first: Sequence[int], second: Sequence[int], n: int,
               generator: torch.Generator, rotate: bool = False) -> dict[str, Any]:
    """The batch of pairs ``(shapes[first[b]], shapes[second[b]])``, ``n`` vertices sampled on each
    shape (0: every vertex); see :func:`sample_batch` for the keys and shapes."""
    batch: dict[str, list[torch.Tensor]] = {}
    for side, picks in (("1", first), ("2", second)):
        for key in ("feats", "evecs", "mass", "evals", "sample_fraction"):
            batch[f"{key}_{side}"] = []
        for i in picks:
            s = shapes[i]
            if n:
                evecs, mass, feats = subsample_vertices(n, s.evecs[None], s.mass[None], s.feats[None],
                                                        generator=generator if s.evecs.device.type == "cpu" else None)
                evecs, mass, feats = evecs[0], mass[0], feats[0]
            else:
                evecs, mass, feats = s.evecs, s.mass, s.feats
            batch[f"feats_{side}"].append(feats)
            batch[f"evecs_{side}"].append(evecs)
            batch[f"mass_{side}"].append(mass)
            batch[f"evals_{side}"].append(s.evals)
            batch[f"sample_fraction_{side}"].append(s.mass.new_tensor(len(mass) / len(s.mass)))
    stacked: dict[str, Any] = {k: _stack_padded(v) for k, v in batch.items()}
    if rotate:
        for side in ("1", "2"):
            feats = stacked[f"feats_{side}"]
            if feats.shape[-1] != 3:
                raise ValueError(f"rotation augmentation needs xyz inputs (width 3), got width {feats.shape[-1]}")
            R = random_rotations(feats.shape[0], generator).to(feats)
            stacked[f"feats_{side}"] = feats @ R.transpose(1, 2)
    if all(s.ops is not None for s in shapes):
        stacked["ops_1"] = [shapes[i].ops for i in first]
        stacked["ops_2"] = [shapes[i].ops for i in second]
    return stacked


def _stack_padded(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    """Stack along a new batch dim, zero-padding the first dim to the longest (zero mass = absent)."""
    longest = max((t.shape[0] if t.ndim else 0) for t in tensors)
    if all((t.shape[0] if t.ndim else 0) == longest for t in tensors):
        return torch.stack(list(tensors))
    return torch.stack([torch.nn.functional.pad(t, (0, 0) * (t.ndim - 1) + (0, longest - t.shape[0]))
                        for t in tensors])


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
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint safely (``weights_only=True``) and check its version."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "checkpoint does not exist (train a model first)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's pickle-protocol notes are noise to a user
            state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # unpickling errors come in many types
        # torch's own message advises weights_only=False, i.e. running the file's code: not repeated
        raise InputError(path, f"not a surfmnet checkpoint (it cannot be read as one safely: "
                         f"{type(err).__name__})") from None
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
                   train_config: TrainConfig, operator_paths: Sequence[str | os.PathLike] | None = None,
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
    shapes = load_shapes(cache_paths, model_config.k_eig, train_config.descriptor, model_config.in_dim, device,
                         operator_paths=operator_paths if diffusion else None,
                         diffusion_k=model_config.diffusion_k if diffusion else 0)
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.lr)
    generator = torch.Generator().manual_seed(train_config.seed)
    return model, shapes, optimizer, generator, device


@dataclass
class ValidationMonitor:
    """Early stopping on an unsupervised validation loss, and the best weights so far.

    :func:`run_steps` calls ``evaluate()`` (a float, lower is better; it must not draw from the
    training generator) every ``every`` steps and at ``n_steps``, logs it as ``val_total``, keeps
    a copy of the weights with the lowest value (``best_step``, ``best_value``, ``best_state``)
    and stops after ``patience`` evaluations in a row without improvement (0: never). The rolling
    checkpoint carries this state (:meth:`state`), so a resumed run keeps the same best model.
    """

    evaluate: Callable[[], float]
    every: int
    patience: int = 0
    best_step: int = 0
    best_value: float = math.inf
    bad: int = 0  # evaluations in a row without improvement
    best_state: dict[str, torch.Tensor] | None = None
    stopped: bool = False  # True when patience ended the run

    def due(self, step: int, n_steps: int) -> bool:
        return step % self.every == 0 or step == n_steps

    def update(self, step: int, value: float, model: torch.nn.Module) -> bool:
        """Record the evaluation of ``step``; True when patience runs out (stop)."""
        if value < self.best_value:
            self.best_step, self.best_value, self.bad = step, value, 0
            self.best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            self.bad += 1
        self.stopped = bool(self.patience) and self.bad >= self.patience
        return self.stopped

    def state(self) -> dict[str, Any]:
        return {"best_step": self.best_step, "best_value": self.best_value, "bad": self.bad,
                "best_state": self.best_state}

    def restore(self, saved: dict[str, Any]) -> None:
        self.best_step, self.best_value = int(saved["best_step"]), float(saved["best_value"])
        self.bad, self.best_state = int(saved["bad"]), saved["best_state"]


def run_steps(step_loss: Callable[[int], dict[str, torch.Tensor]], model: SURFMNet, optimizer: torch.optim.Optimizer,
              generator: torch.Generator, train_config: TrainConfig, log_csv: str | os.PathLike,
              columns: Sequence[str], objective: str, resume_path: str | os.PathLike | None = None,
              checkpoint_extra: dict[str, Any] | None = None, progress: bool = True, desc: str = "train",
              snapshot_dir: str | os.PathLike | None = None, snapshot_every: int = 0,
              snapshot_seconds: float = 0.0, monitor: ValidationMonitor | None = None,
              ) -> tuple[dict[str, float], int, int]:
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

    Returns
    -------
    last : dict name -> float, the last step's logged values
    start : the step the loop resumed from (0: from scratch)
    end : the last step run (``n_steps``, or earlier when the wall-clock budget or the monitor's
        patience ran out)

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
    log_csv.parent.mkdir(parents=True, exist_ok=True)
    with open(log_csv, "w", newline="") as fh:
        csv.writer(fh).writerows([header, *rows])

    logger.info("%s: steps %d..%d", desc, start + 1, train_config.n_steps)
    model.train()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=train_config.n_steps, initial=start, desc=desc, unit="step", mininterval=2.0)
    t0 = time.perf_counter() - elapsed  # seconds in the log count the whole training, across resumes
    last: dict[str, float] = {}
    step = start
    next_snapshot = snapshot_seconds + elapsed if snapshot_seconds else float("inf")
    with open(log_csv, "a", newline="") as fh:
        writer = csv.writer(fh)
        for step in range(start + 1, train_config.n_steps + 1):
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
            if resume is not None and (step % train_config.checkpoint_every == 0 or step == train_config.n_steps):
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


def train(cache_paths: Sequence[str | os.PathLike], model_out: str | os.PathLike, log_csv: str | os.PathLike,
          model_config: SurfmnetConfig, train_config: TrainConfig, resume_path: str | os.PathLike | None = None,
          progress: bool = True, snapshot_dir: str | os.PathLike | None = None,
          snapshot_every: int = 0, snapshot_seconds: float = 0.0,
          operator_paths: Sequence[str | os.PathLike] | None = None,
          monitor_paths: Sequence[str | os.PathLike] | None = None,
          monitor_operator_paths: Sequence[str | os.PathLike] | None = None) -> dict[str, Any]:
    """Train SURFMNet (either backbone) without ground truth and write the final checkpoint.

    With ``train_config.monitor_every > 0``, the model's own unsupervised loss on fixed pairs of
    the ``monitor_paths`` shapes (:func:`monitor_batches`) is evaluated every ``monitor_every``
    steps, and the written model is the one with the lowest such loss (not the last), whether the
    run ends at ``n_steps``, at ``max_seconds`` or when ``patience`` runs out.

    Parameters
    ----------
    cache_paths : per-shape caches to optimise on (at least two)
    model_out : final checkpoint
    log_csv : one row per step: step, seconds, total, each enabled raw term, each weighted term,
        every ``train_config.grad_norm_every`` steps each weighted term's gradient norm, with a
        schedule or warm-up the learning rate ``lr``, and with monitoring ``val_total`` (empty
        between evaluations)
    resume_path : rolling checkpoint; if present and compatible, training resumes from it
    snapshot_dir, snapshot_every, snapshot_seconds : also keep ``snapshot_dir/step_<n>.pt`` every
        ``snapshot_every`` steps (the loss/error correlation study) or every ``snapshot_seconds`` of
        training (the training study's convergence curves)
    operator_paths : the diffusion backbone's operator files, one per cache
    monitor_paths : caches of the validation shapes (at least two; needed when monitoring)
    monitor_operator_paths : their operator files (the diffusion backbone)

    Returns
    -------
    dict with ``seconds``, ``seconds_per_step``, ``steps`` (steps run), ``final`` (last terms),
    ``device``; with monitoring also ``best_step``, ``best_val_total`` and ``stopped_early``
    (patience ran out). It is also the written checkpoint's ``extra``; that checkpoint's ``step``
    is ``best_step`` with monitoring (the step of its weights), else the last step.
    """
    model, shapes, optimizer, generator, device = setup_training(cache_paths, model_config, train_config,
                                                                 operator_paths)
    precision = resolve_precision(train_config.precision, device)
    model.autocast_dtype = PRECISIONS[precision]
    terms = [f"E{i + 1}" for i, on in enumerate(model.config.enabled) if on]
    if model.config.coupling_weight > 0:
        terms.append("coupling")
    rotate = train_config.descriptor == "xyz"  # an extrinsic input learns rotation invariance from data
    weighted = [f"{t}_weighted" for t in terms]
    grad_columns = [f"grad_{t}" for t in terms] if train_config.grad_norm_every else []
    logger.info("training on %d shapes, %s, device %s, %s", len(shapes), train_config.preset, device, precision)

    def step_loss(step: int) -> dict[str, torch.Tensor]:
        batch = sample_batch(shapes, train_config.batch_size, train_config.n_samples, generator, rotate=rotate)
        out = model.loss(batch, generator=generator)
        if train_config.grad_norm_every and (step % train_config.grad_norm_every == 0 or step == 1):
            out.update(term_gradient_norms(model.net, out, terms))
        return out

    monitor = None
    if train_config.monitor_every:
        if not monitor_paths or len(monitor_paths) < 2:
            raise ValueError(f"monitor_every = {train_config.monitor_every} needs at least two validation shapes "
                             f"(monitor_paths), got {len(monitor_paths or [])}")
        if diffusion := model.config.backbone == "diffusion":
            if monitor_operator_paths is None:
                raise ValueError("the diffusion backbone needs the validation shapes' operators (monitor_operator_paths)")
        val_shapes = load_shapes(monitor_paths, model.config.k_eig, train_config.descriptor, model.config.in_dim,
                                 device, operator_paths=monitor_operator_paths if diffusion else None,
                                 diffusion_k=model.config.diffusion_k if diffusion else 0)
        batches = monitor_batches(val_shapes, train_config.batch_size, train_config.n_samples,
                                  train_config.seed + MONITOR_SEED_OFFSET, rotate=rotate)
        monitor = ValidationMonitor(lambda: validation_loss(model, batches, train_config.seed + MONITOR_SEED_OFFSET),
                                    train_config.monitor_every, train_config.patience)
        logger.info("monitoring the loss on %d validation pairs of %d shapes every %d steps",
                    sum(len(b["mass_1"]) for b in batches), len(val_shapes), train_config.monitor_every)

    t0 = time.perf_counter()
    last, start, end = run_steps(step_loss, model, optimizer, generator, train_config, log_csv,
                                 ["total", *terms, *weighted, *grad_columns], "total", resume_path=resume_path,
                                 progress=progress, desc="train", snapshot_dir=snapshot_dir,
                                 snapshot_every=snapshot_every, snapshot_seconds=snapshot_seconds, monitor=monitor)
    seconds = time.perf_counter() - t0
    done = end - start
    info = {"seconds": seconds, "seconds_per_step": seconds / max(done, 1), "steps": end, "final": last,
            "device": str(device), "device_name": describe_device(device), "precision": precision,
            "n_shapes": len(shapes), "shapes": [s.name for s in shapes],
            "preprocess": shapes[0].params, "descriptor": train_config.descriptor}
    saved_step = end
    if monitor is not None and monitor.best_state is not None:
        model.load_state_dict(monitor.best_state)  # the best model by validation loss, not the last
        info.update(best_step=monitor.best_step, best_val_total=monitor.best_value, stopped_early=monitor.stopped)
        saved_step = monitor.best_step
        logger.info("best validation loss %.6g at step %d of %d", monitor.best_value, monitor.best_step, end)
    save_checkpoint(model_out, model, None, saved_step, train_config, extra=info)
    logger.info("trained %d steps in %.1fs (%.3fs/step), final %s", done, seconds, info["seconds_per_step"], last)
    return info


def monitor_batches(shapes: Sequence[ShapeTensors], batch_size: int, n_samples: int, seed: int,
                    rotate: bool = False, max_pairs: int = MONITOR_PAIRS) -> list[dict[str, Any]]:
    """Fixed validation batches: unordered pairs of ``shapes`` (all of them, or ``max_pairs``
    spread evenly over them in name order), ``batch_size`` pairs a batch, each shape's vertex
    sample (and rotation) drawn once, from a generator seeded with ``seed``, never from the
    training's stream.
    """
    pairs = list(combinations(range(len(shapes)), 2))
    if len(pairs) > max_pairs:
        pairs = [pairs[i] for i in np.unique(np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int))]
    n = min(n_samples, min(len(s.mass) for s in shapes)) if n_samples else 0
    generator = torch.Generator().manual_seed(seed)
    return [pair_batch(shapes, [a for a, _ in chunk], [b for _, b in chunk], n, generator, rotate=rotate)
            for chunk in (pairs[i:i + batch_size] for i in range(0, len(pairs), batch_size))]


def validation_loss(model: SURFMNet, batches: Sequence[dict[str, Any]], seed: int) -> float:
    """The mean over pairs of ``model.loss``'s ``total`` on fixed ``batches``, in eval mode without
    gradients (E4's channel choice from a generator seeded with ``seed`` at each call, so two
    calls on the same weights agree). Leaves the model in eval mode."""
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    total, count = 0.0, 0
    with torch.no_grad():
        for batch in batches:
            pairs = len(batch["mass_1"])
            total += float(model.loss(batch, generator=generator)["total"]) * pairs
            count += pairs
    return total / count


def term_gradient_norms(net: torch.nn.Module, out: dict[str, torch.Tensor],
                        terms: Sequence[str]) -> dict[str, torch.Tensor]:
    """``grad_<Ei>``: the L2 norm of d(w_i E_i)/d(network parameters), for each weighted term.

    Tells which term steers the descriptors; costs one extra backward pass per term.
    """
    params = [p for p in net.parameters() if p.requires_grad]
    norms = {}
    for term in terms:
        grads = torch.autograd.grad(out[f"{term}_weighted"], params, retain_graph=True, allow_unused=True)
        norms[f"grad_{term}"] = torch.sqrt(sum((g.double().square().sum() for g in grads if g is not None),
                                               torch.zeros((), dtype=torch.float64)))
    return norms
