# Opt-in studies (not part of `rule all`), each its own target under results/studies/<dataset>/:
#   results/studies/<d>/ablation.md         penalty subsets (paper: Table 1 and supplementary table)
#   results/studies/<d>/k_sensitivity.png   K in config studies.k_values (supplementary figure)
#   results/studies/<d>/correlation.png     unsupervised loss vs true error over training
#   results/studies/<d>/training.md         loss conventions, initialisation and schedule under one budget
#   results/studies/<d>/schedule.md         steps, learning-rate schedules, samples and early stopping (error vs time)
#   results/studies/<d>/diffusion.md        DiffusionNet variants (dropout, the map solve's mask, ...) at equal steps
#   results/studies/<d>/texture             texture-transfer pictures for a few test pairs
# All train on the train split alone (not `val`; of `train_from`'s dataset where the dataset sets one) with
# `studies.preset` (else the dataset's preset; the diffusion study: `diffusion.preset`) and the first of
# `train.seeds`, and are evaluated on validation pairs (`split.val`), never on test pairs.


use rule train as train_variant with:
    input:
        unpack(lambda w: training_inputs(w, variant_run(w))),
    output:
        model="results/studies/{dataset}/{study}/{variant}/model.pt",
        log_csv="results/studies/{dataset}/{study}/{variant}/train.csv",
        snapshots=directory("results/studies/{dataset}/{study}/{variant}/snapshots"),
    log:
        "logs/{dataset}/studies/{study}/{variant}/train.log",
    benchmark:
        "results/benchmarks/{dataset}/studies/{study}/{variant}/train.tsv"
    wildcard_constraints:
        study="ablation|k_sensitivity|training|schedule|correlation|diffusion",
    params:
        code=code("train"),
        run=lambda w: variant_run(w).as_dict(),
        snapshots=lambda w: study_snapshots(w.study, w.variant, variant_run(w).get("n_steps")),
        resume="results/studies/{dataset}/{study}/{variant}/resume.pt",


use rule evaluate as evaluate_variant with:
    input:
        model="results/studies/{dataset}/{study}/{variant}/model.pt",
        caches=lambda w: cache_files(w.dataset, study_shapes(dataset_of(w))),
        geodesics=lambda w: geodesic_files(w.dataset, study_evaluated(dataset_of(w))),
    output:
        directory("results/studies/{dataset}/{study}/{variant}/eval"),
    log:
        "logs/{dataset}/studies/{study}/{variant}/evaluate.log",
    benchmark:
        "results/benchmarks/{dataset}/studies/{study}/{variant}/evaluate.tsv"
    wildcard_constraints:
        study="k_sensitivity",
    params:
        **evaluate_params(seed=STUDY_SEED),
        method="surfmnet_sub",
        test=lambda w: study_shapes(dataset_of(w)),
        pairs=lambda w: study_pairs(dataset_of(w)),
        evaluated=lambda w: study_evaluated(dataset_of(w)),


rule evaluate_snapshots:
    """Every snapshot of a study run and its final model on the study's test pairs (a curve)."""
    input:
        model="results/studies/{dataset}/{study}/{variant}/model.pt",
        snapshots="results/studies/{dataset}/{study}/{variant}/snapshots",
        caches=lambda w: cache_files(w.dataset, study_shapes(dataset_of(w))),
        geodesics=lambda w: geodesic_files(w.dataset, study_evaluated(dataset_of(w))),
        operators=lambda w: backbone_operators(variant_run(w), w.dataset, study_shapes(dataset_of(w))),
    output:
        curve="results/studies/{dataset}/{study}/{variant}/curve.json",
        evals=directory("results/studies/{dataset}/{study}/{variant}/snapshot_evals"),
    log:
        "logs/{dataset}/studies/{study}/{variant}/evaluate_snapshots.log",
    benchmark:
        "results/benchmarks/{dataset}/studies/{study}/{variant}/evaluate_snapshots.tsv"
    wildcard_constraints:
        study="ablation|training|schedule|correlation|diffusion",
    conda:
        "../envs/surfmnet.yaml"
    threads: 2
    resources:
        mem_mb=4000,
    params:
        code=code("evaluate_snapshots"),
        test=lambda w: study_shapes(dataset_of(w)),
        evaluated=lambda w: study_evaluated(dataset_of(w)),
        pairs=study_variant_pairs,
        evaluation=lambda w: evaluation_spec(w, seed=STUDY_SEED),
        descriptor=lambda w: variant_run(w).descriptor,
        device=config["train"]["device"],
    script:
        "../scripts/evaluate_snapshots.py"


rule ablation_study:
    input:
        lambda w: [f"results/studies/{w.dataset}/ablation/{v}/curve.json" for v in ABLATION_SLUGS.values()],
    output:
        md="results/studies/{dataset}/ablation.md",
        csv="results/studies/{dataset}/ablation.csv",
        png=report(
            "results/studies/{dataset}/ablation.png",
            caption="../report/ablation.rst",
            category="Studies",
            subcategory="{dataset}",
        ),
    log:
        "logs/{dataset}/studies/ablation.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        names=list(ABLATION_SLUGS),
        schedule=lambda w: study_schedule(w, with_k=True),
    script:
        "../scripts/study_report.py"


rule k_sensitivity_study:
    input:
        k_sensitivity_evals,
    output:
        png=report(
            "results/studies/{dataset}/k_sensitivity.png",
            caption="../report/k_sensitivity.rst",
            category="Studies",
            subcategory="{dataset}",
        ),
        csv="results/studies/{dataset}/k_sensitivity.csv",
    log:
        "logs/{dataset}/studies/k_sensitivity.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        names=config["studies"]["k_values"],
        schedule=lambda w: study_schedule(w, with_k=False),
    script:
        "../scripts/study_report.py"


rule training_study:
    input:
        curves=lambda w: [
            f"results/studies/{w.dataset}/training/{v}/curve.json" for v in config["studies"]["training"]["variants"]
        ],
        logs=lambda w: [
            f"results/studies/{w.dataset}/training/{v}/train.csv" for v in config["studies"]["training"]["variants"]
        ],
    output:
        md="results/studies/{dataset}/training.md",
        csv="results/studies/{dataset}/training.csv",
        png=report(
            "results/studies/{dataset}/training.png",
            caption="../report/training.rst",
            category="Studies",
            subcategory="{dataset}",
        ),
    log:
        "logs/{dataset}/studies/training.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        names=list(config["studies"]["training"]["variants"]),
        overrides=config["studies"]["training"]["variants"],
        schedule=lambda w: training_schedule(w),
        seed=STUDY_SEED,
    script:
        "../scripts/study_report.py"


rule schedule_study:
    """The schedule study (the dataset's preset against other schedules) or the diffusion study (DiffusionNet
    variants, each for `studies.diffusion.n_steps` steps): each variant's error on the validation pairs
    against its training time."""
    input:
        curves=lambda w: [
            f"results/studies/{w.dataset}/{w.study}/{v}/curve.json" for v in config["studies"][w.study]["variants"]
        ],
        logs=lambda w: [
            f"results/studies/{w.dataset}/{w.study}/{v}/train.csv" for v in config["studies"][w.study]["variants"]
        ],
    output:
        md="results/studies/{dataset}/{study}.md",
        csv="results/studies/{dataset}/{study}.csv",
        png=report(
            "results/studies/{dataset}/{study}.png",
            caption="../report/schedule.rst",
            category="Studies",
            subcategory="{dataset}",
        ),
    log:
        "logs/{dataset}/studies/{study}.log",
    wildcard_constraints:
        study="schedule|diffusion",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        names=lambda w: list(config["studies"][w.study]["variants"]),
        overrides=lambda w: config["studies"][w.study]["variants"],
        schedule=lambda w: training_schedule(w, w.study),
        seed=STUDY_SEED,
    script:
        "../scripts/study_report.py"


rule correlation_study:
    input:
        curve="results/studies/{dataset}/correlation/default/curve.json",
        log_csv="results/studies/{dataset}/correlation/default/train.csv",
        model="results/studies/{dataset}/correlation/default/model.pt",
        caches=lambda w: cache_files(w.dataset, study_shapes(dataset_of(w))),
    output:
        png=report(
            "results/studies/{dataset}/correlation.png",
            caption="../report/correlation.rst",
            category="Studies",
            subcategory="{dataset}",
        ),
        json="results/studies/{dataset}/correlation.json",
    log:
        "logs/{dataset}/studies/correlation.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        test=lambda w: study_shapes(dataset_of(w)),
        pairs=lambda w: study_pairs(dataset_of(w)),
        descriptor=config["train"]["descriptor"],
        seed=STUDY_SEED,
    script:
        "../scripts/study_report.py"


rule texture_study:
    input:
        evals=lambda w: [
            f"results/eval/{w.dataset}/seed{STUDY_SEED}/{m}" for m in config["studies"]["texture"]["methods"]
        ],
        caches=lambda w: cache_files(w.dataset, dataset_of(w).test),
    output:
        report(
            directory("results/studies/{dataset}/texture"),
            patterns=["{name}.png"],
            caption="../report/texture.rst",
            category="Studies",
            subcategory="{dataset}",
        ),
    log:
        "logs/{dataset}/studies/texture.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("texture_study"),
        methods=config["studies"]["texture"]["methods"],
        test=lambda w: dataset_of(w).test,
        pairs=lambda w: dataset_of(w).match_pairs()[: config["studies"]["texture"]["n_pairs"]],
    script:
        "../scripts/texture_study.py"


# The ULRSSM family's protocol beside ours (results/studies/<d>/protocols.md): every ordered test
# pair including self-pairs, Dijkstra distances along mesh edges, the mean pooled over all points.
use rule geodesics as geodesics_dijkstra with:
    output:
        "results/geodesics_dijkstra/{dataset}/{shape}.h5",
    log:
        "logs/{dataset}/geodesics_dijkstra/{shape}.log",
    benchmark:
        "results/benchmarks/{dataset}/geodesics_dijkstra/{shape}.tsv"
    params:
        code=code("geodesics"),
        method="dijkstra",
        subdivisions=0,
        radius=0.1,


use rule evaluate as evaluate_ordered_pairs with:
    input:
        model=model_input,
        caches=lambda w: cache_files(w.dataset, dataset_of(w).test),
        geodesics=lambda w: dijkstra_files(w.dataset, evaluated_shapes(dataset_of(w))),
        operators=operator_input,
    output:
        directory("results/eval_ordered_dijkstra/{dataset}/seed{seed}/{method}"),
    log:
        "logs/{dataset}/evaluate_ordered_dijkstra/seed{seed}/{method}.log",
    benchmark:
        "results/benchmarks/{dataset}/evaluate_ordered_dijkstra/seed{seed}/{method}.tsv"
    params:
        **evaluate_params(),
        test=lambda w: dataset_of(w).test,
        pairs=lambda w: dataset_of(w).ordered_pairs(),
        evaluated=lambda w: evaluated_shapes(dataset_of(w)),


rule protocol_study:
    input:
        ours=lambda w: [
            f"results/eval/{w.dataset}/seed{STUDY_SEED}/{m}" for m in config["studies"]["protocols"]["methods"]
        ],
        ordered=lambda w: [
            f"results/eval_ordered_dijkstra/{w.dataset}/seed{STUDY_SEED}/{m}"
            for m in config["studies"]["protocols"]["methods"]
        ],
    output:
        md="results/studies/{dataset}/protocols.md",
        csv="results/studies/{dataset}/protocols.csv",
    log:
        "logs/{dataset}/studies/protocols.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        names=config["studies"]["protocols"]["methods"],
    script:
        "../scripts/study_report.py"


rule remeshing_study:
    """<d>'s networks on the same test shapes meshed otherwise (datasets with models_from: <d>)."""
    input:
        reference=lambda w: [
            f"results/eval/{w.dataset}/seed{STUDY_SEED}/{m}" for m in config["studies"]["remeshing"]["methods"]
        ],
        variants=lambda w: [
            f"results/eval/{d}/seed{STUDY_SEED}/{m}"
            for d in config["studies"]["remeshing"]["datasets"]
            for m in config["studies"]["remeshing"]["methods"]
        ],
        meshes=lambda w: [c for caches in remeshing_meshes(w).values() for c in caches],
    output:
        md="results/studies/{dataset}/remeshing.md",
        csv="results/studies/{dataset}/remeshing.csv",
    log:
        "logs/{dataset}/studies/remeshing.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("study_report"),
        names=config["studies"]["remeshing"]["methods"],
        variants=config["studies"]["remeshing"]["datasets"],
        meshes=remeshing_meshes,
        remesh=lambda w: {
            d: f"{DATASETS[d].remesh_style} remeshing to {DATASETS[d].remesh_target} vertices"
            for d in config["studies"]["remeshing"]["datasets"]
        },
    script:
        "../scripts/study_report.py"
