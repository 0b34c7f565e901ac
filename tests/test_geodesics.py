"""Geodesic distances against great-circle distances on a sphere."""

import numpy as np
import pytest

from surfmnet.geometry.geodesics import geodesic_distances


@pytest.mark.parametrize("method,tol", [("heat", 0.02), ("fmm", 0.02)])
def test_sphere_great_circle(sphere, method, tol):
    verts, faces = sphere
    unit = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    sources = [0, 17, 400, 1234]
    dist = geodesic_distances(verts, faces, sources=sources, method=method)
    great_circle = np.arccos(np.clip(unit[sources] @ unit.T, -1, 1))
    # relative to the half circumference (pi): within a few percent everywhere
    assert np.abs(dist - great_circle).max() < tol * np.pi
    assert np.abs(dist - great_circle).mean() < tol / 2 * np.pi


def test_all_pairs_matrix_is_symmetric_with_zero_diagonal():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=2)
    dist = geodesic_distances(s.vertices, s.faces, method="heat")
    assert dist.shape == (len(s.vertices),) * 2
    np.testing.assert_allclose(dist, dist.T)
    assert np.all(np.diag(dist) == 0)
    # triangle inequality holds approximately
    i, j, k = 3, 50, 120
    assert dist[i, k] <= dist[i, j] + dist[j, k] + 1e-2


def test_unknown_method_is_rejected(sphere):
    with pytest.raises(ValueError, match="unknown geodesic method"):
        geodesic_distances(*sphere, sources=[0], method="bogus")


def test_dijkstra_is_exact_on_a_grid_graph_and_over_estimates_a_sphere(sphere):
    from conftest import grid_rectangle

    # on a unit grid, edge paths from a corner: exact along the edges of the boundary, never below
    # the straight line, and through a cell's diagonal where there is one
    verts, faces = grid_rectangle(6.0, 4.0, 6, 4)
    dist = geodesic_distances(verts, faces, sources=[0], method="dijkstra")[0]
    x, y = verts[:, 0], verts[:, 1]
    on_axis = y == 0
    np.testing.assert_allclose(dist[on_axis], x[on_axis], atol=1e-12)
    assert np.all(dist >= np.hypot(x, y) - 1e-9)
    # cell (0, 0) is cut from (1, 0) to (0, 1), so (1, 1) is 2 away; cell (1, 0) from (1, 0) to (2, 1)
    at = lambda px, py: int(np.argmin(np.hypot(x - px, y - py)))  # noqa: E731
    assert dist[at(1, 1)] == pytest.approx(2.0) and dist[at(2, 1)] == pytest.approx(1 + np.sqrt(2))
    # on a sphere: never below the great circle, a few percent above it
    verts, faces = sphere
    unit = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    d = geodesic_distances(verts, faces, sources=[0, 400], method="dijkstra")
    great_circle = np.arccos(np.clip(unit[[0, 400]] @ unit.T, -1, 1))
    assert np.all(d >= great_circle * 0.999 - 1e-9)
    assert np.abs(d - great_circle).max() < 0.1 * np.pi


# subdivisions, exact (tvb-gdist), vertex order


def icosphere(level):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=level)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def great_circle(verts, sources):
    unit = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    return np.arccos(np.clip(unit[sources] @ unit.T, -1, 1))


def mean_edge(verts, faces):
    return float(np.linalg.norm(verts[faces[:, 0]] - verts[faces[:, 1]], axis=1).mean())


def test_subdivided_heat_is_closer_to_the_great_circle_at_short_range():
    verts, faces = icosphere(3)
    sources = [0, 17, 100, 333]
    gc = great_circle(verts, sources)
    short = (gc > 0.5 * mean_edge(verts, faces)) & (gc < 4 * mean_edge(verts, faces))  # within about four edges
    bias = {k: np.abs(geodesic_distances(verts, faces, sources, method="heat", subdivisions=k)[short] / gc[short] - 1).mean()
            for k in (0, 1, 2)}
    # the heat method's smoothing shrinks with the edge length it is solved on
    assert bias[1] < 0.75 * bias[0] and bias[2] < 0.75 * bias[1]
    # fast marching over-estimates short distances; one subdivision reduces that too
    fmm = {k: geodesic_distances(verts, faces, sources, method="fmm", subdivisions=k)[short] / gc[short] for k in (0, 1)}
    assert np.abs(fmm[1] - 1).mean() < 0.8 * np.abs(fmm[0] - 1).mean()


@pytest.mark.parametrize("method", ["heat", "fmm"])
def test_subdivisions_keep_the_original_vertices_matrix(method):
    verts, faces = icosphere(2)
    n = len(verts)
    full = geodesic_distances(verts, faces, method=method, subdivisions=1)
    assert full.shape == (n, n)
    np.testing.assert_allclose(full, full.T)
    assert np.all(np.diag(full) == 0)
    rows = geodesic_distances(verts, faces, sources=[5, 7], method=method, subdivisions=1)
    assert rows.shape == (2, n)
    # the same surface: close to the unsubdivided distances, and not the same numbers
    plain = geodesic_distances(verts, faces, sources=[5, 7], method=method)
    assert np.abs(rows - plain).max() < 0.1 and np.abs(rows - plain).max() > 1e-6


def test_subdivisions_are_refused_where_they_change_nothing():
    verts, faces = icosphere(1)
    for method in ("exact", "dijkstra"):
        with pytest.raises(ValueError, match="takes no subdivisions"):
            geodesic_distances(verts, faces, sources=[0], method=method, subdivisions=1)
    with pytest.raises(ValueError, match=">= 0"):
        geodesic_distances(verts, faces, sources=[0], method="heat", subdivisions=-1)


def test_subdivide_midpoints_keeps_vertices_first_and_the_area():
    import trimesh

    from surfmnet.geometry.geodesics import subdivide_midpoints

    verts, faces = icosphere(1)
    fine_v, fine_f = subdivide_midpoints(verts, faces, 2)
    np.testing.assert_array_equal(fine_v[: len(verts)], verts)
    assert len(fine_f) == 16 * len(faces)
    area = lambda v, f: trimesh.Trimesh(v, f, process=False).area  # noqa: E731
    assert area(fine_v, fine_f) == pytest.approx(area(verts, faces), rel=1e-12)


def test_exact_matches_great_circles_and_is_symmetric():
    verts, faces = icosphere(3)
    sources = list(range(0, len(verts), 40))
    dist = geodesic_distances(verts, faces, sources=sources, method="exact")
    gc = great_circle(verts, sources)
    far = gc > 0.5 * mean_edge(verts, faces)  # not the sources (arccos leaves them ~1e-8 from 0)
    # the inscribed polyhedron is slightly shorter than the sphere: a fraction of a percent
    ratio = dist[far] / gc[far]
    assert np.all(ratio < 1 + 1e-9) and ratio.min() > 0.99
    assert np.all(dist[np.arange(len(sources)), sources] == 0)
    # better than the approximate methods on the same mesh
    for method in ("heat", "fmm"):
        approx = geodesic_distances(verts, faces, sources=sources, method=method)
        assert np.abs(dist - gc).max() < 0.5 * np.abs(approx - gc).max()
    # explicit sources are not symmetrised: symmetry is the solver's own
    square = geodesic_distances(verts, faces, sources=sources, method="exact")[:, sources]
    np.testing.assert_allclose(square, square.T, atol=1e-9)


def test_exact_names_the_missing_package(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "gdist", None)
    with pytest.raises(ImportError, match=r"tvb-gdist.*pip install"):
        geodesic_distances(*icosphere(1), sources=[0], method="exact")


@pytest.mark.parametrize("method,subdivisions", [("heat", 0), ("heat", 1), ("fmm", 0), ("fmm", 1), ("dijkstra", 0),
                                                 ("exact", 0), ("hybrid", 0)])
def test_distances_permute_with_the_vertices(method, subdivisions):
    verts, faces = icosphere(2)
    perm = np.random.default_rng(0).permutation(len(verts))  # new vertex i is old vertex perm[i]
    inverse = np.argsort(perm)
    new_verts, new_faces = verts[perm], inverse[faces]
    sources = [0, 11, 99]
    kw = {"method": method, "subdivisions": subdivisions, "radius": 0.3}
    old = geodesic_distances(verts, faces, sources=perm[sources], **kw)
    new = geodesic_distances(new_verts, new_faces, sources=sources, **kw)
    np.testing.assert_allclose(new, old[:, perm], atol=1e-8)


def test_compute_geodesics_records_method_and_subdivisions(tmp_path):
    import json

    from surfmnet.cache import read_h5, write_h5
    from surfmnet.specs import GeodesicsSpec
    from surfmnet.workflow.stages import FORMAT_VERSION, compute_geodesics

    verts, faces = icosphere(1)
    write_h5(tmp_path / "mesh.h5", {"verts": verts, "faces": faces}, {"format_version": FORMAT_VERSION, "shape": "ico"})
    compute_geodesics(tmp_path / "mesh.h5", tmp_path / "geod.h5", GeodesicsSpec(method="fmm", subdivisions=1))
    data, attrs = read_h5(tmp_path / "geod.h5")
    params = attrs["params"] if isinstance(attrs["params"], dict) else json.loads(attrs["params"])
    assert params == {"method": "fmm", "subdivisions": 1}
    assert data["dist"].shape == (len(verts), len(verts))


def test_pair_distances_are_the_matrix_entries():
    from surfmnet.geometry.geodesics import distance_function, pair_distances

    verts, faces = icosphere(2)
    sources, targets = np.array([3, 3, 40, 7, 40]), np.array([10, 3, 0, 150, 41])
    full = geodesic_distances(verts, faces, sources=np.unique(sources), method="fmm")
    rows = {s: r for s, r in zip(np.unique(sources), full)}
    expected = [rows[s][t] for s, t in zip(sources, targets)]
    np.testing.assert_allclose(pair_distances(distance_function(verts, faces, "fmm"), sources, targets), expected)
    with pytest.raises(ValueError, match="differ in shape"):
        pair_distances(distance_function(verts, faces, "fmm"), sources, targets[:2])


def bumpy_sphere(level=3):
    """An icosphere with an off-centre bump: no symmetry for errors to cancel on."""
    verts, faces = icosphere(level)
    x, y, _ = verts.T
    return verts * (1 + 0.3 * np.exp(-6 * ((x - 0.5) ** 2 + (y - 0.2) ** 2)))[:, None], faces


def test_hybrid_is_exact_near_the_source_and_heat_far_from_it():
    verts, faces = bumpy_sphere()
    sources, radius = [0, 17, 300], 0.5
    exact = geodesic_distances(verts, faces, sources=sources, method="exact")
    heat = geodesic_distances(verts, faces, sources=sources, method="heat")
    hybrid = geodesic_distances(verts, faces, sources=sources, method="hybrid", radius=radius)
    near = exact < 0.5 * radius  # inside every patch's proven-global zone (patch edge: 1.2 radius less an edge or two)
    assert near.sum() > 3 * len(sources) and not np.allclose(heat[near], exact[near], rtol=1e-3)
    np.testing.assert_allclose(hybrid[near], exact[near], rtol=1e-9, atol=1e-12)
    far = exact > 1.5 * radius
    np.testing.assert_array_equal(hybrid[far], heat[far])
    # in between, every value is either the exact one or the heat one
    assert np.all(np.isclose(hybrid, exact, rtol=1e-9, atol=1e-12) | (hybrid == heat))


def test_hybrid_patch_distances_are_never_claimed_beyond_the_proven_zone():
    from surfmnet.geometry.geodesics import patch_exact

    verts, faces = bumpy_sphere()
    exact = geodesic_distances(verts, faces, sources=[5], method="exact")[0]
    # a patch shaped so that paths around its edge are longer: every claimed vertex must be exact
    inside = exact < 0.7
    claimed, dist = patch_exact(verts, faces, 5, inside)
    assert 10 < len(claimed) < inside.sum()
    np.testing.assert_allclose(dist, exact[claimed], rtol=1e-9, atol=1e-12)
    assert dist.max() <= 0.7


def test_hybrid_reads_short_great_circles_better_than_heat():
    verts, faces = icosphere(4)
    sources = [0, 100, 1000]
    truth = great_circle(verts, sources)
    short = (truth > 0) & (truth < 4 * mean_edge(verts, faces))
    err = {m: np.abs(geodesic_distances(verts, faces, sources=sources, method=m, radius=0.3)[short] / truth[short] - 1).mean()
           for m in ("heat", "hybrid")}
    assert err["hybrid"] < 0.5 * err["heat"], err


def test_hybrid_on_a_non_manifold_mesh_keeps_exact_distances_away_from_the_bad_edge():
    """A fin on one edge (three faces on it) would corrupt MMP's memory: the exact patches leave out that
    edge's faces, so elsewhere the distances are the clean mesh's exact ones, and near it the heat ones."""
    from helpers import with_fin

    verts, faces = bumpy_sphere()
    fin_verts, fin_faces = with_fin(verts, faces)
    a = int(faces[0, 0])
    exact_a = geodesic_distances(verts, faces, sources=[a], method="exact")[0]
    sources, radius = [a, *np.argsort(exact_a)[-2:].tolist()], 0.5  # on the bad edge, and far from it
    exact = geodesic_distances(verts, faces, sources=sources, method="exact")
    heat = geodesic_distances(fin_verts, fin_faces, sources=sources, method="heat")[:, :len(verts)]
    hybrid = geodesic_distances(fin_verts, fin_faces, sources=sources, method="hybrid", radius=radius)
    assert np.all(np.isfinite(hybrid))
    hybrid = hybrid[:, :len(verts)]
    near = exact < 0.5 * radius
    np.testing.assert_allclose(hybrid[1:][near[1:]], exact[1:][near[1:]], rtol=1e-9, atol=1e-12)
    assert not np.allclose(heat[1:][near[1:]], exact[1:][near[1:]], rtol=1e-3)
    assert np.all(np.isclose(hybrid, exact, rtol=1e-9, atol=1e-12) | (hybrid == heat))


@pytest.mark.parametrize("method", ["exact", "fmm"])
def test_manifold_only_methods_name_the_file_and_the_bad_edge(method):
    from helpers import with_fin

    from surfmnet.errors import InputError

    verts, faces = with_fin(*bumpy_sphere())
    with pytest.raises(InputError, match=r"finned\.off: non-manifold: 1 edge.*'hybrid' or 'heat'"):
        geodesic_distances(verts, faces, sources=[0], method=method, source="finned.off")


def test_hybrid_needs_its_radius_and_every_call_names_its_method():
    verts, faces = icosphere(1)
    with pytest.raises(ValueError, match="radius"):
        geodesic_distances(verts, faces, sources=[0], method="hybrid")
    with pytest.raises(TypeError):
        geodesic_distances(verts, faces, [0], "heat")  # method is keyword-only, with no default


def test_the_exact_patch_is_the_sources_piece_only(monkeypatch):
    """A patch mask with an island away from the source (as heat distances can give near a thin
    gap): MMP runs on the source's piece alone, and the distances it keeps are the global ones."""
    from surfmnet.geometry import geodesics

    verts, faces = icosphere(3)
    source = 0
    antipode = int(np.argmin(verts @ verts[source]))
    exact = geodesic_distances(verts, faces, sources=[source, antipode], method="exact")
    inside = (exact[0] < 0.6) | (exact[1] < 0.4)  # the source's cap and an island around the antipode
    sizes = []
    real = geodesics.exact_distances

    def recording(v, f, i):
        sizes.append(len(v))
        return real(v, f, i)

    monkeypatch.setattr(geodesics, "exact_distances", recording)
    near, dist = geodesics.patch_exact(verts, faces, source, inside)
    cap = np.unique(faces[(exact[0] < 0.6)[faces].all(axis=1)])
    assert sizes == [len(cap)]  # the island's vertices never reach MMP
    assert len(near) > 10 and np.all(exact[0][near] < 0.6)
    np.testing.assert_allclose(dist, exact[0][near], atol=1e-9)


def test_a_vertex_mmp_does_not_reach_bounds_the_patch(monkeypatch):
    """MMP now and then leaves a vertex of a connected patch unreached (inf; FAUST 7k): that vertex
    keeps its heat distance, and so does every vertex the faces around it could shorten."""
    from surfmnet.geometry import geodesics

    verts, faces = icosphere(3)
    exact = geodesic_distances(verts, faces, sources=[0], method="exact")[0]
    inside = exact < 0.8
    near, _ = geodesics.patch_exact(verts, faces, 0, inside)
    lost = int(near[np.argsort(exact[near])[len(near) // 3]])  # a vertex well inside the claimed disc
    real = geodesics.exact_distances

    def losing(v, f, i):
        dist = real(v, f, i)
        dist[np.flatnonzero(np.all(np.isclose(v, verts[lost]), axis=1))] = np.inf
        return dist

    monkeypatch.setattr(geodesics, "exact_distances", losing)
    kept, dist = geodesics.patch_exact(verts, faces, 0, inside)
    assert lost not in kept and np.all(np.isfinite(dist))
    assert np.all(exact[kept] < exact[lost])  # nothing at or beyond the lost vertex is claimed
    np.testing.assert_allclose(dist, exact[kept], atol=1e-9)


def test_unreached_distances_name_the_file_method_and_source(monkeypatch):
    from surfmnet.errors import InputError
    from surfmnet.geometry import geodesics

    verts, faces = icosphere(1)
    solve = geodesics._solver(verts, faces, "heat")
    monkeypatch.setattr(geodesics, "_solver", lambda v, f, m: lambda i: np.where(np.arange(len(v)) == 3, np.inf, solve(i)))
    message = r"ico\.off: geodesics method 'heat' left 2 distance\(s\) unreached \(first from vertex 0"
    with pytest.raises(InputError, match=message):
        geodesic_distances(verts, faces, sources=[0, 5], method="heat", source="ico.off")
