"""The shapes a run trains on and the batches drawn from them: caches read onto the device, the
diffusion backbone's operators, random pairs with sub-sampled (and optionally rotated) vertices.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from surfmnet.cache import read_cache, read_operators
from surfmnet.fmap.layer import subsample_vertices
from surfmnet.networks.diffusionnet import ShapeOperators, sparse_tensor


@dataclass
class ShapeTensors:
    """One shape's inputs on the training device. feats (V,D), evecs (V,K), mass (V,), evals (K,)."""

    name: str
    feats: torch.Tensor
    evecs: torch.Tensor
    mass: torch.Tensor
    evals: torch.Tensor
    params: dict = field(default_factory=dict)  # preprocessing parameters of the cache
    ops: ShapeOperators | None = None  # the diffusion backbone's operators


def shape_key(cache_path: str | os.PathLike, operator_path: str | os.PathLike | None = None) -> tuple:
    """The identity of a loaded shape: its resolved cache path and operators file (or None)."""
    return Path(cache_path).resolve(), None if operator_path is None else Path(operator_path).resolve()


def load_shapes(cache_paths: Sequence[str | os.PathLike], k: int, descriptor: str, in_dim: int,
                device: torch.device, operator_paths: Sequence[str | os.PathLike] | None = None,
                diffusion_k: int = 0, loaded: Mapping[tuple, ShapeTensors] | None = None) -> list[ShapeTensors]:
    """Read caches and move the training inputs to ``device`` as float32.

    With ``operator_paths`` (one per cache, the diffusion backbone), each shape also gets its
    :class:`ShapeOperators` with ``diffusion_k`` eigenpairs. ``loaded`` maps :func:`shape_key` to
    shapes already read with the same ``k``, descriptor and device (a run's training shapes): those
    are reused, not read again.
    """
    if operator_paths is not None and len(operator_paths) != len(cache_paths):
        raise ValueError(f"{len(operator_paths)} operator files for {len(cache_paths)} caches")
    shapes = []
    for index, path in enumerate(cache_paths):
        known = (loaded or {}).get(shape_key(path, None if operator_paths is None else operator_paths[index]))
        if known is not None:
            shapes.append(known)
            continue
        data, attrs = read_cache(path, names=["mass", "evals", "evecs", descriptor], k=max(k, diffusion_k),
                                 descriptor=descriptor, descriptor_dim=in_dim)
        to = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)  # noqa: E731
        shape = ShapeTensors(name=str(attrs.get("shape", Path(path).stem)), feats=to(data[descriptor]),
                             evecs=to(data["evecs"]), mass=to(data["mass"]), evals=to(data["evals"]),
                             params=dict(attrs.get("params", {})))
        if operator_paths is not None:
            shape.ops = shape_operators(data, operator_paths[index], diffusion_k, device)
        shapes.append(shape)
    return shapes


def shape_operators(data: dict[str, np.ndarray], operator_path: str | os.PathLike, diffusion_k: int,
                    device: torch.device | str) -> ShapeOperators:
    """The diffusion backbone's operators from a cache's arrays and its operators file."""
    grad_x, grad_y = read_operators(operator_path, n_verts=len(data["mass"]))
    return operators_from_arrays(data, grad_x, grad_y, diffusion_k, device)


def operators_from_arrays(data: dict[str, np.ndarray], grad_x, grad_y, diffusion_k: int,
                          device: torch.device | str = "cpu") -> ShapeOperators:
    """:class:`ShapeOperators` (float32) from ``mass``, ``evals``, ``evecs`` and scipy gradient operators."""
    to = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)  # noqa: E731
    return ShapeOperators(mass=to(data["mass"]), evals=to(data["evals"][:diffusion_k]),
                          evecs=to(data["evecs"][:, :diffusion_k]), grad_x=sparse_tensor(grad_x, device),
                          grad_y=sparse_tensor(grad_y, device))


def random_rotations(n: int, generator: torch.Generator) -> torch.Tensor:
    """(n, 3, 3) rotations drawn uniformly from SO(3) (QR of Gaussian matrices, signs fixed)."""
    q, r = torch.linalg.qr(torch.randn(n, 3, 3, generator=generator, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r, dim1=1, dim2=2))[:, None, :]
    q[torch.linalg.det(q) < 0, :, 0] *= -1  # reflections -> rotations
    return q


def sample_batch(shapes: Sequence[ShapeTensors], batch_size: int, n_samples: int,
                 generator: torch.Generator, rotate: bool = False) -> dict[str, Any]:
    """A batch of random pairs of distinct shapes with independently sub-sampled vertices.

    ``n_samples`` vertices of each shape (capped by the smallest shape), or, with
    ``n_samples = 0``, every vertex of each shape: shapes with fewer vertices than the
    largest of the batch are padded with zero-mass rows, which no projection, operator or
    norm sees.

    Returns feats_i (B,n,D), evecs_i (B,n,K), mass_i (B,n) (rescaled, see
    :func:`surfmnet.fmap.layer.subsample_vertices`), evals_i (B,K) and sample_fraction_i (B,)
    (n / V, 1 for whole shapes) for i = 1, 2; and ``ops_i`` (lists of B :class:`ShapeOperators`)
    when the shapes carry operators. ``rotate``: each shape's (xyz) descriptors are rotated by a
    random rotation (augmentation of an extrinsic input).
    """
    n_shapes = len(shapes)
    n = min(n_samples, min(len(s.mass) for s in shapes)) if n_samples else 0
    first = torch.randint(n_shapes, (batch_size,), generator=generator)
    # a uniform draw among the other shapes: offset in 1..n-1
    second = (first + torch.randint(1, n_shapes, (batch_size,), generator=generator)) % n_shapes
    return pair_batch(shapes, first.tolist(), second.tolist(), n, generator, rotate=rotate)


def pair_batch(shapes: Sequence[ShapeTensors], first: Sequence[int], second: Sequence[int], n: int,
               generator: torch.Generator, rotate: bool = False) -> dict[str, Any]:
    """The batch of pairs ``(shapes[first[b]], shapes[second[b]])``, ``n`` vertices sampled on each
    shape (0: every vertex); see :func:`sample_batch` for the keys and shapes."""
    batch: dict[str, list[torch.Tensor]] = {}
    for side, picks in (("1", first), ("2", second)):
        for key in ("feats", "evecs", "mass", "evals", "sample_fraction"):
            batch[f"{key}_{side}"] = []
        for i in picks:
            s = shapes[i]
            if n:
                evecs, mass, feats = subsample_vertices(n, s.evecs[None], s.mass[None], s.feats[None],
                                                        generator=generator if s.evecs.device.type == "cpu" else None)
                evecs, mass, feats = evecs[0], mass[0], feats[0]
            else:
                evecs, mass, feats = s.evecs, s.mass, s.feats
            batch[f"feats_{side}"].append(feats)
            batch[f"evecs_{side}"].append(evecs)
            batch[f"mass_{side}"].append(mass)
            batch[f"evals_{side}"].append(s.evals)
            batch[f"sample_fraction_{side}"].append(s.mass.new_tensor(len(mass) / len(s.mass)))
    stacked: dict[str, Any] = {k: _stack_padded(v) for k, v in batch.items()}
    if rotate:
        for side in ("1", "2"):
            feats = stacked[f"feats_{side}"]
            if feats.shape[-1] != 3:
                raise ValueError(f"rotation augmentation needs xyz inputs (width 3), got width {feats.shape[-1]}")
            R = random_rotations(feats.shape[0], generator).to(feats)
            stacked[f"feats_{side}"] = feats @ R.transpose(1, 2)
    if all(s.ops is not None for s in shapes):
        stacked["ops_1"] = [shapes[i].ops for i in first]
        stacked["ops_2"] = [shapes[i].ops for i in second]
    return stacked


def _stack_padded(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    """Stack along a new batch dim, zero-padding the first dim to the longest (zero mass = absent)."""
    longest = max((t.shape[0] if t.ndim else 0) for t in tensors)
    if all((t.shape[0] if t.ndim else 0) == longest for t in tensors):
        return torch.stack(list(tensors))
    return torch.stack([torch.nn.functional.pad(t, (0, 0) * (t.ndim - 1) + (0, longest - t.shape[0]))
                        for t in tensors])
