"""DiffusionNet's operators: tangent frames and the spatial-gradient operator."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import grid_rectangle

from surfmnet.geometry.operators import gradient_operators, tangent_frames


def _tilted_jittered_plane(seed: int = 0):
    rng = np.random.default_rng(seed)
    verts, faces = grid_rectangle(2.0, 1.0, 20, 10)
    verts[:, :2] += rng.uniform(-0.02, 0.02, (len(verts), 2))  # irregular triangles, still planar
    rotation = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    return verts @ rotation.T + np.array([0.3, -1.0, 2.0]), faces


def test_frames_are_orthonormal_with_the_normal_last():
    s = trimesh.creation.icosphere(subdivisions=3)
    frames = tangent_frames(s.vertices, s.faces)
    np.testing.assert_allclose(frames @ frames.transpose(0, 2, 1), np.broadcast_to(np.eye(3), frames.shape),
                               atol=1e-12)
    # on the unit sphere the normal is the position
    np.testing.assert_allclose(frames[:, 2], s.vertices, atol=2e-2)


def test_gradient_exact_on_linear_functions_of_a_plane():
    verts, faces = _tilted_jittered_plane()
    frames = tangent_frames(verts, faces)
    grad_x, grad_y = gradient_operators(verts, faces, frames)
    a = np.array([0.3, -1.2, 0.7])
    f = verts @ a
    expected = np.stack([frames[:, 0] @ a, frames[:, 1] @ a], axis=1)  # a's tangent coordinates
    np.testing.assert_allclose(np.stack([grad_x @ f, grad_y @ f], axis=1), expected, atol=1e-6)
    # constants have zero gradient, exactly
    np.testing.assert_allclose(grad_x @ np.ones(len(verts)), 0.0, atol=1e-12)


def test_gradient_approximates_the_tangent_projection_on_a_sphere():
    s = trimesh.creation.icosphere(subdivisions=4)
    frames = tangent_frames(s.vertices, s.faces)
    grad_x, grad_y = gradient_operators(s.vertices, s.faces, frames)
    a = np.array([0.3, -1.2, 0.7])
    f = s.vertices @ a
    expected = np.stack([frames[:, 0] @ a, frames[:, 1] @ a], axis=1)
    error = np.abs(np.stack([grad_x @ f, grad_y @ f], axis=1) - expected).max() / np.abs(expected).max()
    assert error < 0.02  # first-order fit on a curved surface: O(edge length)


def test_gradient_follows_vertex_order():
    verts, faces = _tilted_jittered_plane(1)
    perm = np.random.default_rng(2).permutation(len(verts))
    inverse = np.argsort(perm)
    grad_x, grad_y = gradient_operators(verts, faces)
    grad_xp, grad_yp = gradient_operators(verts[perm], inverse[faces])
    f = np.sin(verts[:, 0] * 3) + verts[:, 1]
    for g, gp in ((grad_x, grad_xp), (grad_y, grad_yp)):
        np.testing.assert_allclose(gp @ f[perm], (g @ f)[perm], atol=1e-10)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="faces"):
        gradient_operators(np.zeros((3, 3)), np.array([[0, 1, 5]]))
