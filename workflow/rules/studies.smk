# Opt-in studies (not part of `rule all`), each its own target under results/studies/<dataset>/:
#   results/studies/<d>/ablation.md      penalty subsets (paper: Table 1 and supplementary table)
#   results/studies/<d>/k_sensitivity.png   K in config studies.k_values (supplementary figure)
#   results/studies/<d>/correlation.png  unsupervised loss vs true error over training
#   results/studies/<d>/texture          texture-transfer pictures for a few test pairs
# All train on the train split (setting `sub`) with `studies.preset` (else the dataset's preset).


rule train_variant:
    input:
        lambda w: cache_files(w.dataset, dataset_of(w).train),
    output:
        model="results/studies/{dataset}/{study}/{variant}/model.pt",
        log_csv="results/studies/{dataset}/{study}/{variant}/train.csv",
    wildcard_constraints:
        study="ablation|k_sensitivity",
    params:
        model=config["model"],
        preset=lambda w: study_preset(w),
        seed=config["train"]["seed"],
        descriptor=config["train"]["descriptor"],
        device=config["train"].get("device", "auto"),
        overrides=lambda w: study_overrides(w.study, w.variant),
        resume="results/studies/{dataset}/{study}/{variant}/resume.pt",
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/studies/{study}/{variant}/train.log",
    benchmark:
        "results/benchmarks/{dataset}/studies/{study}/{variant}/train.tsv"
    script:
        "../scripts/train.py"


rule evaluate_variant:
    input:
        model="results/studies/{dataset}/{study}/{variant}/model.pt",
        caches=lambda w: cache_files(w.dataset, dataset_of(w).test),
        geodesics=lambda w: geodesic_files(w.dataset, evaluated_shapes(dataset_of(w))),
    output:
        directory("results/studies/{dataset}/{study}/{variant}/eval"),
    wildcard_constraints:
        study="ablation|k_sensitivity",
    params:
        method="surfmnet_sub",
        test=lambda w: dataset_of(w).test,
        pairs=lambda w: study_pairs(dataset_of(w)),
        evaluated=lambda w: evaluated_shapes(dataset_of(w)),
        descriptor=config["train"]["descriptor"],
        device=config["train"].get("device", "auto"),
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/studies/{study}/{variant}/evaluate.log",
    benchmark:
        "results/benchmarks/{dataset}/studies/{study}/{variant}/evaluate.tsv"
    script:
        "../scripts/evaluate_variant.py"


rule ablation_study:
    input:
        lambda w: [f"results/studies/{w.dataset}/ablation/{v}/eval" for v in ABLATION_SLUGS.values()],
    output:
        md="results/studies/{dataset}/ablation.md",
        csv="results/studies/{dataset}/ablation.csv",
        png=report("results/studies/{dataset}/ablation.png", caption="../report/ablation.rst",
                   category="Studies", subcategory="{dataset}"),
    params:
        names=list(ABLATION_SLUGS),
        schedule=lambda w: study_schedule(w, with_k=True),
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/studies/ablation.log",
    script:
        "../scripts/study_report.py"


rule k_sensitivity_study:
    input:
        lambda w: [f"results/studies/{w.dataset}/k_sensitivity/k{k}/eval" for k in config["studies"]["k_values"]],
    output:
        png=report("results/studies/{dataset}/k_sensitivity.png", caption="../report/k_sensitivity.rst",
                   category="Studies", subcategory="{dataset}"),
        csv="results/studies/{dataset}/k_sensitivity.csv",
    params:
        names=config["studies"]["k_values"],
        schedule=lambda w: study_schedule(w, with_k=False),
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/studies/k_sensitivity.log",
    script:
        "../scripts/study_report.py"


rule correlation_study:
    input:
        caches=lambda w: cache_files(w.dataset, dataset_of(w).train + dataset_of(w).test),
        geodesics=lambda w: geodesic_files(w.dataset, evaluated_shapes(dataset_of(w))),
    output:
        png=report("results/studies/{dataset}/correlation.png", caption="../report/correlation.rst",
                   category="Studies", subcategory="{dataset}"),
        json="results/studies/{dataset}/correlation.json",
        log_csv="results/studies/{dataset}/correlation/train.csv",
        snapshots=directory("results/studies/{dataset}/correlation/snapshots"),
    params:
        model=config["model"],
        preset=lambda w: study_preset(w),
        seed=config["train"]["seed"],
        descriptor=config["train"]["descriptor"],
        device=config["train"].get("device", "auto"),
        train=lambda w: dataset_of(w).train,
        test=lambda w: dataset_of(w).test,
        evaluated=lambda w: evaluated_shapes(dataset_of(w)),
        pairs=lambda w: study_pairs(dataset_of(w)),
        every=config["studies"]["correlation"]["snapshot_every"],
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/studies/correlation.log",
    benchmark:
        "results/benchmarks/{dataset}/studies/correlation.tsv"
    script:
        "../scripts/correlation_study.py"


rule texture_study:
    input:
        evals=lambda w: [f"results/eval/{w.dataset}/{m}" for m in config["studies"]["texture"]["methods"]],
        caches=lambda w: cache_files(w.dataset, dataset_of(w).test),
    output:
        report(directory("results/studies/{dataset}/texture"), patterns=["{name}.png"],
               caption="../report/texture.rst", category="Studies", subcategory="{dataset}"),
    params:
        methods=config["studies"]["texture"]["methods"],
        test=lambda w: dataset_of(w).test,
        pairs=lambda w: dataset_of(w).match_pairs()[: config["studies"]["texture"]["n_pairs"]],
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/studies/texture.log",
    script:
        "../scripts/texture_study.py"
