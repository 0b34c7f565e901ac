"""Loading, validation and normalisation: every bad input gets a clear, named error."""

import numpy as np
import pytest
import trimesh
from conftest import write_off

from surfmnet.errors import InputError
from surfmnet.geometry.mesh import (
    boundary_loops,
    find_mesh_files,
    genus,
    load_mesh,
    nonmanifold_problem,
    normalise,
    read_vts,
    remap_corres,
    surface_area,
    topology_mismatch,
    write_vts,
)


@pytest.fixture
def good_mesh():
    s = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(s.vertices), np.asarray(s.faces)


def _expect(path, match):
    with pytest.raises(InputError, match=match) as info:
        load_mesh(path)
    assert str(path) in str(info.value)
    return info.value


def test_good_off_ply_obj_round_trip(tmp_path, good_mesh):
    verts, faces = good_mesh
    write_off(tmp_path / "a.off", verts, faces)
    trimesh.Trimesh(verts, faces, process=False).export(tmp_path / "a.ply")
    trimesh.Trimesh(verts, faces, process=False).export(tmp_path / "a.obj")
    for ext in ("off", "ply", "obj"):
        m = load_mesh(tmp_path / f"a.{ext}")
        np.testing.assert_allclose(m.verts, verts, atol=1e-6)
        np.testing.assert_array_equal(m.faces, faces)


def test_missing_empty_and_wrong_extension(tmp_path):
    _expect(tmp_path / "nope.off", "does not exist")
    (tmp_path / "empty.off").write_text("")
    _expect(tmp_path / "empty.off", "empty")
    (tmp_path / "mesh.stl2").write_text("solid")
    _expect(tmp_path / "mesh.stl2", "unsupported extension")


def test_binary_garbage_and_truncated(tmp_path, good_mesh):
    (tmp_path / "garbage.off").write_bytes(bytes(range(256)) * 10)
    _expect(tmp_path / "garbage.off", "not a text OFF")
    (tmp_path / "garbage.ply").write_bytes(b"\x00\xff" * 100)
    _expect(tmp_path / "garbage.ply", "cannot be read|no triangle mesh")
    p = write_off(tmp_path / "t.off", *good_mesh)
    p.write_text("\n".join(p.read_text().splitlines()[:50]))
    _expect(p, "truncated")
    (tmp_path / "hdr.off").write_text("PLY\n1 2 3\n")
    _expect(tmp_path / "hdr.off", "not an OFF file")


def test_non_triangle_faces(tmp_path):
    (tmp_path / "quad.off").write_text("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    _expect(tmp_path / "quad.off", "face 0 has 4 vertices")


def test_nan_and_inf_coordinates(tmp_path, good_mesh):
    verts, faces = good_mesh
    for bad in (np.nan, np.inf):
        v = verts.copy()
        v[7, 1] = bad
        _expect(write_off(tmp_path / f"bad{bad}.off", v, faces), "vertex 7 has a NaN or infinite")


def test_degenerate_and_zero_area_faces(tmp_path, good_mesh):
    verts, faces = good_mesh
    f = faces.copy()
    f[3] = [f[3, 0], f[3, 0], f[3, 1]]
    _expect(write_off(tmp_path / "rep.off", verts, f), "degenerate face")
    v = verts.copy()
    a, b, c = faces[5]
    v[c] = 0.5 * (v[a] + v[b])  # collinear corner: zero area
    _expect(write_off(tmp_path / "zero.off", v, faces), "zero-area face")


def test_out_of_range_face_index(tmp_path, good_mesh):
    verts, faces = good_mesh
    f = faces.copy()
    f[0, 0] = len(verts) + 5
    _expect(write_off(tmp_path / "oor.off", verts, f), "out of range")


def test_isolated_vertices_are_dropped_and_ground_truth_remapped(tmp_path, good_mesh):
    verts, faces = good_mesh
    v = np.vstack([verts[:10], [[9.0, 9.0, 9.0]], verts[10:]])
    f = np.where(faces >= 10, faces + 1, faces)
    m = load_mesh(write_off(tmp_path / "iso.off", v, f))
    assert len(m.verts) == len(verts)
    np.testing.assert_allclose(m.verts, verts)
    assert m.n_file_vertices == len(verts) + 1
    np.testing.assert_array_equal(remap_corres(np.array([0, 11, 12]), m.kept_vertices, m.n_file_vertices, "x"),
                                  [0, 10, 11])
    with pytest.raises(InputError, match="unreferenced"):
        remap_corres(np.array([10]), m.kept_vertices, m.n_file_vertices, "x")


def test_several_components(tmp_path, good_mesh):
    verts, faces = good_mesh
    v = np.vstack([verts, verts + 5.0])
    f = np.vstack([faces, faces + len(verts)])
    _expect(write_off(tmp_path / "two.off", v, f), "2 connected components")
    assert len(load_mesh(tmp_path / "two.off", allow_multiple_components=True).verts) == 2 * len(verts)


def test_non_manifold_edge(tmp_path, good_mesh):
    verts, faces = good_mesh
    a, b, _ = faces[0]
    v = np.vstack([verts, [[3.0, 3.0, 3.0]]])
    f = np.vstack([faces, [[a, b, len(verts)]]])  # a third face on edge (a, b)
    _expect(write_off(tmp_path / "nm.off", v, f), "non-manifold")
    load_mesh(tmp_path / "nm.off", allow_nonmanifold=True)
    edge = sorted([int(a), int(b)])
    assert nonmanifold_problem(f) == f"non-manifold: 1 edge(s) shared by more than two faces (first: vertices {edge})"
    assert nonmanifold_problem(faces) is None


def test_normalise_unit_area_and_centred(good_mesh):
    verts, faces = good_mesh
    rng = np.random.default_rng(1)
    moved = verts * 3.7 + rng.normal(size=3)
    v, centre, scale = normalise(moved, faces)
    assert abs(surface_area(v, faces) - 1.0) < 1e-12
    np.testing.assert_allclose(v * scale + centre, moved)
    assert abs(scale**2 - surface_area(moved, faces)) < 1e-9


def test_vts_round_trip_and_errors(tmp_path):
    p = tmp_path / "a.vts"
    write_vts(p, np.array([0, 4, 2]))
    assert p.read_text().split() == ["1", "5", "3"]
    np.testing.assert_array_equal(read_vts(p, n_verts=5, n_points=3), [0, 4, 2])
    with pytest.raises(InputError, match="out of range"):
        read_vts(p, n_verts=4)
    with pytest.raises(InputError, match="expected 4"):
        read_vts(p, n_points=4)
    (tmp_path / "z.vts").write_text("0\n1\n")
    with pytest.raises(InputError, match="1-based"):
        read_vts(tmp_path / "z.vts")
    (tmp_path / "x.vts").write_text("1\nfoo\n")
    with pytest.raises(InputError, match="integer"):
        read_vts(tmp_path / "x.vts")
    (tmp_path / "e.vts").write_text("")
    with pytest.raises(InputError, match="empty"):
        read_vts(tmp_path / "e.vts")


def test_find_mesh_files(tmp_path, good_mesh):
    (tmp_path / "off").mkdir()
    write_off(tmp_path / "off" / "b.off", *good_mesh)
    write_off(tmp_path / "off" / "a.off", *good_mesh)
    (tmp_path / "off" / "notes.txt").write_text("x")
    assert list(find_mesh_files(tmp_path)) == ["a", "b"]
    assert find_mesh_files(tmp_path / "missing") == {}


def test_genus_of_sphere_torus_and_an_open_surface():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=32, minor_sections=16)
    assert trimesh.Trimesh(torus.vertices, torus.faces).euler_number == 0  # trimesh's own count agrees
    assert genus(sphere.faces) == 0
    assert genus(torus.faces) == 1
    assert genus(np.random.default_rng(0).permutation(len(torus.vertices))[torus.faces]) == 1  # vertex order
    assert boundary_loops(sphere.faces) == boundary_loops(torus.faces) == 0


def _far_faces(mesh: trimesh.Trimesh, n: int) -> list[int]:
    """n faces of ``mesh`` that share no vertex (greedy), so removing them opens n separate holes."""
    chosen, used = [], set()
    for i, face in enumerate(mesh.faces):
        if not used & set(face):
            chosen.append(i)
            used |= set(face)
        if len(chosen) == n:
            return chosen
    raise AssertionError("not enough separate faces")


@pytest.mark.parametrize("holes", [1, 2, 3])
def test_genus_and_boundary_loops_of_surfaces_with_holes(holes):
    """Removing faces that share no vertex opens one boundary loop each and keeps the genus
    (V - E + F = 2 - 2g - b): a sphere becomes a disc, an annulus, a pair of pants."""
    for mesh, g in ((trimesh.creation.icosphere(subdivisions=2), 0),
                    (trimesh.creation.torus(major_radius=1.0, minor_radius=0.3), 1)):
        faces = np.delete(mesh.faces, _far_faces(mesh, holes), axis=0)
        assert boundary_loops(faces) == holes
        assert genus(faces) == g


def test_genus_refuses_what_is_not_one_orientable_surface():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    two = np.concatenate([sphere.faces, sphere.faces + len(sphere.vertices)])  # two spheres: Euler characteristic 4
    with pytest.raises(ValueError, match="one component"):
        genus(two)


def test_topology_mismatch_names_both_shapes_only_when_they_differ():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    shuffled = np.random.default_rng(1).permutation(len(sphere.vertices))[sphere.faces]
    assert topology_mismatch("a.off", sphere.faces, "b.off", shuffled) is None  # vertex order is not topology
    note = topology_mismatch("a.off", sphere.faces, "b.off", torus.faces)
    assert "a.off has genus 0" in note and "b.off genus 1" in note
    disc = np.delete(sphere.faces, 0, axis=0)
    assert "b.off genus 0 and 1 boundary loops" in topology_mismatch("a.off", sphere.faces, "b.off", disc)
