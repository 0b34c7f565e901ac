import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.evaluation.report import build_report
from surfmnet.workflow.glue import run_rule

p = snakemake.params
run_rule(snakemake, build_report, snakemake.wildcards.dataset, snakemake.output[0],
         dict(zip(p.methods, snakemake.input.evals)), list(snakemake.input.preprocess_benchmarks),
         list(snakemake.input.geodesic_benchmarks), dict(zip(p.models, snakemake.input.train_benchmarks)),
         curve_max=p.curve_max, train_logs=dict(zip(p.models, snakemake.input.train_logs)))
