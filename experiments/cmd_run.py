"""``wmrlab run``: run a scenario and write its outputs into a run folder.

    wmrlab run [SCENARIO|FILE.toml] [--controller NAME] [--condition NAME] [--seed N]
               [--duration S] [--out DIR]

Outputs: ``config.toml`` (fully resolved: ``wmrlab run DIR/config.toml`` reproduces the run),
``timeseries.csv``, ``metrics.json``, ``figure.png``. Everything is validated and simulated
before the first file is written, so a mistake leaves nothing half-written.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from tqdm import tqdm

from experiments import builtin  # noqa: F401  (registers the built-in scenarios)
from experiments.errors import ScenarioError
from experiments.loop import simulate
from experiments.outputs.figures import plot_run
from experiments.outputs.tables import metrics, write_config, write_metrics, write_timeseries
from experiments.scenario import resolve_scenario

DEFAULT_SCENARIO = "field-round-rectangle-ideal"


def register(sub) -> None:
    p = sub.add_parser("run", help="run a scenario and write its outputs")
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help="built-in scenario name or scenario TOML file "
                   f"(default {DEFAULT_SCENARIO})")
    p.add_argument("--controller", help="dynamic controller (see `wmrlab scenarios`)")
    p.add_argument("--condition", help="plant condition, e.g. nominal or disturbed")
    p.add_argument("--seed", type=_nonneg_int, help="random seed (integer >= 0)")
    p.add_argument("--duration", type=_positive_float, help="simulated seconds")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        import argparse

        raise argparse.ArgumentTypeError(f"{text!r} is not an integer >= 0")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        import argparse

        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds > 0")
    return value


def default_out_dir(scenario) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stamp}-{scenario.name}-{scenario.controller}-{scenario.condition}"
    out, k = base, 1
    while out.exists():
        k += 1
        out = base.with_name(f"{base.name}-{k}")
    return out


def run(args) -> int:
    scenario = resolve_scenario(args.scenario).with_options(
        controller=args.controller, condition=args.condition, seed=args.seed,
        duration=args.duration,
    )
    out = args.out if args.out is not None else default_out_dir(scenario)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {str(out)!r} exists and is not a folder")

    bar = None if args.quiet else tqdm(total=100, desc=f"{scenario.name}", unit="%", disable=None,
                                       file=sys.stderr, leave=False)

    def progress(done, total):
        bar.n = int(100 * done / total)
        bar.refresh()

    result = simulate(scenario, [scenario.seed], record=True,
                      progress=None if bar is None else progress)
    if bar is not None:
        bar.close()
    data = metrics(result)

    out.mkdir(parents=True, exist_ok=True)
    write_config(out / "config.toml", scenario.to_dict())
    write_timeseries(out / "timeseries.csv", result)
    write_metrics(out / "metrics.json", data)
    plot_run(out / "figure.png", result)
    o = data["overall"]
    pos_rms, pos_max = o["position_rms"] * 1000, o["position_max"] * 1000
    print(f"{scenario.name} [{scenario.controller}, {scenario.condition}, seed {scenario.seed}]: "
          f"position error RMS {pos_rms:.1f} mm (max {pos_max:.1f}),"
          f" heading RMS {o['heading_rms_deg']:.2f} deg, peak torque "
          f"{max(data['peak_torque'].values()):.2f} N m, wall {result.wall_time:.2f} s -> {out}")
    return 0
