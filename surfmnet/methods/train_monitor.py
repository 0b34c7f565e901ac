"""What a run watches besides its loss: the unsupervised loss on fixed validation pairs (with the
best weights and early stopping) and each weighted term's gradient norm.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np
import torch

from surfmnet.methods.surfmnet import SURFMNet
from surfmnet.methods.train_data import ShapeTensors, pair_batch

#: at most this many validation pairs are monitored (``TrainConfig.monitor_every``)
MONITOR_PAIRS = 16
#: the monitor's vertex samples come from a generator seeded with ``seed + MONITOR_SEED_OFFSET``
MONITOR_SEED_OFFSET = 7919


@dataclass
class ValidationMonitor:
    """Early stopping on an unsupervised validation loss, and the best weights so far.

    :func:`~surfmnet.methods.training.run_steps` calls ``evaluate()`` (a float, lower is better; it must not draw from the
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
