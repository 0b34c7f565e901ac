import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.workflow.glue import run_rule
from surfmnet.specs import PreprocessSpec
from surfmnet.workflow.stages import build_cache

p = snakemake.params
# the descriptor part of the record: the spectral file records k_eig and the Laplacian (build_cache)
spec = PreprocessSpec.from_config({"shot": p.shot, "wks": p.wks, "hks": p.hks})
run_rule(snakemake, build_cache, snakemake.input.mesh, snakemake.input.spectral, snakemake.output[0], spec)
