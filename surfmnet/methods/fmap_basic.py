""""Fmap Basic" of the paper: C_12 and C_21 optimised directly (L-BFGS) on given descriptors
with the descriptor term and E1..E4; no learning.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.sparse
import torch

from surfmnet.fmap.layer import FMAP_EPS, solve_fmap
from surfmnet.fmap.penalties import (
    bijectivity_loss,
    laplacian_commutativity_loss,
    multiplication_operators,
    operator_commutativity_loss,
    orthogonality_loss,
)
from surfmnet.methods.surfmnet import SurfmnetConfig
from surfmnet.specs import EvaluationSpec

logger = logging.getLogger(__name__)


def fmap_basic(
    descr_1: np.ndarray,
    descr_2: np.ndarray,
    evecs_1: np.ndarray,
    mass_1: np.ndarray,
    evals_1: np.ndarray,
    evecs_2: np.ndarray,
    mass_2: np.ndarray,
    evals_2: np.ndarray,
    weights: Sequence[float] = (1.0, *SurfmnetConfig.weights),
    n_iters: int = EvaluationSpec.fmap_basic_iters,
    e4_channels: np.ndarray | None = None,
    eps: float = FMAP_EPS,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's "Fmap Basic" baseline: optimise C_12 and C_21 directly, no network.

    Minimises, in float64 with L-BFGS (strong Wolfe line search) started from the least-squares
    maps of :func:`surfmnet.fmap.layer.solve_fmap`::

        w_d (||C_12 A_1 - A_2||^2 + ||C_21 A_2 - A_1||^2) + w1 E1 + w2 E2 + w3 E3 + w4 E4

    with E1..E4 the functions of :mod:`surfmnet.fmap.penalties` and E4 on the fixed input descriptors.
    The multiplicative operators of E4 are built once, so each L-BFGS evaluation costs
    O(D K^3), independent of V. The descriptor term is not normalised: its balance against the
    structural terms depends on the descriptor scale.

    Parameters
    ----------
    descr_1 : (V1, D) float
        Descriptors on shape 1.
    descr_2 : (V2, D) float
        Corresponding descriptors on shape 2.
    evecs_1 : (V1, K1) float
    mass_1 : (V1,) float
        Vertex areas (a sparse diagonal matrix is accepted).
    evals_1 : (K1,) float
    evecs_2 : (V2, K2) float
    mass_2 : (V2,) float
    evals_2 : (K2,) float
    weights : 5 floats
        (w_desc, w1, w2, w3, w4); a zero weight skips the term. Default: 1 for the descriptor term and
        SURFMNet's own E1..E4 weights (:class:`~surfmnet.methods.surfmnet.SurfmnetConfig`).
    n_iters : int
        Maximum L-BFGS iterations (default: the workflow's ``evaluate.fmap_basic_iters``).
    e4_channels : (C,) int, optional
        Descriptor channels used in E4 (default all).
    eps : float
        Relative ridge of the initial least-squares solve.

    Returns
    -------
    C_12 : (K2, K1) float64
    C_21 : (K1, K2) float64
    """
    if len(weights) != 5:
        raise ValueError(f"weights must be (w_desc, w1, w2, w3, w4), got {weights}")
    w_d, w1, w2, w3, w4 = (float(w) for w in weights)

    def t(x: np.ndarray) -> torch.Tensor:
        if scipy.sparse.issparse(x):
            x = x.diagonal()
        return torch.as_tensor(np.asarray(x, dtype=np.float64))[None]  # add batch dim

    F1, F2, P1, P2, m1, m2, l1, l2 = map(t, (descr_1, descr_2, evecs_1, evecs_2, mass_1, mass_2, evals_1, evals_2))
    if F1.shape[-1] != F2.shape[-1]:
        raise ValueError(f"descr_1 {tuple(F1.shape[1:])} and descr_2 {tuple(F2.shape[1:])} need the same D")
    if l1.shape != (1, P1.shape[-1]) or l2.shape != (1, P2.shape[-1]):
        raise ValueError("evals_1, evals_2 must have one entry per eigenvector")
    with torch.no_grad():
        A_1 = (P1 * m1[..., None]).transpose(1, 2) @ F1  # (1, K1, D)
        A_2 = (P2 * m2[..., None]).transpose(1, 2) @ F2  # (1, K2, D)
        if w4 > 0:
            ch = None if e4_channels is None else torch.as_tensor(np.asarray(e4_channels), dtype=torch.int64)
            f1 = F1 if ch is None else F1[..., ch]
            f2 = F2 if ch is None else F2[..., ch]
            # chunks of 16 channels bound the (V, 16, K) contraction intermediate
            M_1 = torch.cat([multiplication_operators(P1, m1, f1[..., s : s + 16]) for s in range(0, f1.shape[-1], 16)], 1)
            M_2 = torch.cat([multiplication_operators(P2, m2, f2[..., s : s + 16]) for s in range(0, f2.shape[-1], 16)], 1)
        C_12 = solve_fmap(A_1, A_2, eps).clone().requires_grad_(True)  # (1, K2, K1)
        C_21 = solve_fmap(A_2, A_1, eps).clone().requires_grad_(True)  # (1, K1, K2)

    def energy() -> torch.Tensor:
        e = C_12.new_zeros(())
        if w_d:
            e = e + w_d * ((C_12 @ A_1 - A_2).square().sum() + (C_21 @ A_2 - A_1).square().sum())
        if w1:
            e = e + w1 * bijectivity_loss(C_12, C_21).sum()
        if w2:
            e = e + w2 * orthogonality_loss(C_12, C_21).sum()
        if w3:
            e = e + w3 * laplacian_commutativity_loss(C_12, C_21, l1, l2).sum()
        if w4:
            e = e + w4 * operator_commutativity_loss(C_12, C_21, M_1, M_2).sum()
        return e

    opt = torch.optim.LBFGS(
        [C_12, C_21],
        lr=1.0,
        max_iter=n_iters,
        max_eval=int(1.25 * n_iters) + 1,
        tolerance_grad=1e-12,
        tolerance_change=1e-15,
        history_size=20,
        line_search_fn="strong_wolfe",
    )

    def closure() -> torch.Tensor:
        opt.zero_grad()
        e = energy()
        e.backward()
        return e

    with torch.no_grad():
        e0 = float(energy())
    opt.step(closure)
    with torch.no_grad():
        logger.debug("fmap_basic: energy %.4e -> %.4e", e0, float(energy()))
    return C_12.detach()[0].numpy(), C_21.detach()[0].numpy()
