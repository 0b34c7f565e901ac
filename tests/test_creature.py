"""Tests for surfmnet.workflow.creature: skinning weights and posing of the synthetic creature."""

from __future__ import annotations

import numpy as np
import potpourri3d as pp3d
import pytest
from helpers import unique_edges

from surfmnet.geometry.mesh import surface_area
from surfmnet.workflow import creature
from surfmnet.workflow import synthetic as syn


@pytest.fixture(scope="module")
def weights(creature_template):
    return creature.skinning_weights(creature_template[0])


def test_skinning_weights(creature_template, weights):
    v, f = creature_template
    w = weights
    assert w.shape == (len(v), len(creature.LIMBS))
    assert w.min() >= 0 and w.max() <= 1
    assert np.all((w > 0).sum(axis=1) <= 1)  # disjoint supports
    assert np.all((w > 0.99).sum(axis=0) > 20)  # every limb has a rigid part
    assert (w.max(axis=1) == 0).sum() > 0.3 * len(v)  # the body stays put
    # continuity: across an edge the weight changes at most by slope * edge length
    e = unique_edges(f)
    jump = np.abs(w[e[:, 0]] - w[e[:, 1]]).max(axis=1)
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    ramp = 2.5 * np.array([limb.r_start for limb in creature.LIMBS]).min()
    assert np.all(jump <= 1.875 / ramp * length + 1e-9)


def test_pose_zero_is_identity(creature_template, weights):
    v, _ = creature_template
    assert np.allclose(creature.pose(v, np.zeros((len(creature.LIMBS), 2)), weights=weights), v)
    assert np.allclose(creature.pose(v, np.zeros((len(creature.LIMBS), 2))), v)


def test_pose_is_near_isometric(creature_template, creature_samples, weights):
    v, f = creature_template
    e = unique_edges(f)
    l0 = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    src = creature_samples[:12]
    d0 = np.stack([pp3d.MeshHeatMethodDistanceSolver(v, f).compute_distance(s)[creature_samples] for s in src])
    mask = d0 > 1e-9
    for index in (0, 5):
        ang = syn.sample_angles(index)
        pv = creature.pose(v, ang, weights=weights)
        assert not np.allclose(pv, v)
        assert abs(surface_area(pv, f) / surface_area(v, f) - 1) < 0.01
        l1 = np.linalg.norm(pv[e[:, 0]] - pv[e[:, 1]], axis=1)
        assert np.mean(np.abs(l1 - l0) / l0) < 0.03
        solver = pp3d.MeshHeatMethodDistanceSolver(pv, f)
        d1 = np.stack([solver.compute_distance(s)[creature_samples] for s in src])
        assert np.mean(np.abs(d1 - d0)[mask] / d0[mask]) < 0.05
        # the deformation is not rigid: extrinsic distances between samples change
        x0, x1 = v[creature_samples[:200]], pv[creature_samples[:200]]
        de0 = np.linalg.norm(x0[:, None] - x0[None], axis=2)
        de1 = np.linalg.norm(x1[:, None] - x1[None], axis=2)
        assert np.abs(de1 - de0).max() > 0.1
