"""``timeseries.csv``, ``metrics.json`` and ``config.toml`` of a run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import tomli_w

from experiments.loop import COLUMNS, SimResult


def metrics(result: SimResult, run: int = 0) -> dict:
    """Error and torque statistics of one run of a result, as written to ``metrics.json``.

    Position error is the distance from the reference point, sqrt(e1^2 + e2^2), m; heading
    error |e3|, rad (also given in degrees). Windows are [t0, t1) except the last, which
    includes the end.
    """
    acc = result.acc
    s = result.scenario
    edges = acc.edges

    def stats(w: int, t0: float, t1: float) -> dict:
        count = acc.count[w]
        pos_rms = math.sqrt(acc.pos_sq[run, w] / count) if count else float("nan")
        head_rms = math.sqrt(acc.head_sq[run, w] / count) if count else float("nan")
        return {
            "t0": float(t0),
            "t1": float(t1),
            "samples": int(count),
            "position_rms": pos_rms,
            "position_max": float(acc.pos_max[run, w]),
            "heading_rms": head_rms,
            "heading_max": float(acc.head_max[run, w]),
            "heading_rms_deg": math.degrees(head_rms),
            "heading_max_deg": math.degrees(acc.head_max[run, w]),
            "peak_torque": {"right": float(acc.tau_peak[run, w, 0]),
                            "left": float(acc.tau_peak[run, w, 1])},
        }

    n_win = len(edges) - 1
    return {
        "scenario": s.name,
        "controller": s.controller,
        "condition": s.condition,
        "seed": result.seeds[run],
        "duration": s.duration,
        "units": {"position": "m", "heading": "rad", "torque": "N m",
                  "adaptive_gains": "nu' units (m/s^2, rad/s^2)", "wall_time": "s"},
        "overall": stats(n_win, edges[0], edges[-1]),
        "windows": [stats(w, edges[w], edges[w + 1]) for w in range(n_win)],
        "peak_torque": {"right": float(acc.tau_peak[run, n_win, 0]),
                        "left": float(acc.tau_peak[run, n_win, 1])},
        "final_adaptive_gains": {"c1": float(result.final_c[run, 0]),
                                 "c2": float(result.final_c[run, 1])},
        "wall_time": result.wall_time,
    }


def write_timeseries(path: Path, result: SimResult, run: int = 0) -> None:
    """One row per controller step, columns :data:`experiments.loop.COLUMNS`, SI units."""
    rows = result.records[run]
    np.savetxt(path, rows, fmt="%.10g", delimiter=",", header=",".join(COLUMNS), comments="")


def write_metrics(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n")


def write_config(path: Path, config: dict) -> None:
    path.write_text(tomli_w.dumps(config))
