import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.workflow.stages import prepare_mesh
from surfmnet.workflow.glue import run_rule

p = snakemake.params
run_rule(snakemake, prepare_mesh, snakemake.input.mesh, snakemake.output[0], dataset=snakemake.wildcards.dataset,
         shape=snakemake.wildcards.shape, ground_truth=p.ground_truth,
         gt_path=snakemake.input.gt[0] if snakemake.input.gt else None,
         remesh_target=p.remesh_target, laplacian=p.laplacian,
         remesh_style=p.remesh_style)
