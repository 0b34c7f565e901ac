import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

import torch

from surfmnet.evaluation.evaluate import evaluate_method
from surfmnet.workflow.glue import run_rule
from surfmnet.specs import EvaluationSpec

torch.set_num_threads(snakemake.threads)
p = snakemake.params
caches = dict(zip(p.test, snakemake.input.caches))
geodesics = dict(zip(p.evaluated, snakemake.input.geodesics))
model = snakemake.input.get("model")
model = ([model] if isinstance(model, str) else list(model or [])) or [None]
operators = list(snakemake.input.get("operators", None) or [])
operators = dict(zip(p.test, operators)) if operators else None  # the diffusion backbone's
method = p.get("method") or snakemake.wildcards.method  # study variants name theirs in params
spec = EvaluationSpec(**p.evaluation)
run_rule(snakemake, evaluate_method, method, model[0], caches, geodesics, [tuple(pair) for pair in p.pairs],
         snakemake.output[0], spec, descriptor=p.descriptor, device=p.device, operator_paths=operators)
