import os
import re
import sys
from pathlib import Path

from snakemake.utils import min_version, validate

min_version("8.0")

validate(config, "../schemas/config.schema.yaml")  # the schema fills in every default

# jobs inherit this environment: OpenMP threads that sleep when idle instead of spinning, so a
# multi-threaded job beside another busy process does not stall (docs/design/workflow_stages.md);
# a value the user exported wins
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# the package lives next to workflow/; an editable install makes this a no-op. Only torch-free
# modules are imported here: every Snakemake invocation (and every cluster job) parses this file.
sys.path.insert(0, str(Path(workflow.basedir).parent))
from surfmnet.workflow.codeversion import code_version  # noqa: E402
from surfmnet.workflow.datasets import (  # noqa: E402
    NAME_PATTERN,
    decimated_copy_name,
    preprocessing_homes,
    resolve_datasets,
    with_decimated_copies,
)
from surfmnet.methods.names import METHOD_PATTERN, parse_method  # noqa: E402
from surfmnet.workflow.settings import (  # noqa: E402
    basis_sizes,
    capped_steps,
    check_config,
    diffusion_fields,
    named_preset,
)
from surfmnet.workflow.study_specs import ABLATION_VARIANTS, describe_schedule, variant_slug  # noqa: E402
from surfmnet.specs import EvaluationSpec, RunSpec  # noqa: E402
from surfmnet.workflow.scheduling import coalesce_reevaluation_timers  # noqa: E402

# one pending scheduler wake-up instead of one more per finished job, and none that holds the process
# open at exit (docs/design/workflow_stages.md, "The scheduler's timers")
coalesce_reevaluation_timers()

check_config(config)

# every vertex count a training may be fed decimated copies at (diffusion.train_vertices, the diffusion study's
# variants): each dataset gets a copy per count, built only where a training reads it
TRAIN_VERTICES = sorted(
    (
        {config["diffusion"]["train_vertices"]}
        | {v.get("train_vertices") for v in config["studies"]["diffusion"]["variants"].values()}
    )
    - {None}
)
DATASETS = with_decimated_copies(resolve_datasets(config, root="."), TRAIN_VERTICES)
GENERATED = [name for name, d in DATASETS.items() if d.generator is not None]
# a dataset over another's folder with the same preprocessing reads that dataset's per-shape files
HOMES = preprocessing_homes(DATASETS)
SETTINGS = ("sub", "all")
REFINEMENTS = ("", "_icp")
SEEDS = list(config["train"]["seeds"])
STUDY_SEED = SEEDS[0]  # the studies and the figures train and read one seed: the first


ABLATION_SLUGS = {name: variant_slug(name) for name in ABLATION_VARIANTS}


def code(script):
    """Version of the package code a rule's script runs: a param, so that editing that code re-runs it."""
    return code_version(Path(workflow.basedir) / "scripts" / f"{script}.py")


def training_schedule(wildcards, study="training"):
    """The base schedule and budget of the training study (wall-clock) or the schedule study (steps), in words."""
    settings = config["studies"][study]
    chosen = study_preset(wildcards, study)
    if study == "diffusion":
        chosen = dict(chosen, n_steps=settings["n_steps"])
        k = k_sizes(wildcards, diffusion=True)["diffusion_fmap"]
    else:
        k = k_sizes(wildcards, chosen)["model"]
    if study == "training":
        budget, n_pairs = f"{settings['seconds']:g} s per variant", settings["n_pairs"]
    else:
        budget = (
            f"{settings['n_steps']} steps per variant unless it sets its own"
            if study == "diffusion"
            else "each variant's own steps"
        )
        n_pairs = len(study_pairs(dataset_of(wildcards)))
    return (
        f"from preset `{chosen['name']}` ({chosen['batch_size']} pairs x {chosen['n_samples']} vertices, "
        f"K = {k}, {chosen['n_steps']} steps), {budget}, {n_pairs} validation pairs"
    )


def _alternation(names):
    return "|".join(re.escape(n) for n in names) or "(?!x)x"


wildcard_constraints:
    dataset=_alternation(DATASETS),
    shape=NAME_PATTERN,
    setting="sub|all",
    method=METHOD_PATTERN,
    seed=r"\d+",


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


def training_source(wildcards, run=None):
    """The dataset whose shapes the wildcards' networks train on: its own, or `train_from`'s; that
    dataset's decimated copy where the run (a RunSpec) sets `train_vertices`."""
    ds = dataset_of(wildcards)
    source = DATASETS[ds.train_from] if ds.train_from else ds
    if run is not None and run.train_vertices:
        return DATASETS[decimated_copy_name(source.name, run.train_vertices)]
    return source


def monitored_shapes(wildcards, run):
    """(dataset, validation shapes) whose unsupervised loss a training run (a RunSpec) monitors (its
    `monitor_every`), from the dataset the networks train on; None when the run does not monitor, or when
    a table's model (a `setting` wildcard) has fewer than two validation shapes: it then monitors fixed
    pairs of the shapes it trains on (surfmnet.methods.training.train)."""
    if not run.get("monitor_every"):
        return None
    source = training_source(wildcards, run)
    if len(source.val) < 2:
        if hasattr(wildcards, "setting"):
            return None
        raise ValueError(
            f"preset {run.preset!r} sets monitor_every, which needs at least two validation shapes of "
            f"dataset {source.name!r}; set datasets.{source.name}.split.val (or monitor_every: 0)"
        )
    return source.name, list(source.val)


def training_inputs(wildcards, run, setting=None):
    """The named inputs of a training (workflow/scripts/train.py) by the run record `run`, resolved once:
    `caches` of the shapes it trains on (of training_source: a table model's `setting`, or a study's train
    split alone when `setting` is None), `monitor` caches of the validation shapes it watches
    (monitored_shapes), and the DiffusionNet operator files of both when the run's backbone is diffusion
    (`operators`, `monitor_operators`; none otherwise)."""
    source = training_source(wildcards, run)
    shapes = source.train if setting is None else source.shapes_for(setting)
    watched = monitored_shapes(wildcards, run)
    return {
        "caches": cache_files(source.name, shapes),
        "operators": backbone_operators(run, source.name, shapes),
        "monitor": cache_files(*watched) if watched else [],
        "monitor_operators": backbone_operators(run, *watched) if watched else [],
    }


def fmnet_inputs(wildcards):
    """The named inputs of FMNet's training (workflow/scripts/train_fmnet.py), resolved once: `caches` and
    `geodesics` of the wildcards' dataset's `sub` shapes (train + val)."""
    shapes = dataset_of(wildcards).shapes_for("sub")
    return {"caches": cache_files(wildcards.dataset, shapes), "geodesics": geodesic_files(wildcards.dataset, shapes)}


def backbone_operators(run, dataset, shapes):
    """DiffusionNet operator files of `shapes` of `dataset` when the run's backbone is diffusion, else none."""
    return operator_files(dataset, shapes) if run.get("backbone") == "diffusion" else []


def operator_files(dataset, shapes):
    return [f"results/operators/{HOMES[dataset]}/{s}.h5" for s in shapes]


def operator_input(wildcards):
    """Operator files of the test shapes, for methods with the diffusion backbone (the
    diffusion_* methods, and surfmnet_* when `model.backbone` is diffusion)."""
    spec = parse_method(wildcards.method)
    diffusion = spec["backbone"] == "diffusion" or (
        spec["base"].startswith("surfmnet") and run_spec(wildcards).get("backbone") == "diffusion"
    )
    if not diffusion:
        return []
    return operator_files(wildcards.dataset, dataset_of(wildcards).test)


SECTION = object()  # run_spec's train_vertices: the section's (a variant may set null, the shapes as they are)


def run_spec(wildcards, chosen=None, overrides=None, diffusion=False, seed=None, train_vertices=SECTION):
    """The run record (surfmnet.specs.RunSpec) of a training of the wildcards' dataset: the `model` section
    (diffusion: with `diffusion.model` over it), the preset `chosen` (default: the dataset's `preset`;
    diffusion: its `diffusion_preset`, else `diffusion.preset`) over that, a study variant's `overrides` last;
    seeded by ``seed``, else the `seed` wildcard (studies: the first of `train.seeds`); trained on copies
    decimated to ``train_vertices`` (default: `diffusion.train_vertices` for diffusion, none otherwise)."""
    if diffusion:
        model, descriptor = diffusion_fields(config), config["diffusion"]["descriptor"]
        chosen = chosen or diffusion_preset(wildcards)
        default_vertices = config["diffusion"]["train_vertices"]
    else:
        model, descriptor = config["model"], config["train"]["descriptor"]
        chosen = chosen or preset(wildcards)
        default_vertices = None
    return RunSpec.from_config(
        model,
        chosen,
        overrides,
        seed=int(getattr(wildcards, "seed", STUDY_SEED)) if seed is None else seed,
        descriptor=descriptor,
        device=config["train"]["device"],
        train_vertices=default_vertices if train_vertices is SECTION else train_vertices,
    )


def diffusion_run(wildcards):
    """The DiffusionNet methods' run record, once their bases are checked against the stored eigenpairs."""
    k_sizes(wildcards, diffusion=True)
    return run_spec(wildcards, diffusion=True)


def variant_run(wildcards):
    """A study variant's run record: the study's preset with the variant's overrides (the diffusion study:
    over the DiffusionNet methods' fields), seeded by the variant's `seed` if it sets one."""
    overrides = study_overrides(wildcards.study, wildcards.variant)
    overrides.pop("snapshot_every", None)  # the study's snapshots, not a training field (study_snapshots)
    return run_spec(
        wildcards,
        study_preset(wildcards),
        overrides,
        diffusion=wildcards.study == "diffusion",
        seed=overrides.pop("seed", None),
        train_vertices=overrides.pop("train_vertices", SECTION),
    )


def cache_files(dataset, shapes):
    return [f"results/cache/{HOMES[dataset]}/{s}.h5" for s in shapes]


def remeshing_meshes(wildcards):
    """The remeshing study's dataset and each of its meshings -> their evaluated shapes' caches."""
    names = [wildcards.dataset, *config["studies"]["remeshing"]["datasets"]]
    return {d: cache_files(d, evaluated_shapes(DATASETS[d])) for d in names}


def dijkstra_files(dataset, shapes):
    return [f"results/geodesics_dijkstra/{HOMES[dataset]}/{s}.h5" for s in shapes]


def geodesic_files(dataset, shapes):
    return [f"results/geodesics/{HOMES[dataset]}/{s}.h5" for s in shapes]


def evaluated_shapes(ds):
    return sorted({s for pair in ds.test_pairs() for s in pair})


def methods_for(ds):
    """Configured methods; `_sub` variants are dropped when the train split is every shape."""
    methods = list(config["evaluate"]["methods"])
    if set(ds.train) == set(ds.shapes) and ds.models_from is None:
        methods = [m for m in methods if parse_method(m)["setting"] != "sub"]
    return methods


def model_of(method):
    """Checkpoint stem a method needs (surfmnet_sub, surfmnet_all, fmnet) or None."""
    return parse_method(method)["model"]


def models_dataset(ds):
    """The dataset whose trained networks `ds` evaluates: its own, or `models_from`'s."""
    return ds.models_from or ds.name


def model_input(wildcards):
    model = model_of(wildcards.method)
    source = models_dataset(dataset_of(wildcards))
    return [f"results/models/{source}/seed{wildcards.seed}/{model}.pt"] if model else []


def method_seeds(method):
    """Seeds a method is evaluated for: every `train.seeds` entry if it trains, else the first."""
    return SEEDS if model_of(method) else SEEDS[:1]


def eval_dirs(dataset, methods, root="results/eval"):
    """Evaluation folders of `methods` on `dataset`, every seed of each, and the (method, seed) of each."""
    pairs = [(m, s) for m in methods for s in method_seeds(m)]
    return [f"{root}/{dataset}/seed{s}/{m}" for m, s in pairs], pairs


def preset(wildcards):
    """The training preset of the wildcards' networks (their dataset's `preset`, else `train.preset`)."""
    return dataset_preset(wildcards, "preset", "train")


def dataset_preset(wildcards, key, section):
    """The preset the dataset that trains the wildcards' networks (its own, or `models_from`'s) names under
    `key`, else the `preset` of config section `section`."""
    ds = DATASETS[models_dataset(dataset_of(wildcards))]
    if getattr(ds, key):
        return named_preset(config, getattr(ds, key), f"datasets.{ds.name}.{key}")
    return named_preset(config, config[section]["preset"], f"{section}.preset")


def fmnet_preset(wildcards):
    """The FMNet baseline's schedule: the dataset's preset, capped at `train.fmnet_max_steps` steps."""
    return capped_steps(preset(wildcards), config["train"]["fmnet_max_steps"])


def k_sizes(wildcards, chosen=None, studies=False, diffusion=False):
    """Every basis size of the wildcards' dataset (surfmnet.workflow.settings.basis_sizes)."""
    ds = dataset_of(wildcards)
    return basis_sizes(
        config,
        run_spec(wildcards, chosen),
        ds.preprocess["k_eig"],
        ds.name,
        studies=studies,
        diffusion=run_spec(wildcards, diffusion=True) if diffusion else None,
    )


def optimisation_k(wildcards):
    """Basis size of the fmap_* optimisation; other methods read K from their checkpoint."""
    return k_sizes(wildcards)["fmap"]


def evaluation_spec(wildcards, seed=None):
    """The evaluation record (EvaluationSpec, as plain values) of the wildcards' dataset: the
    `evaluate` section with its basis sizes resolved, seeded by the wildcards' seed (or ``seed``)."""
    return EvaluationSpec.from_config(
        config["evaluate"],
        fmap_k=optimisation_k(wildcards),
        zoomout_k=k_sizes(wildcards)["zoomout"],
        seed=int(wildcards.seed) if seed is None else seed,
    ).as_dict()


def evaluate_params(seed=None):
    """The params the evaluate rules (`evaluate`, `evaluate_variant`, `evaluate_ordered_pairs`) share: the
    evaluation record (seeded by the `seed` wildcard, or ``seed``) and the network's input; each rule adds
    its shapes and pairs."""
    return dict(
        code=code("evaluate"),
        evaluation=lambda w: evaluation_spec(w, seed=seed),
        descriptor=config["train"]["descriptor"],
        device=config["train"]["device"],
    )


def diffusion_preset(wildcards):
    """The DiffusionNet methods' preset of the wildcards' networks (their dataset's `diffusion_preset`, else
    `diffusion.preset`)."""
    return dataset_preset(wildcards, "diffusion_preset", "diffusion")


def study_preset(wildcards, study=None):
    """The preset variants of `study` (default: the `study` wildcard) train with: `studies.preset` (the
    training and schedule studies: their own `preset`; the diffusion study: the dataset's DiffusionNet
    preset), else the dataset's own."""
    study = study or getattr(wildcards, "study", None)
    if study == "diffusion":
        return diffusion_preset(wildcards)
    if study in ("training", "schedule"):
        name, key = config["studies"][study]["preset"], f"studies.{study}.preset"
    else:
        name, key = config["studies"]["preset"], "studies.preset"
    return named_preset(config, name, key) if name else preset(wildcards)


def study_schedule(wildcards, with_k):
    """The studies' schedule in words (named in their tables and plots)."""
    chosen = study_preset(wildcards)
    k_eig = k_sizes(wildcards, chosen)["model"] if with_k else None
    return describe_schedule(chosen, k_eig=k_eig, n_pairs=len(study_pairs(dataset_of(wildcards))))


def models_for(ds):
    """Checkpoint stems the dataset's methods need."""
    return sorted({model_of(m) for m in methods_for(ds)} - {None})


def built_shapes(ds):
    """Shapes whose caches the requested methods read: the test shapes and any model's training shapes."""
    shapes = set(ds.test)
    for model in models_for(ds):
        if ds.train_from is None and ds.models_from is None:
            shapes |= set(ds.shapes_for("all" if model.endswith("_all") else "sub"))
    return sorted(shapes)


def trained_runs(ds):
    """(model, seed) of every training the dataset's methods need."""
    return [(m, s) for m in models_for(ds) for s in SEEDS]


def report_inputs(w):
    ds = dataset_of(w)
    source = models_dataset(ds)
    return {
        "evals": eval_dirs(w.dataset, methods_for(ds))[0],
        "train_benchmarks": [f"results/benchmarks/{source}/train/seed{s}/{m}.tsv" for m, s in trained_runs(ds)],
        "train_logs": [f"results/models/{source}/seed{s}/{m}.csv" for m, s in trained_runs(ds)],
        "preprocess_benchmarks": [
            f"results/benchmarks/{HOMES[w.dataset]}/{rule}/{s}.tsv"
            for s in built_shapes(ds)
            for rule in ("prepare_mesh", "spectral", "cache")
        ],
        "geodesic_benchmarks": [
            f"results/benchmarks/{HOMES[w.dataset]}/geodesics/{s}.tsv" for s in evaluated_shapes(ds)
        ],
    }


def k_sensitivity_evals(wildcards):
    """Evaluation folders of the K study; every K must fit in the stored basis (named error otherwise)."""
    k_sizes(wildcards, study_preset(wildcards), studies=True)
    return [f"results/studies/{wildcards.dataset}/k_sensitivity/k{k}/eval" for k in config["studies"]["k_values"]]


def study_overrides(study, variant):
    """Model and schedule fields a study variant changes."""
    if study == "ablation":
        by_slug = {slug: name for name, slug in ABLATION_SLUGS.items()}
        return {"enabled": list(ABLATION_VARIANTS[by_slug[variant]])}
    if study == "k_sensitivity":
        return {"k_eig": int(variant.lstrip("k"))}
    if study == "training":
        # the wall-clock budget ends every variant, not the preset's step count
        return dict(
            config["studies"]["training"]["variants"][variant],
            max_seconds=config["studies"]["training"]["seconds"],
            n_steps=10**7,
        )
    if study == "schedule":
        # steps (not wall-clock) end every variant: a decaying learning rate needs its n_steps
        return dict(config["studies"]["schedule"]["variants"][variant])
    if study == "diffusion":
        # the same steps for every variant that names none, whatever the load: no wall-clock budget
        settings = config["studies"]["diffusion"]
        return {"n_steps": settings["n_steps"], **settings["variants"][variant], "max_seconds": None}
    if study == "correlation":
        return {}
    raise ValueError(f"unknown study {study!r}")


def study_snapshots(study, variant, n_steps):
    """Snapshots a study variant of ``n_steps`` keeps: by steps (correlation, schedule and diffusion, where a
    variant may set its own `snapshot_every`; ablation: half-way, to check that its ranking has settled) or by
    wall-clock time (training)."""
    if study == "ablation":
        return {"every": max(1, n_steps // 2)}
    if study == "correlation":
        return {"every": config["studies"]["correlation"]["snapshot_every"]}
    if study == "training":
        training = config["studies"]["training"]
        return {"seconds": training["seconds"] / training["snapshots"]}
    if study in ("schedule", "diffusion"):
        own = config["studies"][study]["variants"][variant].get("snapshot_every")
        return {"every": own or config["studies"][study]["snapshot_every"]}
    return {}


def study_variant_pairs(wildcards):
    """Validation pairs a study's variants are evaluated on."""
    ds = dataset_of(wildcards)
    if wildcards.study == "training":
        return study_pairs(ds)[: config["studies"]["training"]["n_pairs"]]
    return study_pairs(ds)


def study_shapes(ds):
    """Validation shapes the studies select on: never test shapes (a named error when there are none)."""
    if not ds.val_pairs():
        raise ValueError(
            f"dataset {ds.name!r} has no validation pairs with ground truth: the studies select settings on "
            f"validation shapes, never on test shapes; set datasets.{ds.name}.split.val (e.g. the last 10 "
            f"shapes of the train range)"
        )
    return list(ds.val)


def study_pairs(ds):
    """Validation pairs the studies evaluate on: all, or the first `studies.n_pairs`."""
    study_shapes(ds)
    n = config["studies"]["n_pairs"]
    pairs = ds.val_pairs()
    return pairs[:n] if n else pairs


def study_evaluated(ds):
    """Validation shapes the study pairs read geodesics of."""
    return sorted({s for pair in study_pairs(ds) for s in pair})
