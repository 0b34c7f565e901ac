# SLURM cluster through snakemake-executor-plugin-slurm:
#   snakemake --profile workflow/profiles/slurm results/faust_remeshed
# Training asks for a GPU.
# Set your account/partition once here (or on the command line with --default-resources).
executor: slurm
jobs: 200
latency-wait: 60
retries: 1
rerun-incomplete: true
rerun-triggers: [mtime, params, input, software-env, code]
# Per-shape preprocessing (group "preprocess" in workflow/rules/preprocess.smk) runs 50 shapes per SLURM
# job, every stage of each, not one job per shape and stage (seconds each); geodesics stay one job each.
# `cores` caps a group job's width (8 of its jobs at a time) and each job's threads; a group job asks for
# the sum of its layers' runtimes below. A local run ignores groups.
group-components:
  - preprocess=50
cores: 8
default-resources:
  mem_mb: 2000
  runtime: 30          # minutes
  # slurm_account: my_account
  # slurm_partition: cpu
set-threads:
  train: 4
  evaluate: 4
set-resources:
  synthetic_shape: {runtime: 2}
  prepare_mesh: {runtime: 5}
  spectral: {runtime: 5}
  cache: {runtime: 2}
  operators: {runtime: 2}
  geodesics:
    mem_mb: 4000
    runtime: 30
  train:
    mem_mb: 16000
    runtime: 240
    gpu: 1
    # slurm_partition: gpu
  evaluate:
    mem_mb: 8000
    runtime: 120
  report:
    mem_mb: 4000
