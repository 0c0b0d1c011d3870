"""Rendering speed of the simulated camera: median milliseconds per frame.

    python benchmarks/render.py [--frames N]

One core: the process is pinned to a single CPU (``os.sched_setaffinity``), OpenCV runs
single-threaded (``cv2.setNumThreads(1)``), and the renderer's numba kernels are serial. Each
frame is a full ``Renderer.render`` call (robot region with motion blur over the exposure,
shot + read noise over the whole frame, 8-bit output, ground truth) with the default sensor
(exposure 1/60 s, read noise 1.5 DN, shot-noise gain 0.05) and one robot driving a 0.8 m
radius circle about the field centre at 0.5 m/s (and at 1.5 m/s), so the robot is at a new
place in every frame and always in view. Construction (the cached
static background) and the first frame (compilation or cache load) are not timed.

Then the camcorder sensor (``SensorSpec(model="dv-camcorder")``: interlaced, optics blur, DV
coding) at 720x480, 0.5 m/s, with ``RenderQuality(local_blur=...)`` on and off in turn,
``--pairs`` times: the median ms per frame of each and their ratio per pair, the effect of the
``local-blur`` switch on the render alone.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# benchmarks/vision.py is named like the vision package: keep this folder off the import path.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or os.getcwd()).resolve() != _HERE]
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from wmrlab.sim_camera.motion import constant_twist  # noqa: E402
from wmrlab.sim_camera.render import Renderer, RenderQuality  # noqa: E402
from wmrlab.sim_camera.scene import default_scene  # noqa: E402
from wmrlab.sim_camera.sensor import SensorSpec  # noqa: E402
from wmrlab.vision.camera import default_camera  # noqa: E402


def bench(
    width: int, height: int, frames: int, speed: float, omega: float, sensor=None, quality=None
) -> tuple:
    camera = default_camera(width, height)
    renderer = Renderer(camera, default_scene(), sensor or SensorSpec(), quality)
    motion = constant_twist(np.array([0.0, -0.8, 0.0]), speed, omega)
    rng = np.random.default_rng(0)
    renderer.render(0.0, motion, rng)  # warm-up
    times, samples = [], []
    for k in range(frames):
        t = (k + 1) / camera.fps
        start = time.perf_counter()
        frame = renderer.render(t, motion, rng)
        times.append(time.perf_counter() - start)
        samples.append(frame.time_samples)
    ms = 1e3 * np.array(times)
    return float(np.median(ms)), float(np.percentile(ms, 90)), int(np.median(samples))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--pairs", type=int, default=3, help="local-blur on/off pairs")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)
    print("wmrlab sim_camera render benchmark: one core, blur (1/60 s) and noise on")
    for width, height in ((720, 480), (1280, 960)):
        for speed in (0.5, 1.5):
            omega = speed / 0.8
            med, p90, n_t = bench(width, height, args.frames, speed, omega)
            print(
                f"{width}x{height}  v={speed:.1f} m/s w={omega:.2f} rad/s  "
                f"median {med:.2f} ms/frame  (p90 {p90:.2f} ms, {n_t} time samples)"
            )
    dv = SensorSpec(model="dv-camcorder")
    on, off = [], []
    for _ in range(args.pairs):
        on.append(bench(720, 480, args.frames, 0.5, 0.625, dv, RenderQuality(local_blur=True))[0])
        off.append(bench(720, 480, args.frames, 0.5, 0.625, dv, RenderQuality(local_blur=False))[0])
    ratios = sorted(b / a for a, b in zip(on, off, strict=True))
    print(
        f"720x480 dv-camcorder  local-blur on {np.median(on):.2f} ms/frame, off "
        f"{np.median(off):.2f} ms/frame; off/on {np.median(ratios):.2f} "
        f"({ratios[0]:.2f}-{ratios[-1]:.2f}), {args.pairs} pairs"
    )


if __name__ == "__main__":
    main()
