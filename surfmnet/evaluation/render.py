"""Headless rendering of texture (colour) transfer pictures.

Details: ``docs/design/evaluation_render.md``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from surfmnet.atomic import atomic_path
from surfmnet.geometry.checks import check_faces, check_verts

log = logging.getLogger(__name__)

#: Default ``(elev, azim)`` in degrees: from the front (``+z``), slightly above, with ``y`` up.
DEFAULT_VIEW: tuple[float, float] = (10.0, -90.0)
#: Size of one panel in inches (width, height).
PANEL_SIZE: tuple[float, float] = (2.5, 3.5)
#: Fraction of the figure height, at the top, reserved for the panel titles.
TITLE_FRACTION: float = 0.1

# Rotation taking data coordinates with y up to matplotlib's z-up plot coordinates:
# (x, y, z) -> (x, -z, y).  A proper rotation, so the data's front (+z) faces -Y,
# which is where the camera sits for azim = -90.
_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_UP_ROTATIONS = {"y": _Y_UP, "z": np.eye(3)}


# --------------------------------------------------------------------------- validation


def _check_colors(colors: np.ndarray, n_verts: int, what: str = "vertex_colors") -> np.ndarray:
    c = np.asarray(colors, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] not in (3, 4) or c.shape[0] != n_verts:
        raise ValueError(f"{what}: expected a ({n_verts}, 3) array, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{what}: contains non-finite values")
    return np.clip(c[:, :3], 0.0, 1.0)


def _check_map(p2p_21: np.ndarray, n_source: int, n_target: int | None = None,
               what: str = "p2p_21") -> np.ndarray:
    """Validate a point-to-point map and return it as int64 ``(n_target,)``."""
    p = np.asarray(p2p_21)
    if p.ndim != 1:
        raise ValueError(f"{what}: expected a 1-D vertex map, got shape {p.shape}")
    if n_target is not None and p.shape[0] != n_target:
        raise ValueError(f"{what}: map has {p.shape[0]} entries but the target has {n_target} vertices")
    if p.dtype == bool or not (np.issubdtype(p.dtype, np.integer) or np.issubdtype(p.dtype, np.floating)):
        raise ValueError(f"{what}: expected integer vertex indices, got dtype {p.dtype}")
    if np.issubdtype(p.dtype, np.floating):
        if not np.all(np.isfinite(p)) or np.any(p != np.round(p)):
            raise ValueError(f"{what}: expected integer vertex indices, got non-integral values")
    if p.size and (p.min() < 0 or p.max() >= n_source):
        raise ValueError(f"{what}: indices must lie in [0, {n_source}) (source vertex count), "
                         f"got [{p.min():g}, {p.max():g}]")
    return p.astype(np.int64)


# --------------------------------------------------------------------------- colours


def _principal_axes(verts: np.ndarray) -> np.ndarray:
    """Principal axes of a point cloud, ``(3, 3)`` float64, one axis per row, by decreasing variance.

    Computed on the rows in lexicographic order so that the result is bit-for-bit
    independent of the vertex order (this matters for near-isotropic shapes, whose
    eigenvectors are sensitive to rounding).  Each axis's sign is fixed by making
    its largest-magnitude component positive.
    """
    order = np.lexsort(verts.T[::-1])
    v = verts[order]
    centred = v - v.mean(axis=0)
    cov = centred.T @ centred
    _, vecs = np.linalg.eigh(cov)
    axes = vecs[:, ::-1].T.copy()
    for a in axes:
        if a[np.argmax(np.abs(a))] < 0:
            a *= -1.0
    return axes


def _unit_range(x: np.ndarray) -> np.ndarray:
    lo, hi = x.min(axis=0), x.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    return (x - lo) / span


def texture_colors(verts: np.ndarray, kind: str = "stripes", n_stripes: int = 8) -> np.ndarray:
    """A smooth, high-contrast colouring of a shape as a function of vertex position.

    Parameters
    ----------
    verts : (V, 3) float array
        Vertex positions.
    kind : {"stripes", "xyz"}
        ``"stripes"``: ``n_stripes`` smooth (cosine) light/dark bands along the
        principal axis, times a hue gradient (red to violet) along the second
        principal axis.  ``"xyz"``: the coordinates normalised to ``[0, 1]`` per
        axis, used directly as RGB.
    n_stripes : int
        Number of dark bands for ``"stripes"``; at least 1.

    Returns
    -------
    (V, 3) float64 array
        RGB colours in ``[0, 1]``.  Deterministic, and row ``i`` depends only on
        ``verts[i]`` and on the set of vertices (not on their order).

    Raises
    ------
    ValueError
        On malformed ``verts``, an unknown ``kind`` or ``n_stripes < 1``.
    """
    v = check_verts(verts, allow_empty=False)
    if kind == "xyz":
        return np.clip(_unit_range(v), 0.0, 1.0)
    if kind != "stripes":
        raise ValueError(f"kind: unknown texture {kind!r} (expected 'stripes' or 'xyz')")
    if int(n_stripes) != n_stripes or n_stripes < 1:
        raise ValueError(f"n_stripes: expected a positive integer, got {n_stripes!r}")

    from matplotlib.colors import hsv_to_rgb

    axes = _principal_axes(v)
    proj = _unit_range(v @ axes[:2].T)                      # (V, 2) in [0, 1]
    bands = 0.5 + 0.5 * np.cos(2.0 * np.pi * n_stripes * proj[:, 0])
    hsv = np.stack([0.8 * proj[:, 1],                        # red -> violet, no wrap-around
                    np.full(len(v), 0.9),
                    0.25 + 0.75 * bands], axis=1)
    return np.clip(hsv_to_rgb(hsv), 0.0, 1.0)


def transfer_colors(colors_1: np.ndarray, p2p_21: np.ndarray) -> np.ndarray:
    """Colours on shape 2 pulled back from shape 1 through a point-to-point map.

    Parameters
    ----------
    colors_1 : (V1, C) array
        Per-vertex colours (or any per-vertex values) on shape 1.
    p2p_21 : (V2,) integer array
        ``p2p_21[i]`` is the vertex of shape 1 matched to vertex ``i`` of shape 2.

    Returns
    -------
    (V2, C) array
        ``colors_1[p2p_21]``, same dtype as ``colors_1``.

    Raises
    ------
    ValueError
        If ``p2p_21`` is not 1-D, not integral, or indexes outside ``[0, V1)``.
    """
    c = np.asarray(colors_1)
    if c.ndim < 1 or c.shape[0] == 0:
        raise ValueError(f"colors_1: expected a non-empty (V1, C) array, got shape {c.shape}")
    return c[_check_map(p2p_21, c.shape[0])]


# --------------------------------------------------------------------------- drawing


def _view_direction(elev: float, azim: float) -> np.ndarray:
    """Unit vector from the scene centre towards matplotlib's camera, in plot coordinates."""
    e, a = np.deg2rad(elev), np.deg2rad(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _shade(tris: np.ndarray, view: tuple[float, float]) -> np.ndarray:
    """Two-sided Lambert factor in ``[0.3, 1]`` per triangle, ``(F,)``, for a light near the camera."""
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(norm > 0, norm, 1.0)
    eye = _view_direction(*view)
    # Key light from the camera, raised and moved a little to the left so relief reads.
    up = np.array([0.0, 0.0, 1.0]) - eye[2] * eye
    up = up / max(np.linalg.norm(up), 1e-12)
    left = np.cross(up, eye)
    light = eye + 0.5 * up + 0.35 * left
    light /= np.linalg.norm(light)
    return 0.3 + 0.7 * np.abs(normals @ light)


def _fit_zoom(ax, plot_verts: np.ndarray, fill: float) -> float:
    """Zoom at which ``plot_verts`` (plot coordinates) span ``fill`` of the axes' slot.

    Must be called with the axes at zoom 1.  For an orthographic Axes3D the
    projection scales linearly with the zoom about the centre of its (square,
    centred) drawing box, so one projection suffices.
    """
    from mpl_toolkits.mplot3d import proj3d

    if not 0.0 < fill <= 1.0:
        raise ValueError(f"fill: expected a fraction in (0, 1], got {fill!r}")
    ax.apply_aspect()
    xs, ys, _ = proj3d.proj_transform(*plot_verts.T, ax.get_proj())
    px = ax.transData.transform(np.column_stack([xs, ys]))
    slot = ax.get_position(original=True).transformed(ax.get_figure().transSubfigure)
    centre = np.array([(ax.bbox.x0 + ax.bbox.x1) / 2.0, (ax.bbox.y0 + ax.bbox.y1) / 2.0])
    reach = np.maximum(np.abs(px - centre).max(axis=0), 1e-9)      # half extent, pixels
    scale = min(slot.width / 2.0 / reach[0], slot.height / 2.0 / reach[1])
    return fill * scale


def render_mesh(ax, verts: np.ndarray, faces: np.ndarray, vertex_colors: np.ndarray,
                view: tuple[float, float] | None = None, title: str | None = None, *,
                up: str = "y", fill: float | None = 0.96) -> None:
    """Draw a mesh with per-vertex colours on a matplotlib 3D axes.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
        Target axes (``projection="3d"``).
    verts : (V, 3) float array
        Vertex positions in the shape's own frame.
    faces : (F, 3) integer array
        Triangles.
    vertex_colors : (V, 3) float array
        RGB in ``[0, 1]`` (values outside are clipped; an alpha column is ignored).
    view : (elev, azim) in degrees, optional
        Camera, in matplotlib's convention after the ``up`` rotation; defaults to
        :data:`DEFAULT_VIEW` (front view of a ``y``-up shape facing ``+z``).
    title : str, optional
        Axes title.
    up : {"y", "z"}
        Which data axis points up on screen.
    fill : float or None
        Zoom so that the shape's projection spans this fraction of the width or
        height of the rectangle the axes was placed in (whichever binds first),
        and clip to that rectangle; ``None`` keeps matplotlib's default zoom.

    Notes
    -----
    Each face is coloured with the mean of its vertices' colours times a
    two-sided Lambert term from the face normal.  Axis limits are the shape's
    bounding box with an equal aspect ratio; the axes are hidden.
    """
    from matplotlib.transforms import TransformedBbox
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if up not in _UP_ROTATIONS:
        raise ValueError(f"up: expected 'y' or 'z', got {up!r}")
    v = check_verts(verts, allow_empty=False) @ _UP_ROTATIONS[up].T
    f = check_faces(faces, len(v), allow_empty=False)
    c = _check_colors(vertex_colors, len(v))
    view = DEFAULT_VIEW if view is None else (float(view[0]), float(view[1]))

    tris = v[f]                                            # (F, 3, 3)
    face_rgb = c[f].mean(axis=1) * _shade(tris, view)[:, None]
    rgba = np.concatenate([np.clip(face_rgb, 0.0, 1.0), np.ones((len(f), 1))], axis=1)
    # Edges in the face colour hide the hairline seams Agg leaves between
    # antialiased neighbouring polygons.
    coll = Poly3DCollection(tris, facecolors=rgba, edgecolors=rgba, linewidths=0.25)
    ax.add_collection3d(coll)

    lo, hi = v.min(axis=0), v.max(axis=0)
    centre, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, 1e-9)
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax.set_zlim(centre[2] - half[2], centre[2] + half[2])
    ax.view_init(elev=view[0], azim=view[1])
    ax.set_proj_type("ortho")
    ax.set_axis_off()
    ax.patch.set_visible(False)
    aspect = tuple(half / half.max())
    ax.set_box_aspect(aspect, zoom=1.0)
    if fill is not None:
        ax.set_box_aspect(aspect, zoom=_fit_zoom(ax, v, fill))
        # Axes3D keeps its drawing box square; let the shape use the whole slot
        # the axes was given (e.g. a tall panel) by clipping to that instead.
        coll.set_clip_box(TransformedBbox(ax.get_position(original=True), ax.get_figure().transSubfigure))
    if title is not None:
        ax.set_title(title, fontsize=10)


def render_transfer_figure(path: str | os.PathLike, source: tuple[np.ndarray, np.ndarray],
                           target: tuple[np.ndarray, np.ndarray], maps: Mapping[str, np.ndarray],
                           gt_p2p_21: np.ndarray | None = None, view: tuple[float, float] | None = None,
                           dpi: int = 120, *, texture: str = "stripes", n_stripes: int = 8,
                           up: str = "y") -> None:
    """Write one PNG row: textured source | ground-truth transfer | one panel per method.

    Parameters
    ----------
    path : path-like
        Output PNG; parent folders are created.  Written to a temporary file in
        the same folder, then moved into place with :func:`os.replace`.
    source, target : (verts, faces)
        ``(V1, 3)`` / ``(V2, 3)`` float vertices and ``(F, 3)`` integer faces.
    maps : mapping str -> (V2,) integer array
        Method name -> ``p2p_21`` (target vertex ``i`` -> source vertex), in
        panel order.  The name is the panel title.
    gt_p2p_21 : (V2,) integer array, optional
        Ground-truth map; adds a "ground truth" panel after the source.
    view : (elev, azim), optional
        Camera for every panel (see :func:`render_mesh`); default :data:`DEFAULT_VIEW`.
    dpi : int
        Resolution; each panel is :data:`PANEL_SIZE` inches.
    texture, n_stripes
        Passed to :func:`texture_colors` for the source colouring.
    up : {"y", "z"}
        Up axis of the shapes.

    Raises
    ------
    ValueError
        If a map is malformed (wrong length, out-of-range or non-integral
        indices); the message names the method (or "ground truth").

    Notes
    -----
    Panel ``k`` occupies exactly the pixel columns ``[k * w, (k + 1) * w)`` with
    ``w = PANEL_SIZE[0] * dpi``, the top :data:`TITLE_FRACTION` of the height
    holds the titles, so panels can be compared by cropping.
    """
    import time

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t0 = time.perf_counter()
    v1 = check_verts(source[0], "source verts", allow_empty=False)
    f1 = check_faces(source[1], len(v1), "source faces", allow_empty=False)
    v2 = check_verts(target[0], "target verts", allow_empty=False)
    f2 = check_faces(target[1], len(v2), "target faces", allow_empty=False)

    colors_1 = texture_colors(v1, kind=texture, n_stripes=n_stripes)
    panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = [("source", v1, f1, colors_1)]
    named = ([("ground truth", gt_p2p_21)] if gt_p2p_21 is not None else []) + list(maps.items())
    for name, p2p in named:
        try:
            p = _check_map(p2p, len(v1), len(v2), what=f"map {name!r}")
        except ValueError as err:
            raise ValueError(str(err)) from None
        panels.append((str(name), v2, f2, colors_1[p]))

    pw, ph = PANEL_SIZE
    fig = Figure(figsize=(pw * len(panels), ph), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    n = len(panels)
    for k, (name, v, f, c) in enumerate(panels):
        ax = fig.add_axes((k / n, 0.0, 1.0 / n, 1.0 - TITLE_FRACTION), projection="3d")
        ax.set_facecolor("white")
        render_mesh(ax, v, f, c, view=view, up=up)
        fig.text((k + 0.5) / n, 1.0 - TITLE_FRACTION / 2.0, name, ha="center", va="center", fontsize=10)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor="white")
    log.info("wrote %s (%d panels, %d/%d source/target vertices) in %.2fs",
             path, n, len(v1), len(v2), time.perf_counter() - t0)
