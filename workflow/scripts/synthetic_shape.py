import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.workflow.stages import generate_synthetic_shape
from surfmnet.workflow.glue import run_rule

gen = snakemake.params.generator
run_rule(snakemake, generate_synthetic_shape, snakemake.params.out_dir, snakemake.params.index,
         n_vertices=int(gen["n_vertices"]), seed=int(gen["seed"]))
