import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

import torch

from surfmnet.workflow.glue import run_rule
from surfmnet.methods.fmnet import train_fmnet
from surfmnet.methods.train_config import configs_from_run
from surfmnet.specs import RunSpec

torch.set_num_threads(snakemake.threads)
p = snakemake.params
model_config, train_config = configs_from_run(RunSpec.from_dict(p.run))
run_rule(snakemake, train_fmnet, list(snakemake.input.caches), list(snakemake.input.geodesics),
         snakemake.output.model, snakemake.output.log_csv, model_config, train_config, resume_path=p.resume)
