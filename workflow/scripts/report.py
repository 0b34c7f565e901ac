import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.evaluation.report import build_report, by_method_and_seed
from surfmnet.workflow.glue import run_rule

p = snakemake.params
run_rule(snakemake, build_report, snakemake.wildcards.dataset, snakemake.output[0],
         by_method_and_seed(p.evals, snakemake.input.evals), list(snakemake.input.preprocess_benchmarks),
         list(snakemake.input.geodesic_benchmarks), by_method_and_seed(p.trained, snakemake.input.train_benchmarks),
         curve_max=p.curve_max, train_logs=by_method_and_seed(p.trained, snakemake.input.train_logs))
