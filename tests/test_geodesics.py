"""Geodesic distances against great-circle distances on a sphere."""

import numpy as np
import pytest

from surfmnet.geometry.geodesics import geodesic_distances


@pytest.mark.parametrize("method,tol", [("heat", 0.02), ("fmm", 0.02)])
def test_sphere_great_circle(sphere, method, tol):
    verts, faces = sphere
    unit = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    sources = [0, 17, 400, 1234]
    dist = geodesic_distances(verts, faces, sources=sources, method=method)
    great_circle = np.arccos(np.clip(unit[sources] @ unit.T, -1, 1))
    # relative to the half circumference (pi): within a few percent everywhere
    assert np.abs(dist - great_circle).max() < tol * np.pi
    assert np.abs(dist - great_circle).mean() < tol / 2 * np.pi


def test_all_pairs_matrix_is_symmetric_with_zero_diagonal():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=2)
    dist = geodesic_distances(s.vertices, s.faces)
    assert dist.shape == (len(s.vertices),) * 2
    np.testing.assert_allclose(dist, dist.T)
    assert np.all(np.diag(dist) == 0)
    # triangle inequality holds approximately
    i, j, k = 3, 50, 120
    assert dist[i, k] <= dist[i, j] + dist[j, k] + 1e-2


def test_unknown_method_is_rejected(sphere):
    with pytest.raises(ValueError, match="unknown geodesic method"):
        geodesic_distances(*sphere, sources=[0], method="bogus")
