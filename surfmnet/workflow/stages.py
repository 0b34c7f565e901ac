"""Per-shape preprocessing stages, one function per workflow rule (I/O at the edges).

Details: ``docs/design/workflow_stages.md``.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from surfmnet.cache import FORMAT_VERSION, file_sha256, read_h5, write_h5
from surfmnet.errors import InputError
from surfmnet.geometry.mesh import load_mesh, normalise, read_vts, remap_corres, surface_area
from surfmnet.specs import GeodesicsSpec, PreprocessSpec

logger = logging.getLogger(__name__)


def prepare_mesh(mesh_path: str | os.PathLike, out_path: str | os.PathLike, *, dataset: str, shape: str,
                 ground_truth: str = "none", gt_path: str | os.PathLike | None = None,
                 remesh_target: int | None = None, laplacian: str, seed: int = 0,
                 remesh_style: str | None = None) -> dict[str, Any]:
    """Load, validate, optionally remesh, and normalise one shape; carry its ground truth.

    The ground truth ``corres`` (N,) holds, for template point i, the 0-based vertex of
    this shape. ``vts``: read from ``gt_path``; ``identity``: vertex i is point i.
    """
    t0 = time.perf_counter()
    mesh = load_mesh(mesh_path, allow_nonmanifold=_accepts_nonmanifold(laplacian))
    verts, faces = mesh.verts, mesh.faces
    corres = None
    if ground_truth == "vts" and gt_path is not None:
        corres = read_vts(gt_path, n_verts=mesh.n_file_vertices)
        corres = remap_corres(corres, mesh.kept_vertices, mesh.n_file_vertices, gt_path)
    elif ground_truth == "identity":
        corres = remap_corres(np.arange(mesh.n_file_vertices), mesh.kept_vertices, mesh.n_file_vertices, mesh_path)
    area = surface_area(verts, faces)
    info: dict[str, Any] = {"n_file_vertices": mesh.n_file_vertices}
    if remesh_target:
        from surfmnet.geometry.remesh import remesh
        from surfmnet.geometry.transfer import carry_correspondence

        style = {"style": remesh_style} if remesh_style else {}
        new_verts, new_faces = remesh(verts, faces, int(remesh_target), seed=seed, **style)
        if corres is not None:
            corres = carry_correspondence(verts, faces, corres, new_verts, new_faces)
        logger.info("%s: remeshed (%s) %d -> %d vertices", shape, remesh_style or "default style", len(verts),
                    len(new_verts))
        verts, faces = new_verts, new_faces
    verts, centre, scale = normalise(verts, faces)
    datasets: dict[str, np.ndarray] = {"verts": verts, "faces": faces.astype(np.int32)}
    if corres is not None:
        datasets["corres"] = corres.astype(np.int64)
    attrs = {
        "format_version": FORMAT_VERSION, "dataset": dataset, "shape": shape,
        "source_file": str(mesh_path), "source_sha256": file_sha256(mesh_path),
        "area": area, "scale": scale, "centre": centre.tolist(),
        "params": {"ground_truth": ground_truth, "remesh_target": remesh_target, "laplacian": laplacian, "seed": seed,
                   **({"remesh_style": remesh_style} if remesh_target and remesh_style else {})},
        **info,
    }
    if gt_path is not None and corres is not None:
        attrs["gt_sha256"] = file_sha256(gt_path)
    write_h5(out_path, datasets, attrs, keep_float64=["verts"])
    seconds = time.perf_counter() - t0
    logger.info("%s: %d vertices, %d faces, area %.4g, %s ground truth (%.2fs)", shape, len(verts), len(faces),
                area, "no" if corres is None else f"{len(corres)}-point", seconds)
    return {"n_vertices": len(verts), "seconds": seconds}


def _accepts_nonmanifold(laplacian: str) -> bool:
    """Whether a mesh may keep non-manifold edges under the ``preprocess.laplacian`` choice (the
    schema and :func:`surfmnet.geometry.spectral.resolve_laplacian` check the choice itself; no
    import of the spectral module here, so editing it does not re-run this stage)."""
    return laplacian != "cotan"


def spectral_arrays(verts: np.ndarray, faces: np.ndarray, *, k: int, laplacian: str,
                    source: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Laplace–Beltrami mass (V,), eigenvalues (k,) and eigenvectors (V, k) in float64, and the
    Laplacian used (``laplacian: auto`` resolves per mesh); ``source`` names the mesh in errors."""
    from surfmnet.geometry.spectral import eigenbasis, resolve_laplacian
    from surfmnet.geometry.spectral import laplacian as build_laplacian

    kind = resolve_laplacian(laplacian, faces, source)
    if len(verts) <= k + 1:
        raise InputError(source, f"mesh has {len(verts)} vertices, too few for k={k} eigenpairs")
    L, mass = build_laplacian(verts, faces, kind=kind)
    evals, evecs = eigenbasis(L, mass, k)
    return mass, evals, evecs, kind


def descriptor_arrays(verts: np.ndarray, faces: np.ndarray, evals: np.ndarray, evecs: np.ndarray,
                      spec: PreprocessSpec) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Area-weighted vertex normals (V, 3), SHOT (V, 32 * bins), WKS and HKS of one shape under
    ``spec``'s descriptor fields, and the seconds each took."""
    from surfmnet.geometry.descriptors import hks, shot, vertex_normals, wks

    timings = {}
    t = time.perf_counter()
    normals = vertex_normals(verts, faces)
    shot_desc = shot(verts, faces, radius=spec.shot_radius, normals=normals, n_bins=spec.shot_bins)
    timings["shot"] = time.perf_counter() - t
    t = time.perf_counter()
    wks_desc = wks(evals, evecs, n_energies=spec.wks_energies)
    hks_desc = hks(evals, evecs, n_times=spec.hks_times)
    timings["wks_hks"] = time.perf_counter() - t
    return {"normals": normals, "shot": shot_desc, "wks": wks_desc, "hks": hks_desc}, timings


def compute_spectral(mesh_h5: str | os.PathLike, out_path: str | os.PathLike, *, k: int,
                     laplacian: str) -> dict[str, Any]:
    """Laplace–Beltrami operator and its first ``k`` eigenpairs, computed in float64.

    ``laplacian: auto`` records the Laplacian the mesh got as ``laplacian_used``."""
    t0 = time.perf_counter()
    data, attrs = read_h5(mesh_h5, ["verts", "faces"])
    faces = data["faces"].astype(np.int64)
    mass, evals, evecs, kind = spectral_arrays(data["verts"], faces, k=k, laplacian=laplacian,
                                               source=attrs.get("source_file", mesh_h5))
    write_h5(out_path, {"mass": mass, "evals": evals, "evecs": evecs},
             {"format_version": FORMAT_VERSION,
              "params": {"k": k, "laplacian": laplacian, **({"laplacian_used": kind} if laplacian == "auto" else {})}},
             keep_float64=["mass", "evals", "evecs"])
    seconds = time.perf_counter() - t0
    logger.info("%s: %d eigenpairs, lambda_1=%.4g, lambda_K=%.4g (%.2fs)", attrs.get("shape"), k, evals[1], evals[-1], seconds)
    return {"seconds": seconds}


def build_cache(mesh_h5: str | os.PathLike, spectral_h5: str | os.PathLike, out_path: str | os.PathLike,
                spec: PreprocessSpec) -> dict[str, Any]:
    """Descriptors (SHOT on area-weighted vertex normals, WKS, HKS; ``spec``'s descriptor fields) and the
    final per-shape cache, which records every preprocessing parameter (``params``: the mesh's and spectral
    files' records, so K and the Laplacian as computed, and ``spec``'s descriptor fields)."""
    t0 = time.perf_counter()
    mesh, mesh_attrs = read_h5(mesh_h5)
    spec_data, spec_attrs = read_h5(spectral_h5, ["mass", "evals", "evecs"])
    verts, faces = mesh["verts"], mesh["faces"].astype(np.int64)
    descriptors, timings = descriptor_arrays(verts, faces, spec_data["evals"], spec_data["evecs"], spec)
    datasets = {"verts": verts, "faces": mesh["faces"], "mass": spec_data["mass"], "evals": spec_data["evals"],
                "evecs": spec_data["evecs"], **descriptors}
    if "corres" in mesh:
        datasets["corres"] = mesh["corres"]
    params = {**mesh_attrs.get("params", {}), **spec_attrs.get("params", {}), **spec.descriptor_params()}
    attrs = {k: v for k, v in mesh_attrs.items() if k != "params"}
    attrs.update({"format_version": FORMAT_VERSION, "params": params})
    write_h5(out_path, datasets, attrs)
    seconds = time.perf_counter() - t0
    logger.info("%s: SHOT %.2fs, WKS+HKS %.2fs, cache written (%.2fs)", mesh_attrs.get("shape"), timings["shot"],
                timings["wks_hks"], seconds)
    return {"seconds": seconds, **timings}


def build_operators(cache_h5: str | os.PathLike, out_path: str | os.PathLike) -> dict[str, Any]:
    """The diffusion backbone's operators (tangent frames, gradient operators) of a cached shape,
    written beside the cache (which stays as it is, readable by every older reader)."""
    from surfmnet.cache import write_operators
    from surfmnet.geometry.operators import gradient_operators, tangent_frames

    t0 = time.perf_counter()
    data, attrs = read_h5(cache_h5, ["verts", "faces"])
    verts, faces = data["verts"].astype(np.float64), data["faces"].astype(np.int64)
    frames = tangent_frames(verts, faces)
    grad_x, grad_y = gradient_operators(verts, faces, frames)
    write_operators(out_path, grad_x, grad_y, frames, {"shape": attrs.get("shape", Path(cache_h5).stem)})
    seconds = time.perf_counter() - t0
    logger.info("%s: operators for %d vertices, %d gradient entries (%.2fs)", attrs.get("shape"), len(verts),
                grad_x.nnz, seconds)
    return {"seconds": seconds}


def compute_geodesics(mesh_h5: str | os.PathLike, out_path: str | os.PathLike, spec: GeodesicsSpec) -> dict[str, Any]:
    """All-pairs geodesic distances on the normalised mesh (units of sqrt(area) = 1), float32.

    ``spec.subdivisions`` rounds of midpoint subdivision are solved on, restricted to the mesh's own
    vertices (:func:`surfmnet.geometry.geodesics.distance_function`); ``spec.radius``: the hybrid
    method's exact neighbourhood (units of sqrt(area), the mesh being normalised). The file's
    ``params`` attribute records :meth:`GeodesicsSpec.params`.
    """
    from surfmnet.geometry.geodesics import geodesic_distances

    t0 = time.perf_counter()
    data, attrs = read_h5(mesh_h5, ["verts", "faces"])
    dist = geodesic_distances(data["verts"], data["faces"].astype(np.int64), method=spec.method, progress=True,
                              subdivisions=spec.subdivisions, radius=spec.radius,
                              source=attrs.get("source_file", str(mesh_h5)))
    write_h5(out_path, {"dist": dist}, {"format_version": FORMAT_VERSION, "shape": attrs.get("shape"),
                                        "params": spec.params()})
    seconds = time.perf_counter() - t0
    logger.info("%s: %dx%d geodesic matrix (%s, %d subdivisions, %.1fs)", attrs.get("shape"), *dist.shape,
                spec.method, spec.subdivisions, seconds)
    return {"seconds": seconds}


def generate_synthetic_shape(out_dir: str | os.PathLike, index: int, *, n_vertices: int, seed: int) -> None:
    """Write one shape of the project's synthetic dataset (``off/`` + ``corres/``)."""
    from surfmnet.workflow.synthetic import make_shape, write_shape

    verts, faces, corres = make_shape(index, n_vertices=n_vertices, seed=seed)
    write_shape(Path(out_dir), f"shape_{index:03d}", verts, faces, corres)


def preprocess_in_memory(mesh_path: str | os.PathLike, spec: PreprocessSpec) -> dict[str, np.ndarray]:
    """All preprocessing of one mesh file under ``spec`` without writing files (for ``surfmnet match``):
    the same functions as the ``prepare_mesh`` (no remeshing), ``spectral`` and ``cache`` rules.

    Returns verts, faces, mass, evals, evecs, normals, shot, wks, hks as float64/int64 arrays.
    """
    mesh = load_mesh(mesh_path, allow_nonmanifold=_accepts_nonmanifold(spec.laplacian))
    verts, _, _ = normalise(mesh.verts, mesh.faces)
    mass, evals, evecs, _ = spectral_arrays(verts, mesh.faces, k=spec.k, laplacian=spec.laplacian, source=mesh_path)
    descriptors, _ = descriptor_arrays(verts, mesh.faces, evals, evecs, spec)
    return {"verts": verts, "faces": mesh.faces, "mass": mass, "evals": evals, "evecs": evecs, **descriptors}
