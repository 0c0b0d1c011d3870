"""Wall time and real-time factor of the default vision-in-the-loop experiment.

Runs ``wmrlab run`` (the field round rectangle, ASMDC, 60 s of simulated time) twice: with all
outputs (overlay.mp4, recording.rrd, CSVs, figure) and with ``--no-video --no-rerun``. Goals on
this 2-core machine: at least 8 times real time with all outputs, 20 times without (the floors
of issue 14; ``benchmarks/cli_speed.py`` measures the same as whole processes). Also prints
the run's metrics. A 1 s warm-up run first compiles (or loads from the cache) the numba kernels
and starts the render process that the measured runs then reuse; a fresh ``wmrlab run``
starts its own while it sets up.

    python benchmarks/experiment.py [--duration S] [--scenario NAME]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and benchmarks/vision.py would shadow
# the vision package: take the folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

from wmrlab.experiments.cli.main import main as wmrlab


def run(scenario: str, duration: float, out: Path, *flags: str) -> tuple[float, dict]:
    t0 = time.perf_counter()
    # wmrlab's own summary line is not printed: this script prints what it measures.
    with contextlib.redirect_stdout(io.StringIO()):
        code = wmrlab(
            ["run", scenario, "--duration", str(duration), "--out", str(out), "--quiet", *flags]
        )
    wall = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"wmrlab run failed with code {code}")
    return wall, json.loads((out / "metrics.json").read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="field-round-rectangle")
    p.add_argument("--duration", type=float, default=60.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        wall, _ = run(args.scenario, 1.0, tmp / "warmup", "--no-video", "--no-rerun")
        print(
            f"warm-up, not measured: a 1 s run compiled or loaded the kernels and started the "
            f"render process ({wall:.1f} s)"
        )
        results = {}
        for label, flags, goal in (
            ("all outputs", (), 8.0),
            ("--no-video --no-rerun", ("--no-video", "--no-rerun"), 20.0),
        ):
            wall, m = run(args.scenario, args.duration, tmp / label.replace(" ", "_"), *flags)
            rtf = args.duration / wall
            results[label] = m
            print(
                f"{label:24s} wall {wall:6.2f} s for {args.duration:g} s simulated: "
                f"{rtf:5.1f}x real time (goal >= {goal:g}x: "
                f"{'met' if rtf >= goal else 'NOT met'})"
            )
            if label == "all outputs":
                sizes = {f.name: f.stat().st_size for f in (tmp / "all_outputs").iterdir()}
                print(
                    "  output sizes (bytes): "
                    + ", ".join(f"{k} {v}" for k, v in sorted(sizes.items()))
                )
        m = results["all outputs"]
        o, v = m["overall"], m["vision"]
        print(
            f"metrics of the run ({m['scenario']}, {m['controller']}, {m['condition']}, seed "
            f"{m['seed']}):"
        )
        for w in [o, *m["windows"]]:
            print(
                f"  {w['t0']:5.1f}-{w['t1']:5.1f} s: position RMS {w['position_rms'] * 1000:7.2f}"
                f" mm, max {w['position_max'] * 1000:7.2f} mm; heading RMS "
                f"{w['heading_rms_deg']:5.2f} deg, max {w['heading_max_deg']:5.2f} deg"
            )
        print(f"  peak torque {m['peak_torque']}, final gains {m['final_adaptive_gains']}")
        print(
            f"  vision: {v['frames']} frames, detection rate {100 * v['detection_rate']:.2f} %,"
            f" position RMSE {v['position_rmse'] * 1000:.3f} mm, heading RMSE "
            f"{v['heading_rmse_deg']:.3f} deg"
        )
        lat = v["latency"]
        print(
            f"  latency: exposure-to-host mean {lat['exposure_to_host_mean'] * 1000:.1f} ms "
            f"(p95 {lat['exposure_to_host_p95'] * 1000:.1f}), vision compute median "
            f"{lat['vision_compute_median_ms']:.2f} ms, radio mean "
            f"{lat['radio_mean'] * 1000:.1f} ms, commands lost {lat['commands_lost']} of "
            f"{lat['commands_sent']}; fail-safe stops {v['failsafe']['stop_commands']}"
        )


if __name__ == "__main__":
    main()
