"""The SURFMNet / FMNet descriptor network: residual fully-connected blocks applied to every
vertex with shared weights (``elu``: the paper's text; ``relu_bn``: the authors' code).
"""

from __future__ import annotations

import torch.nn as nn
from torch import Tensor

#: the block variants: the paper's text (``elu``) and the authors' released code (``relu_bn``)
ACTIVATIONS = ("elu", "relu_bn")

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
    hidden : int, optional
        Width of the branch between ``fc1`` and ``fc2`` (default: ``dim``, the paper's block); a
        smaller one makes the block a bottleneck and its step cheaper.
    activation : str
        ``"elu"`` or ``"relu_bn"``.
    bn_running_stats : bool
        Only for ``"relu_bn"``: True gives standard running statistics; False normalises with the
        current input's statistics in train and eval mode alike (the authors' code in effect).
    zero_init : bool
        Start the residual branch at zero, so that the block is ``act(x)``.
    """

    def __init__(self, dim: int, activation: str, bn_running_stats: bool = False,
                 zero_init: bool = False, hidden: int | None = None) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        hidden = dim if hidden is None else hidden
        if hidden < 1:
            raise ValueError(f"hidden must be positive, got {hidden}")
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)
        if activation == "relu_bn":
            self.norm1: nn.Module = _PointBatchNorm(hidden, bn_running_stats)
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

    Parameters
    ----------
    in_dim : int
        Descriptor width D, kept throughout (the residual stream's width).
    n_blocks : int
        Number of residual blocks (0: the identity).
    activation, bn_running_stats, zero_init, hidden
        Passed to every :class:`ResidualBlock`.
    """

    def __init__(self, in_dim: int, n_blocks: int, activation: str,
                 bn_running_stats: bool = False, zero_init: bool = False, hidden: int | None = None) -> None:
        super().__init__()
        self.in_dim = in_dim
        self.blocks = nn.ModuleList(
            ResidualBlock(in_dim, activation, bn_running_stats, zero_init, hidden) for _ in range(n_blocks)
        )

    def forward(self, feats: Tensor) -> Tensor:
        if feats.ndim != 3 or feats.shape[-1] != self.in_dim:
            raise ValueError(f"feats must be (B, V, {self.in_dim}), got {tuple(feats.shape)}")
        x = feats
        for block in self.blocks:
            x = block(x)  # (B, V, D)
        return x
