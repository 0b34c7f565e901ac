# Unsupervised training: `sub` optimises on the train split, `all` on every shape.
# Neither reads ground truth. `train_diffusion`: the same losses on DiffusionNet features. One model per seed of
# `train.seeds` (results/models/<d>/seed<s>/); an interrupted run resumes from its folder's resume_<model>.pt.
# A preset with `monitor_every` also reads the validation shapes' caches (`monitor`, none otherwise) and keeps
# the model with the lowest unsupervised validation loss


rule train:
    input:
        unpack(lambda w: training_inputs(w, run_spec(w), w.setting)),
    output:
        model="results/models/{dataset}/seed{seed}/surfmnet_{setting}.pt",
        log_csv="results/models/{dataset}/seed{seed}/surfmnet_{setting}.csv",
    log:
        "logs/{dataset}/train/seed{seed}/surfmnet_{setting}.log",
    benchmark:
        "results/benchmarks/{dataset}/train/seed{seed}/surfmnet_{setting}.tsv"
    conda:
        "../envs/surfmnet.yaml"
    # one thread: two trainings (sub and all, seeds, study variants) share the cores side by side
    # (config/README.md, "Threads, precision and the scheduler"); a profile or --set-threads overrides it
    threads: 1
    resources:
        mem_mb=4000,
    params:
        code=code("train"),
        run=lambda w: run_spec(w).as_dict(),
        resume="results/models/{dataset}/seed{seed}/resume_{setting}.pt",
    script:
        "../scripts/train.py"


use rule train as train_diffusion with:
    input:
        unpack(lambda w: training_inputs(w, diffusion_run(w), w.setting)),
    output:
        model="results/models/{dataset}/seed{seed}/diffusion_{setting}.pt",
        log_csv="results/models/{dataset}/seed{seed}/diffusion_{setting}.csv",
    log:
        "logs/{dataset}/train/seed{seed}/diffusion_{setting}.log",
    benchmark:
        "results/benchmarks/{dataset}/train/seed{seed}/diffusion_{setting}.tsv"
    params:
        code=code("train"),
        run=lambda w: diffusion_run(w).as_dict(),
        resume="results/models/{dataset}/seed{seed}/resume_diffusion_{setting}.pt",


rule train_fmnet:
    """Supervised FMNet baseline (Litany et al. 2017): soft-error loss against ground truth and
    geodesics of the `sub` shapes (train + val, the published train split, as the `sub` networks).
    Needs geodesic matrices of every training shape."""
    input:
        unpack(fmnet_inputs),
    output:
        model="results/models/{dataset}/seed{seed}/fmnet.pt",
        log_csv="results/models/{dataset}/seed{seed}/fmnet.csv",
    log:
        "logs/{dataset}/train/seed{seed}/fmnet.log",
    benchmark:
        "results/benchmarks/{dataset}/train/seed{seed}/fmnet.tsv"
    conda:
        "../envs/surfmnet.yaml"
    threads: 2
    resources:
        mem_mb=4000,
    params:
        code=code("train_fmnet"),
        run=lambda w: run_spec(w, fmnet_preset(w)).as_dict(),
        resume="results/models/{dataset}/seed{seed}/resume_fmnet.pt",
    script:
        "../scripts/train_fmnet.py"
