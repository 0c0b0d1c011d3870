"""``wmrlab run``: run a scenario and write its outputs into a run folder.

    wmrlab run [SCENARIO|FILE.toml] [--controller NAME] [--condition NAME] [--seed N]
               [--duration S] [--out DIR] [--params FILE] [--no-video] [--no-rerun]

Outputs: ``config.toml`` (fully resolved: ``wmrlab run DIR/config.toml`` reproduces the run),
``timeseries.csv``, ``metrics.json``, ``figure.png``; with the camera in the loop also
``frames.csv``, ``overlay.mp4`` and ``recording.rrd``. Everything is validated before the run;
the files are written into a hidden staging folder and moved into DIR only when the run has
succeeded, so a failure leaves nothing half-written.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from experiments import (
    builtin,  # noqa: F401  (registers the built-in scenarios)
    render_worker,
)
from experiments.argtypes import nonneg_int, positive_seconds
from experiments.errors import ScenarioError
from experiments.loop import simulate
from experiments.outputs.background import BackgroundObservers
from experiments.outputs.figures import plot_run
from experiments.outputs.tables import (
    metrics,
    vision_metrics,
    write_config,
    write_frames,
    write_metrics,
    write_timeseries,
)
from experiments.scenario import resolve_scenario

DEFAULT_SCENARIO = "field-round-rectangle"


def register(sub) -> None:
    p = sub.add_parser("run", help="run a scenario and write its outputs")
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help="built-in scenario name or scenario TOML file "
                   f"(default {DEFAULT_SCENARIO})")
    p.add_argument("--controller", help="dynamic controller (see `wmrlab scenarios`)")
    p.add_argument("--condition", help="plant condition, e.g. nominal or disturbed")
    p.add_argument("--seed", type=nonneg_int, help="random seed (integer >= 0)")
    p.add_argument("--duration", type=positive_seconds, help="simulated seconds")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    p.add_argument("--params", type=Path,
                   help="detector settings file (from `wmrlab tune-vision`) for the vision step")
    p.add_argument("--no-video", action="store_true", help="do not write overlay.mp4")
    p.add_argument("--no-rerun", action="store_true", help="do not write recording.rrd")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def default_out_dir(scenario) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stamp}-{scenario.name}-{scenario.controller}-{scenario.condition}"
    out, k = base, 1
    while out.exists():
        k += 1
        out = base.with_name(f"{base.name}-{k}")
    return out


def _observers(scenario, staging: Path, video: bool, rerun: bool):
    """The outputs that consume camera frames while the run goes."""
    if scenario.sensing != "camera" or not (video or rerun):
        return []
    from experiments import vision_setup
    from experiments.outputs.recording import RerunRecorder
    from experiments.outputs.video import OverlayVideo
    from sim_camera import FieldSpec

    camera = vision_setup.true_camera(scenario.camera)
    height = vision_setup.resolved(scenario)["marker"]["height"]
    traj = scenario.make_trajectory()
    ref = traj.evaluate(np.linspace(0.0, scenario.duration, max(int(scenario.duration * 50), 2)))
    ref_xy = np.column_stack([ref.x, ref.y])
    label = f"{scenario.controller}, {scenario.condition}"
    out = []
    if video:
        out.append(OverlayVideo(staging / "overlay.mp4", camera, ref_xy, height, label))
    if rerun:
        out.append(RerunRecorder(staging / "recording.rrd", camera, FieldSpec().corners(),
                                 ref_xy, height))
    return out


def run(args) -> int:
    scenario = resolve_scenario(args.scenario).with_options(
        controller=args.controller, condition=args.condition, seed=args.seed,
        duration=args.duration,
        vision_params=None if args.params is None else str(args.params.resolve()),
    )
    if scenario.sensing == "camera":
        # The render process starts (imports, loads its kernels) while we set up.
        render_worker.start_server()
    out = args.out if args.out is not None else default_out_dir(scenario)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {str(out)!r} exists and is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        code = _run_into(scenario, staging, args)
        out.mkdir(exist_ok=True)
        for f in staging.iterdir():
            f.replace(out / f.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    print(f"-> {out}")
    return code


@contextlib.contextmanager
def _ctrl_c_at_safe_points():
    """While the loop runs, Ctrl-C only sets the event it yields; the loop's progress
    callback raises KeyboardInterrupt at its next call (every 1 % of the run). A signal that
    raises at an arbitrary instant can land inside numba's dispatcher, where it surfaces
    as a SystemError or is lost. A second Ctrl-C raises at once. Off the main thread (no
    signal handlers there) the event is never set."""
    event = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield event
        return

    def handler(signum, frame):
        if event.is_set():
            raise KeyboardInterrupt
        event.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield event
    finally:
        signal.signal(signal.SIGINT, previous)
    if event.is_set():
        raise KeyboardInterrupt


def _run_into(scenario, staging: Path, args) -> int:
    bar = None if args.quiet else tqdm(total=100, desc=f"{scenario.name}", unit="%",
                                       disable=None, file=sys.stderr, leave=False)

    def progress(done, total):
        if interrupted.is_set():
            raise KeyboardInterrupt
        if bar is not None:
            bar.n = int(100 * done / total)
            bar.refresh()

    observers = _observers(scenario, staging, not args.no_video, not args.no_rerun)
    # One worker thread per output: the video and the recording encode in parallel.
    workers = [BackgroundObservers([ob]) for ob in observers]
    wall0 = time.perf_counter()
    try:
        with _ctrl_c_at_safe_points() as interrupted:
            result = simulate(scenario, [scenario.seed], record=True, observers=workers,
                              progress=progress)
    finally:
        for worker in workers:
            worker.close()
    for ob in observers:
        if hasattr(ob, "finish"):
            ob.finish(result)
        else:
            ob.close()
    if bar is not None:
        bar.close()
    data = metrics(result)
    if scenario.sensing == "camera":
        frames = result.sensing["frame_records"]
        data["vision"] = vision_metrics(result, frames)
        write_frames(staging / "frames.csv", frames)
    data["wall_time_with_outputs"] = time.perf_counter() - wall0
    data["real_time_factor"] = scenario.duration / data["wall_time_with_outputs"]

    write_config(staging / "config.toml", scenario.to_dict())
    write_timeseries(staging / "timeseries.csv", result)
    write_metrics(staging / "metrics.json", data)
    plot_run(staging / "figure.png", result)
    o = data["overall"]
    pos_rms, pos_max = o["position_rms"] * 1000, o["position_max"] * 1000
    line = (f"{scenario.name} [{scenario.controller}, {scenario.condition}, seed "
            f"{scenario.seed}]: position error RMS {pos_rms:.1f} mm (max {pos_max:.1f}), "
            f"heading RMS {o['heading_rms_deg']:.2f} deg, peak torque "
            f"{max(data['peak_torque'].values()):.2f} N m")
    if "vision" in data:
        v = data["vision"]
        line += (f"; vision: {100 * v['detection_rate']:.1f} % detected, position RMSE "
                 f"{1000 * v.get('position_rmse', float('nan')):.2f} mm")
    line += f"; {data['real_time_factor']:.1f}x real time"
    print(line)
    return 0
