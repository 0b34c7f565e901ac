"""Checks on the real benchmark data in ../shared/data (skipped when it is absent)."""

import numpy as np
import pytest
from conftest import shared_path


@pytest.mark.shared
def test_faust_r_pair_end_to_end(tmp_path):
    from surfmnet.cache import read_h5
    from surfmnet.evaluation.metrics import geodesic_error
    from surfmnet.fmap.convert import fmap_from_p2p, p2p_from_fmap
    from surfmnet.specs import GeodesicsSpec, PreprocessSpec
    from surfmnet.workflow.stages import build_cache, compute_geodesics, compute_spectral, prepare_mesh

    root = shared_path("FAUST_r")
    shapes = {}
    for name in ("tr_reg_080", "tr_reg_085"):
        mesh, spec, cache = (tmp_path / f"{name}.{k}.h5" for k in ("mesh", "spec", "cache"))
        prepare_mesh(root / "off" / f"{name}.off", mesh, dataset="faust_remeshed", shape=name, ground_truth="vts",
                     gt_path=root / "corres" / f"{name}.vts", laplacian="cotan")
        compute_spectral(mesh, spec, k=30, laplacian="cotan")
        build_cache(mesh, spec, cache, PreprocessSpec())
        shapes[name] = read_h5(cache)[0]
    compute_geodesics(tmp_path / "tr_reg_080.mesh.h5", tmp_path / "geod.h5", GeodesicsSpec())
    dist = read_h5(tmp_path / "geod.h5")[0]["dist"]
    a, b = shapes["tr_reg_080"], shapes["tr_reg_085"]
    assert abs(a["mass"].sum() - 1) < 1e-5 and a["shot"].shape == (len(a["verts"]), 352)
    # near-isometric shapes: close spectra
    np.testing.assert_allclose(a["evals"][1:30], b["evals"][1:30], rtol=0.1)
    ea, eb = a["evecs"].astype(float), b["evecs"].astype(float)
    # the ground-truth functional map recovers an accurate point map (the .vts are consistent)
    p2p_ba = -np.ones(len(eb), dtype=int)
    p2p_ba[b["corres"]] = a["corres"]
    known = p2p_ba >= 0
    C_ab = fmap_from_p2p(np.where(known, p2p_ba, 0), ea, eb, b["mass"] * known)
    err_gt = geodesic_error(dist, p2p_from_fmap(C_ab, ea, eb), b["corres"], a["corres"]).mean()
    assert err_gt < 0.05
    # raw SHOT alone, least squares at K=30: far better than chance (~0.5), far worse than ground truth
    A_a = ea.T @ (a["mass"][:, None] * a["shot"])
    A_b = eb.T @ (b["mass"][:, None] * b["shot"])
    C_ab = A_b @ np.linalg.pinv(A_a)  # argmin ||C A_a - A_b||
    err_shot = geodesic_error(dist, p2p_from_fmap(C_ab, ea, eb), b["corres"], a["corres"]).mean()
    assert err_gt < err_shot < 0.3
