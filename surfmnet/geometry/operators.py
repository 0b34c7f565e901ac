"""DiffusionNet's per-shape operators: vertex tangent frames and the spatial-gradient operator
(sparse V x V matrices giving each vertex's gradient in its tangent frame).

Derivation and choices: ``docs/design/diffusionnet.md``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from surfmnet.geometry.checks import check_faces, check_verts
from surfmnet.geometry.descriptors import vertex_normals
from surfmnet.geometry.mesh import half_edges


def tangent_frames(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """An orthonormal frame per vertex: ``frames[:, 0]``, ``frames[:, 1]`` span the tangent
    plane, ``frames[:, 2]`` is the (area-weighted) unit normal.

    The in-plane axes are the projection of a global axis (x, or y where x is nearly normal).
    Any choice works: the network's gradient features are invariant to in-plane rotations of the
    frame (see :class:`surfmnet.networks.diffusionnet.SpatialGradientFeatures`).

    Returns
    -------
    frames : (V, 3, 3) float64, rows basis_x, basis_y, normal
    """
    verts = check_verts(verts, allow_empty=False)
    faces = check_faces(faces, len(verts), allow_empty=False)
    normals = vertex_normals(verts, faces)
    reference = np.zeros_like(normals)
    use_x = np.abs(normals[:, 0]) < 0.9
    reference[use_x, 0] = 1.0
    reference[~use_x, 1] = 1.0
    basis_x = reference - np.sum(reference * normals, axis=1, keepdims=True) * normals
    basis_x /= np.linalg.norm(basis_x, axis=1, keepdims=True)
    basis_y = np.cross(normals, basis_x)
    return np.stack([basis_x, basis_y, normals], axis=1)


def gradient_operators(verts: np.ndarray, faces: np.ndarray, frames: np.ndarray | None = None,
                       regularisation: float = 1e-8) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Sparse operators giving the tangent gradient of a per-vertex function.

    At vertex i, the gradient ``g_i`` (2 coordinates in the frame) is the least-squares fit of
    ``<g_i, u_ij> = f_j - f_i`` over the mesh edges ij, with ``u_ij`` the edge vector projected
    on the tangent plane; hence exact for a linear function on a planar patch.

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int
    frames : (V, 3, 3) float, optional
        From :func:`tangent_frames` (computed when absent).
    regularisation : float
        Ridge on the 2 x 2 normal equations, relative to their trace (vertices whose edges
        are all parallel after projection stay finite).

    Returns
    -------
    grad_x, grad_y : (V, V) scipy.sparse.csr_matrix, float64
        ``grad_x @ f`` and ``grad_y @ f`` are the gradient's coordinates on ``frames[:, 0]`` and
        ``frames[:, 1]``.
    """
    verts = check_verts(verts, allow_empty=False)
    faces = check_faces(faces, len(verts), allow_empty=False)
    n = len(verts)
    if frames is None:
        frames = tangent_frames(verts, faces)
    edges = half_edges(faces)
    edges = np.unique(np.concatenate([edges, edges[:, ::-1]]), axis=0)  # both directions, once each
    i, j = edges[:, 0], edges[:, 1]
    vec = verts[j] - verts[i]
    u = np.stack([np.sum(vec * frames[i, 0], axis=1), np.sum(vec * frames[i, 1], axis=1)], axis=1)  # (E, 2)
    # normal equations G_i = sum_j u_ij u_ij^T, one 2 x 2 per vertex
    gram = np.zeros((n, 2, 2))
    np.add.at(gram, i, u[:, :, None] * u[:, None, :])
    trace = np.trace(gram, axis1=1, axis2=2)
    gram += (regularisation * np.maximum(trace, 1e-300))[:, None, None] * np.eye(2)
    weights = np.linalg.solve(gram[i], u[:, :, None])[:, :, 0]  # (E, 2): G_i^-1 u_ij
    operators = []
    for axis in range(2):
        w = weights[:, axis]
        # g_i = sum_j w_ij (f_j - f_i): off-diagonal w_ij, diagonal -sum_j w_ij
        rows = np.concatenate([i, np.arange(n)])
        cols = np.concatenate([j, np.arange(n)])
        diag = np.bincount(i, weights=w, minlength=n)
        operators.append(sp.csr_matrix((np.concatenate([w, -diag]), (rows, cols)), shape=(n, n)))
    return operators[0], operators[1]
