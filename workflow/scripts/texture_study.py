import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.workflow.glue import run_rule
from surfmnet.evaluation.studies import texture_pictures

p = snakemake.params
maps = {m: str(Path(d) / "maps") for m, d in zip(p.methods, snakemake.input.evals)}
run_rule(snakemake, texture_pictures, snakemake.output[0], dict(zip(p.test, snakemake.input.caches)), maps,
         [tuple(x) for x in p.pairs])
