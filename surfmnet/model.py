"""SURFMNet: network, differentiable functional-map layer and unsupervised losses.

Everything the training step needs lives in this one file, top to bottom:

1. :class:`SurfmnetConfig` -- hyper-parameters, serialisable into checkpoints.
2. :class:`ResidualBlock` / :class:`DescriptorNet` -- the FMNet descriptor transform ``T``,
   applied to every vertex independently with shared weights.
3. :func:`project` / :func:`solve_fmap` -- the functional-map layer: spectral coefficients
   ``A = Phi^+ F`` and the least-squares map ``C_12 = argmin_C ||C A_1 - A_2||^2``.
4. :func:`bijectivity_loss`, :func:`orthogonality_loss`, :func:`laplacian_commutativity_loss`,
   :func:`descriptor_commutativity_loss` -- the four penalties E1..E4 of the paper, Sec. 4.2.
5. :class:`SurfmnetLoss`, :class:`SURFMNet` -- glue.

Conventions
-----------
* ``C_12`` maps functions on shape 1 to functions on shape 2: a coefficient vector ``a_1`` (K1,)
  on shape 1 goes to ``C_12 @ a_1`` (K2,) on shape 2, so ``C_12`` is (K2, K1).
* Batched tensors carry a leading batch dim B: ``evecs (B, V, K)``, ``mass (B, V)``,
  ``feats (B, V, D)``, ``evals (B, K)``, ``C_12 (B, K2, K1)``.
* ``mass`` is the lumped (diagonal) area of each vertex, such that ``Phi^T diag(mass) Phi = I``
  and hence ``Phi^+ = Phi^T diag(mass)``. During training only ``n_samples`` random vertices of
  each shape are used; the caller then passes ``mass`` restricted to the sampled vertices and
  multiplied by ``V / n_samples`` (see :func:`subsample_vertices`), so that the Monte-Carlo
  estimate ``Phi_s^T diag(mass_s) Phi_s`` stays close to ``I``.
* Losses are the paper's formulas verbatim (squared Frobenius norms, both directions summed,
  E4 summed over the selected channels). The released TensorFlow code reports
  ``sum_i w_i E_i / (4 K)`` instead (``tf.nn.l2_loss`` halves, the two directions are averaged,
  the total is divided by K); that is a global constant, to which Adam is invariant, so the
  relative weights w1..w4 carry over unchanged.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn as nn
from torch import Tensor

logger = logging.getLogger(__name__)

__all__ = [
    "SurfmnetConfig",
    "ResidualBlock",
    "DescriptorNet",
    "subsample_vertices",
    "project",
    "solve_fmap",
    "bijectivity_loss",
    "orthogonality_loss",
    "laplacian_commutativity_loss",
    "multiplication_operators",
    "operator_commutativity_loss",
    "descriptor_commutativity_loss",
    "normalise_channels",
    "normalised_evals",
    "SurfmnetLoss",
    "SURFMNet",
]

_ACTIVATIONS = ("elu", "relu_bn")
_TERMS = ("E1", "E2", "E3", "E4")
#: E4's operators from the sampled vertices: ``full`` rescales the sampled mass by V/n (an
#: estimate of the full operator, this project's first reading); ``authors`` uses the sampled
#: mass as it is, as the released TF code slices ``evecs_trans`` (E4 times (n/V)^2)
_E4_SCALES = ("full", "authors")
#: E3 on the stored eigenvalues (``raw``, the paper) or on lambda / lambda_K per shape
#: (``normalised``: scale-free, the same meaning at every K)
_E3_EVALS = ("raw", "normalised")


# -----------------------------------------------------------------------------
# configuration


@dataclass
class SurfmnetConfig:
    """Hyper-parameters of SURFMNet (defaults: the paper, Sec. 5).

    Attributes
    ----------
    in_dim : int
        Descriptor width D (352 for SHOT). The network keeps this width throughout.
    n_blocks : int
        Number of residual blocks (7, as FMNet), no dimensionality reduction.
    activation : str
        ``"elu"`` -- the paper's text (FMNet: residual FC layers with ELUs), no normalisation;
        ``"relu_bn"`` -- the authors' released code: FC-BN-ReLU-FC-BN, skip, ReLU.
    bn_running_stats : bool
        Only for ``"relu_bn"``. False (default) makes batch norm always normalise with the
        statistics of the current input, in train and eval mode alike. That is what the released
        code effectively does: its test script feeds ``phase=True`` and its training op never runs
        the moving-average updates. True gives standard PyTorch running statistics.
    k_eig : int
        Spectral basis size K. Inputs with more eigenvectors are truncated to the first K.
    n_samples : int
        Random vertices per shape per training step, drawn independently on each shape
        (0: every vertex).
    weights : tuple of 4 float
        w1..w4 for E1..E4.
    enabled : tuple of 4 bool
        Switches for E1..E4 (ablations use every subset). Disabled terms are not computed.
    e4_fraction : float
        Fraction of the learned descriptor channels drawn at random each step for E4.
    e4_scale : str
        ``"full"`` or ``"authors"``, see ``_E4_SCALES``.
    e4_normalise : bool
        E4 on descriptors normalised per channel (unit mass-weighted L2 norm on each shape), so
        that shrinking the descriptors cannot lower E4 (E4 is otherwise homogeneous of degree 2
        in the descriptors' scale while the maps do not change).
    e3_evals : str
        ``"raw"`` or ``"normalised"``, see ``_E3_EVALS``.
    zero_init : bool
        Initialise the last layer of each residual branch to zero, so that the untrained network
        is the identity on non-negative inputs (SHOT, WKS, HKS): training starts from the raw
        descriptors' maps, not from a random transform of them.
    fmap_eps : float
        Relative Tikhonov weight of the functional-map solve, see :func:`solve_fmap`. The
        ridge is ``fmap_eps * ||A_1||_F^2 / K``, i.e. relative to the mean squared singular
        value of ``A_1``; 1e-6 only touches directions whose singular value is below 1e-3 of the
        RMS one, which is where float32 least squares stops being meaningful anyway.
    """

    in_dim: int = 352
    n_blocks: int = 7
    activation: str = "elu"
    bn_running_stats: bool = False
    k_eig: int = 120
    n_samples: int = 1500
    weights: tuple = (1e3, 1e3, 1.0, 1e5)
    enabled: tuple = (True, True, True, True)
    e4_fraction: float = 0.2
    e4_scale: str = "full"
    e4_normalise: bool = False
    e3_evals: str = "raw"
    zero_init: bool = False
    fmap_eps: float = 1e-6

    def __post_init__(self) -> None:
        self.weights = tuple(float(w) for w in self.weights)
        self.enabled = tuple(bool(e) for e in self.enabled)
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {_ACTIVATIONS}, got {self.activation!r}")
        if len(self.weights) != 4 or len(self.enabled) != 4:
            raise ValueError("weights and enabled must both have 4 entries (E1..E4)")
        if not 0.0 < self.e4_fraction <= 1.0:
            raise ValueError(f"e4_fraction must be in (0, 1], got {self.e4_fraction}")
        if self.in_dim < 1 or self.n_blocks < 0 or self.k_eig < 1 or self.n_samples < 0:
            raise ValueError("in_dim, k_eig must be positive, n_samples and n_blocks >= 0")
        if self.fmap_eps < 0:
            raise ValueError("fmap_eps must be >= 0")
        if self.e4_scale not in _E4_SCALES:
            raise ValueError(f"e4_scale must be one of {_E4_SCALES}, got {self.e4_scale!r}")
        if self.e3_evals not in _E3_EVALS:
            raise ValueError(f"e3_evals must be one of {_E3_EVALS}, got {self.e3_evals!r}")
        self.e4_normalise = bool(self.e4_normalise)
        self.zero_init = bool(self.zero_init)

    @property
    def n_e4_channels(self) -> int:
        """Number of descriptor channels used by E4 each step (at least 1)."""
        return max(1, int(self.e4_fraction * self.in_dim))

    def to_dict(self) -> dict[str, Any]:
        """Plain-python (JSON/YAML friendly) dict; tuples become lists."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SurfmnetConfig:
        """Inverse of :meth:`to_dict`. Unknown keys raise, so stale checkpoints fail loudly."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown SurfmnetConfig keys: {sorted(unknown)}")
        return cls(**dict(d))


# -----------------------------------------------------------------------------
# descriptor network


class _PointBatchNorm(nn.Module):
    """BatchNorm over all points of all shapes in the batch: (B, V, D) -> (B, V, D).

    Statistics are sums over points, hence invariant to the vertex order.
    """

    def __init__(self, dim: int, running_stats: bool) -> None:
        super().__init__()
        # eps=1e-3 is the TF-contrib default used by the authors.
        self.bn = nn.BatchNorm1d(dim, eps=1e-3, track_running_stats=running_stats)

    def forward(self, x: Tensor) -> Tensor:
        B, V, D = x.shape
        return self.bn(x.reshape(B * V, D)).reshape(B, V, D)


class ResidualBlock(nn.Module):
    """FMNet residual fully-connected block, applied per point.

    ``elu``:     ``y = elu(x + fc2(elu(fc1(x))))``
    ``relu_bn``: ``y = relu(x + bn2(fc2(relu(bn1(fc1(x))))))`` (authors' ``res_layer``)

    Parameters
    ----------
    dim : int
        Width D (input = output, no dimensionality reduction).
    activation : str
        ``"elu"`` or ``"relu_bn"``.
    bn_running_stats : bool
        See :class:`SurfmnetConfig`.
    zero_init : bool
        See :class:`SurfmnetConfig`.
    """

    def __init__(self, dim: int, activation: str = "elu", bn_running_stats: bool = False,
                 zero_init: bool = False) -> None:
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {_ACTIVATIONS}, got {activation!r}")
        self.fc1 = nn.Linear(dim, dim)
        self.fc2 = nn.Linear(dim, dim)
        if activation == "relu_bn":
            self.norm1: nn.Module = _PointBatchNorm(dim, bn_running_stats)
            self.norm2: nn.Module = _PointBatchNorm(dim, bn_running_stats)
            self.act: nn.Module = nn.ReLU()
        else:
            self.norm1 = nn.Identity()
            self.norm2 = nn.Identity()
            self.act = nn.ELU()
        # Xavier weights and zero bias, as tf.contrib.layers.fully_connected.
        for fc in (self.fc1, self.fc2):
            nn.init.xavier_uniform_(fc.weight)
            nn.init.zeros_(fc.bias)
        if zero_init:
            # the branch starts at zero: y = act(x), the identity for x >= 0 (ELU and ReLU alike).
            # With batch norm the scale of the last norm is zeroed (zeroing fc2 as well would leave
            # both with zero gradient for ever); without it, fc2's weight.
            if activation == "relu_bn":
                nn.init.zeros_(self.norm2.bn.weight)
            else:
                nn.init.zeros_(self.fc2.weight)

    def forward(self, x: Tensor) -> Tensor:
        # x: (B, V, D); nn.Linear acts on the last dim, i.e. on each point separately
        h = self.act(self.norm1(self.fc1(x)))
        h = self.norm2(self.fc2(h))
        return self.act(x + h)


class DescriptorNet(nn.Module):
    """The descriptor transform T: (B, V, D) -> (B, V, D).

    A stack of :class:`ResidualBlock` with shared weights across points, so points only interact
    through the functional-map layer and the output is equivariant to vertex permutations.
    """

    def __init__(self, config: SurfmnetConfig) -> None:
        super().__init__()
        self.in_dim = config.in_dim
        self.blocks = nn.ModuleList(
            ResidualBlock(config.in_dim, config.activation, config.bn_running_stats, config.zero_init)
            for _ in range(config.n_blocks)
        )

    def forward(self, feats: Tensor) -> Tensor:
        if feats.ndim != 3 or feats.shape[-1] != self.in_dim:
            raise ValueError(f"feats must be (B, V, {self.in_dim}), got {tuple(feats.shape)}")
        x = feats
        for block in self.blocks:
            x = block(x)  # (B, V, D)
        return x


# -----------------------------------------------------------------------------
# functional-map layer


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


def solve_fmap(A_1: Tensor, A_2: Tensor, eps: float = 1e-6) -> Tensor:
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


# -----------------------------------------------------------------------------
# penalties (paper Sec. 4.2); each returns one value per batch item, shape (B,)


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
    _check_spectral(feats, mass)
    norm = (mass[..., None] * feats.square()).sum(dim=1, keepdim=True)  # (B, 1, D)
    return feats / (norm + eps).sqrt()


def normalised_evals(evals: Tensor) -> Tensor:
    """Eigenvalues divided by each shape's largest one: (B, K) -> (B, K), ``lambda / lambda_K``."""
    if evals.ndim != 2:
        raise ValueError(f"evals must be (B, K), got {tuple(evals.shape)}")
    return evals / evals[:, -1:].clamp_min(torch.finfo(evals.dtype).tiny)


# -----------------------------------------------------------------------------
# loss module and model


class SurfmnetLoss(nn.Module):
    """Weighted sum of the enabled penalties, eq. (5) of the paper.

    Returns a dict with, for each enabled term ``Ei``: ``"Ei"`` the raw penalty (mean over the
    batch) and ``"Ei_weighted"`` = w_i * Ei; and ``"total"`` = sum of the weighted enabled terms.
    Disabled terms are absent from the dict and never computed.
    """

    def __init__(self, config: SurfmnetConfig) -> None:
        super().__init__()
        self.weights = config.weights
        self.enabled = config.enabled
        if not any(self.enabled):
            raise ValueError("at least one of E1..E4 must be enabled")

    def forward(
        self,
        C_12: Tensor,
        C_21: Tensor,
        evals_1: Tensor | None = None,
        evals_2: Tensor | None = None,
        evecs_1: Tensor | None = None,
        mass_1: Tensor | None = None,
        feats_1: Tensor | None = None,
        evecs_2: Tensor | None = None,
        mass_2: Tensor | None = None,
        feats_2: Tensor | None = None,
        channels: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Evaluate the penalties.

        Parameters
        ----------
        C_12 : (B, K2, K1) float
        C_21 : (B, K1, K2) float
        evals_1, evals_2 : (B, K1), (B, K2) float
            Needed for E3.
        evecs_1, mass_1, feats_1, evecs_2, mass_2, feats_2, channels
            Needed for E4, see :func:`descriptor_commutativity_loss`.

        Returns
        -------
        dict of str to 0-dim Tensor
        """
        out: dict[str, Tensor] = {}
        if self.enabled[0]:
            out["E1"] = bijectivity_loss(C_12, C_21).mean()
        if self.enabled[1]:
            out["E2"] = orthogonality_loss(C_12, C_21).mean()
        if self.enabled[2]:
            if evals_1 is None or evals_2 is None:
                raise ValueError("E3 needs evals_1 and evals_2")
            out["E3"] = laplacian_commutativity_loss(C_12, C_21, evals_1, evals_2).mean()
        if self.enabled[3]:
            needed = (evecs_1, mass_1, feats_1, evecs_2, mass_2, feats_2)
            if any(t is None for t in needed):
                raise ValueError("E4 needs evecs, mass and feats of both shapes")
            out["E4"] = descriptor_commutativity_loss(
                C_12, C_21, evecs_1, mass_1, feats_1, evecs_2, mass_2, feats_2, channels
            ).mean()
        total = C_12.new_zeros(())
        for name, w in zip(_TERMS, self.weights):
            if name in out:
                out[f"{name}_weighted"] = w * out[name]
                total = total + out[f"{name}_weighted"]
        out["total"] = total
        return out


class SURFMNet(nn.Module):
    """Descriptor network + functional-map layer + unsupervised loss.

    Parameters
    ----------
    config : SurfmnetConfig
    """

    def __init__(self, config: SurfmnetConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else SurfmnetConfig()
        self.net = DescriptorNet(self.config)
        self.criterion = SurfmnetLoss(self.config)
        #: dtype of the descriptor network's matrix products under autocast (e.g. torch.bfloat16
        #: for training on a CPU with BF16 units); None: full precision. The map layer and the
        #: losses always run in the input dtype.
        self.autocast_dtype: torch.dtype | None = None
        logger.debug("SURFMNet with %d parameters", sum(p.numel() for p in self.parameters()))

    def _basis(self, evecs: Tensor) -> Tensor:
        K = self.config.k_eig
        if evecs.ndim != 3 or evecs.shape[-1] < K:
            raise ValueError(f"evecs must be (B, V, >={K}), got {tuple(evecs.shape)}")
        return evecs[..., :K]

    def forward(
        self, feats_1: Tensor, evecs_1: Tensor, mass_1: Tensor, feats_2: Tensor, evecs_2: Tensor, mass_2: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Compute both functional maps from transformed descriptors.

        Parameters
        ----------
        feats_1 : (B, V1, D) float
            Input descriptors (e.g. SHOT) on shape 1.
        evecs_1 : (B, V1, K') float
            Laplacian eigenvectors, K' >= config.k_eig; the first k_eig are used.
        mass_1 : (B, V1) float
            Vertex areas (on sampled vertices: restricted and rescaled by V/n, see module doc).
        feats_2, evecs_2, mass_2
            Same for shape 2.

        Returns
        -------
        C_12 : (B, K, K) float
        C_21 : (B, K, K) float
        T_feats_1 : (B, V1, D) float
        T_feats_2 : (B, V2, D) float
        """
        evecs_1, evecs_2 = self._basis(evecs_1), self._basis(evecs_2)
        _check_spectral(evecs_1, mass_1, feats_1)
        _check_spectral(evecs_2, mass_2, feats_2)
        # Two separate calls, as the authors' code: with relu_bn each shape set gets its own
        # batch statistics (and V1 may differ from V2 at test time).
        T_1 = self.descriptors(feats_1)  # (B, V1, D)
        T_2 = self.descriptors(feats_2)  # (B, V2, D)
        A_1 = project(evecs_1, mass_1, T_1)  # (B, K, D)
        A_2 = project(evecs_2, mass_2, T_2)  # (B, K, D)
        C_12 = solve_fmap(A_1, A_2, self.config.fmap_eps)  # (B, K, K)
        C_21 = solve_fmap(A_2, A_1, self.config.fmap_eps)  # (B, K, K)
        return C_12, C_21, T_1, T_2

    def descriptors(self, feats: Tensor) -> Tensor:
        """The network on (B, V, D) descriptors, under autocast when ``autocast_dtype`` is set."""
        if self.autocast_dtype is None:
            return self.net(feats)
        with torch.autocast(feats.device.type, dtype=self.autocast_dtype):
            out = self.net(feats)
        return out.to(feats.dtype)

    def sample_channels(
        self, batch_size: int, generator: torch.Generator | None = None, device: torch.device | str | None = None
    ) -> Tensor:
        """Random E4 channels, without replacement, independently per batch item: (B, C) int64."""
        D, C = self.config.in_dim, self.config.n_e4_channels
        rand_device = generator.device if generator is not None else device
        return torch.rand(batch_size, D, generator=generator, device=rand_device).argsort(dim=1)[:, :C].to(device)

    def loss(self, batch: Mapping[str, Tensor], generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """Forward pass and all enabled penalties for one batch.

        Parameters
        ----------
        batch : mapping
            ``feats_1 (B, V1, D)``, ``evecs_1 (B, V1, K')``, ``mass_1 (B, V1)``, ``evals_1 (B, K')``
            and the same with suffix ``_2``. Vertices already sub-sampled by the caller
            (:func:`subsample_vertices`), mass rescaled accordingly; optional
            ``sample_fraction_1``, ``sample_fraction_2`` (B,) = n / V of each shape, which the
            ``authors`` E4 scale undoes (absent: 1, whole shapes).
        generator : torch.Generator, optional
            Source of the random E4 channel choice (CPU generator).

        Returns
        -------
        dict of str to 0-dim Tensor
            See :class:`SurfmnetLoss`.
        """
        K = self.config.k_eig
        C_12, C_21, T_1, T_2 = self(
            batch["feats_1"], batch["evecs_1"], batch["mass_1"], batch["feats_2"], batch["evecs_2"], batch["mass_2"]
        )
        kw: dict[str, Any] = {}
        if self.config.enabled[2]:
            evals_1, evals_2 = batch["evals_1"][:, :K], batch["evals_2"][:, :K]
            if self.config.e3_evals == "normalised":
                evals_1, evals_2 = normalised_evals(evals_1), normalised_evals(evals_2)
            kw.update(evals_1=evals_1, evals_2=evals_2)
        if self.config.enabled[3]:
            channels = self.sample_channels(C_12.shape[0], generator, device=C_12.device)
            mass_1, mass_2 = batch["mass_1"], batch["mass_2"]
            if self.config.e4_scale == "authors":
                mass_1 = mass_1 * batch.get("sample_fraction_1", mass_1.new_ones(mass_1.shape[0]))[:, None]
                mass_2 = mass_2 * batch.get("sample_fraction_2", mass_2.new_ones(mass_2.shape[0]))[:, None]
            if self.config.e4_normalise:
                T_1, T_2 = normalise_channels(T_1, mass_1), normalise_channels(T_2, mass_2)
            kw.update(
                evecs_1=self._basis(batch["evecs_1"]),
                mass_1=mass_1,
                feats_1=T_1,
                evecs_2=self._basis(batch["evecs_2"]),
                mass_2=mass_2,
                feats_2=T_2,
                channels=channels,
            )
        return self.criterion(C_12, C_21, **kw)
