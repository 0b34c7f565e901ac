"""Tests for surfmnet.geometry.isosurface: marching tetrahedra against an analytic sphere and random fields."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from surfmnet.geometry.isosurface import marching_tetrahedra
from surfmnet.geometry.remesh import is_closed_manifold


def test_marching_tetrahedra_sphere():
    h = 0.1
    ax = np.arange(-1.3, 1.3 + 1e-9, h)
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1)
    field = np.linalg.norm(g, axis=-1) - 1.0
    v, f = marching_tetrahedra(field, np.array([ax[0]] * 3), h)
    m = trimesh.Trimesh(v, f, process=False)
    assert is_closed_manifold(v, f) and m.euler_number == 2
    assert m.volume > 0  # outward orientation
    assert m.volume == pytest.approx(4 / 3 * np.pi, rel=0.03)
    assert np.abs(np.linalg.norm(v, axis=1) - 1).max() < 0.02


def test_marching_tetrahedra_random_field_closed():
    # any generic field gives closed, consistently oriented surfaces (possibly several pieces)
    rng = np.random.default_rng(0)
    field = rng.normal(size=(10, 10, 10))
    field[[0, -1]] = field[:, [0, -1]] = field[:, :, [0, -1]] = 1.0
    v, f = marching_tetrahedra(field, np.zeros(3), 1.0)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
