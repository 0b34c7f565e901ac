import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.specs import GeodesicsSpec
from surfmnet.workflow.stages import compute_geodesics
from surfmnet.workflow.glue import run_rule

p = snakemake.params
spec = GeodesicsSpec.from_config({"method": p.method, "subdivisions": p.subdivisions, "radius": p.radius})
run_rule(snakemake, compute_geodesics, snakemake.input[0], snakemake.output[0], spec)
