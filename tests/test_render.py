"""Tests of surfmnet.evaluation.render: textures, colour transfer and headless transfer figures."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg
import numpy as np
import pytest
import trimesh

from surfmnet.evaluation import render
from surfmnet.evaluation.render import PANEL_SIZE, TITLE_FRACTION, render_transfer_figure, texture_colors, transfer_colors

DPI = 40                      # panels of exactly 100 x 140 pixels
PANEL_PX = int(round(PANEL_SIZE[0] * DPI))


def _sphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _standing_capsule() -> tuple[np.ndarray, np.ndarray]:
    """A capsule of height 3, radius 0.5, standing along +y."""
    m = trimesh.creation.capsule(height=2.0, radius=0.5, count=[16, 16])
    v = np.asarray(m.vertices, dtype=np.float64)[:, [0, 2, 1]] * [1.0, 1.0, -1.0]  # z-axis -> y-axis
    return v, np.asarray(m.faces, dtype=np.int64)


def _blob(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A bumpy, anisotropic, randomly rotated sphere (distinct principal axes)."""
    v, f = _sphere(3)
    rng = np.random.default_rng(seed)
    v = v * [2.0, 1.0, 0.6] * (1.0 + 0.05 * np.sin(5 * v[:, :1]))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return v @ q.T, f


def _panel(img: np.ndarray, k: int) -> np.ndarray:
    """Pixels of panel ``k`` below the title band."""
    top = int(np.ceil(TITLE_FRACTION * img.shape[0])) + 1
    return img[top:, k * PANEL_PX:(k + 1) * PANEL_PX]


def _ink_bbox(panel: np.ndarray) -> tuple[int, int]:
    """(height, width) in pixels of the non-white part of a panel."""
    ink = np.any(panel[..., :3] < 0.97, axis=-1)
    rows, cols = np.nonzero(ink)
    return int(rows.max() - rows.min() + 1), int(cols.max() - cols.min() + 1)


# --------------------------------------------------------------------------- texture_colors


@pytest.mark.parametrize("kind", ["stripes", "xyz"])
@pytest.mark.parametrize("mesh", [_blob, _sphere])
def test_texture_colors_range_shape_invariance(kind, mesh):
    v, _ = mesh()
    c = texture_colors(v, kind=kind)
    assert c.shape == (len(v), 3) and c.dtype == np.float64
    assert np.all(np.isfinite(c)) and c.min() >= 0.0 and c.max() <= 1.0
    assert c.std(axis=0).max() > 0.1, "texture is (nearly) constant"
    perm = np.random.default_rng(1).permutation(len(v))
    np.testing.assert_allclose(texture_colors(v[perm], kind=kind), c[perm], atol=1e-12)
    np.testing.assert_array_equal(texture_colors(v, kind=kind), c)


def test_texture_stripes_high_contrast_and_count():
    v, _ = _blob()
    lum = texture_colors(v, n_stripes=4).mean(axis=1)
    many = texture_colors(v, n_stripes=12)
    assert lum.max() - lum.min() > 0.5
    assert not np.allclose(many, texture_colors(v, n_stripes=4))


def test_texture_colors_rejects_bad_input():
    v, _ = _sphere(1)
    with pytest.raises(ValueError, match="kind"):
        texture_colors(v, kind="plaid")
    with pytest.raises(ValueError, match="n_stripes"):
        texture_colors(v, n_stripes=0)
    with pytest.raises(ValueError, match="verts"):
        texture_colors(v[:, :2])


# --------------------------------------------------------------------------- transfer_colors


def test_transfer_colors_identity_and_permutation():
    v, _ = _blob()
    c = texture_colors(v)
    np.testing.assert_array_equal(transfer_colors(c, np.arange(len(v))), c)
    perm = np.random.default_rng(2).permutation(len(v))
    np.testing.assert_array_equal(transfer_colors(c, perm), c[perm])
    # a many-to-one map onto fewer target vertices
    p2p = np.array([0, 0, 5, 3])
    np.testing.assert_array_equal(transfer_colors(c, p2p), c[[0, 0, 5, 3]])


@pytest.mark.parametrize("bad", [np.array([0, 1, 10]), np.array([-1, 0]), np.array([0.5, 1.0]),
                                 np.zeros((2, 2), dtype=int)])
def test_transfer_colors_rejects_bad_maps(bad):
    with pytest.raises(ValueError, match="p2p_21"):
        transfer_colors(np.zeros((10, 3)), bad)


# --------------------------------------------------------------------------- figures


def test_figure_is_valid_png_and_width_grows(tmp_path: Path):
    src, tgt = _blob(0), _blob(1)
    ident = np.arange(len(tgt[0]))
    small, large = tmp_path / "small.png", tmp_path / "sub" / "large.png"
    render_transfer_figure(small, src, tgt, {"A": ident}, dpi=DPI)
    render_transfer_figure(large, src, tgt, {"A": ident, "B": ident, "C": ident}, gt_p2p_21=ident, dpi=DPI)
    img_s, img_l = mpimg.imread(small), mpimg.imread(large)
    height = int(round(PANEL_SIZE[1] * DPI))
    assert img_s.shape[:2] == (height, 2 * PANEL_PX)
    assert img_l.shape[:2] == (height, 5 * PANEL_PX)
    for img in (img_s, img_l):
        assert img[..., :3].var() > 0
        for k in range(img.shape[1] // PANEL_PX):
            assert _panel(img, k)[..., :3].var() > 0, f"panel {k} is blank"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["large.png", "small.png", "sub"], "temp file left"


def test_identical_maps_give_identical_panels(tmp_path: Path):
    src, tgt = _blob(0), _blob(1)
    n2 = len(tgt[0])
    gt = np.arange(n2)
    rand = np.random.default_rng(3).integers(0, len(src[0]), n2)
    path = tmp_path / "fig.png"
    render_transfer_figure(path, src, tgt, {"method A": gt, "method B": gt.copy(), "random": rand},
                           gt_p2p_21=gt, dpi=DPI)
    img = mpimg.imread(path)
    source, truth, a, b, r = (_panel(img, k) for k in range(5))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, truth)
    assert np.abs(r - a).mean() > 0.01, "random map's panel should differ"
    assert np.abs(source - a).mean() > 0.0, "different shapes should render differently"


def test_default_view_shows_y_up_shape_standing(tmp_path: Path):
    v, f = _standing_capsule()
    ident = np.arange(len(v))
    render_transfer_figure(tmp_path / "y.png", (v, f), (v, f), {"id": ident}, dpi=DPI)
    h, w = _ink_bbox(_panel(mpimg.imread(tmp_path / "y.png"), 0))
    assert h > 2 * w, (h, w)
    # the same capsule lying along z, declared z-up, also stands; seen with y up it lies
    vz = v[:, [0, 2, 1]] * [1.0, -1.0, 1.0]
    render_transfer_figure(tmp_path / "z.png", (vz, f), (vz, f), {"id": ident}, dpi=DPI, up="z")
    h, w = _ink_bbox(_panel(mpimg.imread(tmp_path / "z.png"), 0))
    assert h > 2 * w, (h, w)
    render_transfer_figure(tmp_path / "side.png", (v, f), (v, f), {"id": ident}, dpi=DPI, view=(0.0, 0.0))
    render_transfer_figure(tmp_path / "top.png", (v, f), (v, f), {"id": ident}, dpi=DPI, view=(90.0, -90.0))
    h, w = _ink_bbox(_panel(mpimg.imread(tmp_path / "top.png"), 0))
    assert abs(h - w) <= 0.2 * max(h, w), "seen from the top a standing capsule is a disc"


@pytest.mark.parametrize("which", ["method", "gt"])
@pytest.mark.parametrize("problem", ["short", "too_large", "negative"])
def test_bad_maps_raise_naming_the_method(tmp_path: Path, which, problem):
    src, tgt = _sphere(1), _blob(1)
    n1, n2 = len(src[0]), len(tgt[0])
    bad = {"short": np.arange(n2 - 1) % n1,
           "too_large": np.full(n2, n1),
           "negative": np.full(n2, -1)}[problem]
    good = np.zeros(n2, dtype=int)
    path = tmp_path / "bad.png"
    if which == "method":
        with pytest.raises(ValueError, match="my-method"):
            render_transfer_figure(path, src, tgt, {"ok": good, "my-method": bad}, gt_p2p_21=good, dpi=DPI)
    else:
        with pytest.raises(ValueError, match="ground truth"):
            render_transfer_figure(path, src, tgt, {"ok": good}, gt_p2p_21=bad, dpi=DPI)
    assert not list(tmp_path.iterdir()), "nothing is written on failure"


def test_render_mesh_on_plain_subplot():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    v, f = _sphere(2)
    fig = Figure(figsize=(2, 2), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    render.render_mesh(ax, v, f, texture_colors(v, kind="xyz"), view=(20, 30), title="sphere")
    assert ax.get_title() == "sphere"
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())
    assert img[..., :3].std() > 0
    with pytest.raises(ValueError, match="vertex_colors"):
        render.render_mesh(ax, v, f, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="faces"):
        render.render_mesh(ax, v, f + len(v), texture_colors(v))
