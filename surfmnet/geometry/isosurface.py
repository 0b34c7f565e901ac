"""The zero level set of a sampled scalar field as a closed, oriented triangle mesh (marching tetrahedra).

Used by the synthetic dataset's template (:mod:`surfmnet.workflow.synthetic`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["marching_tetrahedra"]


# Kuhn (Freudenthal) split of the unit cube into 6 tetrahedra along the main
# diagonal; it is translation invariant, hence conforming across cells, which makes
# the extracted level set a closed manifold.
_CUBE_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)


def _kuhn_tets() -> np.ndarray:
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        c = np.zeros(3, dtype=np.int64)
        idx = [0]
        for ax in perm:
            c[ax] = 1
            idx.append(int(c[0] * 4 + c[1] * 2 + c[2]))
        tets.append(idx)
    return np.array(tets, dtype=np.int64)


_KUHN = _kuhn_tets()


def marching_tetrahedra(
    field: np.ndarray, origin: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of a sampled scalar field as a triangle mesh.

    Parameters
    ----------
    field : (nx, ny, nz) float array
        Samples on a regular grid, negative inside. Must be positive on the boundary
        of the grid for a closed result.
    origin : (3,) float array
        Position of sample ``[0, 0, 0]``.
    spacing : float
        Grid step.

    Returns
    -------
    verts : (V, 3) float64 array
    faces : (F, 3) int64 array
        Outward-oriented triangles (normals towards positive field values).
    """
    val = np.asarray(field, dtype=np.float64).copy()
    # a sample exactly on the level set would give coincident vertices / non-manifold
    # contacts; nudging it outside keeps every crossing strictly inside an edge
    val[val == 0.0] = 1e-12
    nx, ny, nz = val.shape
    inside = val < 0
    # active cells: corners of mixed sign
    corner_in = [inside[i : nx - 1 + i, j : ny - 1 + j, k : nz - 1 + k] for i, j, k in _CUBE_CORNERS]
    n_in_cell = np.sum(corner_in, axis=0)
    cells = np.argwhere((n_in_cell > 0) & (n_in_cell < 8))
    gid = lambda ijk: (ijk[..., 0] * ny + ijk[..., 1]) * nz + ijk[..., 2]  # noqa: E731
    corners = cells[:, None, :] + _CUBE_CORNERS[None, :, :]  # (C, 8, 3)
    tv = corners[:, _KUHN, :].reshape(-1, 4, 3)  # (6C, 4, 3)
    tg = gid(tv)
    tval = val.ravel()[tg]
    tin = tval < 0
    n_in = tin.sum(axis=1)

    edges_a: list[np.ndarray] = []
    edges_b: list[np.ndarray] = []
    inner_pts: list[np.ndarray] = []
    outer_pts: list[np.ndarray] = []

    # cases 1 and 3: one vertex differs from the other three -> one triangle
    for lone_inside in (True, False):
        sel = np.where(n_in == (1 if lone_inside else 3))[0]
        if len(sel) == 0:
            continue
        mask = tin[sel] if lone_inside else ~tin[sel]
        order = np.argsort(~mask, axis=1, kind="stable")  # lone vertex first
        o = np.take_along_axis(tg[sel], order, axis=1)
        ea = np.repeat(o[:, :1], 3, axis=1)
        eb = o[:, 1:]
        edges_a.append(ea)
        edges_b.append(eb)
        pos = np.take_along_axis(tv[sel], order[:, :, None], axis=1).astype(np.float64)
        c_lone, c_rest = pos[:, 0], pos[:, 1:].mean(axis=1)
        inner_pts.append(c_lone if lone_inside else c_rest)
        outer_pts.append(c_rest if lone_inside else c_lone)
    tri_edges = (np.concatenate(edges_a), np.concatenate(edges_b)) if edges_a else None

    # case 2: two inside, two outside -> quad (i0o0, i0o1, i1o1, i1o0) split in two
    sel = np.where(n_in == 2)[0]
    order = np.argsort(~tin[sel], axis=1, kind="stable")  # inside vertices first
    o = np.take_along_axis(tg[sel], order, axis=1)
    i0, i1, o0, o1 = o[:, 0], o[:, 1], o[:, 2], o[:, 3]
    qa = np.stack([i0, i0, i1, i1], axis=1)
    qb = np.stack([o0, o1, o1, o0], axis=1)
    pos = np.take_along_axis(tv[sel], order[:, :, None], axis=1).astype(np.float64)
    q_in, q_out = pos[:, :2].mean(axis=1), pos[:, 2:].mean(axis=1)

    # unique edge crossings -> vertices
    all_a = np.concatenate([tri_edges[0].ravel() if tri_edges else np.zeros(0, np.int64), qa.ravel()])
    all_b = np.concatenate([tri_edges[1].ravel() if tri_edges else np.zeros(0, np.int64), qb.ravel()])
    lo, hi = np.minimum(all_a, all_b), np.maximum(all_a, all_b)
    n_grid = nx * ny * nz
    key = lo * n_grid + hi
    ukey, inv = np.unique(key, return_inverse=True)
    ua, ub = ukey // n_grid, ukey % n_grid
    va, vb = val.ravel()[ua], val.ravel()[ub]
    t = va / (va - vb)
    pa = np.stack(np.unravel_index(ua, val.shape), axis=1).astype(np.float64)
    pb = np.stack(np.unravel_index(ub, val.shape), axis=1).astype(np.float64)
    verts = np.asarray(origin, dtype=np.float64) + spacing * (pa + t[:, None] * (pb - pa))

    n_tri_edges = tri_edges[0].size if tri_edges else 0
    tri = inv[:n_tri_edges].reshape(-1, 3)
    quad = inv[n_tri_edges:].reshape(-1, 4)
    faces = np.concatenate([tri, quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]], axis=0).astype(np.int64)
    p_in = np.concatenate([np.concatenate(inner_pts) if inner_pts else np.zeros((0, 3)), q_in, q_in])
    p_out = np.concatenate([np.concatenate(outer_pts) if outer_pts else np.zeros((0, 3)), q_out, q_out])
    # Orient each triangle so its normal points from the inside to the outside part of
    # its tet. The test uses the edge *midpoints* (grid units) instead of the
    # interpolated positions: the midpoint surface has the same combinatorics but no
    # degenerate triangles, so the sign is exact, and orientation is combinatorial.
    mid = 0.5 * (pa + pb)
    nrm = np.cross(mid[faces[:, 1]] - mid[faces[:, 0]], mid[faces[:, 2]] - mid[faces[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, p_out - p_in) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return verts, faces

