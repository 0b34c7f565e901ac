"""HDF5 files: atomic writing, validated reading, and the per-shape cache format.

Details: ``docs/design/cache.md``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from surfmnet.atomic import atomic_path
from surfmnet.errors import InputError

FORMAT_VERSION = 1
CACHE_DATASETS = ("verts", "faces", "mass", "evals", "evecs", "shot", "wks", "hks")


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _as_stored(value: np.ndarray) -> np.ndarray:
    value = np.asarray(value)
    if np.issubdtype(value.dtype, np.floating):
        return value.astype(np.float32)  # compute in float64, store float32
    return value


def write_h5(path: str | os.PathLike, datasets: Mapping[str, np.ndarray], attrs: Mapping[str, Any] | None = None,
             keep_float64: Iterable[str] = ()) -> None:
    """Write datasets and attributes to ``path`` atomically.

    The file is written under a temporary name in the same folder and renamed into
    place, so an interrupted write never leaves a half-written file at ``path``.
    Floating arrays are stored as float32 unless named in ``keep_float64``.
    Non-scalar, non-string attributes are stored as JSON strings.
    """
    keep = set(keep_float64)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as fh:
        for name, value in datasets.items():
            fh.create_dataset(name, data=np.asarray(value) if name in keep else _as_stored(value))
        for key, value in (attrs or {}).items():
            if isinstance(value, (dict, list, tuple)):
                value = json.dumps(value, sort_keys=True)
            fh.attrs[key] = value


def read_h5(path: str | os.PathLike, names: Iterable[str] | None = None,
            expected_version: int | None = FORMAT_VERSION) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read datasets (all, or ``names``) and attributes from an HDF5 file.

    Raises
    ------
    InputError
        If the file is missing, unreadable, lacks a dataset, or has another format version.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file does not exist (run the preprocessing rules first)")
    try:
        with h5py.File(path, "r") as fh:
            attrs = {k: _decode_attr(v) for k, v in fh.attrs.items()}
            if expected_version is not None and attrs.get("format_version") != expected_version:
                raise InputError(
                    path, f"format version {attrs.get('format_version')} is not the supported {expected_version}; "
                    "delete it and re-run the workflow",
                )
            wanted = list(fh.keys()) if names is None else list(names)
            missing = [n for n in wanted if n not in fh]
            if missing:
                raise InputError(path, f"missing dataset(s) {', '.join(missing)}")
            data = {n: fh[n][()] for n in wanted}
    except OSError as err:
        raise InputError(path, f"not a readable HDF5 file ({err})") from None
    return data, attrs


def _decode_attr(value: Any) -> Any:
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str) and value[:1] in "{[":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def require_eigenpairs(path: str | os.PathLike, have: int, need: int) -> None:
    """A named error when the cache ``path`` holds fewer eigenpairs (``have``) than a basis needs."""
    if have < need:
        raise InputError(path, f"cache holds {have} eigenfunctions but {need} are needed; "
                         "raise `preprocess.k_eig` and re-run preprocessing")


def read_cache(path: str | os.PathLike, names: Iterable[str] = CACHE_DATASETS, k: int | None = None,
               descriptor: str | None = None, descriptor_dim: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a per-shape cache and check it fits the model that will use it.

    Parameters
    ----------
    k : if given, the cache must hold at least ``k`` eigenpairs (they are truncated to ``k``)
    descriptor, descriptor_dim : if given, that dataset must have this width

    The name ``xyz`` gives the vertex coordinates centred on the area-weighted centroid (the
    shapes are already normalised to unit area): an extrinsic input descriptor.
    """
    names = list(names)
    wants_xyz = "xyz" in names
    if wants_xyz:
        names = [n for n in names if n != "xyz"] + [n for n in ("verts", "mass") if n not in names]
    data, attrs = read_h5(path, names)
    if wants_xyz:
        data["xyz"] = centred_xyz(data["verts"], data["mass"]).astype(np.float32)
    if k is not None and "evecs" in data:
        require_eigenpairs(path, data["evecs"].shape[1], k)
        data["evecs"] = data["evecs"][:, :k]
        data["evals"] = data["evals"][:k]
    if descriptor is not None and descriptor_dim is not None:
        width = data[descriptor].shape[1]
        if width != descriptor_dim:
            raise InputError(path, f"descriptor {descriptor!r} has width {width}, the model expects {descriptor_dim}")
    return data, attrs


def centred_xyz(verts: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """The ``xyz`` descriptor: (V, 3) coordinates minus their area-weighted centroid."""
    w = np.asarray(mass, dtype=np.float64)
    return verts - (w[:, None] * verts).sum(axis=0) / w.sum()


def write_operators(path: str | os.PathLike, grad_x, grad_y, frames: np.ndarray, attrs: Mapping[str, Any]) -> None:
    """The diffusion backbone's operators of one shape, beside (not inside) its cache.

    grad_x, grad_y : (V, V) scipy sparse; frames : (V, 3, 3) float.
    """
    datasets = {"frames": frames}
    for name, matrix in (("grad_x", grad_x), ("grad_y", grad_y)):
        csr = matrix.tocsr()
        datasets.update({f"{name}_data": csr.data, f"{name}_indices": csr.indices.astype(np.int64),
                         f"{name}_indptr": csr.indptr.astype(np.int64)})
    write_h5(path, datasets, {"format_version": FORMAT_VERSION, "kind": "operators",
                              "n_verts": int(grad_x.shape[0]), **dict(attrs)})


def read_operators(path: str | os.PathLike, n_verts: int | None = None) -> tuple[Any, Any]:
    """``grad_x, grad_y`` (V, V) scipy CSR from :func:`write_operators`' file; ``n_verts``, if
    given, must match (the operators belong to that cache)."""
    import scipy.sparse as sp

    names = [f"{m}_{part}" for m in ("grad_x", "grad_y") for part in ("data", "indices", "indptr")]
    data, attrs = read_h5(path, names)
    n = int(attrs.get("n_verts", -1))
    if n_verts is not None and n != n_verts:
        raise InputError(path, f"operators are for {n} vertices, the shape's cache has {n_verts}; "
                         "re-run the operators rule")
    return tuple(sp.csr_matrix((data[f"{m}_data"], data[f"{m}_indices"], data[f"{m}_indptr"]), shape=(n, n))
                 for m in ("grad_x", "grad_y"))
