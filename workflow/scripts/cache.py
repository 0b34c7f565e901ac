import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

from surfmnet.workflow.stages import build_cache
from surfmnet.workflow.glue import run_rule

p = snakemake.params
run_rule(snakemake, build_cache, snakemake.input.mesh, snakemake.input.spectral, snakemake.output[0],
         shot_radius=float(p.shot["radius"]), shot_bins=int(p.shot["n_bins"]),
         wks_energies=int(p.wks["n_energies"]), hks_times=int(p.hks["n_times"]))
