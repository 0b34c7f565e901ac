import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.workflow.glue import run_rule
from surfmnet.workflow.stages import build_operators

run_rule(snakemake, build_operators, snakemake.input[0], snakemake.output[0])
