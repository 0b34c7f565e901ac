import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the checkout's surfmnet package

import torch

from surfmnet.workflow.glue import run_rule
from surfmnet.methods.train_config import configs_from_run
from surfmnet.methods.training import train
from surfmnet.specs import RunSpec

torch.set_num_threads(snakemake.threads)
p = snakemake.params
model_config, train_config = configs_from_run(RunSpec.from_dict(p.run))
snapshots = p.get("snapshots", {}) or {}
snapshot_dir = snakemake.output.get("snapshots")
if snapshot_dir:
    Path(snapshot_dir).mkdir(parents=True, exist_ok=True)
operators = list(snakemake.input.get("operators", None) or []) or None  # the diffusion backbone's
monitor = list(snakemake.input.get("monitor", None) or []) or None  # validation shapes (monitor_every)
monitor_operators = list(snakemake.input.get("monitor_operators", None) or []) or None
run_rule(snakemake, train, list(snakemake.input.caches), snakemake.output.model, snakemake.output.log_csv,
         model_config, train_config, resume_path=p.resume, snapshot_dir=snapshot_dir,
         snapshot_every=snapshots.get("every", 0), snapshot_seconds=snapshots.get("seconds", 0.0),
         operator_paths=operators, monitor_paths=monitor, monitor_operator_paths=monitor_operators)
