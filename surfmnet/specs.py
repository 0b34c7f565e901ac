"""Torch-free run records: what a shape was preprocessed with, how a network is trained and how a
method is evaluated.

Each is built once from the validated workflow config (or from what a cache or checkpoint
recorded) and passed whole to the package functions, which keep no defaults of their own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any


@dataclass(frozen=True)
class PreprocessSpec:
    """The preprocessing of one shape (the config's ``preprocess`` section, less geodesics).

    The defaults are the schema's (``workflow/schemas/config.schema.yaml``; a test keeps them equal).
    ``k``: eigenpairs stored; ``laplacian``: cotan | robust | auto; ``shot_radius``: SHOT support
    radius / sqrt(area); ``shot_bins``: SHOT bins per sector; ``wks_energies``, ``hks_times``:
    WKS and HKS sizes.
    """

    k: int = 150
    laplacian: str = "auto"
    shot_radius: float = 0.05
    shot_bins: int = 11
    wks_energies: int = 100
    hks_times: int = 16

    @classmethod
    def from_config(cls, preprocess: Mapping[str, Any]) -> PreprocessSpec:
        """From a validated ``preprocess`` section (global, or a dataset's after its overrides), or
        the part of it a rule depends on (the ``cache`` rule: ``shot``, ``wks``, ``hks``); a section left
        out keeps the record's default."""
        values: dict[str, Any] = {}
        if "k_eig" in preprocess:
            values["k"] = int(preprocess["k_eig"])
        if "laplacian" in preprocess:
            values["laplacian"] = str(preprocess["laplacian"])
        if "shot" in preprocess:
            values.update(shot_radius=float(preprocess["shot"]["radius"]), shot_bins=int(preprocess["shot"]["n_bins"]))
        if "wks" in preprocess:
            values["wks_energies"] = int(preprocess["wks"]["n_energies"])
        if "hks" in preprocess:
            values["hks_times"] = int(preprocess["hks"]["n_times"])
        return cls(**values)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> PreprocessSpec:
        """From the ``params`` a cache recorded (a checkpoint keeps its first training shape's);
        fields the record lacks (older caches) take the defaults."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in params.items() if k in names})

    def descriptor_params(self) -> dict[str, Any]:
        """The fields the descriptors depend on (what a cache records beside the spectral ones)."""
        return {"shot_radius": self.shot_radius, "shot_bins": self.shot_bins, "wks_energies": self.wks_energies,
                "hks_times": self.hks_times}

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class GeodesicsSpec:
    """The evaluation geodesics of one shape (the config's ``preprocess.geodesics``).

    The defaults are the schema's (a test keeps them equal). ``method``: one of
    :data:`surfmnet.geometry.geodesics.GEODESIC_METHODS`; ``radius``: the hybrid method's exact
    neighbourhood, in units of sqrt(area); ``subdivisions``: midpoint-subdivision rounds solved on.
    """

    method: str = "hybrid"
    radius: float = 0.1
    subdivisions: int = 0

    @classmethod
    def from_config(cls, geodesics: Mapping[str, Any]) -> GeodesicsSpec:
        """From a validated ``preprocess.geodesics`` section (global, or a dataset's after its overrides)."""
        return cls(method=str(geodesics["method"]), radius=float(geodesics["radius"]),
                   subdivisions=int(geodesics["subdivisions"]))

    def params(self) -> dict[str, Any]:
        """What a geodesics file records: the method, its subdivisions and, for hybrid, the radius."""
        return {"method": self.method, "subdivisions": self.subdivisions,
                **({"radius": self.radius} if self.method == "hybrid" else {})}


#: How a network's point map is read from its descriptors: ``fmap`` (nearest neighbours in the
#: spectral embedding of the map solved from them), ``features`` (nearest neighbours of the unit-norm
#: descriptors), ``induced`` (the functional map of ``features``' point map, read back as ``fmap``).
POINT_MAPS = ("fmap", "features", "induced")


@dataclass(frozen=True)
class EvaluationSpec:
    """How a method's maps are computed and refined (the config's ``evaluate`` section).

    The defaults are the schema's (a test keeps them equal). ``fmap_k``: basis size of the methods
    that solve for the map (``fmap_basic``, ``fmap_ours_opt_*``); ``zoomout_k``: ZoomOut's final
    size (None: every stored eigenfunction); ``icp_k``: ICP's basis size where it exceeds the map's K
    (None: the map's own K); ``seed``: ICP sampling, the E4 channels of the optimisation and, with each
    pair's names, test-time adaptation. ``point_map_resmlp``, ``point_map_diffusion``: how a
    network's point map is read, per backbone (:data:`POINT_MAPS`,
    :func:`surfmnet.evaluation.evaluate.network_maps`).
    """

    icp_iters: int = 10
    icp_samples: int | None = 1000
    icp_k: int | None = 60
    nn_precision: str = "float32"
    precision: str = "auto"
    zoomout_k: int | None = 120
    zoomout_step: int = 5
    fmap_basic_iters: int = 50
    fmap_k: int = 120
    tta_steps: int = 10
    tta_lr: float = 1e-4
    seed: int = 0
    point_map_resmlp: str = "fmap"
    point_map_diffusion: str = "fmap"

    def __post_init__(self) -> None:
        if self.nn_precision not in ("float32", "float64"):
            raise ValueError(f"nn_precision must be float32 or float64, got {self.nn_precision!r}")
        for backbone in ("resmlp", "diffusion"):
            if self.point_map(backbone) not in POINT_MAPS:
                raise ValueError(f"point_map of the {backbone} backbone must be one of {POINT_MAPS}, "
                                 f"got {self.point_map(backbone)!r}")

    def point_map(self, backbone: str) -> str:
        """How the point map of a network with this backbone (``resmlp`` or ``diffusion``) is read."""
        return {"resmlp": self.point_map_resmlp, "diffusion": self.point_map_diffusion}[backbone]

    @classmethod
    def from_config(cls, evaluate: Mapping[str, Any], *, fmap_k: int, zoomout_k: int | None,
                    seed: int) -> EvaluationSpec:
        """From a validated ``evaluate`` section and the fields the workflow resolves per dataset:
        ``fmap_k`` and ``zoomout_k``, the basis sizes of
        :func:`~surfmnet.workflow.settings.basis_sizes` (their one resolution: ``evaluate.fmap_k``
        null there means the network's K), and the run's ``seed``."""
        values = {"icp_iters": int(evaluate["icp_iters"]), "icp_samples": evaluate["icp_samples"],
                  "icp_k": evaluate["icp_k"],
                  "nn_precision": str(evaluate["nn_precision"]), "precision": str(evaluate["precision"]),
                  "zoomout_step": int(evaluate["zoomout"]["step"]),
                  "fmap_basic_iters": int(evaluate["fmap_basic_iters"]),
                  "tta_steps": int(evaluate["tta"]["steps"]), "tta_lr": float(evaluate["tta"]["lr"]),
                  "point_map_resmlp": str(evaluate["point_map"]["resmlp"]),
                  "point_map_diffusion": str(evaluate["point_map"]["diffusion"])}
        return cls(**values, fmap_k=int(fmap_k), zoomout_k=zoomout_k, seed=int(seed))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class RunSpec:
    """A training run: its model and schedule fields after the one merge, and what the run is fed.

    ``fields`` is the workflow's ``model`` section (or the DiffusionNet methods' fields), then the
    preset's entries over it, then a study variant's ``overrides``: whatever is named last wins, so a
    preset's ``k_eig`` is the network's K. The split into model and schedule fields, and the check of
    every name, happen where the run is built (:func:`surfmnet.methods.train_config.configs_from_run`).
    ``preset``: the preset's name; ``seed``, ``descriptor``, ``device``: as the ``train`` section;
    ``train_vertices``: the training shapes are copies decimated to this many vertices (None: the shapes as
    they are; ``diffusion.train_vertices``).
    """

    fields: Mapping[str, Any]
    preset: str = "custom"
    seed: int = 0
    descriptor: str = "shot"
    device: str = "auto"
    train_vertices: int | None = None

    @classmethod
    def from_config(cls, model: Mapping[str, Any], preset: Mapping[str, Any],
                    overrides: Mapping[str, Any] | None = None, **run: Any) -> RunSpec:
        """From a ``model`` section, a preset (with its ``name``, as ``named_preset`` gives it) and a
        study variant's ``overrides``; ``run``: ``seed``, ``descriptor``, ``device``, ``train_vertices``."""
        merged = {**model, **{k: v for k, v in preset.items() if k != "name"}, **(overrides or {})}
        return cls(fields=merged, preset=str(preset.get("name", "custom")), **run)

    @property
    def k(self) -> int:
        """The network's basis size K (``k_eig`` after the merge)."""
        return int(self.fields["k_eig"])

    def get(self, name: str, default: Any = None) -> Any:
        """A merged field, or ``default`` when no section names it."""
        return self.fields.get(name, default)

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "fields": dict(self.fields)}

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> RunSpec:
        return cls(**record)
