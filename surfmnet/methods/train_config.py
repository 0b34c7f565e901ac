"""A training run's settings: the schedule dataclass (``TrainConfig``), its translation from a run
record (:class:`~surfmnet.specs.RunSpec`), and the learning-rate schedule.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from surfmnet.methods.devices import PRECISION_CHOICES
from surfmnet.methods.surfmnet import SurfmnetConfig
from surfmnet.specs import RunSpec

LR_SCHEDULES = ("constant", "cosine")


@dataclass
class TrainConfig:
    """Training schedule (a preset of ``config.yaml``) and reproducibility settings."""

    batch_size: int = 4
    n_steps: int = 500
    lr: float = 1e-3
    n_samples: int = 1500
    checkpoint_every: int = 100
    seed: int = 0
    descriptor: str = RunSpec.descriptor
    device: str = RunSpec.device
    preset: str = RunSpec.preset
    #: the training shapes are copies decimated to this many vertices (a record: the caller chose the caches)
    train_vertices: int | None = RunSpec.train_vertices
    #: ``float32``, or ``bf16``: the descriptor network under bfloat16 autocast (CPUs with BF16
    #: units, recent GPUs); the map solve and the losses stay in float32; ``auto``: bf16 where the
    #: device computes it natively, else float32 (:func:`~surfmnet.methods.devices.resolve_precision`)
    precision: str = "float32"
    #: wall-clock budget: stop after this many seconds even before ``n_steps`` (None: no budget)
    max_seconds: float | None = None
    #: every this many steps, log each weighted term's gradient norm w.r.t. the network (0: never)
    grad_norm_every: int = 50
    #: ``constant``, or ``cosine``: decay to ``lr * lr_min_fraction`` at ``n_steps`` (:func:`learning_rate`)
    lr_schedule: str = "constant"
    #: linear warm-up of the learning rate from ~0 to ``lr`` over this many steps (0: none)
    warmup_steps: int = 0
    #: the cosine schedule's final learning rate, as a fraction of ``lr``
    lr_min_fraction: float = 0.01
    #: every this many steps, the unsupervised loss on fixed validation pairs (0: never;
    #: :class:`~surfmnet.methods.train_monitor.ValidationMonitor`)
    monitor_every: int = 0
    #: stop after this many validation evaluations without improvement (0: never stop early)
    patience: int = 0
    #: candidate seeds trained ``restart_steps`` steps each; the one with the lowest unsupervised loss on
    #: fixed training pairs goes on to ``n_steps`` (1: one seed, no screening;
    #: :mod:`~surfmnet.methods.restarts`)
    restarts: int = 1
    #: the steps each candidate of ``restarts`` trains before the choice
    restart_steps: int = 0

    def __post_init__(self) -> None:
        if self.precision not in PRECISION_CHOICES:
            raise ValueError(f"precision must be one of {PRECISION_CHOICES}, got {self.precision!r}")
        if self.n_samples < 0:
            raise ValueError(f"n_samples must be >= 0 (0: every vertex), got {self.n_samples}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        for name in ("warmup_steps", "monitor_every", "patience", "restart_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.restarts < 1:
            raise ValueError(f"restarts must be >= 1 (1: no screening), got {self.restarts}")
        if self.restarts > 1 and not 0 < self.restart_steps < self.n_steps:
            raise ValueError(f"restarts = {self.restarts} needs 0 < restart_steps < n_steps = {self.n_steps}, "
                             f"got restart_steps = {self.restart_steps}")
        if not 0.0 <= self.lr_min_fraction <= 1.0:
            raise ValueError(f"lr_min_fraction must be in [0, 1], got {self.lr_min_fraction}")


#: :class:`SurfmnetConfig` fields the workflow does not set: the input width is the caches'
#: (:func:`~surfmnet.methods.training.setup_training`), the sampled vertices are the preset's
#: ``n_samples``; batch-norm running statistics and the solve's ridge are not workflow settings
NOT_MODEL_KEYS = ("in_dim", "n_samples", "bn_running_stats", "fmap_eps")
#: model fields a workflow ``model`` section, a preset or a study override may set
MODEL_KEYS = tuple(f.name for f in dataclasses.fields(SurfmnetConfig) if f.name not in NOT_MODEL_KEYS)
#: :class:`TrainConfig` fields a run record carries beside its merged fields, not preset fields
NOT_SCHEDULE_KEYS = ("seed", "descriptor", "device", "preset", "train_vertices")
#: schedule fields of a preset (and of study overrides)
SCHEDULE_KEYS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in NOT_SCHEDULE_KEYS)


def configs_from_run(run: RunSpec) -> tuple[SurfmnetConfig, TrainConfig]:
    """Model and training configs of a run record: its merged fields split into model fields
    (:data:`MODEL_KEYS`, plus the schedule's ``n_samples``) and schedule fields
    (:data:`SCHEDULE_KEYS`).

    Raises
    ------
    ValueError
        When a field is neither (a study override or preset entry with a typo), naming it.
    """
    fields = dict(run.fields)
    unknown = set(fields) - set(MODEL_KEYS) - set(SCHEDULE_KEYS)
    if unknown:
        raise ValueError(f"unknown model or schedule fields {sorted(unknown)} in the run of preset {run.preset!r}")
    model = {name: fields[name] for name in MODEL_KEYS if name in fields}
    if "n_samples" in fields:
        model["n_samples"] = fields["n_samples"]
    schedule = {name: fields[name] for name in SCHEDULE_KEYS if name in fields}
    train_config = TrainConfig(**schedule, seed=run.seed, descriptor=run.descriptor, device=run.device,
                               preset=run.preset, train_vertices=run.train_vertices)
    return SurfmnetConfig(**model), train_config


def learning_rate(step: int, n_steps: int, lr: float, schedule: str, warmup_steps: int,
                  min_fraction: float) -> float:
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
