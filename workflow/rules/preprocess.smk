# Per-shape preprocessing: one job per shape and stage, independent, parallel under --cores N. On a cluster
# the stages but geodesics share the group "preprocess": 50 shapes per job (workflow/profiles/slurm).


rule synthetic_shape:
    output:
        mesh=f"{config['data_dir']}/{{dataset}}/off/{{shape}}.off",
        corres=f"{config['data_dir']}/{{dataset}}/corres/{{shape}}.vts",
    log:
        "logs/{dataset}/synthetic_shape/{shape}.log",
    wildcard_constraints:
        dataset=_alternation(GENERATED),
        shape=r"shape_\d+",
    group:
        "preprocess"
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("synthetic_shape"),
        generator=lambda w: dataset_of(w).generator,
        index=lambda w: int(w.shape.split("_")[1]),
        out_dir=lambda w: str(dataset_of(w).path),
    script:
        "../scripts/synthetic_shape.py"


rule prepare_mesh:
    input:
        mesh=mesh_file,
        gt=gt_file,
    output:
        "results/mesh/{dataset}/{shape}.h5",
    log:
        "logs/{dataset}/prepare_mesh/{shape}.log",
    benchmark:
        "results/benchmarks/{dataset}/prepare_mesh/{shape}.tsv"
    group:
        "preprocess"
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("prepare_mesh"),
        ground_truth=lambda w: dataset_of(w).ground_truth,
        remesh_target=lambda w: dataset_of(w).remesh_target,
        remesh_style=lambda w: dataset_of(w).remesh_style,
        laplacian=lambda w: prep(w, "laplacian"),
    script:
        "../scripts/prepare_mesh.py"


rule spectral:
    input:
        "results/mesh/{dataset}/{shape}.h5",
    output:
        "results/spectral/{dataset}/{shape}.h5",
    log:
        "logs/{dataset}/spectral/{shape}.log",
    benchmark:
        "results/benchmarks/{dataset}/spectral/{shape}.tsv"
    group:
        "preprocess"
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("spectral"),
        k=lambda w: prep(w, "k_eig"),
        laplacian=lambda w: prep(w, "laplacian"),
    script:
        "../scripts/spectral.py"


rule cache:
    input:
        mesh="results/mesh/{dataset}/{shape}.h5",
        spectral="results/spectral/{dataset}/{shape}.h5",
    output:
        "results/cache/{dataset}/{shape}.h5",
    log:
        "logs/{dataset}/cache/{shape}.log",
    benchmark:
        "results/benchmarks/{dataset}/cache/{shape}.tsv"
    group:
        "preprocess"
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("cache"),
        shot=lambda w: prep(w, "shot"),
        wks=lambda w: prep(w, "wks"),
        hks=lambda w: prep(w, "hks"),
    script:
        "../scripts/cache.py"


rule operators:
    """DiffusionNet's tangent frames and gradient operators, beside the cache; built only for
    shapes a diffusion method trains or tests on."""
    input:
        "results/cache/{dataset}/{shape}.h5",
    output:
        "results/operators/{dataset}/{shape}.h5",
    log:
        "logs/{dataset}/operators/{shape}.log",
    benchmark:
        "results/benchmarks/{dataset}/operators/{shape}.tsv"
    group:
        "preprocess"
    conda:
        "../envs/surfmnet.yaml"
    params:
        code=code("operators"),
    script:
        "../scripts/operators.py"


rule geodesics:
    input:
        "results/mesh/{dataset}/{shape}.h5",
    output:
        "results/geodesics/{dataset}/{shape}.h5",
    log:
        "logs/{dataset}/geodesics/{shape}.log",
    benchmark:
        "results/benchmarks/{dataset}/geodesics/{shape}.tsv"
    # before any training: a job left waiting beside a running one makes the scheduler re-run every cycle
    priority: 2
    conda:
        "../envs/surfmnet.yaml"
    resources:
        mem_mb=1500,
    params:
        code=code("geodesics"),
        method=lambda w: prep(w, "geodesics")["method"],
        subdivisions=lambda w: prep(w, "geodesics")["subdivisions"],
        radius=lambda w: prep(w, "geodesics")["radius"],
    script:
        "../scripts/geodesics.py"


rule dataset_cache:
    """Every shape's cache of a dataset (target: results/cache/<dataset>.done)."""
    input:
        lambda w: cache_files(w.dataset, dataset_of(w).shapes),
    output:
        touch("results/cache/{dataset}.done"),
