"""Training throughput per precision: seconds per step and achieved FLOP/s of the descriptor
network, against this machine's own matrix-multiply FLOP/s for the same dtype, measured in the run.

    python benchmarks/bench_train.py [--preset cpu] [--steps 20] [--precision float32 bf16] [--compile]
    python benchmarks/bench_train.py --preset diffusion_cpu     # the DiffusionNet methods' network and schedule
    python benchmarks/bench_train.py --branch-width 176         # the residual MLP with bottleneck blocks

Also prints the preset's total steps; with ``monitor_every`` (early stopping on a validation
loss) the steps a real training runs depend on the data: its checkpoint's ``best_step`` (and the
log's last step) tell.

Uses FAUST_r-sized random inputs (V=5000, D=352, K of the preset): the timings do not depend on
the values. FLOPs of the network: 2 linear layers per residual block (D -> H -> D, H the
``branch_width``, D by default), 2*N*D*H each forward, and twice that backward (input and weight
gradients). The preset named by the config's ``diffusion.preset`` (or ``--backbone diffusion``)
times the DiffusionNet methods' fields (``diffusion.model`` over ``model``) on whole shapes with
WKS-width inputs and random gradient operators of a triangle mesh's sparsity (:func:`diffusion_flops` counts its arithmetic).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import torch
import yaml

from surfmnet.methods.devices import PRECISIONS, describe_device, native_bf16
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.methods.train_config import configs_from_run
from surfmnet.methods.train_data import ShapeTensors, operators_from_arrays, sample_batch
from surfmnet.specs import RunSpec
from surfmnet.workflow.settings import diffusion_fields

REPO = Path(__file__).resolve().parents[1]


def matmul_flops(n: int, d: int, dtype: torch.dtype = torch.float32, repeats: int = 20) -> float:
    """Achieved FLOP/s of (n, d) @ (d, d) matmuls in ``dtype``, the network's own shape."""
    a, w = torch.randn(n, d, dtype=dtype), torch.randn(d, d, dtype=dtype)
    for _ in range(3):
        a @ w
    t = time.perf_counter()
    for _ in range(repeats):
        a @ w
    return 2 * n * d * d * repeats / (time.perf_counter() - t)


def diffusion_flops(V: int, D: int, C: int, K: int, F: int, n_blocks: int, nnz: int) -> float:
    """Forward + backward FLOPs of DiffusionNet on one shape of V vertices: input (D -> C) and output
    (C -> F) layers; per block the spectral diffusion (project onto K eigenvectors and back: 4 V K C),
    two sparse gradient products (2 nnz C each), the gradient features' four C x C maps (8 V C^2) and
    the MLP (3C -> C -> C -> C: 10 V C^2). Backward counted as twice the forward."""
    block = 4 * V * K * C + 4 * nnz * C + 18 * V * C * C
    return 3 * (2 * V * D * C + n_blocks * block + 2 * V * C * F)


def random_gradient(V: int, per_row: int, rng: np.random.Generator) -> sp.csr_matrix:
    """A (V, V) sparse matrix with ``per_row`` entries per row (a vertex and its one-ring)."""
    rows = np.repeat(np.arange(V), per_row)
    cols = (rows + rng.integers(0, V, size=rows.size)) % V
    cols[::per_row] = np.arange(V)
    return sp.csr_matrix((rng.normal(size=rows.size), (rows, cols)), shape=(V, V))


def synthetic_shapes(V: int, K: int, D: int, g: torch.Generator, diffusion_k: int = 0) -> list[ShapeTensors]:
    """Four random shapes; with ``diffusion_k``, each with DiffusionNet operators (7 entries per row)."""
    shapes = []
    rng = np.random.default_rng(0)
    for i in range(4):
        evecs = torch.linalg.qr(torch.randn(V, K, generator=g))[0] * (V ** 0.5)
        shape = ShapeTensors(f"s{i}", torch.rand(V, D, generator=g), evecs, torch.full((V,), 1.0 / V),
                             torch.linspace(0, 500, K))
        if diffusion_k:
            arrays = {"mass": shape.mass.numpy(), "evals": shape.evals.numpy(), "evecs": shape.evecs.numpy()}
            shape.ops = operators_from_arrays(arrays, random_gradient(V, 7, rng), random_gradient(V, 7, rng),
                                              diffusion_k)
        shapes.append(shape)
    return shapes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--precision", nargs="+", default=["float32", "bf16"], choices=sorted(PRECISIONS))
    parser.add_argument("--compile", action="store_true", help="also time torch.compile of the network")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--branch-width", type=int, default=None,
                        help="the residual MLP's branch_width (default: the preset's; 0: the paper's block)")
    parser.add_argument("--coupling-samples", type=int, default=None,
                        help="the DiffusionNet coupling term's sampled vertices (default: the config's; 0: every vertex)")
    parser.add_argument("--vertices", type=int, default=5000,
                        help="vertices of each synthetic shape (whole shapes for the DiffusionNet preset)")
    parser.add_argument("--backbone", choices=["resmlp", "diffusion"], default=None,
                        help="default: diffusion for the config's diffusion.preset, else resmlp")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cpu = torch.device("cpu")
    print(f"{describe_device(cpu)}; native bf16: {native_bf16(cpu)}; OMP_WAIT_POLICY "
          f"{os.environ.get('OMP_WAIT_POLICY', 'unset')}")
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    preset = dict(config["presets"][args.preset], name=args.preset)
    diffusion = (args.backbone or ("diffusion" if args.preset == config["diffusion"]["preset"] else "resmlp")
                 ) == "diffusion"
    fields = diffusion_fields(config) if diffusion else config["model"]
    overrides = {} if args.branch_width is None else {"branch_width": args.branch_width}
    if args.coupling_samples is not None:
        overrides["coupling_samples"] = args.coupling_samples
    cfg, tcfg = configs_from_run(RunSpec.from_config(fields, preset, overrides, device="cpu"))
    if diffusion:  # the network keeps its input's width (as training does): the WKS energies
        cfg = SurfmnetConfig.from_dict({**cfg.to_dict(), "in_dim": int(config["preprocess"]["wks"]["n_energies"])})
    V, K, D = args.vertices, 150, cfg.in_dim
    g = torch.Generator().manual_seed(0)
    shapes = synthetic_shapes(V, K, D, g, diffusion_k=cfg.diffusion_k if diffusion else 0)
    B, n = tcfg.batch_size, tcfg.n_samples
    N = 2 * B * (n or V)  # points through the network per step
    if diffusion:
        nnz = int(shapes[0].ops.grad_x.values().numel())
        flops_net = 2 * B * diffusion_flops(V, D, cfg.width, cfg.diffusion_k, cfg.out_dim, cfg.n_blocks, nnz)
        mm_shape = (N, cfg.width)
        print(f"threads {torch.get_num_threads()}, preset {args.preset}: DiffusionNet, batch {B} pairs of whole "
              f"shapes ({V} vertices), K={cfg.k_eig}, D={D}, width {cfg.width}, {cfg.n_blocks} blocks, "
              f"diffusion K={cfg.diffusion_k}, coupling on {cfg.coupling_samples or 'every'} vertices"
              f"{'' if cfg.coupling_weight > 0 else ' (off)'}")
    else:
        H = cfg.branch_width or D  # each block: D -> H -> D
        flops_net = 3 * cfg.n_blocks * 2 * (2 * N * D * H)
        mm_shape = (N, D)
        print(f"threads {torch.get_num_threads()}, preset {args.preset}: batch {B} pairs x {n or V} vertices, "
              f"K={cfg.k_eig}, D={D}, branch width {H}, activation {cfg.activation}")
    budget = f", at most {tcfg.max_seconds:g} s of wall-clock" if tcfg.max_seconds is not None else ""
    print(f"preset {args.preset}: {tcfg.n_steps} steps in total{budget}, learning rate {tcfg.lr_schedule}"
          f"{f' after {tcfg.warmup_steps} warm-up steps' if tcfg.warmup_steps else ''}")
    if tcfg.monitor_every:
        print(f"validation loss every {tcfg.monitor_every} steps (patience {tcfg.patience or 'none'}): the stopping "
              f"point is data-dependent, measured by a real training's best_step (the written model's step) and "
              f"the last step of its log; the totals below assume all {tcfg.n_steps} steps")
    variants = [(p, False) for p in args.precision] + ([(p, True) for p in args.precision] if args.compile else [])
    for precision, compiled in variants:
        model = SURFMNet(cfg)
        model.autocast_dtype = PRECISIONS[precision]
        if compiled:
            model.net = torch.compile(model.net)
        opt = torch.optim.Adam(model.parameters(), lr=tcfg.lr)

        def step(net_only: bool) -> None:
            batch = sample_batch(shapes, B, n, g)
            if net_only and diffusion:
                out = [model.descriptors(batch[f"feats_{i}"], batch[f"ops_{i}"]) for i in (1, 2)]
                (out[0].square().mean() + out[1].square().mean()).backward()
            elif net_only:
                out = model.descriptors(torch.cat([batch["feats_1"], batch["feats_2"]]))
                out.square().mean().backward()
            else:
                loss = model.loss(batch, generator=g)["total"]
                opt.zero_grad()
                loss.backward()
                opt.step()

        for net_only in (False, True):
            for _ in range(3):
                step(net_only)
        t = time.perf_counter()
        for _ in range(args.steps):
            step(False)
        per_step = (time.perf_counter() - t) / args.steps
        t = time.perf_counter()
        for _ in range(args.steps):
            step(True)
        per_net = (time.perf_counter() - t) / args.steps
        rows, cols = mm_shape
        mm = matmul_flops(rows, cols, PRECISIONS[precision] or torch.float32)
        achieved = flops_net / per_net
        name = precision + (" + torch.compile" if compiled else "")
        print(f"[{name}] full training step:         {per_step:.3f} s/step ({preset['n_steps']} steps -> "
              f"{per_step * preset['n_steps'] / 60:.1f} min)")
        print(f"[{name}] descriptor network fwd+bwd: {per_net:.3f} s/step, {flops_net / 1e9:.1f} GFLOP -> "
              f"{achieved / 1e9:.1f} GFLOP/s; matmul {rows}x{cols} @ {cols}x{cols} in this dtype: {mm / 1e9:.1f} GFLOP/s "
              f"({100 * achieved / mm:.0f}% of it); network share of the step {100 * per_net / per_step:.0f}%")


if __name__ == "__main__":
    main()
