"""Speed of the pure-simulation runner (issue "Foundation", goal figures printed).

Prints the wall time of one 40 s paper scenario at 1 kHz (goal <= 0.5 s) and the robot-steps per
second of a batch of 1000 seeds of it (goal >= 2 million per second on one core). Compiled
kernels are warmed up first (numba caches them on disk; the first run of a fresh install
compiles for a few seconds).

    python benchmarks/control_batch.py [--scenario NAME] [--condition NAME] [--batch N]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # one core

from wmrlab.experiments.config.load import get_scenario  # noqa: E402
from wmrlab.experiments.sim.loop import simulate  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-round-rectangle")
    p.add_argument("--condition", default="disturbed")
    p.add_argument("--controller", default="asmdc")
    p.add_argument("--batch", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    s = get_scenario(args.scenario).with_options(
        condition=args.condition, controller=args.controller
    )
    simulate(s.with_options(duration=0.1), [0])  # warm-up: load the compiled kernels
    n_steps = int(round(s.duration / s.timing.control_dt))

    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        simulate(s, [0], record=True)
        walls.append(time.perf_counter() - t0)
    single = statistics.median(walls)
    print(
        f"single run: {s.name} [{s.controller}, {s.condition}], {s.duration:g} s at "
        f"{1 / s.timing.control_dt:g} Hz ({n_steps} steps), full time series recorded"
    )
    print(
        f"  wall time median of {args.repeats}: {single:.3f} s  (goal <= 0.5 s: "
        f"{'met' if single <= 0.5 else 'NOT met'})"
    )

    seeds = list(range(args.batch))
    t0 = time.perf_counter()
    simulate(s, seeds, record=False)
    wall = time.perf_counter() - t0
    rate = args.batch * n_steps / wall
    print(f"batch: {args.batch} seeds x {n_steps} steps, metrics only: {wall:.2f} s")
    print(
        f"  robot-steps per second: {rate / 1e6:.2f} million  (goal >= 2 million: "
        f"{'met' if rate >= 2e6 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
