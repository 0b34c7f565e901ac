"""Tests of surfmnet.evaluation.metrics: geodesic errors against known answers."""

import numpy as np
import pytest
from conftest import grid_rectangle

from surfmnet.evaluation.metrics import geodesic_error


@pytest.fixture(scope="module")
def unit_square():
    from scipy.spatial.distance import cdist

    verts, faces = grid_rectangle(1.0, 1.0, 20, 20)  # unit area, spacing 0.05
    # geodesics on a flat convex domain are straight lines: the exact answer, independent of any solver
    return verts, faces, cdist(verts, verts)




def test_identity_map_has_zero_error(unit_square):
    verts, faces, dist = unit_square
    corres = np.arange(len(verts))
    errors = geodesic_error(dist, np.arange(len(verts)), corres, corres, area_2=1.0)
    assert np.all(errors == 0)


def test_known_offset_gives_the_known_error(unit_square):
    verts, faces, dist = unit_square
    # every source vertex maps to the vertex 3 grid steps further along x (clamped to the grid)
    n = 21
    idx = np.arange(len(verts)).reshape(n, n)
    shifted = np.minimum(np.arange(n) + 3, n - 1)
    p2p_12 = idx[shifted, :].ravel()
    interior = idx[: n - 3, :].ravel()  # points whose shift stays on the grid
    errors = geodesic_error(dist, p2p_12, interior, interior, area_2=1.0)
    np.testing.assert_allclose(errors, 0.15, rtol=1e-12)  # 3 steps x 0.05, along a straight line
    # scaling the target by s scales geodesics by s and sqrt(area) by s: the error is unchanged
    s = 2.5
    errors_scaled = geodesic_error(dist * s, p2p_12, interior, interior, area_2=s**2)
    np.testing.assert_allclose(errors_scaled, errors)


def test_mismatched_ground_truth_lengths_are_rejected():
    with pytest.raises(ValueError, match="lengths differ"):
        geodesic_error(np.zeros((3, 3)), np.arange(3), np.arange(3), np.arange(2))

