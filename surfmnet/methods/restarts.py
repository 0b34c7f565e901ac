"""Restarts: several candidate seeds train a few steps each, and the one with the lowest
unsupervised loss on fixed training pairs goes on (a seed bound for a poor plateau shows it in
its loss early). The files and the choice of a screening; the loop is ``training.train``'s.

Details: ``docs/design/methods_training.md``, "Restarts".
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from surfmnet.atomic import atomic_path

#: candidate ``r`` of a run with seed ``s`` has seed ``s + r * RESTART_SEED_OFFSET`` (candidate 0: the run's seed)
RESTART_SEED_OFFSET = 1000
#: the fixed pairs every candidate is scored on draw their vertex samples from ``seed + SCORE_SEED_OFFSET``
#: (the run's seed: the same pairs for every candidate)
SCORE_SEED_OFFSET = 6007


def candidate_seeds(seed: int, restarts: int) -> list[int]:
    """The seeds of a screening's candidates, the run's own first."""
    if restarts < 1:
        raise ValueError(f"restarts must be >= 1, got {restarts}")
    return [seed + r * RESTART_SEED_OFFSET for r in range(restarts)]


def choose(scores: Mapping[int, float]) -> int:
    """The seed with the lowest finite score (ties: the first); a diverged candidate never wins.

    Raises
    ------
    FloatingPointError
        When no candidate has a finite score.
    """
    finite = {seed: value for seed, value in scores.items() if math.isfinite(value)}
    if not finite:
        raise FloatingPointError(f"no restart candidate has a finite score: {dict(scores)}")
    return min(finite, key=lambda seed: (finite[seed], list(scores).index(seed)))


def candidate_file(path: str | os.PathLike, index: int) -> Path:
    """``<stem>.restart<index><suffix>`` beside ``path`` (a candidate's rolling checkpoint or log)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.restart{index}{path.suffix}")


def record_file(resume_path: str | os.PathLike) -> Path:
    """The screening's record beside the run's rolling checkpoint: ``<stem>.restarts.json``."""
    path = Path(resume_path)
    return path.with_name(f"{path.stem}.restarts.json")


def read_record(path: Path, key: Mapping[str, Any]) -> dict[str, Any]:
    """The record at ``path`` if it was made for ``key`` (the run's configs), else a fresh one.

    A record holds ``key``, ``scores`` (seed as str -> score, in candidate order), ``seed`` (the
    chosen one, or None while screening) and ``seconds`` (the screening's wall-clock so far).
    """
    fresh = {"key": dict(key), "scores": {}, "seed": None, "seconds": 0.0}
    if not path.exists():
        return fresh
    record = json.loads(path.read_text())
    return record if record.get("key") == json.loads(json.dumps(dict(key))) else fresh


def write_record(path: Path, record: Mapping[str, Any]) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(record, indent=1))


def hand_over(winner: Path, resume_path: Path, losers: Sequence[Path]) -> None:
    """Make the winning candidate's checkpoint the run's rolling checkpoint; drop the others'."""
    with atomic_path(resume_path) as tmp:
        shutil.copyfile(winner, tmp)
    for path in (*losers, winner):
        path.unlink(missing_ok=True)
