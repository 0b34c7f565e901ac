import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

import torch

from surfmnet.specs import EvaluationSpec
from surfmnet.workflow.glue import run_rule
from surfmnet.evaluation.study_runs import evaluate_snapshots

torch.set_num_threads(snakemake.threads)
p = snakemake.params
operators = list(snakemake.input.get("operators", None) or [])  # the diffusion backbone's
run_rule(snakemake, evaluate_snapshots, snakemake.output.curve, snakemake.input.snapshots, snakemake.input.model,
         dict(zip(p.test, snakemake.input.caches)), dict(zip(p.evaluated, snakemake.input.geodesics)),
         [tuple(x) for x in p.pairs], snakemake.output.evals, EvaluationSpec(**p.evaluation), descriptor=p.descriptor,
         device=p.device, operator_paths=dict(zip(p.test, operators)) if operators else None)
