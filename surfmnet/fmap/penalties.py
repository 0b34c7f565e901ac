"""The four structural penalties of SURFMNet (paper Sec. 4.2) on a pair of functional maps:
E1 bijectivity, E2 orthogonality, E3 Laplacian commutativity, E4 descriptor-product
commutativity; each returns one value per batch item. Derivations: ``docs/design/losses.md``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from surfmnet.fmap.layer import _check_spectral


def _sq_frob(X: Tensor) -> Tensor:
    return X.square().sum(dim=(-2, -1))

def _check_pair(C_12: Tensor, C_21: Tensor) -> None:
    if C_12.ndim != 3 or C_21.ndim != 3:
        raise ValueError(f"C_12, C_21 must be (B, K, K), got {tuple(C_12.shape)}, {tuple(C_21.shape)}")
    B, K2, K1 = C_12.shape
    if C_21.shape != (B, K1, K2):
        raise ValueError(f"C_21 must be {(B, K1, K2)} to match C_12 {tuple(C_12.shape)}, got {tuple(C_21.shape)}")

def bijectivity_loss(C_12: Tensor, C_21: Tensor) -> Tensor:
    """E1 = ||C_12 C_21 - I||^2 + ||C_21 C_12 - I||^2.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
    C_21 : (B, K1, K2) float

    Returns
    -------
    E1 : (B,) float
    """
    _check_pair(C_12, C_21)
    I2 = torch.eye(C_12.shape[1], dtype=C_12.dtype, device=C_12.device)
    I1 = torch.eye(C_12.shape[2], dtype=C_12.dtype, device=C_12.device)
    return _sq_frob(C_12 @ C_21 - I2) + _sq_frob(C_21 @ C_12 - I1)

def orthogonality_loss(C_12: Tensor, C_21: Tensor) -> Tensor:
    """E2 = ||C_12^T C_12 - I||^2 + ||C_21^T C_21 - I||^2.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
    C_21 : (B, K1, K2) float

    Returns
    -------
    E2 : (B,) float
    """
    _check_pair(C_12, C_21)
    I1 = torch.eye(C_12.shape[2], dtype=C_12.dtype, device=C_12.device)
    I2 = torch.eye(C_12.shape[1], dtype=C_12.dtype, device=C_12.device)
    return _sq_frob(C_12.transpose(1, 2) @ C_12 - I1) + _sq_frob(C_21.transpose(1, 2) @ C_21 - I2)

def laplacian_commutativity_loss(C_12: Tensor, C_21: Tensor, evals_1: Tensor, evals_2: Tensor) -> Tensor:
    """E3 = ||C_12 L_1 - L_2 C_12||^2 + ||C_21 L_2 - L_1 C_21||^2, L = diag(evals).

    Uses ``(C L_1 - L_2 C)_ij = C_ij (l1_j - l2_i)``, no diagonal matrices formed.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
    C_21 : (B, K1, K2) float
    evals_1 : (B, K1) float
        Eigenvalues of shape 1 as stored (no rescaling).
    evals_2 : (B, K2) float

    Returns
    -------
    E3 : (B,) float
    """
    _check_pair(C_12, C_21)
    B, K2, K1 = C_12.shape
    if evals_1.shape != (B, K1) or evals_2.shape != (B, K2):
        raise ValueError(
            f"evals_1, evals_2 must be {(B, K1)}, {(B, K2)}, got {tuple(evals_1.shape)}, {tuple(evals_2.shape)}"
        )
    D12 = evals_1[:, None, :] - evals_2[:, :, None]  # (B, K2, K1): l1_j - l2_i
    # (C_21 L_2 - L_1 C_21)_ij = -(D12^T)_ij; the sign vanishes in the square
    return _sq_frob(C_12 * D12) + _sq_frob(C_21 * D12.transpose(1, 2))

def multiplication_operators(evecs: Tensor, mass: Tensor, feats: Tensor, channels: Tensor | None = None) -> Tensor:
    """Multiplicative operators ``M_f = Phi^+ Diag(f) Phi`` for the selected descriptor channels.

    Built by contracting over vertices (``M[c,k,l] = sum_v Phi[v,k] mass[v] f[v,c] Phi[v,l]``),
    never forming a V x V diagonal.

    Parameters
    ----------
    evecs : (B, V, K) float
    mass : (B, V) float
    feats : (B, V, D) float
    channels : (C,) or (B, C) int64, optional
        Selected channels (shared by the batch, or one row per batch item). All D if None.

    Returns
    -------
    M : (B, C, K, K) float
    """
    _check_spectral(evecs, mass, feats)
    f = _select_channels(feats, channels)  # (B, V, C)
    W = evecs * mass[..., None]  # (B, V, K): rows of Phi^+ transposed
    return torch.einsum("bvk,bvc,bvl->bckl", W, f, evecs)

def _select_channels(feats: Tensor, channels: Tensor | None) -> Tensor:
    """(B, V, D) -> (B, V, C) for channels (C,) or (B, C)."""
    if channels is None:
        return feats
    channels = torch.as_tensor(channels, device=feats.device)
    if channels.dtype not in (torch.int64, torch.int32):
        raise ValueError(f"channels must be an integer tensor, got {channels.dtype}")
    B, V, D = feats.shape
    if channels.numel() and (int(channels.min()) < 0 or int(channels.max()) >= D):
        raise ValueError(f"channels must lie in [0, {D}), got range [{int(channels.min())}, {int(channels.max())}]")
    if channels.ndim == 1:
        return feats[..., channels]
    if channels.ndim == 2 and channels.shape[0] == B:
        return torch.gather(feats, 2, channels.long()[:, None, :].expand(B, V, -1))
    raise ValueError(f"channels must be (C,) or (B={B}, C), got {tuple(channels.shape)}")

def operator_commutativity_loss(C_12: Tensor, C_21: Tensor, M_1: Tensor, M_2: Tensor) -> Tensor:
    """E4 from precomputed operators: sum_c ||C_12 M_1c - M_2c C_12||^2 + ||C_21 M_2c - M_1c C_21||^2.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
    C_21 : (B, K1, K2) float
    M_1 : (B, C, K1, K1) float
        Operators of the descriptors on shape 1 (:func:`multiplication_operators`).
    M_2 : (B, C, K2, K2) float
        Operators of the corresponding descriptors on shape 2.

    Returns
    -------
    E4 : (B,) float
    """
    _check_pair(C_12, C_21)
    B, K2, K1 = C_12.shape
    if M_1.ndim != 4 or M_1.shape[0] != B or M_1.shape[2:] != (K1, K1):
        raise ValueError(f"M_1 must be (B, C, {K1}, {K1}), got {tuple(M_1.shape)}")
    if M_2.shape != (B, M_1.shape[1], K2, K2):
        raise ValueError(f"M_2 must be {(B, M_1.shape[1], K2, K2)}, got {tuple(M_2.shape)}")
    c12, c21 = C_12[:, None], C_21[:, None]  # broadcast over channels
    r12 = c12 @ M_1 - M_2 @ c12  # (B, C, K2, K1)
    r21 = c21 @ M_2 - M_1 @ c21  # (B, C, K1, K2)
    return _sq_frob(r12).sum(1) + _sq_frob(r21).sum(1)

def descriptor_commutativity_loss(
    C_12: Tensor,
    C_21: Tensor,
    evecs_1: Tensor,
    mass_1: Tensor,
    feats_1: Tensor,
    evecs_2: Tensor,
    mass_2: Tensor,
    feats_2: Tensor,
    channels: Tensor | None = None,
    chunk: int = 16,
) -> Tensor:
    """E4 = sum_c ||C_12 M_fc - M_gc C_12||^2 + ||C_21 M_gc - M_fc C_21||^2.

    ``M_f = Phi_1^+ Diag(f) Phi_1`` with f the (learned) descriptor channel c on shape 1 and
    g the same channel on shape 2 (Nogneng & Ovsjanikov 2017).

    Parameters
    ----------
    C_12 : (B, K2, K1) float
    C_21 : (B, K1, K2) float
    evecs_1 : (B, V1, K1) float
    mass_1 : (B, V1) float
    feats_1 : (B, V1, D) float
    evecs_2 : (B, V2, K2) float
    mass_2 : (B, V2) float
    feats_2 : (B, V2, D) float
    channels : (C,) or (B, C) int64, optional
        Channels to use (all if None).
    chunk : int
        Channels processed at once; bounds the (B, V, chunk, K) einsum intermediate.

    Returns
    -------
    E4 : (B,) float
    """
    _check_pair(C_12, C_21)
    _check_spectral(evecs_1, mass_1, feats_1)
    _check_spectral(evecs_2, mass_2, feats_2)
    if feats_1.shape[-1] != feats_2.shape[-1]:
        raise ValueError(f"feats_1 and feats_2 need the same D, got {feats_1.shape[-1]}, {feats_2.shape[-1]}")
    if evecs_1.shape[-1] != C_12.shape[2] or evecs_2.shape[-1] != C_12.shape[1]:
        raise ValueError(
            f"evecs widths ({evecs_1.shape[-1]}, {evecs_2.shape[-1]}) must match C_12 (K2, K1) = {tuple(C_12.shape[1:])}"
        )
    f = _select_channels(feats_1, channels)  # (B, V1, C)
    g = _select_channels(feats_2, channels)  # (B, V2, C)
    total = C_12.new_zeros(C_12.shape[0])
    for s in range(0, f.shape[-1], chunk):
        M_1 = multiplication_operators(evecs_1, mass_1, f[..., s : s + chunk])  # (B, c, K1, K1)
        M_2 = multiplication_operators(evecs_2, mass_2, g[..., s : s + chunk])  # (B, c, K2, K2)
        total = total + operator_commutativity_loss(C_12, C_21, M_1, M_2)
    return total

def normalise_channels(feats: Tensor, mass: Tensor, eps: float = 1e-12) -> Tensor:
    """Each descriptor channel scaled to unit mass-weighted L2 norm, per shape.

    Parameters
    ----------
    feats : (B, V, D) float
    mass : (B, V) float

    Returns
    -------
    (B, V, D) float, ``f_c / sqrt(sum_v mass_v f_vc^2)``
    """
    if feats.ndim != 3 or mass.shape != feats.shape[:2]:
        raise ValueError(f"feats (B, V, D) and mass (B, V) must agree, got {tuple(feats.shape)}, {tuple(mass.shape)}")
    norm = (mass[..., None] * feats.square()).sum(dim=1, keepdim=True)  # (B, 1, D)
    return feats / (norm + eps).sqrt()

def normalised_evals(evals: Tensor) -> Tensor:
    """Eigenvalues divided by each shape's largest one: (B, K) -> (B, K), ``lambda / lambda_K``."""
    if evals.ndim != 2:
        raise ValueError(f"evals must be (B, K), got {tuple(evals.shape)}")
    return evals / evals[:, -1:].clamp_min(torch.finfo(evals.dtype).tiny)


def coupling_loss(C_12: Tensor, C_21: Tensor, feats_1: Tensor, feats_2: Tensor, evecs_1: Tensor, mass_1: Tensor,
                  evecs_2: Tensor, mass_2: Tensor, tau: float) -> Tensor:
    """Spatial-spectral coupling (as ULRSSM, Cao et al. 2023): the solved maps should agree with
    the ones induced by soft point maps from feature similarity.

    ``Pi_21 = softmax_rows(<f_2, f_1> / tau)`` on per-vertex unit-norm features sends functions on
    shape 1 to shape 2, so it induces ``Phi_2^T M_2 Pi_21 Phi_1``; the loss is
    ``||C_12 - Phi_2^T M_2 Pi_21 Phi_1||^2 + ||C_21 - Phi_1^T M_1 Pi_12 Phi_2||^2``.
    Zero-mass (padding) vertices take no part.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
    C_21 : (B, K1, K2) float
    feats_1, feats_2 : (B, V1, D), (B, V2, D) float
    evecs_1, mass_1, evecs_2, mass_2 : (B, V1, K1), (B, V1), (B, V2, K2), (B, V2) float
    tau : float
        Softmax temperature on cosine similarities.

    Returns
    -------
    coupling : (B,) float
    """
    _check_pair(C_12, C_21)
    _check_spectral(evecs_1, mass_1, feats_1)
    _check_spectral(evecs_2, mass_2, feats_2)
    unit_1 = torch.nn.functional.normalize(feats_1, dim=-1)
    unit_2 = torch.nn.functional.normalize(feats_2, dim=-1)
    similarity = unit_2 @ unit_1.transpose(1, 2) / tau  # (B, V2, V1)
    absent_1 = (mass_1 <= 0)[:, None, :]  # (B, 1, V1)
    absent_2 = (mass_2 <= 0)[:, :, None]  # (B, V2, 1)
    Pi_21 = torch.softmax(similarity.masked_fill(absent_1, float("-inf")), dim=2)  # (B, V2, V1)
    Pi_12 = torch.softmax(similarity.masked_fill(absent_2, float("-inf")), dim=1).transpose(1, 2)  # (B, V1, V2)
    induced_12 = (evecs_2 * mass_2[..., None]).transpose(1, 2) @ (Pi_21 @ evecs_1)  # (B, K2, K1)
    induced_21 = (evecs_1 * mass_1[..., None]).transpose(1, 2) @ (Pi_12 @ evecs_2)  # (B, K1, K2)
    return _sq_frob(C_12 - induced_12) + _sq_frob(C_21 - induced_21)
