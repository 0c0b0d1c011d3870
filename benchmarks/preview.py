"""The kinematic law's feedforward preview against the corners of the field round rectangle.

The round rectangle's reference steps its turn rate from 0 to 0.75 rad/s at every corner (a
straight entering a 0.4 m arc at 0.3 m/s). Followed literally, each step asks an infinite yaw
acceleration; the field drive's torque limit (2.5 N m per wheel) then sets how fast the robot
turns, and with the inertia doubled (the disturbed condition) the wheels reach that limit at
every corner. ``[kinematic] preview = T`` averages the feedforward over a centred window of T
seconds, which turns the step into a ramp of T seconds starting T/2 before the corner.

This script runs the field round rectangle with ideal sensing (``field-round-rectangle-ideal``,
so that the camera's noise does not blur the comparison) for each preview, controller and
condition, and prints the position RMS over 5-60 s and over the last 60 s, the largest error in
the last 60 s, the share of periods (after 5 s) with a wheel at its torque limit and the peak
torque after 5 s.

    python benchmarks/preview.py [--duration S] [--previews 0,0.2,0.3,0.4,0.6]
                                 [--controllers asmdc,smdc,kinematic-pi] [--conditions ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import importlib.util

import numpy as np

from wmrlab.experiments.config.load import get_scenario
from wmrlab.experiments.sim.loop import COLUMNS, simulate

# The soak's summary of a run (its windows, peak torque, share at the limit), loaded from the
# file beside this one (this folder is off sys.path, see above).
_SPEC = importlib.util.spec_from_file_location("soak", Path(__file__).with_name("soak.py"))
soak = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(soak)


def measure(controller: str, condition: str, preview: float, duration: float) -> dict:
    s = get_scenario("field-round-rectangle-ideal").with_options(
        controller=controller,
        condition=condition,
        duration=duration,
        kinematic={"preview": preview},
    )
    rec = simulate(s, [s.seed], record=True).records[0]
    summary = soak.summarise(rec, s, wall=float("nan"))
    t = rec[:, COLUMNS.index("t")]
    e = np.hypot(rec[:, COLUMNS.index("e1")], rec[:, COLUMNS.index("e2")])
    return {
        "rms_5_60": 1000 * summary["rms_5_60"],
        "rms_last": 1000 * summary["rms_last_60"],
        "max_last": 1000 * float(e[t >= duration - 60.0].max()),
        "at_limit": 100 * summary["saturated"],
        "peak_tau": summary["peak_torque"],
        "outcome": summary["outcome"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--previews", default="0,0.2,0.3,0.4,0.6")
    ap.add_argument("--controllers", default="asmdc,smdc,kinematic-pi")
    ap.add_argument("--conditions", default="nominal,disturbed")
    args = ap.parse_args()
    if args.duration < 60.0:
        ap.error(f"--duration {args.duration!r} is too short, expected >= 60 s")
    previews = [float(p) for p in args.previews.split(",")]
    print(
        f"field-round-rectangle-ideal, {args.duration:g} s, seed 0; position RMS in mm, "
        "torque in N m"
    )
    print(
        f"{'controller':13s} {'condition':10s} {'preview s':>9s} {'RMS 5-60':>9s} "
        f"{'RMS last 60':>11s} {'max last 60':>11s} {'at limit':>9s} {'peak tau':>8s} outcome"
    )
    for controller in args.controllers.split(","):
        for condition in args.conditions.split(","):
            for p in previews:
                m = measure(controller, condition, p, args.duration)
                print(
                    f"{controller:13s} {condition:10s} {p:9.2f} {m['rms_5_60']:9.2f} "
                    f"{m['rms_last']:11.2f} {m['max_last']:11.1f} {m['at_limit']:8.1f}% "
                    f"{m['peak_tau']:8.2f} {m['outcome']}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
