# Maps for every test pair, geodesic errors where ground truth exists, and the result folder.


rule evaluate:
    input:
        model=model_input,
        caches=lambda w: cache_files(w.dataset, dataset_of(w).test),
        geodesics=lambda w: geodesic_files(w.dataset, evaluated_shapes(dataset_of(w))),
        operators=operator_input,
    output:
        directory("results/eval/{dataset}/seed{seed}/{method}"),
    log:
        "logs/{dataset}/evaluate/seed{seed}/{method}.log",
    benchmark:
        "results/benchmarks/{dataset}/evaluate/seed{seed}/{method}.tsv"
    # a model's evaluations before the next training (see geodesics)
    priority: 1
    conda:
        "../envs/surfmnet.yaml"
    threads: 2
    resources:
        mem_mb=4000,
    params:
        **evaluate_params(),
        test=lambda w: dataset_of(w).test,
        pairs=lambda w: dataset_of(w).match_pairs(),
        evaluated=lambda w: evaluated_shapes(dataset_of(w)),
    script:
        "../scripts/evaluate.py"


rule report:
    input:
        unpack(report_inputs),
    output:
        report(
            directory("results/{dataset}"),
            patterns=["{name}.png", "{name}.csv"],
            caption="../report/results.rst",
            category="Results",
            subcategory="{dataset}",
        ),
    log:
        "logs/{dataset}/report.log",
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("report"),
        evals=lambda w: eval_dirs(w.dataset, methods_for(dataset_of(w)))[1],
        trained=lambda w: trained_runs(dataset_of(w)),
        curve_max=config["evaluate"]["curve_max"],
    script:
        "../scripts/report.py"
