"""``wmrlab track``: the closed loop's vision step on recorded footage or a live camera.

    wmrlab track SOURCE --camera CAMERA.toml [--marker-dict NAME] [--marker-id N[,N...]]
                 [--marker-size M] [--marker-height H] [--marker-offset FWD LEFT]
                 [--params FILE] [--out DIR] [--force] [--duration S] [--fps F]
                 [--timestamps FILE] [--truth FILE] [--[no-]smooth] [--no-video]
                 [--no-rerun] [--quiet]

SOURCE is a video file (whatever PyAV decodes), an image sequence (a folder, a glob pattern in
quotes, or one image file), or a live camera (a device index such as ``0``, or a device path
such as ``/dev/video0``; write ``./0`` for a file named ``0``). Every frame goes through the same
detector and tracker as the loop's frames, stamped with its presentation time (the capture
clock for a camera); each ``--marker-id`` gets its own track. Writes into ``--out`` (default
``runs/track-STAMP-NAME``): ``poses.csv``, ``overlay.mp4`` (unless ``--no-video``),
``recording.rrd`` (unless ``--no-rerun``), ``track.json`` and, for files and image sequences
(``--smooth``/``--no-smooth`` to choose), ``smoothed.csv``: the tracks smoothed over the whole
footage (:mod:`wmrlab.experiments.outputs.track`).

A file is tracked to its end with a progress bar on stderr; Ctrl-C stops it and writes
nothing (exit 130). A live camera is captured for ``--duration`` seconds, or until Ctrl-C,
which ends the capture and keeps everything up to it (exit 0); a second Ctrl-C abandons it.
Everything the command reads is checked before the first frame (one line, exit 2), and the
folder is written whole or not at all.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
import time
from pathlib import Path

from wmrlab.experiments.cli.args import (
    add_camera,
    add_force,
    add_out,
    add_quiet,
    positive_rate,
    positive_seconds,
)
from wmrlab.experiments.cli.locate import add_marker_arguments

# The footage, vision and output modules (PyAV, OpenCV, numba, rerun) are imported by run()
# only: `wmrlab track --help` does not pay for them.


def register(sub) -> None:
    p = sub.add_parser("track", help="track markers in a video, an image sequence or a live camera")
    p.add_argument(
        "source",
        metavar="SOURCE",
        help="video file, image folder or glob, or a live camera (device index or /dev path)",
    )
    add_camera(p, required=True, help="camera description (TOML)")
    add_marker_arguments(p, several_ids=True)
    p.add_argument(
        "--params",
        type=Path,
        help="detector settings file (from tune-vision; a [tracker] table in it sets the "
        "tracker too, as a run's params.toml does)",
    )
    add_out(p, help="output folder (default: runs/track-STAMP-NAME)")
    add_force(p, help="replace --out if it is a previous `wmrlab track` output")
    p.add_argument(
        "--duration",
        type=positive_seconds,
        help="seconds to capture from a live camera (default: until Ctrl-C), or to read "
        "from a file",
    )
    p.add_argument(
        "--fps",
        type=positive_rate,
        help="frame rate of an image sequence, frames/s (default: the camera file's)",
    )
    p.add_argument(
        "--timestamps",
        type=Path,
        help="CSV with a t column: the frames' exact times, s (a run's camera_frames.csv)",
    )
    p.add_argument(
        "--truth",
        type=Path,
        help="CSV with t, x, y, theta (and marker_id) columns: the true poses, for the "
        "accuracy in track.json (a run's camera_frames.csv or frames.csv)",
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also write smoothed.csv: each frame's pose from the frames before and after it "
        "(default: on for files and image sequences, off for a live camera)",
    )
    p.add_argument("--no-video", action="store_true", help="do not write overlay.mp4")
    p.add_argument("--no-rerun", action="store_true", help="do not write recording.rrd")
    add_quiet(p)
    p.set_defaults(func=run)


def read_track_params(path: Path | None):
    """(DetectorParams, TrackerConfig) from a params file: its ``[detector]`` table and, if
    it has one, its ``[tracker]`` table (defaults for what is missing)."""
    from wmrlab.experiments.config.vision import read_params, tracker_from_table
    from wmrlab.experiments.errors import ScenarioError
    from wmrlab.experiments.files import load_toml_file
    from wmrlab.vision.params import DetectorParams
    from wmrlab.vision.tracker import TrackerConfig

    if path is None:
        return DetectorParams(), TrackerConfig()
    _, data = load_toml_file(path, "--params file")
    if "detector" not in data and "tracker" not in data:
        raise ScenarioError(
            f"--params file {str(path)!r} has neither a [detector] nor a [tracker] table"
        )
    params = read_params(path) if "detector" in data else DetectorParams()
    table = data.get("tracker", {})
    if not isinstance(table, dict):
        raise ScenarioError(f"--params file {str(path)!r}: tracker must be a table")
    try:
        tracker = tracker_from_table(table)
    except ScenarioError as exc:
        raise ScenarioError(f"--params file {str(path)!r}: {exc}") from None
    return params, tracker


def check_size(footage, camera, camera_path) -> None:
    """The footage's frames must have the camera description's image size."""
    from wmrlab.experiments.footage import FootageError

    if (footage.width, footage.height) != (camera.width, camera.height):
        raise FootageError(
            f"{footage.name} has {footage.width}x{footage.height} frames but {camera_path} "
            f"describes a {camera.width}x{camera.height} camera"
        )


@contextlib.contextmanager
def ctrl_c_ends_capture():
    """While a live camera is captured, the first Ctrl-C (or SIGTERM) only sets the event it
    yields (the capture ends at the next frame, and what it has is written); a second one
    raises :class:`~wmrlab.experiments.errors.Interrupted` (nothing is written)."""
    from wmrlab.experiments.errors import Interrupted

    event = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield event
        return

    def handler(signum, frame):
        if event.is_set():
            raise Interrupted(signum)
        event.set()

    sigs = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, handler) for s in sigs}
    try:
        yield event
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _out_dir(source: str) -> Path:
    from wmrlab.experiments.outputs.folder import safe_name, unique_default

    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = Path(source.rstrip("/")).stem or "footage"
    return unique_default(Path("runs"), f"track-{stamp}-{safe_name(name)}")


def run(args) -> int:
    from wmrlab.experiments.config.vision import check_marker_below, read_camera
    from wmrlab.experiments.footage import FootageError, is_device, open_footage, read_timestamps
    from wmrlab.experiments.outputs.folder import OutputFolder
    from wmrlab.experiments.studies.track import Truth
    from wmrlab.vision.tracker import VisionTracker

    out = args.out if args.out is not None else _out_dir(args.source)
    folder = OutputFolder(out, "track", force=args.force)
    folder.check()
    camera = read_camera(args.camera)
    from wmrlab.experiments.cli.locate import marker_from_args

    markers = [marker_from_args(args, i) for i in args.marker_id]
    for m in markers:
        check_marker_below(camera, m)
    params, tracker_config = read_track_params(args.params)
    live = is_device(args.source)
    if args.fps is not None and not live and not _is_image_source(args.source):
        raise FootageError(
            f"--fps is for image sequences; the frames of video {args.source} keep their "
            "presentation times"
        )
    timestamps = read_timestamps(args.timestamps) if args.timestamps is not None else None
    truth = Truth.from_csv(args.truth) if args.truth is not None else None
    if truth is not None and truth.marker_ids is not None:
        missing = [m.id for m in markers if m.id not in truth.marker_ids]
        if missing:
            raise FootageError(
                f"--truth file {args.truth} has no rows for marker id {missing[0]} (it has "
                f"{', '.join(map(str, truth.marker_ids))})"
            )
    tracker = VisionTracker(camera, markers, params, tracker_config)
    footage = open_footage(
        args.source,
        fps=args.fps or camera.fps,
        duration=args.duration,
        timestamps=timestamps,
        size=(camera.width, camera.height),
    )
    try:
        check_size(footage, camera, args.camera)
        with folder.staging() as staging:
            summary = _track_into(staging, footage, tracker, markers, camera, truth, args)
    finally:
        footage.close()
    _print_summary(summary, out)
    return 0


def _is_image_source(source: str) -> bool:
    import glob

    from wmrlab.experiments.footage import IMAGE_SUFFIXES

    path = Path(source)
    return path.is_dir() or path.suffix.lower() in IMAGE_SUFFIXES or glob.has_magic(source)


def _track_into(staging: Path, footage, tracker, markers, camera, truth, args) -> dict:
    """Track ``footage`` and write every output into ``staging``; the summary."""
    from tqdm import tqdm

    from wmrlab.experiments.cli.locate import quiet_stderr
    from wmrlab.experiments.outputs.background import BackgroundObservers
    from wmrlab.experiments.outputs.track import PosesWriter, write_track_json
    from wmrlab.experiments.studies.track import run_track

    observers: list = [PosesWriter(staging / "poses.csv")]
    outputs = _media_outputs(staging, footage, camera, markers, truth, args)
    # One worker thread for the overlay and the recording (the recording takes the overlay's
    # packets on that thread): they draw and encode while the next frame is tracked.
    workers = [BackgroundObservers(outputs)] if outputs else []
    live = footage.kind == "camera"
    smooth = _smooth(args, live)
    bar = tqdm(
        total=footage.expected_frames,
        desc="track",
        unit="frame",
        file=sys.stderr,
        disable=True if args.quiet else None,
        leave=False,
    )
    if live and not args.quiet:
        until = f"for {args.duration:g} s" if args.duration else "until Ctrl-C"
        print(f"wmrlab track: capturing from camera {footage.name} {until}", file=sys.stderr)
    wall0 = time.perf_counter()
    stopper = ctrl_c_ends_capture() if live else contextlib.nullcontext(None)
    try:
        with stopper as stop:
            summary = run_track(
                footage,
                tracker,
                [m.id for m in markers],
                observers + workers,
                truth,
                progress=bar.update,
                should_stop=(lambda: stop.is_set()) if stop is not None else None,
                keep_images=bool(outputs),
                smoothed_csv=staging / "smoothed.csv" if smooth else None,
            )
            stopped = stop is not None and stop.is_set()
    except BaseException:
        with quiet_stderr():  # an encoder closed mid-stream says so on fd 2
            for ob in [*workers, *observers, *outputs]:
                with contextlib.suppress(Exception):
                    getattr(ob, "abort", ob.close)()
        raise
    finally:
        bar.close()
    for ob in [*observers, *workers, *outputs]:  # the video before the recording
        ob.close()
    wall = time.perf_counter() - wall0
    summary["stopped_by_user"] = stopped
    summary["wall_time"] = wall
    summary["frames_per_second"] = summary["frames"] / wall if wall > 0 else None
    summary["settings"] = _settings(args, tracker, markers, smooth)
    write_track_json(staging / "track.json", summary)
    return summary


def _smooth(args, live: bool) -> bool:
    """Whether to write smoothed.csv: ``--smooth``/``--no-smooth``, else all but live cameras
    (whose captures can run for hours: the smoother keeps every frame's measurement)."""
    return (not live) if args.smooth is None else bool(args.smooth)


def _media_outputs(staging, footage, camera, markers, truth, args) -> list:
    outputs = []
    recorder = None
    if not args.no_rerun:
        from wmrlab.experiments.outputs.track_recording import TrackRecorder

        recorder = TrackRecorder(
            staging / "recording.rrd",
            camera,
            markers,
            footage.fps,
            truth is not None,
            encode=args.no_video,
        )
    if not args.no_video:
        from wmrlab.experiments.outputs.track_video import TrackOverlay

        outputs.append(
            TrackOverlay(
                staging / "overlay.mp4",
                camera,
                markers,
                footage.fps,
                truth is not None,
                recorder.add_sample if recorder is not None else None,
            )
        )
    if recorder is not None:
        outputs.append(recorder)  # after the video: its last packets come at its close
    return outputs


def _settings(args, tracker, markers, smooth: bool) -> dict:
    import dataclasses

    return {
        "camera": str(args.camera),
        "params": None if args.params is None else str(args.params),
        "timestamps": None if args.timestamps is None else str(args.timestamps),
        "truth": None if args.truth is None else str(args.truth),
        "smooth": smooth,
        "markers": [dataclasses.asdict(m) for m in markers],
        "detector": tracker.estimator.params.to_dict(),
        "tracker": dataclasses.asdict(tracker.config),
    }


def _print_summary(summary: dict, out: Path) -> None:
    n = summary["frames"]
    span = ""
    if n:
        span = f", {summary['t_first']:.3f}-{summary['t_last']:.3f} s"
    parts = [f"{summary['source']['name']}: {n} frames{span}"]
    for marker_id, m in summary["markers"].items():
        pct = {k: 100 * m[k] / n if n else math.nan for k in ("found", "predicted", "lost")}
        text = (
            f"marker {marker_id}: found {pct['found']:.1f} %, predicted {pct['predicted']:.1f} "
            f"%, lost {pct['lost']:.1f} %"
        )
        acc = m.get("accuracy", {}).get("measured")
        if acc and acc.get("frames"):
            text += (
                f" (vs truth: position RMSE {1e3 * acc['position_rmse']:.2f} mm, heading RMSE "
                f"{acc['heading_rmse_deg']:.2f} deg, {100 * acc['within_goal']:.1f} % of the "
                "frames within 1 mm and 0.5 deg"
            )
            smoothed = m["accuracy"].get("smoothed")
            if smoothed and smoothed.get("frames"):
                text += (
                    f"; smoothed: {1e3 * smoothed['position_rmse']:.2f} mm, "
                    f"{smoothed['heading_rmse_deg']:.2f} deg, {100 * smoothed['within_goal']:.1f} %"
                )
            text += ")"
        parts.append(text)
    parts.append(
        f"{summary['gaps']} gaps ({summary['dropped']} frames dropped), "
        f"{summary['decode_errors']} decode errors"
    )
    if summary.get("frames_per_second"):
        parts.append(f"{summary['frames_per_second']:.0f} frames/s")
    print("; ".join(parts))
    if summary.get("stopped_by_user"):
        print("capture ended by Ctrl-C: everything up to it is kept")
    print(f"-> {out}")
