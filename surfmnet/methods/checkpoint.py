"""Checkpoints that carry their configs: writing them atomically, loading them safely
(``weights_only``), rebuilding the model, and resuming a run from a rolling checkpoint.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import logging
import os
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from surfmnet.atomic import atomic_path
from surfmnet.errors import InputError
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.methods.train_config import TrainConfig

logger = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1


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
