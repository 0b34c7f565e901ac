# Local execution (picked up automatically by `snakemake` run from the repository root).
# Threads and resources live in the rules; a profile given with --profile (e.g. slurm) overrides them.
printshellcmds: false
keep-going: false
rerun-incomplete: true
rerun-triggers: [mtime, params, input, software-env, code]
# The greedy scheduler on a 10 s cycle instead of the ILP one re-run every second (the default 100/1s rate
# limit) while a job waits for cores, which takes CPU from a training beside it (config/README.md;
# measured in docs/results.md, "Precision, threads and scheduling").
scheduler: greedy
max-jobs-per-timespan: 100/10s
