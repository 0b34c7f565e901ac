"""Shared fixtures: small analytic meshes and the optional shared benchmark data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from helpers import deformed_sphere

from surfmnet.specs import GeodesicsSpec, PreprocessSpec
from surfmnet.workflow.stages import build_cache, compute_geodesics, compute_spectral, prepare_mesh

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SURFMNET_SHARED_DATA", REPO.parent / "shared" / "data"))


def shared_path(*parts: str) -> Path:
    """Path under ../shared/data; skips the test when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared benchmark data not available ({path})")
    return path


def grid_rectangle(a: float, b: float, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated rectangle [0,a] x [0,b] in the z=0 plane, alternating diagonals."""
    xs, ys = np.linspace(0, a, nx + 1), np.linspace(0, b, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    verts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    faces = []
    for i in range(nx):
        for j in range(ny):
            v00, v10, v01, v11 = idx[i, j], idx[i + 1, j], idx[i, j + 1], idx[i + 1, j + 1]
            if (i + j) % 2:
                faces += [[v00, v10, v11], [v00, v11, v01]]
            else:
                faces += [[v00, v10, v01], [v10, v11, v01]]
    return verts, np.asarray(faces, dtype=np.int64)


@pytest.fixture
def sphere():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=4)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="session")
def fine_sphere() -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere, 5 subdivisions (10242 vertices)."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=5)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="session")
def fine_sphere_remeshed(fine_sphere):
    """`fine_sphere` remeshed isotropically to about 1500 vertices."""
    from surfmnet.geometry.remesh import remesh

    return remesh(*fine_sphere, target_vertices=1500)


@pytest.fixture(scope="session")
def faust_remeshed_here():
    """FAUST tr_reg_000 (shared data; skips without it) and its pymeshlab remeshing to 5000 vertices."""
    import trimesh

    from surfmnet.geometry.remesh import remesh

    m = trimesh.load(shared_path("FAUST", "off", "tr_reg_000.off"), process=False)
    v, f = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    return v, f, remesh(v, f, target_vertices=5000)


@pytest.fixture(scope="session")
def creature_template():
    """The synthetic creature's template mesh (vertices, faces)."""
    from surfmnet.workflow.synthetic import make_template

    return make_template()


@pytest.fixture(scope="session")
def creature_samples():
    """The template's farthest-point samples (the ground-truth points of every synthetic shape)."""
    from surfmnet.workflow.synthetic import template_samples

    return template_samples()


def write_off(path: Path, verts: np.ndarray, faces: np.ndarray) -> Path:
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(verts)} {len(faces)} 0\n")
        for v in verts:
            fh.write(" ".join(repr(float(x)) for x in v) + "\n")
        for f in faces:
            fh.write("3 " + " ".join(str(int(i)) for i in f) + "\n")
    return path


# spectral fixtures: a deformed sphere and a permuted copy with known ground truth


@pytest.fixture(scope="module")
def perm_pair():
    """Shape 1 and shape 2 = a vertex permutation of shape 1 with eigenvector sign flips.

    Ground truth: p2p_21 = perm and C_12 = C_21 = diag(signs).
    """
    rng = np.random.default_rng(0)
    v, f, evals, evecs, mass = deformed_sphere()
    V, K = evecs.shape
    perm = rng.permutation(V)
    signs = rng.choice([-1.0, 1.0], size=K)
    # smooth-ish and random descriptors: coordinates, products, plus noise channels
    feats = np.concatenate([v, v**2, v[:, [0]] * v[:, [1]], rng.standard_normal((V, 41))], axis=1)  # (V, 48)
    return dict(
        evecs_1=evecs, mass_1=mass, evals_1=evals, feats_1=feats,
        evecs_2=evecs[perm] * signs, mass_2=mass[perm], evals_2=evals.copy(), feats_2=feats[perm],
        perm=perm, signs=signs,
    )



@pytest.fixture(scope="module")
def pair():
    """Shape 2 = vertex permutation of shape 1, eigenvectors with random sign flips.

    Ground truth p2p_21 = perm, C_12 = diag(signs).
    """
    rng = np.random.default_rng(0)
    v, _, evals, evecs, mass = deformed_sphere(k=40)
    V, K = evecs.shape
    perm = rng.permutation(V)
    signs = rng.choice([-1.0, 1.0], size=K)
    return dict(v=v, evals=evals, evecs_1=evecs, mass_1=mass, evecs_2=evecs[perm] * signs,
                mass_2=mass[perm], perm=perm, signs=signs, rng=rng)


# the synthetic training data shared by the training and CLI tests
N_SHAPES, TEST = 6, ("shape_004", "shape_005")


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """Caches for 6 synthetic shapes (~600 vertices) and geodesics for the 2 test shapes."""
    from surfmnet.workflow.synthetic import make_shape, write_shape

    root = tmp_path_factory.mktemp("synthetic")
    caches, geodesics = {}, {}
    for i in range(N_SHAPES):
        name = f"shape_{i:03d}"
        verts, faces, corres = make_shape(i, n_vertices=600, seed=0)
        write_shape(root / "data", name, verts, faces, corres)
        mesh_h5, spec_h5, cache_h5 = (root / f"{name}.{kind}.h5" for kind in ("mesh", "spectral", "cache"))
        prepare_mesh(root / "data" / "off" / f"{name}.off", mesh_h5, dataset="synthetic", shape=name,
                     ground_truth="vts", gt_path=root / "data" / "corres" / f"{name}.vts", laplacian="cotan")
        compute_spectral(mesh_h5, spec_h5, k=40, laplacian="cotan")
        build_cache(mesh_h5, spec_h5, cache_h5, PreprocessSpec(shot_radius=0.15))  # ~600 vertices per unit area
        caches[name] = cache_h5
        if name in TEST:
            geodesics[name] = root / f"{name}.geod.h5"
            compute_geodesics(mesh_h5, geodesics[name], GeodesicsSpec(method="heat"))
    return root, caches, geodesics

