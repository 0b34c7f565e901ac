import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.evaluation.report import paper_results
from surfmnet.workflow.glue import run_rule
from surfmnet.evaluation.report import field_results
from surfmnet.evaluation.studies import (ablation_report, k_sensitivity_report, protocol_report, remeshing_report,
                                         training_report)
from surfmnet.evaluation.study_runs import correlation_study

p, out, dataset = snakemake.params, snakemake.output, snakemake.wildcards.dataset
if snakemake.rule == "ablation_study":
    run_rule(snakemake, ablation_report, out.md, out.csv, dict(zip(p.names, snakemake.input)), paper_results(),
             dataset, schedule=p.schedule, out_png=out.png)
elif snakemake.rule == "k_sensitivity_study":
    run_rule(snakemake, k_sensitivity_report, out.png, out.csv, dict(zip(p.names, snakemake.input)), dataset,
             schedule=p.schedule)
elif snakemake.rule in ("training_study", "schedule_study"):
    run_rule(snakemake, training_report, out.md, out.csv, out.png, dict(zip(p.names, snakemake.input.curves)),
             p.overrides, dict(zip(p.names, snakemake.input.logs)), dataset, schedule=p.schedule,
             study=snakemake.wildcards.get("study", "training"), seed=p.seed)
elif snakemake.rule == "remeshing_study":
    n = len(p.names)
    variants = {d: dict(zip(p.names, snakemake.input.variants[i * n:(i + 1) * n])) for i, d in enumerate(p.variants)}
    run_rule(snakemake, remeshing_report, out.md, out.csv, dict(zip(p.names, snakemake.input.reference)), variants,
             dataset, descriptions=p.remesh, meshes=p.meshes)
elif snakemake.rule == "protocol_study":
    run_rule(snakemake, protocol_report, out.md, out.csv, dict(zip(p.names, snakemake.input.ours)),
             dict(zip(p.names, snakemake.input.ordered)), dataset, published=field_results(dataset))
else:  # correlation_study
    run_rule(snakemake, correlation_study, out.png, out.json, snakemake.input.curve, snakemake.input.log_csv,
             snakemake.input.model, dict(zip(p.test, snakemake.input.caches)), [tuple(x) for x in p.pairs], dataset,
             descriptor=p.descriptor, seed=p.seed)
