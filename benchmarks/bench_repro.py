"""Is a training step reproducible? The same seed and inputs trained twice at each thread count: the loss
trajectories compared bit for bit, within a thread count and across thread counts.

    python benchmarks/bench_repro.py [--preset cpu] [--steps 30] [--precision bf16 float32] [--threads 1 2]

A seed fixes a model only together with the precision and the number of threads: a reduction split over
more threads sums in another order. Random FAUST_r-sized inputs (V=5000, D=352, the preset's K, batch and
samples), as ``bench_train.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
import yaml

from surfmnet.methods.devices import PRECISIONS, describe_device
from surfmnet.methods.surfmnet import SURFMNet
from surfmnet.methods.train_config import configs_from_run
from surfmnet.methods.train_data import sample_batch
from surfmnet.specs import RunSpec

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import synthetic_shapes  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def trajectory(cfg, tcfg, precision: str, threads: int, steps: int) -> list[float]:
    """The loss of each of ``steps`` Adam steps from seed 0 on ``threads`` threads."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    shapes = synthetic_shapes(5000, cfg.k_eig, cfg.in_dim, g)
    model = SURFMNet(cfg)
    model.autocast_dtype = PRECISIONS[precision]
    opt = torch.optim.Adam(model.parameters(), lr=tcfg.lr)
    losses = []
    for _ in range(steps):
        loss = model.loss(sample_batch(shapes, tcfg.batch_size, tcfg.n_samples, g), generator=g)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return losses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--precision", nargs="+", default=["bf16", "float32"], choices=sorted(PRECISIONS))
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    preset = dict(config["presets"][args.preset], name=args.preset)
    cfg, tcfg = configs_from_run(RunSpec.from_config(config["model"], preset, device="cpu"))
    print(f"{describe_device(torch.device('cpu'))}; preset {args.preset}, {args.steps} steps from seed 0")
    for precision in args.precision:
        runs = {t: [trajectory(cfg, tcfg, precision, t, args.steps) for _ in range(2)] for t in args.threads}
        for t, (a, b) in runs.items():
            print(f"{precision}, {t} thread(s), run twice: {'identical' if a == b else 'DIFFERENT'}")
        first = args.threads[0]
        for t in args.threads[1:]:
            a, b = runs[first][0], runs[t][0]
            differ = next((i + 1 for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
            print(f"{precision}, {first} against {t} threads: " + (
                "identical" if differ is None else
                f"differ from step {differ}; last loss {a[-1]:.6g} against {b[-1]:.6g} "
                f"(relative {abs(a[-1] - b[-1]) / abs(a[-1]):.1e})"))


if __name__ == "__main__":
    main()
