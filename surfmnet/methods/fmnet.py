"""Supervised FMNet baseline (Litany et al., ICCV 2017, "Deep Functional Maps").

Details: ``docs/design/methods_fmnet.md``.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from torch import Tensor

from surfmnet.cache import FORMAT_VERSION, read_h5
from surfmnet.errors import InputError
from surfmnet.fmap.layer import project, solve_fmap
from surfmnet.methods.checkpoint import save_checkpoint
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.methods.train_config import TrainConfig
from surfmnet.methods.train_data import ShapeTensors
from surfmnet.methods.training import run_steps, setup_training

logger = logging.getLogger(__name__)

__all__ = [
    "SOFT_ERROR_MODES",
    "soft_correspondence",
    "soft_error_loss",
    "hard_error",
    "GeodesicStore",
    "load_corres",
    "sample_supervised_batch",
    "fmnet_loss",
    "train_fmnet",
]

METHOD = "fmnet"
SOFT_ERROR_MODES = ("fmnet", "l1")


# -----------------------------------------------------------------------------
# soft error


def _check_mode(mode: str) -> None:
    if mode not in SOFT_ERROR_MODES:
        raise ValueError(f"mode must be one of {SOFT_ERROR_MODES}, got {mode!r}")


def soft_correspondence(C_12: Tensor, evecs_1: Tensor, evecs_2: Tensor, mode: str = "fmnet") -> Tensor:
    """Row-stochastic soft map induced by a functional map.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
        Functional map from shape 1 to shape 2.
    evecs_1 : (B, n1, K1) float
        Source eigenvectors at the source samples.
    evecs_2 : (B, n2, K2) float
        Target eigenvectors at the target samples.
    mode : str
        ``"fmnet"``: weights ``P^2`` (authors' code, L2-normalised rows squared);
        ``"l1"``: weights ``|P|``. See the module docstring.

    Returns
    -------
    Q : (B, n1, n2) float
        Non-negative, each row sums to 1 (an all-zero row stays zero).
    """
    _check_mode(mode)
    if C_12.ndim != 3 or evecs_1.ndim != 3 or evecs_2.ndim != 3:
        raise ValueError(f"C_12, evecs_1, evecs_2 must be 3-d, got {tuple(C_12.shape)}, {tuple(evecs_1.shape)}, "
                         f"{tuple(evecs_2.shape)}")
    B, K2, K1 = C_12.shape
    if evecs_1.shape[0] != B or evecs_1.shape[2] != K1 or evecs_2.shape[0] != B or evecs_2.shape[2] != K2:
        raise ValueError(f"evecs_1 {tuple(evecs_1.shape)} and evecs_2 {tuple(evecs_2.shape)} must be (B, n1, K1) "
                         f"and (B, n2, K2) for C_12 (B, K2, K1) = {tuple(C_12.shape)}")
    P = (evecs_1 @ C_12.transpose(1, 2)) @ evecs_2.transpose(1, 2)  # (B, n1, K2) @ (B, K2, n2)
    W = P.square() if mode == "fmnet" else P.abs()
    # the floor only guards an exactly-zero row (0 / tiny = 0)
    return W / W.sum(dim=-1, keepdim=True).clamp_min(torch.finfo(W.dtype).tiny)


def _true_rows(dist_2: Tensor, gt_2: Tensor | None, n1: int, n2: int) -> Tensor:
    """(B, n1, n2): distances from the true match of each source sample to every target sample."""
    if dist_2.ndim != 3 or dist_2.shape[2] != n2:
        raise ValueError(f"dist_2 must be (B, R, n2={n2}), got {tuple(dist_2.shape)}")
    if gt_2 is None:
        if dist_2.shape[1] != n1:
            raise ValueError(f"without gt_2, dist_2 must be (B, n1={n1}, n2={n2}), got {tuple(dist_2.shape)}")
        return dist_2
    B = dist_2.shape[0]
    if gt_2.shape != (B, n1):
        raise ValueError(f"gt_2 must be (B, n1) = {(B, n1)}, got {tuple(gt_2.shape)}")
    gt_2 = gt_2.to(device=dist_2.device, dtype=torch.long)
    if gt_2.numel() and (int(gt_2.min()) < 0 or int(gt_2.max()) >= dist_2.shape[1]):
        raise ValueError(f"gt_2 must index the {dist_2.shape[1]} rows of dist_2")
    return torch.gather(dist_2, 1, gt_2[..., None].expand(-1, -1, n2))


def _soft_error_from_map(Q: Tensor, D: Tensor, mode: str) -> Tensor:
    """(B,) mean over source samples of the expected (squared, for ``fmnet``) geodesic error."""
    D = D.to(Q.dtype)
    return (Q * (D.square() if mode == "fmnet" else D)).sum(dim=-1).mean(dim=-1)


def soft_error_loss(C_12: Tensor, evecs_1: Tensor, evecs_2: Tensor, dist_2: Tensor, gt_2: Tensor | None = None,
                    mode: str = "fmnet") -> Tensor:
    """FMNet's soft error of the pointwise map induced by ``C_12``, per batch item.

    Parameters
    ----------
    C_12 : (B, K2, K1) float
        Functional map from shape 1 to shape 2.
    evecs_1 : (B, n1, K1) float
        Source eigenvectors at the n1 source samples.
    evecs_2 : (B, n2, K2) float
        Target eigenvectors at the n2 target samples.
    dist_2 : (B, R, n2) float
        Geodesic distances on the target from R target vertices (rows) to the target samples
        (columns). With ``gt_2=None``, R = n1 and row i is the true match of source sample i.
    gt_2 : (B, n1) int64, optional
        Row of ``dist_2`` holding the true match of each source sample. For samples drawn in
        correspondence (:func:`sample_supervised_batch`) with ``dist_2`` among the target
        samples, ``gt_2 = arange(n)``.
    mode : str
        ``"fmnet"`` (default): ``mean_i sum_j Q_ij d_ij^2`` with ``Q ~ P^2`` as the authors'
        code; ``"l1"``: ``mean_i sum_j Q_ij d_ij`` with ``Q ~ |P|``. See the module docstring.

    Returns
    -------
    loss : (B,) float
        Differentiable in ``C_12``, ``evecs_1`` and ``evecs_2``.
    """
    Q = soft_correspondence(C_12, evecs_1, evecs_2, mode)
    D = _true_rows(dist_2, gt_2, Q.shape[1], Q.shape[2])
    return _soft_error_from_map(Q, D, mode)


@torch.no_grad()
def hard_error(Q: Tensor, D: Tensor) -> Tensor:
    """Mean geodesic error of the row-wise argmax of a soft map (FMNet's ``average_error``).

    Parameters
    ----------
    Q : (B, n1, n2) float
        Soft map (or any score; only the argmax of each row is used).
    D : (B, n1, n2) float
        Distances from the true match of each source sample to the target samples.

    Returns
    -------
    error : (B,) float
    """
    pick = Q.argmax(dim=-1, keepdim=True)  # (B, n1, 1)
    return torch.gather(D, 2, pick)[..., 0].to(Q.dtype).mean(dim=-1)


# -----------------------------------------------------------------------------
# data


class GeodesicStore:
    """Rows and columns of on-disk geodesic matrices, read on demand.

    Each file holds ``dist (V, V)`` float32 (``results/geodesics/<d>/<s>.h5``). A block is read
    as the sorted unique rows it needs (h5py fancy indexing requires increasing indices), then
    re-ordered and column-sliced in memory, so one read costs ``len(unique rows) * V * 4`` bytes.
    Whole matrices are kept in memory only while they fit ``cache_bytes`` in total; the cache is
    filled once and never evicts (with random pairs an evicting LRU would mostly re-read whole
    matrices, which is slower than reading rows). ``cache_bytes=0`` keeps nothing.

    Parameters
    ----------
    paths : sequence of path
        One geodesic file per shape.
    n_vertices : sequence of int, optional
        Expected V of each shape; a mismatching matrix raises :class:`InputError` up front.
    cache_bytes : int
        Budget for whole matrices kept in memory.
    """

    def __init__(self, paths: Sequence[str | os.PathLike], n_vertices: Sequence[int] | None = None,
                 cache_bytes: int = 0) -> None:
        self.paths = [Path(p) for p in paths]
        if n_vertices is not None and len(n_vertices) != len(self.paths):
            raise ValueError(f"{len(self.paths)} geodesic files but {len(n_vertices)} vertex counts")
        self.sizes: list[int] = []
        for i, path in enumerate(self.paths):
            V = self._inspect(path)
            if n_vertices is not None and V != int(n_vertices[i]):
                raise InputError(path, f"geodesic matrix is {V}x{V} but its shape has {int(n_vertices[i])} vertices")
            self.sizes.append(V)
        self.cache_bytes = int(cache_bytes)
        self._cache: dict[int, np.ndarray] = {}
        self._cached_bytes = 0

    @staticmethod
    def _inspect(path: Path) -> int:
        if not path.is_file():
            raise InputError(path, "geodesic file does not exist (run the geodesics rule first)")
        try:
            with h5py.File(path, "r") as fh:
                version = fh.attrs.get("format_version")
                if version != FORMAT_VERSION:
                    raise InputError(path, f"format version {version} is not the supported {FORMAT_VERSION}")
                if "dist" not in fh:
                    raise InputError(path, "missing dataset dist")
                shape = fh["dist"].shape
        except OSError as err:
            raise InputError(path, f"not a readable HDF5 file ({err})") from None
        if len(shape) != 2 or shape[0] != shape[1]:
            raise InputError(path, f"dist must be a square (V, V) matrix, got {shape}")
        return int(shape[0])

    def __len__(self) -> int:
        return len(self.paths)

    def block(self, index: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Distances ``dist[rows][:, cols]`` of shape ``index``.

        Parameters
        ----------
        index : int
            Shape (position in ``paths``).
        rows : (R,) int
            Vertices (any order, repeats allowed).
        cols : (C,) int

        Returns
        -------
        block : (R, C) float32
        """
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        V = self.sizes[index]
        for name, idx in (("rows", rows), ("cols", cols)):
            if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= V)):
                raise ValueError(f"{name} must be a 1-d array of vertices in [0, {V}) for {self.paths[index]}")
        full = self._cache.get(index)
        if full is None and self._cached_bytes + V * V * 4 <= self.cache_bytes:
            full = read_h5(self.paths[index], ["dist"])[0]["dist"].astype(np.float32, copy=False)
            self._cache[index] = full
            self._cached_bytes += full.nbytes
        if full is not None:
            return full[np.ix_(rows, cols)]
        unique, inverse = np.unique(rows, return_inverse=True)  # sorted, as h5py needs
        with h5py.File(self.paths[index], "r") as fh:
            part = np.asarray(fh["dist"][unique], dtype=np.float32)  # (U, V)
        return part[inverse.reshape(-1)][:, cols]


def load_corres(cache_paths: Sequence[str | os.PathLike]) -> list[np.ndarray]:
    """Ground truth of every training cache: ``corres (N,)`` int64, 0-based vertices.

    Raises
    ------
    InputError
        If a cache has no ground truth (supervised training needs it).
    """
    out = []
    for path in cache_paths:
        try:
            data, _ = read_h5(path, ["corres"])
        except InputError as err:
            if "missing dataset" in err.problem:
                raise InputError(path, "cache has no ground truth (corres); FMNet training is supervised") from None
            raise
        out.append(np.asarray(data["corres"], dtype=np.int64).reshape(-1))
    return out


def sample_supervised_batch(shapes: Sequence[ShapeTensors], corres: Sequence[np.ndarray], geodesics: GeodesicStore,
                            batch_size: int, n_samples: int, generator: torch.Generator) -> dict[str, Tensor]:
    """Random pairs of distinct shapes, sampled in correspondence.

    For each pair (1, 2), ``n = min(n_samples, shortest ground truth)`` template points ``t`` are
    drawn without replacement among the points both shapes have (a truncated ``corres`` is a
    prefix of the full one); source samples are ``corres_1[t]``, target samples ``corres_2[t]``.

    Parameters
    ----------
    shapes : sequence of ShapeTensors
        Inputs of every training shape (on the training device).
    corres : sequence of (N_s,) int64 arrays
        Ground truth of every shape, aligned with ``shapes``.
    geodesics : GeodesicStore
        Geodesic matrices, aligned with ``shapes``.
    batch_size : int
    n_samples : int
    generator : torch.Generator
        CPU generator: pair choice and template points.

    Returns
    -------
    dict of str to Tensor
        ``feats_i (B, n, D)``, ``evecs_i (B, n, K)``, ``mass_i (B, n)`` (rescaled by V/n),
        ``evals_i (B, K)`` for i = 1, 2; ``dist_2 (B, n, n)`` float32 with ``dist_2[b, r, j] =
        d_2(corres_2[t_r], corres_2[t_j])``; ``gt_2 (B, n)`` int64 = arange(n);
        ``index_1, index_2 (B,)`` int64 shape indices.
    """
    n_shapes = len(shapes)
    if n_shapes < 2 or len(corres) != n_shapes or len(geodesics) != n_shapes:
        raise ValueError(f"need >= 2 shapes with aligned ground truth and geodesics, got {n_shapes}, "
                         f"{len(corres)}, {len(geodesics)}")
    n = min(int(n_samples), min(len(c) for c in corres))
    if n < 1:
        raise ValueError("no ground-truth points to sample")
    first = torch.randint(n_shapes, (batch_size,), generator=generator)
    second = (first + torch.randint(1, n_shapes, (batch_size,), generator=generator)) % n_shapes
    keys = ("feats", "evecs", "mass", "evals")
    batch: dict[str, list[Tensor]] = {f"{key}_{side}": [] for side in "12" for key in keys}
    batch["dist_2"] = []
    for a, b in zip(first.tolist(), second.tolist()):
        n_common = min(len(corres[a]), len(corres[b]))
        t = torch.randperm(n_common, generator=generator)[:n].numpy()
        for side, s, verts in (("1", shapes[a], corres[a][t]), ("2", shapes[b], corres[b][t])):
            V = s.mass.shape[0]
            idx = torch.as_tensor(verts, device=s.mass.device)
            batch[f"feats_{side}"].append(s.feats[idx])
            batch[f"evecs_{side}"].append(s.evecs[idx])
            batch[f"mass_{side}"].append(s.mass[idx] * (V / n))
            batch[f"evals_{side}"].append(s.evals)
        target = corres[b][t]
        dist = geodesics.block(b, target, target)  # (n, n): rows = true matches, cols = target samples
        batch["dist_2"].append(torch.as_tensor(dist, device=shapes[b].mass.device))
    out = {k: torch.stack(v) for k, v in batch.items()}
    out["gt_2"] = torch.arange(n, device=out["dist_2"].device).expand(batch_size, n).clone()
    out["index_1"], out["index_2"] = first, second
    return out


# -----------------------------------------------------------------------------
# training


def fmnet_loss(model: SURFMNet, batch: Mapping[str, Tensor], mode: str = "fmnet") -> dict[str, Tensor]:
    """Forward pass of FMNet on one batch: learned descriptors -> C_12 -> soft error.

    Parameters
    ----------
    model : SURFMNet
        Only ``model.net`` (the descriptor network) and ``model.config`` (k_eig, fmap_eps) are used.
    batch : mapping
        As returned by :func:`sample_supervised_batch`.
    mode : str
        Soft-error mode, see :func:`soft_error_loss`.

    Returns
    -------
    dict
        ``loss`` (0-dim, differentiable: batch mean of the soft error) and ``error`` (0-dim,
        detached: mean geodesic error of the hard argmax map on the samples).
    """
    K = model.config.k_eig
    evecs_1, evecs_2 = batch["evecs_1"][..., :K], batch["evecs_2"][..., :K]
    T_1 = model.net(batch["feats_1"])  # (B, n, D)
    T_2 = model.net(batch["feats_2"])  # (B, n, D)
    A_1 = project(evecs_1, batch["mass_1"], T_1)  # (B, K, D)
    A_2 = project(evecs_2, batch["mass_2"], T_2)  # (B, K, D)
    C_12 = solve_fmap(A_1, A_2, model.config.fmap_eps)  # (B, K, K)
    Q = soft_correspondence(C_12, evecs_1, evecs_2, mode)  # (B, n, n)
    D = _true_rows(batch["dist_2"], batch.get("gt_2"), Q.shape[1], Q.shape[2])
    return {"loss": _soft_error_from_map(Q, D, mode).mean(), "error": hard_error(Q.detach(), D).mean()}


def _geodesic_list(cache_paths: Sequence[str | os.PathLike],
                   geodesic_paths: Sequence[str | os.PathLike] | Mapping[str, str | os.PathLike],
                   names: Sequence[str]) -> list[Path]:
    if isinstance(geodesic_paths, Mapping):
        missing = [n for n in names if n not in geodesic_paths]
        if missing:
            raise ValueError(f"no geodesic file for shape(s) {', '.join(missing)}")
        return [Path(geodesic_paths[n]) for n in names]
    paths = [Path(p) for p in geodesic_paths]
    if len(paths) != len(cache_paths):
        raise ValueError(f"{len(cache_paths)} caches but {len(paths)} geodesic files")
    return paths


def train_fmnet(cache_paths: Sequence[str | os.PathLike],
                geodesic_paths: Sequence[str | os.PathLike] | Mapping[str, str | os.PathLike],
                model_out: str | os.PathLike, log_csv: str | os.PathLike, model_config: SurfmnetConfig,
                train_config: TrainConfig, resume_path: str | os.PathLike | None = None, progress: bool = True,
                loss_mode: str = "fmnet", geodesic_cache_bytes: int = 512 << 20) -> dict[str, Any]:
    """Train the FMNet baseline (supervised soft error) and write the final checkpoint.

    The checkpoint is a :class:`surfmnet.methods.surfmnet.SURFMNet` whose ``.net`` was trained, written by
    :func:`surfmnet.methods.checkpoint.save_checkpoint` with ``extra["method"] == "fmnet"``, so
    :func:`surfmnet.methods.checkpoint.load_model` and the evaluation code (which calls ``model.net``) use it
    unchanged. SURFMNet's loss weights in ``model_config`` are stored but unused.

    Parameters
    ----------
    cache_paths : sequence of path
        Per-shape caches with ground truth (``corres``); at least two.
    geodesic_paths : sequence of path, or mapping shape name -> path
        Geodesic matrix of every training shape (aligned with ``cache_paths``, or keyed by the
        cache's ``shape`` attribute).
    model_out : path
        Final checkpoint.
    log_csv : path
        One row per step: ``step, seconds, loss, error`` (error: mean geodesic error of the hard
        argmax map on the sampled points, FMNet's ``average_error``).
    model_config : SurfmnetConfig
        Network and functional-map layer; ``in_dim`` and ``n_samples`` are taken from the caches
        and ``train_config``.
    train_config : TrainConfig
        Schedule, seed, descriptor, device.
    resume_path : path, optional
        Rolling checkpoint; if present and compatible (FMNet, same loss mode and configs),
        training resumes from it with the same random stream.
    progress : bool
        Show a tqdm progress bar.
    loss_mode : str
        ``"fmnet"`` (authors' code) or ``"l1"``, see :func:`soft_error_loss`.
    geodesic_cache_bytes : int
        Memory budget for whole geodesic matrices kept between steps (:class:`GeodesicStore`).

    Returns
    -------
    dict
        ``seconds``, ``seconds_per_step``, ``final`` (last loss and error), ``device``,
        ``n_shapes``, ``shapes``, ``preprocess``, ``descriptor``, ``method``, ``loss_mode``.
    """
    _check_mode(loss_mode)
    model, shapes, optimizer, generator, device = setup_training(cache_paths, model_config, train_config)
    corres = load_corres(cache_paths)
    for path, s, c in zip(cache_paths, shapes, corres):
        V = int(s.mass.shape[0])
        if c.size == 0 or c.min() < 0 or c.max() >= V:
            raise InputError(path, f"ground truth must hold vertices in [0, {V}), got {c.size} points "
                             f"in [{c.min() if c.size else '-'}, {c.max() if c.size else '-'}]")
    geodesics = GeodesicStore(_geodesic_list(cache_paths, geodesic_paths, [s.name for s in shapes]),
                              n_vertices=[int(s.mass.shape[0]) for s in shapes], cache_bytes=geodesic_cache_bytes)
    ckpt_extra = {"method": METHOD, "loss_mode": loss_mode}
    logger.info("FMNet (%s soft error) on %d shapes, %s, device %s", loss_mode, len(shapes), train_config.preset,
                device)

    def step_loss(step: int) -> dict[str, Tensor]:
        batch = sample_supervised_batch(shapes, corres, geodesics, train_config.batch_size,
                                        train_config.n_samples, generator)
        return fmnet_loss(model, batch, loss_mode)

    t0 = time.perf_counter()
    last, start, end = run_steps(step_loss, model, optimizer, generator, train_config, log_csv, ["loss", "error"], "loss",
                            resume_path=resume_path, checkpoint_extra=ckpt_extra, progress=progress, desc="fmnet")
    seconds = time.perf_counter() - t0
    done = end - start
    info = {**ckpt_extra, "seconds": seconds, "seconds_per_step": seconds / max(done, 1), "final": last,
            "device": str(device), "n_shapes": len(shapes), "shapes": [s.name for s in shapes],
            "preprocess": shapes[0].params, "descriptor": train_config.descriptor, "supervised": True}
    save_checkpoint(model_out, model, None, train_config.n_steps, train_config, extra=info)
    logger.info("FMNet trained %d steps in %.1fs (%.3fs/step), final %s", done, seconds, info["seconds_per_step"],
                last)
    return info
