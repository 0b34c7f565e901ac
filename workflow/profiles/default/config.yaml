# Local execution (picked up automatically by `snakemake` run from the repository root).
# Threads and resources live in the rules; a profile given with --profile (e.g. slurm) overrides them.
printshellcmds: false
keep-going: false
rerun-incomplete: true
rerun-triggers: [mtime, params, input, software-env, code]
# The ILP scheduler, re-run every second while a job waits for cores (the default 100/1s rate limit),
# took a third of a core beside a 2-thread training (0.18 s per step instead of 0.12); greedy on a 10 s cycle idles.
scheduler: greedy
max-jobs-per-timespan: 100/10s
