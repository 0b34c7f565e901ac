"""What Snakemake's scheduler costs while jobs wait for cores: a synthetic workflow (many quick jobs, then
more sleeping jobs than cores) run with Snakemake's own re-evaluation timers and with the workflow's
coalesced one (``surfmnet.workflow.scheduling``); wall clock, and the CPU seconds of the Snakemake process.

    python benchmarks/bench_scheduler.py [--quick 300] [--slow 3] [--seconds 30] [--cores 2]

The sleeping jobs use no CPU, so the CPU column is the scheduler's; the wall-clock difference includes
the wait at exit for the timers that are not daemons.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SNAKEFILE = """
import os, sys
sys.path.insert(0, {repo!r})
if os.environ.get("BENCH_COALESCE") == "1":
    from surfmnet.workflow.scheduling import coalesce_reevaluation_timers
    coalesce_reevaluation_timers()

rule all:
    input: expand("quick/{{i}}.txt", i=range({quick})), expand("slow/{{j}}.txt", j=range({slow}))

rule quick:
    output: "quick/{{i}}.txt"
    shell: "touch {{output}}"

rule slow:
    input: expand("quick/{{i}}.txt", i=range({quick}))
    output: "slow/{{j}}.txt"
    threads: 1
    shell: "sleep {seconds}; touch {{output}}"
"""


def run_once(folder: Path, coalesce: bool, cores: int) -> tuple[float, float]:
    """Wall-clock seconds and CPU seconds (user + system) of one Snakemake run in ``folder``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "snakemake", "--cores", str(cores), "--scheduler", "greedy",
                    "--max-jobs-per-timespan", "100/10s"], cwd=folder, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=dict(os.environ, BENCH_COALESCE="1" if coalesce else "0"))
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # the children's CPU includes the quick jobs' `touch` processes: the same in both runs
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", type=int, default=300, help="quick jobs before the sleeping ones")
    parser.add_argument("--slow", type=int, default=3, help="sleeping jobs (more than --cores: some wait)")
    parser.add_argument("--seconds", type=int, default=30, help="each sleeping job's length")
    parser.add_argument("--cores", type=int, default=2)
    args = parser.parse_args()
    print(f"{args.quick} quick jobs, then {args.slow} jobs of {args.seconds} s on {args.cores} cores")
    for coalesce in (False, True):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            (folder / "Snakefile").write_text(SNAKEFILE.format(repo=str(REPO), quick=args.quick,
                                                               slow=args.slow, seconds=args.seconds))
            wall, cpu = run_once(folder, coalesce, args.cores)
        label = "coalesced timer (the workflow)" if coalesce else "Snakemake's timers"
        print(f"{label:32s} wall {wall:7.1f} s   CPU of snakemake and its jobs {cpu:6.2f} s")


if __name__ == "__main__":
    main()
