# Maps for every test pair, geodesic errors where ground truth exists, and the result folder.


rule evaluate:
    input:
        model=model_input,
        caches=lambda w: cache_files(w.dataset, dataset_of(w).test),
        geodesics=lambda w: geodesic_files(w.dataset, evaluated_shapes(dataset_of(w))),
    output:
        directory("results/eval/{dataset}/{method}"),
    params:
        test=lambda w: dataset_of(w).test,
        pairs=lambda w: dataset_of(w).match_pairs(),
        evaluated=lambda w: evaluated_shapes(dataset_of(w)),
        icp_iters=config["evaluate"]["icp_iters"],
        zoomout=config["evaluate"]["zoomout"],
        fmap_basic_iters=config["evaluate"]["fmap_basic_iters"],
        k_eig=lambda w: optimisation_k(w),
        descriptor=config["train"]["descriptor"],
        device=config["train"].get("device", "auto"),
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/evaluate/{method}.log",
    benchmark:
        "results/benchmarks/{dataset}/evaluate/{method}.tsv"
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
    params:
        methods=lambda w: methods_for(dataset_of(w)),
        models=lambda w: sorted({model_of(m) for m in methods_for(dataset_of(w))} - {None}),
        preprocess_benchmarks=lambda w: [f"results/benchmarks/{w.dataset}/{r}/{s}.tsv"
                                         for s in dataset_of(w).shapes for r in ("prepare_mesh", "spectral", "cache")],
        geodesic_benchmarks=lambda w: [f"results/benchmarks/{w.dataset}/geodesics/{s}.tsv"
                                       for s in evaluated_shapes(dataset_of(w))],
        curve_max=config["evaluate"]["curve_max"],
    conda:
        "../envs/surfmnet.yaml"
    log:
        "logs/{dataset}/report.log",
    script:
        "../scripts/report.py"
