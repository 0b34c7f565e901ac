"""The functional-map layer: spectral coefficients ``A = Phi^+ F``, the closed-form least-squares
map ``C_12`` (plain, or regularised by a spectral mask), and the vertex sub-sampling of a
training step. Shape conventions: ``docs/design/conventions.md``.
"""

from __future__ import annotations

import torch
from torch import Tensor

#: the least-squares solve's ridge, relative to the largest singular value of ``A_1`` (:func:`solve_fmap`)
FMAP_EPS = 1e-6


def _check_spectral(evecs: Tensor, mass: Tensor, feats: Tensor | None = None) -> None:
    if evecs.ndim != 3:
        raise ValueError(f"evecs must be (B, V, K), got {tuple(evecs.shape)}")
    B, V, _ = evecs.shape
    if mass.shape != (B, V):
        raise ValueError(f"mass must be (B, V) = {(B, V)}, got {tuple(mass.shape)}")
    if feats is not None and (feats.ndim != 3 or feats.shape[:2] != (B, V)):
        raise ValueError(f"feats must be (B, V, D) with (B, V) = {(B, V)}, got {tuple(feats.shape)}")

def subsample_vertices(
    n_samples: int, evecs: Tensor, mass: Tensor, feats: Tensor, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Draw ``n_samples`` vertices uniformly without replacement, independently per batch item.

    Parameters
    ----------
    n_samples : int
        Number of vertices to keep (clamped to V).
    evecs : (B, V, K) float
    mass : (B, V) float
        Lumped vertex areas of the full shape.
    feats : (B, V, D) float
    generator : torch.Generator, optional

    Returns
    -------
    evecs_s : (B, n, K) float
    mass_s : (B, n) float
        ``mass`` at the samples times ``V / n``: an unbiased estimate of the mass matrix, so that
        ``evecs_s^T diag(mass_s) evecs_s ~ I``.
    feats_s : (B, n, D) float
    """
    _check_spectral(evecs, mass, feats)
    B, V, _ = evecs.shape
    n = min(int(n_samples), V)
    # argsort of iid uniforms = one random permutation per batch item; drawn on the generator's
    # device so a CPU generator also drives GPU batches
    rand_device = generator.device if generator is not None else evecs.device
    idx = torch.rand(B, V, generator=generator, device=rand_device).argsort(dim=1)[:, :n].to(evecs.device)  # (B, n)

    def take(t: Tensor) -> Tensor:
        return torch.gather(t, 1, idx[..., None].expand(-1, -1, t.shape[-1]))

    return take(evecs), torch.gather(mass, 1, idx) * (V / n), take(feats)

def project(evecs: Tensor, mass: Tensor, feats: Tensor) -> Tensor:
    """Spectral coefficients ``A = Phi^+ F = Phi^T diag(mass) F``.

    Parameters
    ----------
    evecs : (B, V, K) float
    mass : (B, V) float
        Vertex areas; on sub-sampled vertices already rescaled by V/n (module docstring).
    feats : (B, V, D) float

    Returns
    -------
    A : (B, K, D) float
    """
    _check_spectral(evecs, mass, feats)
    return (evecs * mass[..., None]).transpose(1, 2) @ feats  # (B, K, V) @ (B, V, D)

def solve_fmap(A_1: Tensor, A_2: Tensor, eps: float = FMAP_EPS) -> Tensor:
    """Least-squares functional map ``C_12 = argmin_C ||C A_1 - A_2||^2 + lam ||C||^2``.

    Transposed, this is the ridge regression ``min ||A_1^T X - A_2^T||^2 + lam ||X||^2`` with
    ``X = C_12^T``, solved stably as the ordinary least-squares problem on the stacked matrix
    ``[A_1^T; sqrt(lam) I]`` via a reduced QR and a triangular solve. Unlike the normal equations
    (Cholesky of ``A_1 A_1^T``, as TF's ``matrix_solve_ls``) this does not square the condition
    number, and the stacked matrix always has full column rank, so R is invertible and the QR
    backward is well defined even for rank-deficient ``A_1``.

    Parameters
    ----------
    A_1 : (B, K1, D) float
        Descriptor coefficients on shape 1 (D descriptors as columns).
    A_2 : (B, K2, D) float
        Descriptor coefficients on shape 2.
    eps : float
        Relative ridge: ``lam = eps * ||A_1||_F^2 / K1`` per batch item (mean squared singular
        value of A_1 times eps), so the regularisation is scale-free. ``eps = 0`` gives plain
        least squares (requires full-rank A_1).

    Returns
    -------
    C_12 : (B, K2, K1) float
    """
    if A_1.ndim != 3 or A_2.ndim != 3:
        raise ValueError(f"A_1, A_2 must be (B, K, D), got {tuple(A_1.shape)}, {tuple(A_2.shape)}")
    if A_1.shape[0] != A_2.shape[0] or A_1.shape[2] != A_2.shape[2]:
        raise ValueError(f"A_1 {tuple(A_1.shape)} and A_2 {tuple(A_2.shape)} must share B and D")
    B, K1, D = A_1.shape
    M = A_1.transpose(1, 2)  # (B, D, K1)
    rhs = A_2.transpose(1, 2)  # (B, D, K2)
    if eps > 0:
        # mean squared singular value; the floor keeps lam > 0 for an all-zero A_1
        scale = (A_1.square().sum(dim=(1, 2)) / K1).clamp_min(torch.finfo(A_1.dtype).tiny)
        ridge = (eps * scale).sqrt()[:, None, None] * torch.eye(K1, dtype=A_1.dtype, device=A_1.device)
        M = torch.cat([M, ridge], dim=1)  # (B, D + K1, K1)
    elif D < K1:
        raise ValueError(f"eps=0 needs D >= K1 for a unique solution, got D={D}, K1={K1}")
    Q, R = torch.linalg.qr(M, mode="reduced")  # Q (B, D[+K1], K1), R (B, K1, K1)
    # The ridge rows of the right-hand side are zero, so only the first D rows of Q matter.
    X = torch.linalg.solve_triangular(R, Q[:, :D].transpose(1, 2) @ rhs, upper=True)  # (B, K1, K2)
    return X.transpose(1, 2)  # (B, K2, K1)


#: masks of the regularised solve: GeomFmaps' Laplacian mask, ULRSSM's resolvent mask
FMAP_MASKS = ("laplacian", "resolvent")

#: exponent of the resolvent mask (ULRSSM's ``resolvant_gamma``)
RESOLVENT_GAMMA = 0.5


def _check_evals(evals_1: Tensor, evals_2: Tensor) -> None:
    if evals_1.ndim != 2 or evals_2.ndim != 2 or evals_1.shape[0] != evals_2.shape[0]:
        raise ValueError(f"evals must be (B, K1) and (B, K2), got {tuple(evals_1.shape)}, {tuple(evals_2.shape)}")


def laplacian_mask(evals_1: Tensor, evals_2: Tensor) -> Tensor:
    """GeomFmaps' (Donati et al. 2020) Laplacian mask ``D_ij = (l1_j - l2_i)^2``, with each
    shape's eigenvalues normalised by its largest (``l = lambda / lambda_K``).

    Parameters
    ----------
    evals_1, evals_2 : (B, K1), (B, K2) float
        Ascending eigenvalues of each shape.

    Returns
    -------
    D_21 : (B, K2, K1) float
        Row i indexes shape 2's basis, column j shape 1's (the layout of ``C_12``).
    """
    _check_evals(evals_1, evals_2)
    l1 = evals_1 / evals_1[:, -1:].clamp_min(torch.finfo(evals_1.dtype).tiny)
    l2 = evals_2 / evals_2[:, -1:].clamp_min(torch.finfo(evals_2.dtype).tiny)
    return (l1[:, None, :] - l2[:, :, None]).square()


def resolvent_mask(evals_1: Tensor, evals_2: Tensor, gamma: float = RESOLVENT_GAMMA) -> Tensor:
    """ULRSSM's (Cao, Roetzer, Bernard 2023) resolvent mask, after Ren et al.'s resolvent
    commutativity: with ``e = (lambda / s)^gamma``, ``s`` the largest eigenvalue of the two
    shapes together, each eigenvalue becomes the point ``(e, 1) / (e^2 + 1)`` and
    ``D_ij = |r(e2_i) - r(e1_j)|^2``. Scaling both shapes' eigenvalues by one factor leaves it
    unchanged; eigenvalues are clamped at 0 first (the first is ~0, possibly slightly negative).

    Parameters
    ----------
    evals_1, evals_2 : (B, K1), (B, K2) float
    gamma : float, > 0

    Returns
    -------
    D_21 : (B, K2, K1) float
        Row i indexes shape 2's basis, column j shape 1's (the layout of ``C_12``).
    """
    _check_evals(evals_1, evals_2)
    if gamma <= 0:
        raise ValueError(f"gamma must be > 0, got {gamma}")
    evals_1, evals_2 = evals_1.clamp_min(0), evals_2.clamp_min(0)
    scaling = torch.maximum(evals_1.amax(dim=1), evals_2.amax(dim=1)).clamp_min(torch.finfo(evals_1.dtype).tiny)
    e1 = (evals_1 / scaling[:, None]) ** gamma  # (B, K1)
    e2 = (evals_2 / scaling[:, None]) ** gamma  # (B, K2)
    gamma1, gamma2 = e1 / (e1.square() + 1), 1 / (e1.square() + 1)  # (B, K1): columns j
    sigma1, sigma2 = e2 / (e2.square() + 1), 1 / (e2.square() + 1)  # (B, K2): rows i
    return (sigma1[:, :, None] - gamma1[:, None, :]).square() + (sigma2[:, :, None] - gamma2[:, None, :]).square()


def fmap_mask(kind: str, evals_1: Tensor, evals_2: Tensor) -> Tensor:
    """The mask ``kind`` in :data:`FMAP_MASKS` of the pair: (B, K2, K1), the layout of ``C_12``."""
    if kind == "laplacian":
        return laplacian_mask(evals_1, evals_2)
    if kind == "resolvent":
        return resolvent_mask(evals_1, evals_2)
    raise ValueError(f"unknown fmap mask {kind!r}; use one of {FMAP_MASKS}")


def solve_fmap_masked(A_1: Tensor, A_2: Tensor, D_21: Tensor, lam: float) -> Tensor:
    """Functional map with a mask-weighted regulariser in the solve (GeomFmaps, ULRSSM):

    ``C_12 = argmin_C ||C A_1 - A_2||^2 + lam' sum_ij D_ij C_ij^2``,

    with ``lam' = lam * ||A_1||_F^2 / K1`` (a relative weight, so that the features' scale does
    not change the balance). The problem separates by rows: row i solves
    ``(A_1 A_1^T + lam' diag(D_i)) c_i = A_1 a_i``. ``lam = 0`` is plain least squares (use
    :func:`solve_fmap`, which is stabler there).

    Parameters
    ----------
    A_1 : (B, K1, D) float
    A_2 : (B, K2, D) float
    D_21 : (B, K2, K1) float, >= 0
        The mask, e.g. :func:`laplacian_mask` or :func:`resolvent_mask`.
    lam : float, > 0

    Returns
    -------
    C_12 : (B, K2, K1) float
    """
    if lam <= 0:
        raise ValueError(f"lam must be > 0 (lam = 0: solve_fmap), got {lam}")
    if A_1.ndim != 3 or A_2.ndim != 3 or A_1.shape[0] != A_2.shape[0] or A_1.shape[2] != A_2.shape[2]:
        raise ValueError(f"A_1, A_2 must be (B, K, D) sharing B and D, got {tuple(A_1.shape)}, {tuple(A_2.shape)}")
    B, K1, D = A_1.shape
    K2 = A_2.shape[1]
    if D_21.shape != (B, K2, K1):
        raise ValueError(f"the mask must be (B, K2, K1) = {(B, K2, K1)}, got {tuple(D_21.shape)}")
    scale = (A_1.square().sum(dim=(1, 2)) / K1).clamp_min(torch.finfo(A_1.dtype).tiny)  # (B,)
    gram = A_1 @ A_1.transpose(1, 2)  # (B, K1, K1)
    systems = gram[:, None] + torch.diag_embed(lam * scale[:, None, None] * D_21)  # (B, K2, K1, K1)
    rhs = (A_2 @ A_1.transpose(1, 2))[..., None]  # (B, K2, K1, 1): row i is A_1 a_i
    return torch.linalg.solve(systems, rhs)[..., 0]  # (B, K2, K1)
