"""Controllers compared in the vision-guided field experiment (docs/benchmarks.md).

Runs the field round rectangle with the camera and vision in the loop for every dynamic
controller and prints the position and heading errors after the 5 s start transient, the peak
torque and the vision figures.

    python benchmarks/field_controllers.py [--scenario NAME] [--condition NAME] [--duration S]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse

from wmrlab.control import CONTROLLERS
from wmrlab.experiments.config.load import get_scenario
from wmrlab.experiments.outputs.tables import metrics, vision_metrics
from wmrlab.experiments.sim.loop import simulate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="field-round-rectangle")
    p.add_argument("--condition", default="nominal")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(
        f"{args.scenario}, {args.condition}, {args.duration:g} s, seed {args.seed}; errors "
        "after 5 s"
    )
    print(
        f"{'controller':16s} {'pos RMS mm':>10s} {'pos max mm':>10s} {'head RMS deg':>12s} "
        f"{'head max deg':>12s} {'tau peak':>9s} {'vision mm':>9s} {'detected':>8s}"
    )
    for name in sorted(CONTROLLERS):
        s = get_scenario(args.scenario).with_options(
            controller=name,
            condition=args.condition,
            duration=args.duration,
            seed=args.seed,
            windows=(5.0,),
        )
        r = simulate(s, [args.seed])
        m = metrics(r)
        w = m["windows"][1]
        v = vision_metrics(r, r.sensing["frame_records"])
        print(
            f"{name:16s} {w['position_rms'] * 1000:10.2f} {w['position_max'] * 1000:10.2f} "
            f"{w['heading_rms_deg']:12.3f} {w['heading_max_deg']:12.3f} "
            f"{max(w['peak_torque'].values()):9.2f} {v['position_rmse'] * 1000:9.3f} "
            f"{100 * v['detection_rate']:7.1f}%"
        )


if __name__ == "__main__":
    main()
