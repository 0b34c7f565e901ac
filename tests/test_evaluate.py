"""The geodesic-error metric on known maps, curves, and the report tables."""

import numpy as np
import pytest
from conftest import grid_rectangle

from surfmnet.methods import parse_method
from surfmnet.metrics import geodesic_error, summarise_errors
from surfmnet.report import build_table, error_curve, paper_results


@pytest.fixture(scope="module")
def unit_square():
    from scipy.spatial.distance import cdist

    verts, faces = grid_rectangle(1.0, 1.0, 20, 20)  # unit area, spacing 0.05
    # geodesics on a flat convex domain are straight lines: the exact answer, independent of any solver
    return verts, faces, cdist(verts, verts)


def test_identity_map_has_zero_error(unit_square):
    verts, faces, dist = unit_square
    corres = np.arange(len(verts))
    errors = geodesic_error(dist, np.arange(len(verts)), corres, corres, area_2=1.0)
    assert np.all(errors == 0)


def test_known_offset_gives_the_known_error(unit_square):
    verts, faces, dist = unit_square
    # every source vertex maps to the vertex 3 grid steps further along x (clamped to the grid)
    n = 21
    idx = np.arange(len(verts)).reshape(n, n)
    shifted = np.minimum(np.arange(n) + 3, n - 1)
    p2p_12 = idx[shifted, :].ravel()
    interior = idx[: n - 3, :].ravel()  # points whose shift stays on the grid
    errors = geodesic_error(dist, p2p_12, interior, interior, area_2=1.0)
    np.testing.assert_allclose(errors, 0.15, rtol=1e-12)  # 3 steps x 0.05, along a straight line
    # scaling the target by s scales geodesics by s and sqrt(area) by s: the error is unchanged
    s = 2.5
    errors_scaled = geodesic_error(dist * s, p2p_12, interior, interior, area_2=s**2)
    np.testing.assert_allclose(errors_scaled, errors)


def test_summary_and_curve():
    errors = np.array([0.0, 0.1, 0.2, 0.3])
    stats = summarise_errors(errors)
    assert stats["mean"] == pytest.approx(0.15) and stats["max"] == 0.3
    assert stats["p95"] == pytest.approx(np.percentile(errors, 95))
    curve = error_curve(errors, np.array([0.0, 0.05, 0.1, 0.25, 0.3]))
    np.testing.assert_allclose(curve, [0.25, 0.25, 0.5, 0.75, 1.0])


def test_mismatched_ground_truth_lengths_are_rejected():
    with pytest.raises(ValueError, match="lengths differ"):
        geodesic_error(np.zeros((3, 3)), np.arange(3), np.arange(3), np.arange(2))


def test_method_names():
    sub_icp = parse_method("surfmnet_sub_icp")
    assert sub_icp["setting"] == "sub" and sub_icp["refine"] == "icp" and sub_icp["model"] == "surfmnet_sub"
    assert parse_method("surfmnet_all")["refine"] is None
    basic = parse_method("fmap_basic_zo")
    assert basic["model"] is None and basic["optimise"] and basic["refine"] == "zo"
    opt = parse_method("fmap_ours_opt_all")
    assert opt["model"] == "surfmnet_all" and opt["optimise"]
    assert parse_method("fmnet_icp")["model"] == "fmnet"
    for bad in ("surfmnet_most", "fmap_basic_icp_zo", "fmnet_sub"):
        with pytest.raises(ValueError, match="unknown method"):
            parse_method(bad)


def test_table_puts_ours_beside_the_paper():
    paper = paper_results()
    table = build_table("faust_remeshed", {"surfmnet_all": {"mean": 0.03712, "p95": 0.1, "max": 1.0}}, paper)
    assert "| surfmnet_all | 37.12 | 100.00 | 1000.00 | 18.56 | 50.25 | 1156.30 | 2.0x the paper's error |" in table
    assert "no published numbers" in build_table("synthetic", {}, paper)


def test_paper_table_lists_every_published_row():
    from surfmnet.report import build_paper_table

    paper = paper_results()
    table = build_paper_table("faust_remeshed", {"surfmnet_sub": {"mean": 0.05, "p95": 0.2, "max": 1.0},
                                                 "surfmnet_sub_zo": {"mean": 0.02, "p95": 0.05, "max": 0.9}}, paper)
    assert "| SURFMNet Subset | 92.09 / 493.60 / 1279.40 | surfmnet_sub | 50.00 / 200.00 / 1000.00 | matches or beats" in table
    assert "| BCICP | 31.08 / 64.51 / 1149.90 | not implemented here (needs the authors' third-party code) |" in table
    assert "| FMNet + ICP | 47.53 / 237.30 / 1348.60 | implemented, not in `evaluate.methods` of this run |" in table
    assert "| (no published row) | – | surfmnet_sub_zo |" in table
