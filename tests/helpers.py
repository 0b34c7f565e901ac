"""Shared test data: a deformed sphere, its spectrum, and helpers for permuted copies."""

from __future__ import annotations

import numpy as np
import robust_laplacian
import scipy.sparse.linalg as sla
import torch
import trimesh

from surfmnet.fmap.layer import subsample_vertices
from surfmnet.geometry.mesh import half_edges
from surfmnet.methods.surfmnet import SURFMNet
from surfmnet.methods.train_config import TrainConfig


def deformed_sphere(k: int = 30, subdiv: int = 3):
    """Asymmetrically deformed icosphere (no eigenvalue multiplicities) and its spectrum.

    Returns vertices (V, 3), faces, evals (k,), evecs (V, k) with evecs^T M evecs = I, mass (V,).
    """
    m = trimesh.creation.icosphere(subdivisions=subdiv)
    v = np.asarray(m.vertices, dtype=np.float64)
    x, y, z = v.T
    # anisotropic scaling + an off-axis bump breaks all symmetries of the sphere
    v = v * np.array([1.0, 0.75, 0.55]) + 0.25 * np.exp(-4 * ((x - 0.6) ** 2 + (y - 0.3) ** 2))[:, None] * v
    v[:, 2] += 0.1 * x * y
    f = np.asarray(m.faces)
    L, M = robust_laplacian.mesh_laplacian(v, f)
    # fixed ARPACK start vector and a sign convention make the basis reproducible run to run
    evals, evecs = sla.eigsh(L, k, M, sigma=-1e-8, v0=np.ones(len(v)))
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    evecs = evecs * np.sign(evecs[np.abs(evecs).argmax(0), np.arange(k)])
    return v, f, evals, evecs, M.diagonal()


def with_fin(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh with one extra triangle on the edge (faces[0, 0], faces[0, 1]): that edge is then
    shared by three faces (non-manifold), the mesh stays one connected component."""
    a, b, c = faces[0]
    normal = np.cross(verts[b] - verts[a], verts[c] - verts[a])
    edge = np.linalg.norm(verts[b] - verts[a])
    tip = (verts[a] + verts[b]) / 2 + edge * normal / np.linalg.norm(normal)
    return np.vstack([verts, tip]), np.vstack([faces, [a, b, len(verts)]])


def torch_pair(p, dtype=torch.float64):
    return {k: torch.as_tensor(p[k], dtype=dtype)[None] for k in
            ("evecs_1", "mass_1", "evals_1", "feats_1", "evecs_2", "mass_2", "evals_2", "feats_2")}


def _training_batch(perm_pair, n_samples: int, seed: int, B: int = 2):
    """One batch of B copies of the permuted pair, vertices sampled independently per shape."""
    t = torch_pair(perm_pair, torch.float32)
    g = torch.Generator().manual_seed(seed)
    out = {}
    for s in ("1", "2"):
        P, m, F = (t[f"{n}_{s}"].expand(B, *t[f"{n}_{s}"].shape[1:]) for n in ("evecs", "mass", "feats"))
        out[f"evecs_{s}"], out[f"mass_{s}"], out[f"feats_{s}"] = subsample_vertices(n_samples, P, m, F, g)
        out[f"evals_{s}"] = t[f"evals_{s}"].expand(B, -1)
    return out


def _loss_terms(cfg, batch, seed=0):
    torch.manual_seed(0)
    model = SURFMNet(cfg).double()
    with torch.no_grad():
        return model.loss(batch, torch.Generator().manual_seed(seed))


def accuracy(p2p, perm) -> float:
    return float(np.mean(p2p == perm))


def noisy_map(pair, k: int, sigma: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.diag(pair["signs"][:k]) + sigma * rng.standard_normal((k, k))


def quick_config(**kw) -> TrainConfig:
    base = dict(batch_size=2, n_steps=40, lr=1e-3, n_samples=300, checkpoint_every=10, seed=0, preset="test")
    base.update(kw)
    return TrainConfig(**base)


def max_edge_length(v: np.ndarray, f: np.ndarray) -> float:
    """Longest edge of a triangle mesh."""
    return float(np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2).max())


def unique_edges(f: np.ndarray) -> np.ndarray:
    """(E, 2) sorted vertex pairs of the undirected edges of faces f."""
    return np.unique(np.sort(half_edges(f), axis=1), axis=0)


def schema_defaults(config: dict | None = None) -> dict:
    """The config as the workflow sees it with nothing set (or only ``config``): the schema's
    defaults, filled in by the same validation the Snakefile runs."""
    from pathlib import Path

    from snakemake.utils import validate

    config = dict(config or {})
    validate(config, str(Path(__file__).resolve().parents[1] / "workflow/schemas/config.schema.yaml"))
    return config
