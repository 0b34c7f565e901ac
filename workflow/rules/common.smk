import re
import sys
from pathlib import Path

from snakemake.utils import min_version, validate

min_version("8.0")

validate(config, "../schemas/config.schema.yaml")

# the package lives next to workflow/; an editable install makes this a no-op
sys.path.insert(0, str(Path(workflow.basedir).parent))
from surfmnet.datasets import NAME_PATTERN, resolve_datasets  # noqa: E402
from surfmnet.evaluate import parse_method  # noqa: E402
from surfmnet.studies import ABLATION_VARIANTS, describe_schedule, variant_slug  # noqa: E402

DATASETS = resolve_datasets(config, root=".")
GENERATED = [name for name, d in DATASETS.items() if d.generator is not None]
SETTINGS = ("sub", "all")
REFINEMENTS = ("", "_icp")
METHOD_PATTERN = "(?:surfmnet_(?:sub|all)|fmap_ours_opt_(?:sub|all)|fmap_basic|fmnet)(?:_icp|_zo)?"


ABLATION_SLUGS = {name: variant_slug(name) for name in ABLATION_VARIANTS}


def _alternation(names):
    return "|".join(re.escape(n) for n in names) or "(?!x)x"


wildcard_constraints:
    dataset=_alternation(DATASETS),
    shape=NAME_PATTERN,
    setting="sub|all",
    method=METHOD_PATTERN,


def dataset_of(wildcards):
    return DATASETS[wildcards.dataset]


def prep(wildcards, key):
    """A preprocessing parameter of the wildcards' dataset (global value or the dataset's override)."""
    return dataset_of(wildcards).preprocess[key]


def mesh_file(wildcards):
    ds = dataset_of(wildcards)
    if wildcards.shape not in ds.shapes:
        raise ValueError(f"shape {wildcards.shape!r} is not part of dataset {ds.name!r} ({ds.path})")
    return str(ds.shapes[wildcards.shape])


def gt_file(wildcards):
    path = dataset_of(wildcards).gt_file(wildcards.shape)
    return [str(path)] if path is not None else []


def training_caches(wildcards, setting):
    """Caches a model of this dataset trains on: its own, or `train_from`'s (cross-dataset setting)."""
    ds = dataset_of(wildcards)
    source = DATASETS[ds.train_from] if ds.train_from else ds
    return cache_files(source.name, source.shapes_for(setting))


def cache_files(dataset, shapes):
    return [f"results/cache/{dataset}/{s}.h5" for s in shapes]


def geodesic_files(dataset, shapes):
    return [f"results/geodesics/{dataset}/{s}.h5" for s in shapes]


def evaluated_shapes(ds):
    return sorted({s for pair in ds.test_pairs() for s in pair})


def methods_for(ds):
    """Configured methods; `_sub` variants are dropped when the train split is every shape."""
    methods = list(config["evaluate"]["methods"])
    if set(ds.train) == set(ds.shapes):
        methods = [m for m in methods if parse_method(m)["setting"] != "sub"]
    return methods


def model_of(method):
    """Checkpoint stem a method needs (surfmnet_sub, surfmnet_all, fmnet) or None."""
    return parse_method(method)["model"]


def model_input(wildcards):
    model = model_of(wildcards.method)
    return [f"results/models/{wildcards.dataset}/{model}.pt"] if model else []


def preset(wildcards):
    """The training preset of the wildcards' dataset (its own `preset`, else `train.preset`)."""
    return _named_preset(dataset_of(wildcards).preset or config["train"]["preset"], "train.preset")


def optimisation_k(wildcards):
    """Basis size of the fmap_* optimisation (`evaluate.fmap_k`, else the preset's K).

    Other methods read K from their checkpoint; they get the preset's K, unused, as before.
    """
    fmap_k = config["evaluate"].get("fmap_k")
    if fmap_k and parse_method(wildcards.method)["optimise"]:
        return fmap_k
    return preset(wildcards).get("k_eig", config["model"]["k_eig"])


def study_preset(wildcards):
    """The preset study variants train with: `studies.preset`, else the dataset's own."""
    name = config["studies"].get("preset")
    return _named_preset(name, "studies.preset") if name else preset(wildcards)


def study_schedule(wildcards, with_k):
    """The studies' schedule in words (named in their tables and plots)."""
    chosen = study_preset(wildcards)
    k_eig = chosen.get("k_eig", config["model"]["k_eig"]) if with_k else None
    return describe_schedule(chosen, k_eig=k_eig, n_pairs=len(study_pairs(dataset_of(wildcards))))


def _named_preset(name, key):
    if name not in config["presets"]:
        raise ValueError(f"{key} {name!r} is not one of the presets {sorted(config['presets'])}")
    return dict(config["presets"][name], name=name)


def report_inputs(w):
    methods = methods_for(dataset_of(w))
    models = sorted({model_of(m) for m in methods} - {None})
    return {
        "evals": [f"results/eval/{w.dataset}/{m}" for m in methods],
        "train_benchmarks": [f"results/benchmarks/{w.dataset}/train/{m}.tsv" for m in models],
    }


def study_overrides(study, variant):
    """Model fields a study variant changes: the penalty switches or the basis size."""
    if study == "ablation":
        by_slug = {slug: name for name, slug in ABLATION_SLUGS.items()}
        return {"enabled": list(ABLATION_VARIANTS[by_slug[variant]])}
    if study == "k_sensitivity":
        return {"k_eig": int(variant.lstrip("k"))}
    raise ValueError(f"unknown study {study!r}")


def study_pairs(ds):
    """Test pairs the studies evaluate on: all, or the first `studies.n_pairs`."""
    n = config["studies"].get("n_pairs")
    pairs = ds.match_pairs()
    return pairs[:n] if n else pairs
