"""Wall time of ``wmrlab reproduce`` (the goals: ``--quick`` under 2 minutes, the full default
under 15 minutes on a 2-core machine), for each number of worker processes.

    python benchmarks/reproduce.py [--full] [--repeat R] [--workers 1,2]

Each measurement is a fresh ``wmrlab reproduce`` process (cluster start-up included) writing
into a temporary folder; prints min / median over the repeats and the user CPU time.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import os
import resource
import statistics
import subprocess
import tempfile
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--full", action="store_true", help="the full default instead of --quick")
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    args = p.parse_args()
    mode = [] if args.full else ["--quick"]
    print(
        f"wmrlab reproduce {' '.join(mode)}; {os.cpu_count()} cores; load average "
        f"{os.getloadavg()[0]:.1f} at the start"
    )
    for w in [int(x) for x in args.workers.split(",")]:
        walls, cpus = [], []
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as tmp:
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "wmrlab.experiments.cli.main",
                        "reproduce",
                        *mode,
                        "--quiet",
                        "--workers",
                        str(w),
                        "--out",
                        f"{tmp}/out",
                    ],
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                walls.append(time.perf_counter() - t0)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpus.append(after.ru_utime - before.ru_utime)
        print(
            f"workers {w}: wall min {min(walls):.1f} s, median {statistics.median(walls):.1f} "
            f"s; user CPU median {statistics.median(cpus):.1f} s"
        )


if __name__ == "__main__":
    main()
