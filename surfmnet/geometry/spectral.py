"""Laplace–Beltrami operator and its eigenbasis.

The generalised eigenproblem ``L phi = lambda M phi`` is solved with the cotangent
stiffness matrix ``L`` (positive semi-definite) and the lumped (barycentric) mass
matrix ``M``. Eigenvectors are M-orthonormal: ``evecs.T @ diag(mass) @ evecs = I``.
"""

from __future__ import annotations

import logging
import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from surfmnet.geometry.mesh import face_areas, nonmanifold_problem

logger = logging.getLogger(__name__)

#: the Laplacians :func:`laplacian` builds
LAPLACIAN_KINDS = ("cotan", "robust")
#: what a configuration may ask for: a Laplacian, or ``auto`` (see :func:`resolve_laplacian`)
LAPLACIAN_CHOICES = (*LAPLACIAN_KINDS, "auto")


def cotangent_laplacian(verts: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Cotangent stiffness matrix and lumped mass.

    Parameters
    ----------
    verts : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    L : (V, V) sparse float64, symmetric positive semi-definite,
        ``L_ij = -(cot a_ij + cot b_ij) / 2`` off the diagonal, rows sum to zero
    mass : (V,) float64, one third of the area of the incident triangles
    """
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = len(v)
    rows, cols, vals = [], [], []
    for k in range(3):
        # the angle at corner k is opposite the edge (i, j)
        i, j, o = f[:, (k + 1) % 3], f[:, (k + 2) % 3], f[:, k]
        e1, e2 = v[i] - v[o], v[j] - v[o]
        cross = np.linalg.norm(np.cross(e1, e2), axis=1)
        cot = np.einsum("ij,ij->i", e1, e2) / np.maximum(cross, 1e-300)
        rows += [i, j]
        cols += [j, i]
        vals += [-0.5 * cot, -0.5 * cot]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    off = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    diag = -np.asarray(off.sum(axis=1)).ravel()
    L = (off + sp.diags(diag)).tocsr()

    areas = face_areas(v, f)
    mass = np.bincount(f.ravel(), weights=np.repeat(areas / 3.0, 3), minlength=n)
    return L, mass


def robust_laplacian(verts: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Intrinsic-Delaunay 'robust' Laplacian (Sharp & Crane 2020), for non-manifold input.

    Same return convention as :func:`cotangent_laplacian`.
    """
    import robust_laplacian as rl

    L, M = rl.mesh_laplacian(np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64))
    return sp.csr_matrix(L), np.asarray(M.diagonal(), dtype=np.float64)


def laplacian(verts: np.ndarray, faces: np.ndarray, kind: str = "cotan") -> tuple[sp.csr_matrix, np.ndarray]:
    """Dispatch on ``kind`` in :data:`LAPLACIAN_KINDS`."""
    if kind == "cotan":
        return cotangent_laplacian(verts, faces)
    if kind == "robust":
        return robust_laplacian(verts, faces)
    raise ValueError(f"unknown Laplacian kind {kind!r}; use one of {LAPLACIAN_KINDS}")


def resolve_laplacian(choice: str, faces: np.ndarray, path: str | os.PathLike = "mesh") -> str:
    """The Laplacian a mesh gets when ``choice`` (in :data:`LAPLACIAN_CHOICES`) is asked for.

    ``auto``: cotan where every edge has at most two faces, else the robust Laplacian, with a
    warning naming ``path``; ``cotan`` and ``robust`` are returned as they are.
    """
    if choice not in LAPLACIAN_CHOICES:
        raise ValueError(f"unknown Laplacian {choice!r}; use one of {LAPLACIAN_CHOICES}")
    if choice != "auto":
        return choice
    problem = nonmanifold_problem(faces)
    if problem is None:
        return "cotan"
    logger.warning("%s: %s; using the robust Laplacian", path, problem)
    return "robust"


def eigenbasis(L: sp.spmatrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """First ``k`` eigenpairs of ``L phi = lambda M phi``.

    Parameters
    ----------
    L : (V, V) sparse, symmetric PSD stiffness
    mass : (V,) float, lumped mass
    k : number of eigenpairs, ``k < V``

    Returns
    -------
    evals : (k,) float64, ascending, the first ~0
    evecs : (V, k) float64, M-orthonormal, each column's sign fixed so that its
        largest-magnitude entry is positive (deterministic across runs)
    """
    n = L.shape[0]
    if not 0 < k < n - 1:
        raise ValueError(f"k={k} eigenpairs requested but the mesh has only {n} vertices")
    M = sp.diags(np.asarray(mass, dtype=np.float64))
    # shift-invert slightly below 0 keeps (L - sigma M) positive definite, so the
    # factorisation is stable even though L itself is singular
    sigma = -1e-8 * float(L.diagonal().mean()) / float(np.mean(mass))
    # deterministic start vector; not the constant vector, which is itself an eigenvector
    # (a Krylov space grown from it is invariant, and ARPACK must restart at random)
    v0 = np.random.default_rng(0).standard_normal(n)
    for attempt in range(3):
        try:
            evals, evecs = sla.eigsh(L.tocsc(), k=k, M=M.tocsc(), sigma=sigma, which="LM", v0=v0)
            break
        except sla.ArpackNoConvergence:
            logger.warning("eigsh did not converge (attempt %d), retrying with a larger shift", attempt + 1)
            sigma *= 100
    else:
        raise RuntimeError("Laplace-Beltrami eigensolver did not converge")
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    evals = np.maximum(evals, 0.0) if evals[0] > -1e-8 * max(1.0, abs(evals[-1])) else evals
    # re-orthonormalise in the M inner product (ARPACK returns it to ~1e-12 already)
    gram = evecs.T @ (mass[:, None] * evecs)
    chol = np.linalg.cholesky(gram)
    evecs = np.linalg.solve(chol, evecs.T).T
    idx = np.argmax(np.abs(evecs), axis=0)
    signs = np.sign(evecs[idx, np.arange(k)])
    signs[signs == 0] = 1.0
    return evals, evecs * signs
