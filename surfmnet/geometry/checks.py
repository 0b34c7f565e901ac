"""The one set of array input checks of the geometry code (vertices, faces); each names its argument.

File-level validation of user meshes (degenerate faces, components, ...) is
:func:`surfmnet.geometry.mesh.validate_mesh`; the tensor checks of the map layer live with it
(:mod:`surfmnet.fmap.layer`).
"""

from __future__ import annotations

import numpy as np


def check_verts(verts: np.ndarray, what: str = "verts", allow_empty: bool = True) -> np.ndarray:
    """(V, 3) finite coordinates as float64."""
    v = np.asarray(verts, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or (not allow_empty and v.shape[0] == 0):
        raise ValueError(f"{what}: expected a {'non-empty ' if not allow_empty else ''}(V, 3) array, "
                         f"got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what}: contains NaN or infinite coordinates")
    return v


def check_faces(faces: np.ndarray, n_verts: int, what: str = "faces", allow_empty: bool = True) -> np.ndarray:
    """(F, 3) integer vertex indices in [0, n_verts) as int64."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or (not allow_empty and f.shape[0] == 0):
        raise ValueError(f"{what}: expected a {'non-empty ' if not allow_empty else ''}(F, 3) array, "
                         f"got shape {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"{what}: expected integer vertex indices, got dtype {f.dtype}")
    if f.size and (f.min() < 0 or f.max() >= n_verts):
        raise ValueError(f"{what}: indices must lie in [0, {n_verts}), got [{f.min()}, {f.max()}]")
    return f.astype(np.int64, copy=False)
