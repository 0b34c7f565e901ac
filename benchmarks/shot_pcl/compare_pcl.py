"""Compare :func:`surfmnet.geometry.descriptors.shot` with PCL's ``SHOTEstimation`` on FAUST_r shapes.

Build the PCL tool first (needs ``apt-get install -y libpcl-dev``)::

    benchmarks/shot_pcl/build.sh
    python benchmarks/shot_pcl/compare_pcl.py --shapes 000 001 010 050 099

Each shape is centred and scaled to unit area. Both implementations get the same
float32-rounded points and normals (PCL stores float32), every vertex is a feature
point and the LRF radius equals the support radius. Per shape we print the median and
5th percentile of the row-wise cosine similarity, how often the two local reference
frames disagree in sign, and the timings (ours: single-threaded numpy; PCL: the
single-threaded ``SHOTEstimation``, LRF included, as timed inside the tool).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from surfmnet.geometry.descriptors import shot, shot_local_reference_frames, vertex_normals  # noqa: E402
from surfmnet.geometry.mesh import normalise, read_mesh_arrays  # noqa: E402
from surfmnet.specs import PreprocessSpec  # noqa: E402

DEFAULT_TOOL = REPO / "benchmarks" / "bin" / "shot_pcl"
DESC_LEN = 352


def run_pcl(
    tool: Path, points: np.ndarray, normals: np.ndarray, radius: float, workdir: Path
) -> tuple[np.ndarray, np.ndarray, float]:
    """Run the PCL tool; returns descriptors (V, 352), frames (V, 3, 3) and PCL's own compute seconds."""
    src, dst = workdir / "in.bin", workdir / "out.bin"
    n = len(points)
    with open(src, "wb") as fh:
        fh.write(np.uint32(n).tobytes())
        fh.write(np.hstack([points, normals]).astype("<f4").tobytes())
    cmd = [str(tool), str(src), repr(float(radius)), str(dst)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    secs = float(next(ln.split()[1] for ln in res.stdout.splitlines() if ln.startswith("pcl_seconds")))
    raw = np.fromfile(dst, dtype="<f4")
    if int(raw[:1].view("<u4")[0]) != n:
        raise RuntimeError("PCL tool wrote an unexpected number of rows")
    rows = raw[1:].reshape(n, DESC_LEN + 9).astype(np.float64)
    return rows[:, :DESC_LEN], rows[:, DESC_LEN:].reshape(n, 3, 3), secs


def row_cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosine similarity of matching rows (NaN where either row is zero or NaN)."""
    num = np.sum(a * b, axis=1)
    den = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def compare_shape(path: Path, radius: float, tool: Path, workdir: Path) -> dict:
    verts, faces = read_mesh_arrays(path)
    verts, _, _ = normalise(verts, faces)
    normals = vertex_normals(verts, faces)
    # Give both sides exactly the float32 data PCL works on.
    verts32 = verts.astype(np.float32).astype(np.float64)
    normals32 = normals.astype(np.float32).astype(np.float64)

    shot(verts32, faces, radius, normals=normals32)  # warm caches, page in the code
    t0 = time.perf_counter()
    ours = shot(verts32, faces, radius, normals=normals32)
    t_ours = time.perf_counter() - t0
    frames = shot_local_reference_frames(verts32, verts32, radius)

    t0 = time.perf_counter()
    theirs, pcl_frames, t_pcl = run_pcl(tool, verts32, normals32, radius, workdir)
    t_pcl_wall = time.perf_counter() - t0

    valid = np.all(np.isfinite(theirs), axis=1)
    cos = row_cosine(ours[valid], theirs[valid])
    x_flip = np.sum(frames[valid, 0] * pcl_frames[valid, 0], axis=1) < 0
    z_flip = np.sum(frames[valid, 2] * pcl_frames[valid, 2], axis=1) < 0
    return {
        "shape": path.stem,
        "n_verts": len(verts),
        "pcl_nan_rows": int((~valid).sum()),
        "median_cos": float(np.nanmedian(cos)),
        "p5_cos": float(np.nanpercentile(cos, 5)),
        "min_cos": float(np.nanmin(cos)),
        "frac_cos_gt_0.99": float(np.mean(cos > 0.99)),
        "x_sign_diff": float(np.mean(x_flip)),
        "z_sign_diff": float(np.mean(z_flip)),
        "max_abs_diff": float(np.nanmax(np.abs(ours[valid] - theirs[valid]))),
        "t_ours": t_ours,
        "t_pcl": t_pcl,
        "t_pcl_wall": t_pcl_wall,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-dir", type=Path, default=Path("/work/shared/data/FAUST_r"))
    ap.add_argument("--shapes", nargs="+", default=["000", "001", "010", "050", "099"],
                    help="FAUST_r shape numbers (tr_reg_<NNN>.off)")
    ap.add_argument("--radius", type=float, default=PreprocessSpec.shot_radius)
    ap.add_argument("--tool", type=Path, default=DEFAULT_TOOL)
    args = ap.parse_args(argv)

    if not args.tool.exists():
        print(f"PCL tool not found at {args.tool}; run benchmarks/shot_pcl/build.sh", file=sys.stderr)
        return 1
    header = (f"{'shape':<12}{'V':>6}{'nanPCL':>7}{'median':>10}{'p5':>10}{'min':>10}{'>0.99':>8}"
              f"{'xflip':>8}{'zflip':>8}{'maxdiff':>10}{'ours_s':>8}{'pcl_s':>8}")
    print(f"radius {args.radius}\n{header}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.shapes:
            r = compare_shape(args.data_dir / "off" / f"tr_reg_{name}.off", args.radius, args.tool, Path(tmp))
            rows.append(r)
            print(f"{r['shape']:<12}{r['n_verts']:>6}{r['pcl_nan_rows']:>7}{r['median_cos']:>10.6f}{r['p5_cos']:>10.6f}"
                  f"{r['min_cos']:>10.6f}{r['frac_cos_gt_0.99']:>8.4f}{r['x_sign_diff']:>8.4f}{r['z_sign_diff']:>8.4f}"
                  f"{r['max_abs_diff']:>10.2e}{r['t_ours']:>8.3f}{r['t_pcl']:>8.3f}", flush=True)
    print(f"mean: median_cos {np.mean([r['median_cos'] for r in rows]):.6f}  "
          f"p5_cos {np.mean([r['p5_cos'] for r in rows]):.6f}  "
          f"ours {np.mean([r['t_ours'] for r in rows]):.3f} s  pcl {np.mean([r['t_pcl'] for r in rows]):.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
