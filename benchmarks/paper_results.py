"""Table of the paper's scenarios: every controller x condition, errors per window, torque.

    python benchmarks/paper_results.py [--seed N]

Windows 0-15 s, 15-25 s (mass +50 %, inertia +100 % in ``disturbed``), 25-40 s (random
disturbance in ``disturbed``). Position RMS in mm, peak heading error after 10 s in degrees
(the rectangle's corners), peak torque over the run in N m, final adaptive gains.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import math

import numpy as np

from wmrlab.control import CONTROLLERS
from wmrlab.experiments.config.load import get_scenario
from wmrlab.experiments.outputs.tables import metrics
from wmrlab.experiments.sim.loop import simulate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(
        f"{'scenario':22s} {'controller':16s} {'condition':9s} {'rms 0-15':>9s} "
        f"{'15-25':>8s} {'25-40':>8s} {'head>10s':>9s} {'tau peak':>9s}  c_final"
    )
    for name in ("paper-straight", "paper-round-rectangle"):
        for controller in sorted(CONTROLLERS):
            for condition in ("nominal", "disturbed"):
                s = get_scenario(name).with_options(
                    controller=controller, condition=condition, seed=args.seed
                )
                r = simulate(s, [args.seed])
                m = metrics(r)
                w = [x["position_rms"] * 1000 for x in m["windows"]]
                t, e3 = r.column("t")[0], r.column("e3")[0]
                head = math.degrees(np.abs(e3[t > 10]).max())
                tau = max(m["peak_torque"].values())
                c = m["final_adaptive_gains"]
                print(
                    f"{name:22s} {controller:16s} {condition:9s} {w[0]:9.1f} {w[1]:8.3f} "
                    f"{w[2]:8.3f} {head:9.3f} {tau:9.2f}  ({c['c1']:.1f}, {c['c2']:.1f})"
                )


if __name__ == "__main__":
    main()
