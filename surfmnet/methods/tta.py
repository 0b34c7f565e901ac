"""Test-time adaptation (the ``_tta`` methods): a few unsupervised steps on one test pair.

From the trained weights, Adam steps on the pair alone with the model's own training loss, then the
weights, buffers and training mode are restored exactly. Details: ``docs/design/methods_tta.md``.
"""

from __future__ import annotations

import copy
import zlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np
import torch

from surfmnet.methods.surfmnet import SURFMNet
from surfmnet.methods.train_data import ShapeTensors, sample_batch


def pair_seed(seed: int, source: str, target: str) -> int:
    """A seed for one pair from the run's ``seed`` and the pair's names: the same pair gets the
    same random stream whatever pairs are evaluated before it."""
    key = zlib.crc32(f"{source}__{target}".encode())
    return int(np.random.SeedSequence([int(seed), key]).generate_state(1, dtype=np.uint64)[0] >> 1)


@contextmanager
def adapt(model: SURFMNet, shapes: Sequence[ShapeTensors], steps: int, lr: float, seed: int,
          batch_size: int = 1, n_samples: int = 0, rotate: bool = False) -> Iterator[list[float]]:
    """Adapt ``model`` in place to ``shapes`` (a test pair) for the ``with`` block, restore it on exit.

    Parameters
    ----------
    model : the trained network; inside the block it holds the adapted weights, in eval mode
    shapes : the pair's two shapes on the model's device (with ``ops`` for the diffusion backbone)
    steps : Adam steps (0: the block sees the trained model unchanged)
    lr : Adam's learning rate; the optimizer is fresh for each call
    seed : seeds the batches' vertex sampling and E4 channels (:func:`pair_seed`), and torch's
        global stream for the steps (dropout); neither stream is left changed for the caller
    batch_size, n_samples, rotate : as the model's training drew its batches
        (:func:`surfmnet.methods.train_data.sample_batch`: each item is (1, 2) or (2, 1); ``n_samples``
        vertices per shape, 0 for whole shapes)

    Yields
    ------
    list of float
        The loss (``total``) before each step, ``steps`` values.
    """
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    if len(shapes) != 2:
        raise ValueError(f"test-time adaptation works on one pair, got {len(shapes)} shapes")
    saved = copy.deepcopy(model.state_dict())  # parameters and buffers (batch-norm running statistics)
    was_training = model.training
    losses: list[float] = []
    try:
        if steps:
            generator = torch.Generator().manual_seed(seed)
            optimizer = torch.optim.Adam(model.parameters(), lr=lr)
            devices = [model_device(model)] if model_device(model).type == "cuda" else []
            with torch.random.fork_rng(devices=devices):
                torch.manual_seed(seed)
                model.train()
                for step in range(steps):
                    batch = sample_batch(shapes, batch_size, n_samples, generator, rotate=rotate)
                    out = model.loss(batch, generator=generator)
                    optimizer.zero_grad(set_to_none=True)
                    out["total"].backward()
                    optimizer.step()
                    losses.append(float(out["total"].detach()))
                    if not np.isfinite(losses[-1]):
                        raise FloatingPointError(f"test-time adaptation diverged at step {step + 1}: loss {losses[-1]}")
        model.eval()
        yield losses
    finally:
        model.load_state_dict(saved)
        model.train(was_training)
        for p in model.parameters():
            p.grad = None


def model_device(model: torch.nn.Module) -> torch.device:
    """The device of the model's parameters."""
    return next(model.parameters()).device
