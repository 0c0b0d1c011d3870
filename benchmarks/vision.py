"""Accuracy and speed of the vision pipeline against the simulated camera's ground truth
(issue "Vision pipeline", goal figures printed).

Setup: the default 720x480 overhead camera, sensor noise sigma 3 grey levels, a 15 cm
DICT_4X4_50 marker 12 cm above the floor, poses across the whole field. The camera file used by
the vision side is CALIBRATED first from rendered images alone: ChArUco board views (intrinsics)
and one view of the field's floor markers (pose), exactly as ``wmrlab calibrate`` does.

1. Static: random poses (position, heading) over the field, full-frame search.
2. Moving: 0.5 m/s with a 1/60 s exposure, short constant-twist runs (turn rates up to
   +-1 rad/s) across the field, processed frame by frame by the tracker (ROI search around the
   prediction, full frame when lost); per-frame measurements against the truth at the exposure
   mid-time.
3. Speed: median detect+pose time per frame (ROI tracking, and full frame on the same frames),
   single process, wall clock.

    python benchmarks/vision.py [--static N] [--runs N] [--views N] [--seed N]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

# This script is named like the package it measures: keep its own folder off the import path
# so that ``import vision`` finds the package, not this file.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or os.getcwd()).resolve() != _HERE]
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from sim_camera import (  # noqa: E402
    Renderer,
    SensorSpec,
    calibration_views,
    constant_twist,
    default_scene,
    static_poses,
)
from vision.calibration import BoardSpec, calibrate_camera  # noqa: E402
from vision.camera import camera_from_toml, camera_to_toml, default_camera  # noqa: E402
from vision.locate import MarkerLocator  # noqa: E402
from vision.markers import MarkerSpec  # noqa: E402
from vision.tracker import VisionTracker  # noqa: E402

GOALS = {
    "static position RMSE": (1.0, "mm"),
    "static heading RMSE": (0.5, "deg"),
    "moving position RMSE": (3.0, "mm"),
    "moving heading RMSE": (1.5, "deg"),
    "moving detection rate": (99.0, "%"),
    "median ms/frame, ROI tracking": (2.0, "ms"),
    "median ms/frame, full frame": (5.0, "ms"),
}


def calibrate(truth_cam, sensor, n_views, rng):
    views = calibration_views(truth_cam, rng, n_views=n_views, sensor=sensor)
    floor = Renderer(truth_cam, default_scene(0), sensor).render(
        0.0, lambda t: np.zeros((len(t), 0, 3)), rng).image
    b = views.board
    board = BoardSpec(b.squares_x, b.squares_y, b.square, b.marker, b.dictionary)
    result = calibrate_camera(views.images, floor, board, fps=truth_cam.fps)
    # Through the file format, as the CLI would write and read it.
    return camera_from_toml(camera_to_toml(result.camera)), result


def random_pose(rng, margin=0.2, length=3.0, width=2.5):
    return np.array([rng.uniform(-length / 2 + margin, length / 2 - margin),
                     rng.uniform(-width / 2 + margin, width / 2 - margin),
                     rng.uniform(-math.pi, math.pi)])


def errors(meas, truth):
    return (math.hypot(meas.x - truth[0], meas.y - truth[1]),
            math.remainder(meas.theta - truth[2], 2 * math.pi))


def rms(values):
    return math.sqrt(float(np.mean(np.square(values)))) if len(values) else math.inf


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--static", type=int, default=300, help="static poses")
    p.add_argument("--runs", type=int, default=20, help="moving runs (30 frames each)")
    p.add_argument("--views", type=int, default=30, help="calibration board views")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    truth_cam = default_camera()
    marker = MarkerSpec("DICT_4X4_50", 0, 0.15, 0.12)
    sensor = SensorSpec(exposure=1.0 / 60.0, read_noise=3.0, shot_noise_gain=0.0)
    figures: dict[str, float] = {}

    # ---------------------------------------------------------------- calibration
    cam, cal = calibrate(truth_cam, sensor, args.views, rng)
    intr, extr = cal.intrinsics, cal.extrinsics
    grid = np.stack(np.meshgrid(np.linspace(-1.4, 1.4, 29), np.linspace(-1.15, 1.15, 24)), -1)
    plane = np.concatenate([grid.reshape(-1, 2), np.full((grid.size // 2, 1), 0.12)], axis=1)
    mapped = cam.rays_to_plane(truth_cam.project(plane), 0.12)
    map_err = np.linalg.norm(mapped[:, :2] - plane[:, :2], axis=1)
    print(f"calibration: {len(intr.views_used)} of {args.views} board views, "
          f"intrinsics RMS {intr.rms_px:.3f} px; floor markers {list(extr.marker_ids)}, "
          f"extrinsics RMS {extr.rms_px:.3f} px")
    print(f"  vs truth: fx {cam.K[0, 0] - truth_cam.K[0, 0]:+.3f} px, fy "
          f"{cam.K[1, 1] - truth_cam.K[1, 1]:+.3f} px, camera centre "
          f"{1e3 * np.linalg.norm(cam.centre_in_field() - truth_cam.centre_in_field()):.2f} mm "
          f"off; marker-plane mapping error RMS {1e3 * rms(map_err):.3f} mm, max "
          f"{1e3 * map_err.max():.3f} mm")

    # ---------------------------------------------------------------- static
    renderer = Renderer(truth_cam, default_scene(1), sensor)
    locators = {"calibrated": MarkerLocator(cam, [marker]),
                "true": MarkerLocator(truth_cam, [marker])}
    static = {k: ([], [], 0) for k in locators}
    for _ in range(args.static):
        frame = renderer.render(0.0, static_poses(random_pose(rng)[None]), rng)
        truth = frame.truth[0].pose
        for name, loc in locators.items():
            meas = loc.locate(frame.image).measurements.get(marker.id)
            pe, he, n = static[name]
            if meas is not None:
                e = errors(meas, truth)
                pe.append(e[0])
                he.append(e[1])
                n += 1
            static[name] = (pe, he, n)
    for name in ("true", "calibrated"):
        pe, he, n = static[name]
        print(f"static, {name} camera: {args.static} poses, detected {100 * n / args.static:.1f} "
              f"%, position RMSE {1e3 * rms(pe):.3f} mm (max {1e3 * max(pe):.3f}), heading "
              f"RMSE {math.degrees(rms(he)):.3f} deg (max {math.degrees(max(np.abs(he))):.3f})")
    pe, he, _ = static["calibrated"]
    figures["static position RMSE"] = 1e3 * rms(pe)
    figures["static heading RMSE"] = math.degrees(rms(he))

    # ---------------------------------------------------------------- moving + tracking
    n_frames = 30
    dt = 1.0 / truth_cam.fps
    pos, head, roi_ms, full_ms, searches = [], [], [], [], []
    found = total = 0
    full_locator = MarkerLocator(cam, [marker])
    for _ in range(args.runs):
        for _attempt in range(1000):
            start, omega = random_pose(rng), rng.uniform(-1.0, 1.0)
            motion = constant_twist(start[None], 0.5, omega)
            path = motion(np.arange(n_frames) * dt)[:, 0]
            if np.all(np.abs(path[:, 0]) < 1.3) and np.all(np.abs(path[:, 1]) < 1.05):
                break
        tracker = VisionTracker(cam, [marker])
        for k in range(n_frames):
            frame = renderer.render(k * dt, motion, rng)
            t0 = time.perf_counter()
            result = tracker.process(frame.image, frame.t)
            elapsed = time.perf_counter() - t0
            t0 = time.perf_counter()
            full_locator.locate(frame.image)
            full_ms.append(1e3 * (time.perf_counter() - t0))
            if k > 0:  # the first frame of a run has no prediction yet
                roi_ms.append(1e3 * elapsed)
                searches.append(result.searches[marker.id])
            total += 1
            meas = result.measurements.get(marker.id)
            if meas is not None:
                found += 1
                e = errors(meas, frame.truth[0].pose)
                pos.append(e[0])
                head.append(e[1])
    rate = 100.0 * found / max(total, 1)
    print(f"moving at 0.5 m/s, exposure 1/60 s: {args.runs} runs x {n_frames} frames, "
          f"detected {rate:.2f} %, position RMSE {1e3 * rms(pos):.3f} mm (max "
          f"{1e3 * max(pos):.3f}), heading RMSE {math.degrees(rms(head)):.3f} deg (max "
          f"{math.degrees(max(np.abs(head))):.3f})")
    print(f"  tracker searches after the first frame: {searches.count('roi')} in the ROI, "
          f"{searches.count('full')} full frame")
    figures["moving position RMSE"] = 1e3 * rms(pos)
    figures["moving heading RMSE"] = math.degrees(rms(head))
    figures["moving detection rate"] = rate
    figures["median ms/frame, ROI tracking"] = float(np.median(roi_ms))
    figures["median ms/frame, full frame"] = float(np.median(full_ms))
    print(f"speed (detect + pose, one thread): ROI tracking median "
          f"{np.median(roi_ms):.3f} ms (p90 {np.percentile(roi_ms, 90):.3f}), full frame median "
          f"{np.median(full_ms):.3f} ms (p90 {np.percentile(full_ms, 90):.3f})")

    # ---------------------------------------------------------------- goals
    print("goals:")
    for name, (goal, unit) in GOALS.items():
        value = figures[name]
        ok = value >= goal if unit == "%" else value <= goal
        sign = ">=" if unit == "%" else "<="
        print(f"  {name:32s} {value:8.3f} {unit:3s} (goal {sign} {goal:g} {unit}): "
              f"{'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
