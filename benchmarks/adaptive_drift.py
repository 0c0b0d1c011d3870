"""ASMDC's adaptive gains in a long vision-guided run: the paper's law, the default, remedies.

The paper's adaptation law (c_i' = rho_i s_i sat(s_i, eps)) has no leakage. With the camera in
the loop, the sliding variables never settle to zero: the command changes in steps at frame
rate and the wheel velocities come from quantised encoders. So the gains creep upward. Once
c_i / eps is large against the encoder's 5 ms window, the wheel-velocity loop itself
oscillates, the gains run away and the torque with them (without a torque limit; with one,
the wheels chatter between their limits). This script runs the default experiment (field
round rectangle, ASMDC, camera in the loop, no outputs) for a long time with the paper's law,
with the default bounded law (``adaptation = "bounded"``: dead zone, leakage towards c0,
projection onto the torque-derived bound, adaptation hold while a wheel is at its limit), and
with each remedy alone, and prints the gains over time, the peak torque, the share of periods
at the torque limit and the tracking error.

    python benchmarks/adaptive_drift.py [--duration S] [--condition NAME] [--variants A,B]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import dataclasses

import numpy as np

from wmrlab.experiments.config.load import get_scenario
from wmrlab.experiments.sim.loop import simulate

#: name -> (label, ASMDC options, robot options).
VARIANTS = {
    "paper-unlimited": (
        "paper's law, no torque limit or friction (the plant before)",
        {"adaptation": "paper"},
        {
            "tau_max": None,
            "no_load_speed": None,
            "friction_coulomb": 0.0,
            "rolling_resistance": 0.0,
            "friction_viscous": 0.0,
        },
    ),
    "paper": ("paper's law", {"adaptation": "paper"}),
    "default": ("bounded (default)", {"adaptation": "bounded"}),
    "projection": (
        "projection + hold only",
        {"adaptation": "bounded", "dead_zone": False, "sigma": 0.0},
    ),
    "dead-zone": ("dead zone only", {"adaptation": "paper", "dead_zone": True}),
    "sigma": ("leakage only (sigma 0.02)", {"adaptation": "paper", "sigma": 0.02}),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="field-round-rectangle")
    p.add_argument("--condition", default="nominal")
    p.add_argument("--duration", type=float, default=180.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--variants",
        default=",".join(v for v in VARIANTS if v != "paper-unlimited"),
        help=f"comma-separated subset of {','.join(VARIANTS)} (default: all but paper-unlimited)",
    )
    args = p.parse_args()
    chosen = [v for v in args.variants.split(",") if v]
    for v in chosen:
        if v not in VARIANTS:
            p.error(f"--variants: unknown variant {v!r}, expected some of {list(VARIANTS)}")
    base = get_scenario(args.scenario)
    checkpoints = [t for t in (30.0, 60.0, 90.0, 120.0, 180.0, 300.0) if t <= args.duration]
    late = max(args.duration - 60.0, 5.0)
    print(
        f"{args.scenario} [asmdc, {args.condition}, seed {args.seed}], camera in the loop, "
        f"{args.duration:g} s"
    )
    for label, options, *robot in (VARIANTS[v] for v in chosen):
        s = dataclasses.replace(
            base,
            controllers=base.controllers.with_gains("asmdc", **options),
            robot=dataclasses.replace(base.robot, **(robot or [{}])[0]),
        )
        s = s.with_options(
            controller="asmdc",
            condition=args.condition,
            duration=args.duration,
            seed=args.seed,
            windows=(5.0, late),
        )
        r = simulate(s, [args.seed])
        t = r.column("t")[0]
        c1, c2 = r.column("c1")[0], r.column("c2")[0]
        at = [int(np.searchsorted(t, tc - 1e-9)) for tc in checkpoints]
        at = [min(i, len(t) - 1) for i in at]
        gains_txt = ", ".join(
            f"{tc:g} s ({c1[i]:.1f}, {c2[i]:.1f})" for tc, i in zip(checkpoints, at, strict=True)
        )
        tau = np.abs(np.stack([r.column("tau_r")[0], r.column("tau_l")[0]]))
        k5 = int(np.searchsorted(t, 5.0))
        k_late = int(np.searchsorted(t, late))
        e = np.hypot(r.column("e1")[0], r.column("e2")[0])
        rms = lambda a: float(np.sqrt(np.mean(a * a)))  # noqa: E731
        sat = np.maximum(r.column("sat_r")[0], r.column("sat_l")[0])
        print(f"  {label}: gains (c1, c2) at {gains_txt}; peak ({c1.max():.1f}, {c2.max():.1f})")
        print(
            f"    peak torque 5 s-end {tau[:, k5:].max():.2f} N m, last 60 s "
            f"{tau[:, k_late:].max():.2f} N m; at the torque limit {100 * sat[k5:].mean():.1f} "
            f"% of periods after 5 s, {100 * sat[k_late:].mean():.1f} % in the last 60 s"
        )
        print(
            f"    position RMS 5 s-{late:g} s {1000 * rms(e[k5:k_late]):.2f} mm, last 60 s "
            f"{1000 * rms(e[k_late:]):.2f} mm"
        )


if __name__ == "__main__":
    main()
