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


def test_dijkstra_is_exact_on_a_grid_graph_and_over_estimates_a_sphere(sphere):
    from conftest import grid_rectangle

    # on a unit grid, edge paths from a corner: exact along the edges of the boundary, never below
    # the straight line, and through a cell's diagonal where there is one
    verts, faces = grid_rectangle(6.0, 4.0, 6, 4)
    dist = geodesic_distances(verts, faces, sources=[0], method="dijkstra")[0]
    x, y = verts[:, 0], verts[:, 1]
    on_axis = y == 0
    np.testing.assert_allclose(dist[on_axis], x[on_axis], atol=1e-12)
    assert np.all(dist >= np.hypot(x, y) - 1e-9)
    # cell (0, 0) is cut from (1, 0) to (0, 1), so (1, 1) is 2 away; cell (1, 0) from (1, 0) to (2, 1)
    at = lambda px, py: int(np.argmin(np.hypot(x - px, y - py)))  # noqa: E731
    assert dist[at(1, 1)] == pytest.approx(2.0) and dist[at(2, 1)] == pytest.approx(1 + np.sqrt(2))
    # on a sphere: never below the great circle, a few percent above it
    verts, faces = sphere
    unit = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    d = geodesic_distances(verts, faces, sources=[0, 400], method="dijkstra")
    great_circle = np.arccos(np.clip(unit[[0, 400]] @ unit.T, -1, 1))
    assert np.all(d >= great_circle * 0.999 - 1e-9)
    assert np.abs(d - great_circle).max() < 0.1 * np.pi
