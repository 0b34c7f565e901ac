import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.report import paper_results
from surfmnet.runner import run_rule
from surfmnet.studies import ablation_report, k_sensitivity_report

evals = dict(zip(snakemake.params.names, snakemake.input))
if snakemake.rule == "ablation_study":
    run_rule(snakemake, ablation_report, snakemake.output.md, snakemake.output.csv, evals, paper_results(),
             snakemake.wildcards.dataset, schedule=snakemake.params.schedule, out_png=snakemake.output.png)
else:
    run_rule(snakemake, k_sensitivity_report, snakemake.output.png, snakemake.output.csv, evals,
             snakemake.wildcards.dataset, schedule=snakemake.params.schedule)
