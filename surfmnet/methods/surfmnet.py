"""SURFMNet (Roufosse et al. 2019) in one place: its config dataclass (carried by checkpoints),
the weighted loss, and the model (feature network -> functional-map layer -> penalties). The
feature network is the paper's residual MLP or DiffusionNet. Loss conventions and their sources:
``docs/design/losses.md``; the DiffusionNet backbone: ``docs/design/diffusionnet.md``.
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

from surfmnet.fmap.layer import (
    FMAP_EPS,
    FMAP_MASKS,
    _check_spectral,
    fmap_mask,
    project,
    solve_fmap,
    solve_fmap_masked,
    subsample_vertices,
)
from surfmnet.fmap.penalties import (
    bijectivity_loss,
    coupling_loss,
    descriptor_commutativity_loss,
    laplacian_commutativity_loss,
    normalise_channels,
    normalised_evals,
    orthogonality_loss,
)
from surfmnet.networks.diffusionnet import DiffusionNet, ShapeOperators
from surfmnet.networks.resmlp import ACTIVATIONS, DescriptorNet

logger = logging.getLogger(__name__)

_TERMS = ("E1", "E2", "E3", "E4")

#: E4's operators from the sampled vertices: ``full`` rescales the sampled mass by V/n (an
#: estimate of the full operator, this project's first reading); ``authors`` uses the sampled
#: mass as it is, as the released TF code slices ``evecs_trans`` (E4 times (n/V)^2)
_E4_SCALES = ("full", "authors")

#: E3 on the stored eigenvalues (``raw``, the paper) or on lambda / lambda_K per shape
#: (``normalised``: scale-free, the same meaning at every K)
_E3_EVALS = ("raw", "normalised")

#: the feature network: the paper's per-vertex residual MLP, or DiffusionNet (Sharp et al. 2022)
BACKBONES = ("resmlp", "diffusion")

@dataclass
class SurfmnetConfig:
    """Hyper-parameters of SURFMNet (defaults: the paper, Sec. 5).

    Attributes
    ----------
    backbone : str
        ``"resmlp"`` (the paper's network) or ``"diffusion"`` (DiffusionNet), see ``BACKBONES``.
    in_dim : int
        Input descriptor width D (352 for SHOT). The residual MLP's stream keeps this width throughout.
    n_blocks : int
        Number of residual blocks (7, as FMNet; DiffusionNet's paper uses 4).
    branch_width : int
        Residual MLP only: width inside each block's branch, between its two linear layers
        (0: ``in_dim``, the paper's block); smaller makes each block a bottleneck.
    width, out_dim : int
        DiffusionNet only: width of its blocks and of its output features (paper: 128).
    diffusion_k : int
        DiffusionNet only: eigenpairs of its learned diffusion (paper: 128), independent of the
        functional maps' ``k_eig``.
    dropout : float
        DiffusionNet only: dropout probability before each linear layer of a block's MLP but the
        first (as the reference MiniMLP); 0: none.
    fmap_lambda : float
        Relative weight of the mask regulariser inside the map solve (0: the paper's plain least
        squares), see :func:`surfmnet.fmap.layer.solve_fmap_masked`.
    fmap_mask : str
        The solve's mask when ``fmap_lambda > 0``, see ``FMAP_MASKS``: ``"laplacian"``
        (GeomFmaps, :func:`~surfmnet.fmap.layer.laplacian_mask`) or ``"resolvent"`` (ULRSSM,
        :func:`~surfmnet.fmap.layer.resolvent_mask`).
    coupling_weight, coupling_tau : float
        Weight (0: off, as SURFMNet) and softmax temperature of the spatial-spectral coupling
        term, see :func:`surfmnet.fmap.penalties.coupling_loss`.
    coupling_samples : int
        Vertices per shape the coupling term's soft map is computed on, drawn at random each step
        (0: every vertex). Its cost is quadratic in this number; the sampled mass is rescaled by
        V/n, as :func:`surfmnet.fmap.layer.subsample_vertices` does.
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
        (0: every vertex). A record: training sets it from its schedule's
        :attr:`~surfmnet.methods.train_config.TrainConfig.n_samples`.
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

    backbone: str = "resmlp"
    in_dim: int = 352
    n_blocks: int = 7
    branch_width: int = 0
    width: int = 128
    out_dim: int = 128
    diffusion_k: int = 128
    dropout: float = 0.0
    fmap_lambda: float = 0.0
    fmap_mask: str = "laplacian"
    coupling_weight: float = 0.0
    coupling_tau: float = 0.07
    coupling_samples: int = 0
    activation: str = "elu"
    bn_running_stats: bool = False
    k_eig: int = 120
    n_samples: int = 0
    weights: tuple = (1e3, 1e3, 1.0, 1e5)
    enabled: tuple = (True, True, True, True)
    e4_fraction: float = 0.2
    e4_scale: str = "full"
    e4_normalise: bool = False
    e3_evals: str = "raw"
    zero_init: bool = False
    fmap_eps: float = FMAP_EPS

    def __post_init__(self) -> None:
        self.weights = tuple(float(w) for w in self.weights)
        self.enabled = tuple(bool(e) for e in self.enabled)
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        if len(self.weights) != 4 or len(self.enabled) != 4:
            raise ValueError("weights and enabled must both have 4 entries (E1..E4)")
        if not 0.0 < self.e4_fraction <= 1.0:
            raise ValueError(f"e4_fraction must be in (0, 1], got {self.e4_fraction}")
        if self.in_dim < 1 or self.n_blocks < 0 or self.k_eig < 1 or self.n_samples < 0:
            raise ValueError("in_dim, k_eig must be positive, n_samples and n_blocks >= 0")
        if self.fmap_eps < 0:
            raise ValueError("fmap_eps must be >= 0")
        if self.branch_width < 0:
            raise ValueError(f"branch_width must be >= 0 (0: in_dim), got {self.branch_width}")
        if self.e4_scale not in _E4_SCALES:
            raise ValueError(f"e4_scale must be one of {_E4_SCALES}, got {self.e4_scale!r}")
        if self.e3_evals not in _E3_EVALS:
            raise ValueError(f"e3_evals must be one of {_E3_EVALS}, got {self.e3_evals!r}")
        self.e4_normalise = bool(self.e4_normalise)
        self.zero_init = bool(self.zero_init)
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {BACKBONES}, got {self.backbone!r}")
        if min(self.width, self.out_dim, self.diffusion_k) < 1:
            raise ValueError("width, out_dim and diffusion_k must be positive")
        if self.fmap_lambda < 0:
            raise ValueError(f"fmap_lambda must be >= 0, got {self.fmap_lambda}")
        if self.fmap_mask not in FMAP_MASKS:
            raise ValueError(f"fmap_mask must be one of {FMAP_MASKS}, got {self.fmap_mask!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.coupling_samples < 0:
            raise ValueError(f"coupling_samples must be >= 0, got {self.coupling_samples}")
        if self.coupling_weight < 0 or self.coupling_tau <= 0:
            raise ValueError("coupling_weight must be >= 0 and coupling_tau > 0")
        if self.backbone == "diffusion" and self.n_samples:
            raise ValueError("the diffusion backbone trains on whole shapes: set n_samples to 0")

    @property
    def feature_dim(self) -> int:
        """Width of the learned features the maps are solved from."""
        return self.in_dim if self.backbone == "resmlp" else self.out_dim

    @property
    def n_e4_channels(self) -> int:
        """Number of descriptor channels used by E4 each step (at least 1)."""
        return max(1, int(self.e4_fraction * self.feature_dim))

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
        self.coupling_weight = config.coupling_weight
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
        coupling: Tensor | None = None,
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
        coupling : (B,) float, optional
            The coupling term (its weight is applied here), see :func:`coupling_loss`.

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
        if coupling is not None:
            out["coupling"] = coupling.mean()
        for name, w in zip((*_TERMS, "coupling"), (*self.weights, self.coupling_weight)):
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
        c = self.config
        if c.backbone == "diffusion":
            self.net: nn.Module = DiffusionNet(c.in_dim, c.width, c.out_dim, c.n_blocks, c.dropout)
        else:
            self.net = DescriptorNet(c.in_dim, c.n_blocks, c.activation, c.bn_running_stats, c.zero_init,
                                     c.branch_width or c.in_dim)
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
        self, feats_1: Tensor, evecs_1: Tensor, mass_1: Tensor, feats_2: Tensor, evecs_2: Tensor, mass_2: Tensor,
        ops_1: list[ShapeOperators] | None = None, ops_2: list[ShapeOperators] | None = None,
        evals_1: Tensor | None = None, evals_2: Tensor | None = None,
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
        ops_1, ops_2 : list of B ShapeOperators
            The diffusion backbone's operators of each shape (its first ``len(mass)`` vertices
            are the shape, the rest of V is padding).
        evals_1, evals_2 : (B, K') float
            Eigenvalues, needed when ``config.fmap_lambda > 0``.

        Returns
        -------
        C_12 : (B, K, K) float
        C_21 : (B, K, K) float
        T_feats_1 : (B, V1, F) float, F = ``config.feature_dim``
        T_feats_2 : (B, V2, F) float
        """
        evecs_1, evecs_2 = self._basis(evecs_1), self._basis(evecs_2)
        _check_spectral(evecs_1, mass_1, feats_1)
        _check_spectral(evecs_2, mass_2, feats_2)
        # Two separate calls, as the authors' code: with relu_bn each shape set gets its own
        # batch statistics (and V1 may differ from V2 at test time).
        T_1 = self.descriptors(feats_1, ops_1)  # (B, V1, F)
        T_2 = self.descriptors(feats_2, ops_2)  # (B, V2, F)
        A_1 = project(evecs_1, mass_1, T_1)  # (B, K, F)
        A_2 = project(evecs_2, mass_2, T_2)  # (B, K, F)
        C_12, C_21 = self.solve_maps(A_1, A_2, evals_1, evals_2)
        return C_12, C_21, T_1, T_2

    def solve_maps(self, A_1: Tensor, A_2: Tensor, evals_1: Tensor | None = None,
                   evals_2: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """C_12 (B, K, K) and C_21 from spectral coefficients A_i (B, K, F), with the configured solver
        (plain least squares, or regularised by ``fmap_mask`` when ``fmap_lambda > 0``)."""
        lam = self.config.fmap_lambda
        if lam == 0:
            return solve_fmap(A_1, A_2, self.config.fmap_eps), solve_fmap(A_2, A_1, self.config.fmap_eps)
        if evals_1 is None or evals_2 is None:
            raise ValueError("fmap_lambda > 0 needs the eigenvalues of both shapes")
        K = self.config.k_eig
        e_1, e_2 = evals_1[:, :K], evals_2[:, :K]
        mask = self.config.fmap_mask
        return (solve_fmap_masked(A_1, A_2, fmap_mask(mask, e_1, e_2), lam),
                solve_fmap_masked(A_2, A_1, fmap_mask(mask, e_2, e_1), lam))

    def descriptors(self, feats: Tensor, ops: list[ShapeOperators] | None = None) -> Tensor:
        """The network on (B, V, D) descriptors -> (B, V, F), under autocast when
        ``autocast_dtype`` is set. The diffusion backbone needs each shape's ``ops``."""
        if self.autocast_dtype is None:
            return self._features(feats, ops)
        with torch.autocast(feats.device.type, dtype=self.autocast_dtype):
            out = self._features(feats, ops)
        return out.to(feats.dtype)

    def _features(self, feats: Tensor, ops: list[ShapeOperators] | None) -> Tensor:
        if self.config.backbone == "resmlp":
            return self.net(feats)
        if ops is None or len(ops) != feats.shape[0]:
            raise ValueError("the diffusion backbone needs one ShapeOperators per batch item")
        if feats.ndim != 3 or feats.shape[-1] != self.config.in_dim:
            raise ValueError(f"feats must be (B, V, {self.config.in_dim}), got {tuple(feats.shape)}")
        V = feats.shape[1]
        out = []
        for b, shape_ops in enumerate(ops):
            n = shape_ops.mass.shape[0]
            T = self.net(feats[b, :n], shape_ops)  # (n, F)
            out.append(nn.functional.pad(T, (0, 0, 0, V - n)))  # padding rows stay zero
        return torch.stack(out)

    def sample_channels(
        self, batch_size: int, generator: torch.Generator | None = None, device: torch.device | str | None = None
    ) -> Tensor:
        """Random E4 channels, without replacement, independently per batch item: (B, C) int64."""
        D, C = self.config.feature_dim, self.config.n_e4_channels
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
            batch["feats_1"], batch["evecs_1"], batch["mass_1"], batch["feats_2"], batch["evecs_2"], batch["mass_2"],
            batch.get("ops_1"), batch.get("ops_2"), batch["evals_1"], batch["evals_2"],
        )
        kw: dict[str, Any] = {}
        if self.config.coupling_weight > 0:
            sides = [(T_1, self._basis(batch["evecs_1"]), batch["mass_1"]),
                     (T_2, self._basis(batch["evecs_2"]), batch["mass_2"])]
            n = self.config.coupling_samples
            if n and min(side[2].shape[1] for side in sides) > n:
                sides = [subsample_vertices(n, evecs, mass, feats, generator) for feats, evecs, mass in sides]
                sides = [(feats, evecs, mass) for evecs, mass, feats in sides]
            (F_1, P_1, m_1), (F_2, P_2, m_2) = sides
            kw["coupling"] = coupling_loss(C_12, C_21, F_1, F_2, P_1, m_1, P_2, m_2, self.config.coupling_tau)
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
