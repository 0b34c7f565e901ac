"""Tests of surfmnet.methods.train_config: the learning-rate schedule."""

from __future__ import annotations

import pytest
from helpers import quick_config

from surfmnet.methods.train_config import learning_rate


def test_learning_rate_schedule_values():
    lr, n, warm, floor = 1e-3, 110, 10, 0.01
    cosine = dict(n_steps=n, lr=lr, schedule="cosine", warmup_steps=warm, min_fraction=floor)
    assert learning_rate(0, **cosine) == 0.0
    assert learning_rate(5, **cosine) == pytest.approx(lr / 2)
    assert learning_rate(warm, **cosine) == pytest.approx(lr)  # end of the warm-up
    assert learning_rate(warm + (n - warm) // 2, **cosine) == pytest.approx(lr * (floor + (1 - floor) / 2))
    assert learning_rate(n, **cosine) == pytest.approx(lr * floor)
    assert learning_rate(n + 50, **cosine) == pytest.approx(lr * floor)  # past the end: the floor
    assert learning_rate(warm + 1, **cosine) > learning_rate(warm + 2, **cosine)
    constant = dict(n_steps=n, lr=lr, schedule="constant")
    assert all(learning_rate(k, **constant) == lr for k in (0, 1, 50, n))  # no warm-up: lr itself
    assert learning_rate(3, **constant, warmup_steps=6) == pytest.approx(lr / 2)
    assert learning_rate(6, **constant, warmup_steps=6) == lr == learning_rate(n, **constant, warmup_steps=6)
    with pytest.raises(ValueError, match="lr_schedule"):
        learning_rate(1, n, lr, schedule="step")
    with pytest.raises(ValueError, match="lr_schedule"):
        quick_config(lr_schedule="linear")
