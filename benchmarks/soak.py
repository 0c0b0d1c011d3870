"""Soak: the default field experiment for 10 minutes with each controller and condition.

Runs the field round rectangle with the camera in the loop (pure timing: no video, no
recording, no files) for 600 s with kinematic-pi, SMDC and ASMDC (its default, bounded
adaptation), in the nominal and the disturbed condition, plus the ASMDC with the paper's law
(``adaptation = "paper"``) for comparison. Prints per run: position RMS over 5-60 s and over
the last 60 s, the peak torque after 5 s and the share of periods with a wheel at its torque
limit, the final and peak adaptive gains, and the outcome:

- ``ok``: the robot stayed in the 3 m x 2.5 m field and the run stayed finite and bounded;
- ``left_field``: the true position left the field;
- ``diverged``: a non-finite value, or a position error above 0.5 m.

Goal for the ASMDC (default law): last-60-s position RMS within 1.5x of the 5-60 s RMS and at
most 5 mm, torques within the actuator limit, gains bounded (below the projection bound).

    python benchmarks/soak.py [--duration S] [--jobs N] [--seed N] [--paper-law both|nominal|none]
                              [--controllers LIST] [--conditions LIST]

``--controllers`` / ``--conditions`` (comma-separated) run a subset, e.g.
``--controllers asmdc --conditions disturbed --paper-law none`` for the default ASMDC alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import dataclasses
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from wmrlab.experiments.config.load import get_scenario
from wmrlab.experiments.sim.loop import simulate

#: Half-extents of the field (its centre is the field frame's origin), m.
FIELD_HALF = (1.5, 1.25)
#: A position error above this means the run diverged, m.
DIVERGED_ERROR = 0.5


def soak_run(
    controller: str,
    condition: str,
    duration: float,
    seed: int = 0,
    adaptation: str | None = None,
    scenario: str = "field-round-rectangle",
) -> dict:
    """One long run of a field scenario; returns its summary (SI units; see the module doc).

    ``adaptation`` overrides the ASMDC's law (None: the scenario's default).
    """
    s = get_scenario(scenario)
    if adaptation is not None:
        s = dataclasses.replace(
            s, controllers=s.controllers.with_gains("asmdc", adaptation=adaptation)
        )
    s = s.with_options(controller=controller, condition=condition, duration=duration, seed=seed)
    wall0 = time.perf_counter()
    r = simulate(s, [seed])
    wall = time.perf_counter() - wall0
    return summarise(r.records[0], r.scenario, wall)


def summarise(rec: np.ndarray, scenario, wall: float) -> dict:
    """Summary of one run's time series ``rec`` (T, len(COLUMNS)) of ``scenario``."""
    from wmrlab.experiments.sim.loop import COLUMNS

    col = {name: rec[:, i] for i, name in enumerate(COLUMNS)}
    t = col["t"]
    e = np.hypot(col["e1"], col["e2"])
    tau = np.abs(np.stack([col["tau_r"], col["tau_l"]], axis=1))
    sat = np.maximum(col["sat_r"], col["sat_l"])
    c = np.stack([col["c1"], col["c2"]], axis=1)
    k5 = int(np.searchsorted(t, 5.0))
    k60 = int(np.searchsorted(t, 60.0))
    k_last = int(np.searchsorted(t, t[-1] + scenario.timing.control_dt - 60.0))

    def rms(a):
        return float(np.sqrt(np.mean(a * a))) if len(a) else float("nan")

    finite = bool(np.all(np.isfinite(rec)))
    inside = bool(
        np.all(np.abs(col["x"]) <= FIELD_HALF[0]) and np.all(np.abs(col["y"]) <= FIELD_HALF[1])
    )
    if not finite or np.nanmax(e[k5:]) > DIVERGED_ERROR:
        outcome = "diverged"
    elif not inside:
        outcome = "left_field"
    else:
        outcome = "ok"
    tau_max = scenario.robot.tau_max
    return {
        "controller": scenario.controller,
        "adaptation": scenario.make_controller().gains().get("adaptation", ""),
        "condition": scenario.condition,
        "duration": float(scenario.duration),
        "rms_5_60": rms(e[k5:k60]),
        "rms_last_60": rms(e[k_last:]),
        "peak_torque": float(tau[k5:].max()),
        "tau_max": float("inf") if tau_max is None else float(tau_max),
        "saturated": float(sat[k5:].mean()),
        "final_c": c[-1].tolist(),
        "peak_c": c.max(axis=0).tolist(),
        "outcome": outcome,
        "wall_time": wall,
    }


def _job(args):
    return soak_run(*args)


def _row(r: dict) -> str:
    name = r["controller"] + (f" ({r['adaptation']})" if r["adaptation"] else "")
    fc = f"{r['final_c'][0]:.1f}, {r['final_c'][1]:.1f}"
    pc = f"{r['peak_c'][0]:.1f}, {r['peak_c'][1]:.1f}"
    return (
        f"{name:20s} {r['condition']:9s} {1000 * r['rms_5_60']:9.2f} "
        f"{1000 * r['rms_last_60']:10.2f} {r['peak_torque']:8.2f} "
        f"{100 * r['saturated']:6.2f} {fc:>15s} {pc:>15s} {r['outcome']:>10s} "
        f"{r['wall_time']:7.1f}"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=600.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    p.add_argument(
        "--paper-law",
        choices=("both", "nominal", "none"),
        default="both",
        help="conditions in which the ASMDC also runs with the paper's law",
    )
    p.add_argument(
        "--controllers",
        default="kinematic-pi,smdc,asmdc",
        help="comma-separated subset of kinematic-pi,smdc,asmdc",
    )
    p.add_argument(
        "--conditions",
        default="nominal,disturbed",
        help="comma-separated subset of nominal,disturbed",
    )
    args = p.parse_args()
    controllers = [c.strip() for c in args.controllers.split(",")]
    conditions = [c.strip() for c in args.conditions.split(",")]
    for c in controllers:
        if c not in ("kinematic-pi", "smdc", "asmdc"):
            p.error(
                f"--controllers {args.controllers!r}: {c!r} is not one of kinematic-pi, smdc, asmdc"
            )
    for c in conditions:
        if c not in ("nominal", "disturbed"):
            p.error(f"--conditions {args.conditions!r}: {c!r} is not one of nominal, disturbed")
    if not (args.duration > 60.0 and np.isfinite(args.duration)):
        p.error(f"--duration {args.duration!r}: expected a number of seconds > 60")
    if args.jobs < 1:
        p.error(f"--jobs {args.jobs!r}: expected an integer >= 1")
    paper_in = {"both": ("nominal", "disturbed"), "nominal": ("nominal",), "none": ()}
    runs = [
        (ctrl, cond, args.duration, args.seed, law)
        for cond in ("nominal", "disturbed")
        if cond in conditions
        for ctrl, law in (
            ("kinematic-pi", None),
            ("smdc", None),
            ("asmdc", None),
            *((("asmdc", "paper"),) if cond in paper_in[args.paper_law] else ()),
        )
        if ctrl in controllers
    ]
    print(
        f"field-round-rectangle, camera in the loop, {args.duration:g} s per run, seed "
        f"{args.seed}; position RMS in mm, torque in N m, gains (c1 m/s^2, c2 rad/s^2)"
    )
    head = (
        f"{'controller':20s} {'condition':9s} {'RMS 5-60':>9s} {'RMS last60':>10s} "
        f"{'peak tau':>8s} {'sat %':>6s} {'final c':>15s} {'peak c':>15s} "
        f"{'outcome':>10s} {'wall s':>7s}"
    )
    # Each run is printed as it ends (a long soak keeps what it has), then the table in order.
    results = [None] * len(runs)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(_job, run): i for i, run in enumerate(runs)}
        for future in as_completed(futures):
            results[futures[future]] = r = future.result()
            print("done: " + _row(r), flush=True)
    print(head)
    print("-" * len(head))
    for r in results:
        print(_row(r))
    for r in results:
        if r["controller"] != "asmdc" or r["adaptation"] != "bounded":
            continue
        ratio = r["rms_last_60"] / r["rms_5_60"]
        ok = (
            ratio <= 1.5
            and r["rms_last_60"] <= 0.005
            and r["peak_torque"] <= r["tau_max"]
            and r["outcome"] == "ok"
        )
        print(
            f"goal, asmdc (bounded) {r['condition']}: last-60 / 5-60 RMS = {ratio:.2f} "
            f"(<= 1.5), last-60 RMS {1000 * r['rms_last_60']:.2f} mm (<= 5), peak torque "
            f"{r['peak_torque']:.2f} <= {r['tau_max']:g} N m: {'met' if ok else 'NOT met'}"
        )
    print("(wall times on a shared 2-core machine are pessimistic)")


if __name__ == "__main__":
    main()
