"""Datasets as the workflow sees them: shape lists, splits, ground truth, test pairs.

A dataset is a folder ``<data_dir>/<name>/`` with meshes in ``off/`` (or ``shapes/``)
and optional ground truth ``corres/<shape>.vts``. ``config.yaml`` may register it
with a split (train / val / test) and a ground-truth kind; an unregistered folder gets
defaults: every shape is used for training and testing, ground truth where ``.vts`` exist.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from itertools import combinations
from pathlib import Path
from typing import Any

from surfmnet.geometry.mesh import find_mesh_files

logger = logging.getLogger(__name__)

#: dataset and shape names: no path separators, no leading dot, so wildcards cannot traverse paths
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.\-]*"
#: folder names under results/ used by the workflow itself
RESERVED_NAMES = frozenset({"mesh", "spectral", "cache", "geodesics", "models", "eval", "benchmarks",
                            "logs", "studies", "report"})
GROUND_TRUTH_KINDS = ("vts", "identity", "none")


@dataclass
class Dataset:
    """One dataset, resolved against the file system.

    Attributes
    ----------
    name : dataset name (also the results folder name)
    path : dataset folder
    shapes : shape name -> mesh file, sorted by name
    ground_truth : "vts", "identity" (all shapes share connectivity) or "none"
    train, test : shape names of the train and test splits
    val : shape names of the validation split (empty when none is configured): the studies select
        settings on its pairs and train on ``train`` alone; the final ``sub`` models train on
        ``train`` and ``val`` together (the published train split)
    remesh_target : vertex count to remesh to, or None
    generator : synthetic-dataset parameters when the project generates the meshes
    preprocess : the global ``preprocess`` config with this dataset's overrides merged in
    train_from : cross-dataset setting: train the networks on that dataset's shapes instead
    models_from : evaluate that dataset's trained networks (nothing is trained for this one)
    remesh_style : how to remesh (``surfmnet.geometry.remesh.REMESH_STYLES``); None: not remeshed, or
        ``remesh()``'s own default where the entry was not filled in by the schema
    preset : training preset for this dataset (overrides ``train.preset``)
    diffusion_preset : the DiffusionNet methods' preset for this dataset (overrides ``diffusion.preset``)
    """

    name: str
    path: Path
    shapes: dict[str, Path]
    ground_truth: str
    train: list[str]
    test: list[str]
    remesh_target: int | None = None
    generator: dict[str, Any] | None = None
    registered: bool = True
    preprocess: dict[str, Any] = field(default_factory=dict)
    train_from: str | None = None
    preset: str | None = None
    diffusion_preset: str | None = None
    models_from: str | None = None
    remesh_style: str | None = None
    val: list[str] = field(default_factory=list)

    def gt_file(self, shape: str) -> Path | None:
        """The shape's ``.vts`` file, or None when there is none (or ground truth is implicit)."""
        if self.ground_truth != "vts":
            return None
        path = self.path / "corres" / f"{shape}.vts"
        if self.generator is not None or path.exists():
            return path
        return None

    def has_ground_truth(self, shape: str) -> bool:
        return self.ground_truth == "identity" or self.gt_file(shape) is not None

    def test_pairs(self) -> list[tuple[str, str]]:
        """All unordered pairs of test shapes with ground truth, as (source, target) with
        source before target in name order (190 pairs for 20 shapes)."""
        evaluable = [s for s in self.test if self.has_ground_truth(s)]
        return list(combinations(evaluable, 2))

    def ordered_pairs(self) -> list[tuple[str, str]]:
        """Every ordered pair of test shapes, self-pairs included (400 for 20 shapes): the
        ULRSSM family's protocol."""
        return [(a, b) for a in self.test for b in self.test]

    def val_pairs(self) -> list[tuple[str, str]]:
        """All unordered pairs of validation shapes with ground truth (source before target)."""
        return list(combinations([s for s in self.val if self.has_ground_truth(s)], 2))

    def match_pairs(self) -> list[tuple[str, str]]:
        """Pairs to compute maps for: all unordered test pairs, with or without ground truth."""
        return list(combinations(self.test, 2))

    def shapes_for(self, setting: str) -> list[str]:
        """Shapes the network is optimised on: ``sub`` = train and validation splits (the published
        train split), ``all`` = every shape."""
        if setting == "sub":
            chosen = set(self.train) | set(self.val)
            return [s for s in self.shapes if s in chosen]
        if setting == "all":
            return list(self.shapes)
        raise ValueError(f"unknown training setting {setting!r}; use 'sub' or 'all'")


def _split(names: list[str], bounds: list[int] | None, what: str, dataset: str) -> list[str]:
    if bounds is None:
        return list(names)
    start, stop = bounds
    chosen = names[start:stop]
    if names and not chosen:
        raise ValueError(f"dataset {dataset!r}: {what} split {bounds} selects no shape out of {len(names)}")
    return chosen


def _check_disjoint(names: list[str], split: Mapping[str, Any], dataset: str) -> None:
    """The configured ranges of ``split`` select disjoint shapes (a shape is in one split only)."""
    given = [(part, set(names[slice(*split[part])])) for part in ("train", "val", "test") if split.get(part) is not None]
    for i, (part_a, shapes_a) in enumerate(given):
        for part_b, shapes_b in given[i + 1:]:
            common = sorted(shapes_a & shapes_b)
            if common:
                raise ValueError(f"dataset {dataset!r}: split ranges {part_a} {list(split[part_a])} and {part_b} "
                                 f"{list(split[part_b])} overlap ({len(common)} shapes, first {common[0]!r}); "
                                 f"a shape may be in one split only")


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: values of ``override`` win, nested mappings are merged."""
    out = dict(base)
    for key, value in override.items():
        out[key] = merge(out[key], value) if isinstance(value, Mapping) and isinstance(out.get(key), Mapping) else value
    return out


def resolve_dataset(name: str, entry: Mapping[str, Any] | None, data_dir: str | Path, root: str | Path = ".",
                    preprocess: Mapping[str, Any] | None = None) -> Dataset:
    """Build a :class:`Dataset` from its config entry (or defaults when ``entry`` is None)."""
    if not re.fullmatch(NAME_PATTERN, name) or name in RESERVED_NAMES:
        raise ValueError(f"invalid dataset name {name!r}: use letters, digits, '_', '-', '.', and none of "
                         f"{sorted(RESERVED_NAMES)}")
    entry = dict(entry or {})
    root = Path(root)
    path = Path(entry.get("path", Path(data_dir) / name))
    if not path.is_absolute():
        path = root / path
    generator = entry.get("generator")
    if generator is not None:
        n = int(generator["n_shapes"])  # the schema fills in the generator's defaults
        shapes = {f"shape_{i:03d}": path / "off" / f"shape_{i:03d}.off" for i in range(n)}
    else:
        shapes = find_mesh_files(path)
    bad = [s for s in shapes if not re.fullmatch(NAME_PATTERN, s)]
    if bad:
        raise ValueError(f"dataset {name!r}: shape names {bad[:3]} contain characters outside {NAME_PATTERN}")
    ground_truth = entry.get("ground_truth")
    if ground_truth is None:
        ground_truth = "vts" if (path / "corres").is_dir() else "none"
    if ground_truth not in GROUND_TRUTH_KINDS:
        raise ValueError(f"dataset {name!r}: ground_truth must be one of {GROUND_TRUTH_KINDS}")
    names = list(shapes)
    split = entry.get("split", {})
    _check_disjoint(names, split, name)
    remesh = entry.get("remesh") or {}
    return Dataset(
        name=name,
        path=path,
        shapes=shapes,
        ground_truth=ground_truth,
        train=_split(names, split.get("train"), "train", name),
        test=_split(names, split.get("test"), "test", name),
        val=_split(names, split["val"], "val", name) if split.get("val") is not None else [],
        remesh_target=remesh.get("target_vertices"),
        generator=generator,
        registered=bool(entry) or generator is not None,
        preprocess=merge(preprocess or {}, entry.get("preprocess", {})),
        train_from=entry.get("train_from"),
        preset=entry.get("preset"),
        diffusion_preset=entry.get("diffusion_preset"),
        models_from=entry.get("models_from"),
        remesh_style=remesh.get("style"),
    )


def decimated_copy_name(name: str, vertices: int) -> str:
    """The name of dataset ``name``'s copy decimated to ``vertices`` (see :func:`with_decimated_copies`)."""
    return f"{name}.decimated{vertices}"


def with_decimated_copies(datasets: Mapping[str, Dataset], counts: Iterable[int]) -> dict[str, Dataset]:
    """``datasets`` and, for each vertex count in ``counts``, a copy of each dataset that trains networks (no
    ``models_from``) whose shapes are decimated to that count (remesh style ``decimated``, from the dataset's
    own meshes; shapes with fewer vertices are kept as they are), named :func:`decimated_copy_name`: what a
    run's ``train_vertices`` trains on. A copy has its dataset's splits and no ground truth (nothing is
    evaluated on it)."""
    out = dict(datasets)
    for vertices in counts:
        for name, ds in datasets.items():
            if ds.models_from is not None:
                continue
            copy = decimated_copy_name(name, vertices)
            if copy in datasets:
                raise ValueError(f"dataset {copy!r} is registered, but it is the name of {name!r}'s copy "
                                 f"decimated to {vertices} vertices (train_vertices); rename it")
            out[copy] = replace(ds, name=copy, ground_truth="none", remesh_target=int(vertices),
                                remesh_style="decimated", generator=None, registered=True)
    return out


def preprocessing_key(ds: Dataset) -> str:
    """What a dataset's per-shape files (mesh, spectral, cache, operators, geodesics) depend on: the mesh
    and ground-truth folder, the ground-truth kind, the remeshing and the resolved ``preprocess`` section."""
    return json.dumps({"path": str(ds.path.resolve()), "ground_truth": ds.ground_truth,
                       "remesh": [ds.remesh_target, ds.remesh_style], "generator": ds.generator,
                       "preprocess": ds.preprocess}, sort_keys=True, default=str)


def preprocessing_homes(datasets: Mapping[str, Dataset]) -> dict[str, str]:
    """Each dataset's name -> the dataset whose per-shape files it reads: the first (in ``datasets``' order)
    with the same :func:`preprocessing_key`, so that a cross-dataset setting over another dataset's folder
    (``models_from`` / ``train_from``) reuses that dataset's preprocessing instead of repeating it."""
    first: dict[str, str] = {}
    return {name: first.setdefault(preprocessing_key(ds), name) for name, ds in datasets.items()}


def resolve_datasets(config: Mapping[str, Any], root: str | Path = ".") -> dict[str, Dataset]:
    """All datasets: those registered in ``config['datasets']`` plus unregistered folders in ``data_dir``
    (``config``: validated, so its ``data_dir`` is set)."""
    root = Path(root)
    data_dir = Path(config["data_dir"])
    entries: dict[str, Any] = dict(config.get("datasets") or {})
    folder = data_dir if data_dir.is_absolute() else root / data_dir
    if folder.is_dir():
        for sub in sorted(folder.iterdir()):
            if sub.is_dir() and sub.name not in entries and re.fullmatch(NAME_PATTERN, sub.name) \
                    and sub.name not in RESERVED_NAMES and find_mesh_files(sub):
                entries[sub.name] = None
    datasets = {name: resolve_dataset(name, entry, data_dir, root, config.get("preprocess"))
                for name, entry in entries.items()}
    for ds in datasets.values():
        if ds.train_from is not None and ds.train_from not in datasets:
            raise ValueError(f"dataset {ds.name!r}: train_from {ds.train_from!r} is not a known dataset")
        if ds.models_from is not None and ds.models_from not in datasets:
            raise ValueError(f"dataset {ds.name!r}: models_from {ds.models_from!r} is not a known dataset")
        if ds.models_from is not None and ds.train_from is not None:
            raise ValueError(f"dataset {ds.name!r}: set train_from or models_from, not both")
        for key in ("preset", "diffusion_preset"):
            if ds.models_from is not None and getattr(ds, key):
                raise ValueError(f"dataset {ds.name!r}: {key} {getattr(ds, key)!r} would not be used: a models_from "
                                 f"dataset evaluates {ds.models_from!r}'s networks, trained under that dataset's "
                                 f"{key}; remove it")
    return datasets
