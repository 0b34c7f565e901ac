"""Checks of the workflow configuration beyond its schema, and the one place basis sizes are resolved.

The schema (``workflow/schemas/config.schema.yaml``) owns the keys, their types and defaults;
this module checks what a schema cannot (names that refer to other keys, method names, basis
sizes against what preprocessing stores) and says which key is wrong. Torch-free.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from surfmnet.errors import ConfigError
from surfmnet.methods.names import parse_method
from surfmnet.specs import RunSpec


def named_preset(config: Mapping[str, Any], name: str, key: str) -> dict[str, Any]:
    """The preset ``name`` (as given by config key ``key``), with its name added."""
    if name not in config["presets"]:
        raise ConfigError(f"{key}: {name!r} is not one of the presets {sorted(config['presets'])}")
    return dict(config["presets"][name], name=name)


def capped_steps(preset: Mapping[str, Any], max_steps: int | None) -> dict[str, Any]:
    """``preset`` with at most ``max_steps`` steps (None: unchanged) and no restarts (the supervised
    FMNet baseline trains its one seed); its other fields stay."""
    schedule = {k: v for k, v in preset.items() if k not in ("restarts", "restart_steps")}
    if max_steps is not None:
        schedule["n_steps"] = min(int(schedule["n_steps"]), int(max_steps))
    return schedule


def diffusion_fields(config: Mapping[str, Any]) -> dict[str, Any]:
    """Model fields of the DiffusionNet methods: ``model`` overridden by ``diffusion.model``."""
    return {**config["model"], **config["diffusion"]["model"]}


def basis_sizes(config: Mapping[str, Any], run: RunSpec, stored: int, dataset: str | None = None,
                studies: bool = False, diffusion: RunSpec | None = None) -> dict[str, int]:
    """Every basis size a dataset's run uses, resolved in one place.

    Parameters
    ----------
    config : the validated workflow config
    run : the run record of the dataset's SURFMNet trainings (or a study's); its ``k`` is the network's K
    stored : eigenpairs preprocessing stores for the dataset (``preprocess.k_eig``, or the
        dataset's ``preprocess`` override)
    studies : also resolve (and check) the K-sensitivity study's largest K
    diffusion : the DiffusionNet methods' run record, to resolve (and check) their bases too (only a
        run that trains them needs ``diffusion.model.diffusion_k`` eigenpairs)

    Returns
    -------
    dict with ``stored``; ``model`` (the network's K); ``fmap`` (Fmap Basic / Fmap Ours Opt:
    ``evaluate.fmap_k``, else the model's K); ``zoomout`` (ZoomOut's final K:
    ``evaluate.zoomout.k_final`` clamped to what is stored); with ``diffusion``, ``diffusion_fmap``
    and ``diffusion`` (the DiffusionNet methods' map basis and diffusion basis); with ``studies``,
    ``studies`` (the largest of ``studies.k_values``).

    Raises
    ------
    ConfigError
        When a basis needs more eigenpairs than are stored, naming both keys.
    """
    where = f"datasets.{dataset}.preprocess.k_eig or preprocess.k_eig" if dataset else "preprocess.k_eig"
    sizes = {"stored": int(stored), "model": run.k}
    fmap_k = config["evaluate"].get("fmap_k")
    sizes["fmap"] = int(fmap_k) if fmap_k else sizes["model"]
    sizes["zoomout"] = min(int(config["evaluate"]["zoomout"]["k_final"]), sizes["stored"])
    checks = [("model", f"the network's K (k_eig of preset {run.preset!r}, else of `model`)"),
              ("fmap", "evaluate.fmap_k")]
    if diffusion is not None:
        sizes["diffusion_fmap"] = diffusion.k
        sizes["diffusion"] = int(diffusion.fields["diffusion_k"])
        checks += [("diffusion_fmap", f"the DiffusionNet methods' K (k_eig of preset {diffusion.preset!r}, else of "
                                      "`diffusion.model`)"), ("diffusion", "diffusion.model.diffusion_k")]
    if studies:
        sizes["studies"] = max(config["studies"]["k_values"], default=sizes["model"])
        checks.append(("studies", "studies.k_values"))
    for name, key in checks:
        if sizes[name] > sizes["stored"]:
            raise ConfigError(f"{key} = {sizes[name]} needs more eigenpairs than the {sizes['stored']} "
                              f"preprocessing stores for {dataset or 'the dataset'} ({where}); raise {where}")
    return sizes


def check_methods(methods: list[str], key: str) -> None:
    """Every entry of ``methods`` (config key ``key``) is a method name."""
    for i, method in enumerate(methods):
        try:
            parse_method(method)
        except ValueError as err:  # its message names the method and the grammar (or why _tta does not apply)
            raise ConfigError(f"{key}[{i}]: {err}") from None


def check_config(config: Mapping[str, Any]) -> None:
    """What the schema cannot check: references between keys and method names."""
    named_preset(config, config["train"]["preset"], "train.preset")
    named_preset(config, config["diffusion"]["preset"], "diffusion.preset")
    if config["studies"].get("preset"):
        named_preset(config, config["studies"]["preset"], "studies.preset")
    for name, entry in config.get("datasets", {}).items():
        for key in ("preset", "diffusion_preset"):
            if entry.get(key):
                named_preset(config, entry[key], f"datasets.{name}.{key}")
    check_methods(config["evaluate"]["methods"], "evaluate.methods")
    check_methods(config["studies"]["texture"]["methods"], "studies.texture.methods")
    check_methods(config["studies"]["protocols"]["methods"], "studies.protocols.methods")
    check_methods(config["studies"]["remeshing"]["methods"], "studies.remeshing.methods")
    for i, name in enumerate(config["studies"]["remeshing"]["datasets"]):
        if name not in config.get("datasets", {}):
            raise ConfigError(f"studies.remeshing.datasets[{i}]: {name!r} is not a dataset of `datasets`")
    for study, section in config["studies"].items():
        if study == "diffusion" or not isinstance(section, Mapping):
            continue
        for variant, fields in (section.get("variants") or {}).items():
            if "train_vertices" in fields:
                raise ConfigError(f"studies.{study}.variants.{variant}.train_vertices: only the diffusion "
                                  f"study's variants train on decimated copies (diffusion.train_vertices)")
