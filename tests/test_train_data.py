"""Tests of surfmnet.methods.train_data: the rotation augmentation (and the centred xyz input it rotates)."""

from __future__ import annotations

import numpy as np
import torch

from surfmnet.cache import read_cache
from surfmnet.methods.train_data import random_rotations


def test_random_rotations_are_rotations_and_xyz_is_centred(dataset):
    R = random_rotations(50, torch.Generator().manual_seed(0))
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3, dtype=R.dtype).expand(50, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(50, dtype=R.dtype), atol=1e-12)
    # uniform on SO(3): the mean rotation is near zero
    assert R.mean(dim=0).abs().max() < 0.3
    _, caches, _ = dataset
    data, _ = read_cache(caches["shape_000"], names=["xyz", "mass"])
    centroid = (data["mass"][:, None] * data["xyz"]).sum(axis=0) / data["mass"].sum()
    assert np.abs(centroid).max() < 1e-5 and data["xyz"].shape[1] == 3
