"""DiffusionNet (Sharp et al., TOG 2022), written from the paper: per-vertex MLPs, learned
per-channel heat diffusion in the Laplacian eigenbasis, and rotation-invariant spatial-gradient
features in per-vertex tangent frames. Choices and derivations: ``docs/design/diffusionnet.md``.
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn as nn
from torch import Tensor


@contextlib.contextmanager
def _csr_beta_quiet():
    """Silence torch's "Sparse CSR tensor support is in beta" warning while CSR tensors are formed."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        yield


@dataclass
class ShapeOperators:
    """What DiffusionNet needs of one shape, on the training device (float32).

    mass (V,), evals (K,), evecs (V, K) for diffusion; grad_x, grad_y (V, V) sparse CSR, the
    gradient's coordinates in each vertex's tangent frame. Their transposes (CSR, formed once
    here) give the backward pass of :func:`sparse_product`.
    """

    mass: Tensor
    evals: Tensor
    evecs: Tensor
    grad_x: Tensor
    grad_y: Tensor
    grad_x_t: Tensor = field(init=False, repr=False)
    grad_y_t: Tensor = field(init=False, repr=False)

    def __post_init__(self) -> None:
        with _csr_beta_quiet():
            self.grad_x_t = self.grad_x.t().to_sparse_csr()
            self.grad_y_t = self.grad_y.t().to_sparse_csr()

    def to(self, device: torch.device | str) -> ShapeOperators:
        return ShapeOperators(*(t.to(device) for t in (self.mass, self.evals, self.evecs, self.grad_x, self.grad_y)))


class LearnedTimeDiffusion(nn.Module):
    """Heat diffusion of each channel for its own learned time, in the spectral basis.

    ``x_t = Phi diag(exp(-lambda t_c)) Phi^T M x``: (V, C) -> (V, C). Times start at 0 (the
    identity). Each forward first clamps the parameter's data in place to at least
    ``MIN_TIME`` and then diffuses with the parameter itself, so the times get the loss's
    gradient (a clamp inside the graph passes none below its minimum, and times at 0 would
    never move).
    """

    #: floor of the learned times, applied to the parameter's data before each forward
    MIN_TIME = 1e-8

    def __init__(self, width: int) -> None:
        super().__init__()
        self.time = nn.Parameter(torch.zeros(width))

    def forward(self, x: Tensor, ops: ShapeOperators) -> Tensor:
        with torch.no_grad():
            # on .data: no version bump, so calling the module again before backward (both shapes
            # of a pair, every batch item) stays valid; the clamp is a no-op after the first call
            self.time.data.clamp_(min=self.MIN_TIME)
        return heat_diffusion(x, self.time, ops)


class _SparseProduct(torch.autograd.Function):
    """``A @ x`` for a constant sparse ``A`` whose transpose is given: the backward is one
    product with ``A_t``, where ``torch.sparse.mm`` transposes ``A`` into CSR on every call."""

    @staticmethod
    def forward(ctx, A: Tensor, A_t: Tensor, x: Tensor) -> Tensor:  # noqa: D102
        ctx.A_t = A_t
        return torch.sparse.mm(A, x)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[None, None, Tensor]:  # noqa: D102
        return None, None, torch.sparse.mm(ctx.A_t, grad)


def sparse_product(A: Tensor, A_t: Tensor, x: Tensor) -> Tensor:
    """``A @ x`` (V, C) for a constant sparse CSR ``A`` (V, V) and its transpose ``A_t`` (CSR).

    The same values and gradient with respect to ``x`` as ``torch.sparse.mm(A, x)``; no
    gradient reaches ``A``.
    """
    return _SparseProduct.apply(A, A_t, x)


def heat_diffusion(x: Tensor, times: Tensor, ops: ShapeOperators) -> Tensor:
    """Each channel of x (V, C) diffused for its time (C,) in the spectral basis -> (V, C)."""
    coefs = ops.evecs.T @ (ops.mass[:, None] * x)  # (K, C)
    coefs = coefs * torch.exp(-ops.evals[:, None] * times[None, :])  # (K, C)
    return ops.evecs @ coefs  # (V, C)


class SpatialGradientFeatures(nn.Module):
    """Scalar features from the tangent gradients of each channel: ``tanh(Re(conj(g) * (A g)))``.

    ``g = grad_x x + i grad_y x`` is each channel's gradient as a complex number in the vertex
    frame; ``A`` is a learned complex-linear map across channels. Rotating a frame by theta
    multiplies every ``g`` at that vertex by ``exp(i theta)``, and ``conj(g) A g`` is unchanged:
    the features do not depend on the choice of tangent frames (the official form; the variant
    with two real matrices on the real and imaginary parts does).
    """

    def __init__(self, width: int) -> None:
        super().__init__()
        self.A_re = nn.Linear(width, width, bias=False)
        self.A_im = nn.Linear(width, width, bias=False)

    def forward(self, g_re: Tensor, g_im: Tensor) -> Tensor:
        b_re = self.A_re(g_re) - self.A_im(g_im)
        b_im = self.A_re(g_im) + self.A_im(g_re)
        return torch.tanh(g_re * b_re + g_im * b_im)


class DiffusionBlock(nn.Module):
    """x + MLP([x, diffuse(x), gradient features(diffuse(x))]): (V, C) -> (V, C)."""

    def __init__(self, width: int, dropout: float) -> None:
        super().__init__()
        self.diffusion = LearnedTimeDiffusion(width)
        self.gradient_features = SpatialGradientFeatures(width)
        self.mlp = nn.Sequential(
            nn.Linear(3 * width, width), nn.ReLU(), nn.Dropout(dropout), nn.Linear(width, width), nn.ReLU(),
            nn.Dropout(dropout), nn.Linear(width, width),
        )

    def forward(self, x: Tensor, ops: ShapeOperators) -> Tensor:
        # the spectral projection and the sparse gradients stay in the operators' dtype under
        # autocast (a bf16 eigenbasis would blur the diffusion; sparse products take one dtype)
        with torch.autocast(x.device.type, enabled=False):
            x_diffused = self.diffusion(x.to(ops.evecs.dtype), ops)  # (V, C)
            g_re = sparse_product(ops.grad_x, ops.grad_x_t, x_diffused)  # (V, C)
            g_im = sparse_product(ops.grad_y, ops.grad_y_t, x_diffused)  # (V, C)
        features = torch.cat([x, x_diffused, self.gradient_features(g_re, g_im)], dim=-1)  # (V, 3C)
        return x + self.mlp(features)


class DiffusionNet(nn.Module):
    """Linear in -> ``n_blocks`` diffusion blocks of ``width`` -> linear out, on one shape.

    Parameters
    ----------
    in_dim, width, out_dim, n_blocks : int
        Input, hidden and output widths, and the number of blocks (the paper's: width 128, 4 blocks;
        the workflow passes the ``diffusion.model`` section's).
    dropout : float
        Dropout probability after each block's first two linear layers (0: none).
    """

    def __init__(self, in_dim: int, width: int, out_dim: int, n_blocks: int, dropout: float) -> None:
        super().__init__()
        self.first = nn.Linear(in_dim, width)
        self.blocks = nn.ModuleList(DiffusionBlock(width, dropout) for _ in range(n_blocks))
        self.last = nn.Linear(width, out_dim)

    def forward(self, feats: Tensor, ops: ShapeOperators) -> Tensor:
        """feats (V, D) -> (V, out_dim)."""
        x = self.first(feats)
        for block in self.blocks:
            x = block(x, ops)
        return self.last(x)


def sparse_tensor(matrix, device: torch.device | str = "cpu") -> Tensor:
    """A scipy sparse matrix as a float32 torch CSR tensor (its products with a dense matrix, and
    their gradients, run several times faster on a CPU than a COO tensor's)."""
    csr = matrix.tocsr(copy=True)
    csr.sort_indices()
    as_long = lambda a: torch.as_tensor(np.asarray(a, dtype=np.int64))  # noqa: E731
    with _csr_beta_quiet():
        return torch.sparse_csr_tensor(as_long(csr.indptr), as_long(csr.indices),
                                       torch.as_tensor(csr.data, dtype=torch.float32), csr.shape, device=device,
                                       check_invariants=False)
