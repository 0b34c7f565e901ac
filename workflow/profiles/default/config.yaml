# Local execution (picked up automatically by `snakemake` run from the repository root).
# Threads and resources live in the rules; a profile given with --profile (e.g. slurm) overrides them.
printshellcmds: false
keep-going: false
rerun-incomplete: true
rerun-triggers: [mtime, params, input, software-env, code]
