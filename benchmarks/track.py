"""Speed of ``wmrlab track`` on H.264 footage: decode + detect + track, as a whole process.

The footage is made once (cached in ``--work``): the simulator renders a robot driving a
circle once around in ``--period`` seconds (the default camera and scene, sensor noise as in
the loop), and the frames are encoded with libx264 at its defaults (preset medium, CRF 23,
B-frames, CABAC: what a camera or a phone writes) for ``--seconds`` seconds, the circle
driven over and over (the motion is continuous, so the tracker never loses the robot). Sizes:
720x480 (the default camera) and 1920x1080 (the default mount at that size).

Each figure is a fresh ``wmrlab track CLIP --camera CAMERA.toml --quiet`` process (interpreter
start, imports, numba cache loading, the job, the outputs, teardown): its wall time, the CPU
time it used (user + system, from ``wait4``; more than the wall time when both cores work)
and frames / wall time, as min / median / max of ``--runs`` runs after one warm-up run. The
first row of each size is decode + detect + track with ``poses.csv`` and ``track.json`` only
(``--no-video --no-rerun``; ``smoothed.csv`` is written, as by default for a file), the
second the same with ``--no-smooth`` (what the smoother costs); the third writes every
output (``overlay.mp4`` and ``recording.rrd`` too). ``job frames/s`` is the tracking loop's
own rate (``track.json``'s ``frames_per_second``: from the first frame to the last, without
the start-up). The load average is printed first and last: on a shared machine the figures
are pessimistic.

    python benchmarks/track.py [--seconds 60] [--period 10] [--runs 5] [--sizes 720x480,1920x1080]
                               [--work DIR]
"""

from __future__ import annotations

import argparse
import fractions
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or os.getcwd()).resolve() != HERE]

import numpy as np  # noqa: E402


def load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average unknown"


def make_clip(folder: Path, width: int, height: int, seconds: float, period: float) -> Path:
    """``folder/clip.mp4`` and ``folder/camera.toml`` (made once)."""
    import av

    from wmrlab.sim_camera import Renderer, RobotSpec, Scene, SensorSpec
    from wmrlab.sim_camera.scene import default_scene
    from wmrlab.vision.camera import default_camera
    from wmrlab.vision.camera_file import camera_to_toml

    clip = folder / "clip.mp4"
    if clip.exists() and (folder / "camera.toml").exists():
        return clip
    folder.mkdir(parents=True, exist_ok=True)
    cam = default_camera(width, height, 29.97)
    (folder / "camera.toml").write_text(camera_to_toml(cam))
    renderer = Renderer(
        cam,
        Scene(floor_markers=default_scene(0).floor_markers, robots=(RobotSpec(),)),
        SensorSpec(),
    )
    radius, rate = 0.8, fractions.Fraction(30000, 1001)
    omega = 2 * np.pi / period

    def pose_at(times):
        th = omega * np.asarray(times, dtype=np.float64)
        return np.stack([radius * np.cos(th), radius * np.sin(th), th + np.pi / 2], -1)[:, None]

    n_distinct = int(round(period * float(rate)))
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    images = [renderer.render(i / float(rate), pose_at, rng).image for i in range(n_distinct)]
    print(f"  rendered {n_distinct} frames at {width}x{height} in {time.perf_counter() - t0:.0f} s")
    t0 = time.perf_counter()
    tmp = folder / "clip.part.mp4"
    with av.open(str(tmp), "w") as c:
        s = c.add_stream("libx264", rate=rate)
        s.width, s.height, s.pix_fmt = width, height, "yuv420p"
        s.options = {"crf": "23"}
        for i in range(int(round(seconds * float(rate)))):
            f = av.VideoFrame.from_ndarray(images[i % n_distinct], format="gray")
            f = f.reformat(format="yuv420p")
            f.pts = i
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    tmp.rename(clip)
    print(f"  encoded {clip} in {time.perf_counter() - t0:.0f} s")
    return clip


def one_run(clip: Path, camera: Path, outputs: bool, extra=()) -> tuple[float, float, dict]:
    """(wall s, CPU s, track.json) of one ``wmrlab track`` process."""
    with tempfile.TemporaryDirectory(prefix="wmrlab-bench-track-") as tmp:
        out = Path(tmp) / "out"
        cmd = [
            sys.executable,
            "-m",
            "wmrlab.experiments.cli.main",
            "track",
            str(clip),
            "--camera",
            str(camera),
            "--quiet",
            "--out",
            str(out),
        ]
        if not outputs:
            cmd += ["--no-video", "--no-rerun"]
        cmd += list(extra)
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        err = proc.stderr.read().decode(errors="replace")
        proc.stderr.close()
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"{' '.join(cmd)} failed: {err.strip()[-500:]}")
        summary = json.loads((out / "track.json").read_text())
    return wall, usage.ru_utime + usage.ru_stime, summary


def stats(values) -> str:
    return f"{min(values):7.2f} {statistics.median(values):7.2f} {max(values):7.2f}"


def series(label: str, clip: Path, camera: Path, outputs: bool, runs: int, extra=()) -> None:
    one_run(clip, camera, outputs, extra)  # warm-up: file cache, numba cache
    walls, cpus, rates, jobs = [], [], [], []
    frames = 0
    for _ in range(runs):
        wall, cpu, summary = one_run(clip, camera, outputs, extra)
        frames = summary["frames"]
        walls.append(wall)
        cpus.append(cpu)
        rates.append(frames / wall)
        jobs.append(summary["frames_per_second"])
    print(f"{label} ({frames} frames, {runs} runs; min / median / max)")
    print(f"  wall s          {stats(walls)}")
    print(f"  CPU s           {stats(cpus)}")
    print(f"  frames/s        {stats(rates)}   (whole process)")
    print(f"  job frames/s    {stats(jobs)}   (tracking loop, without start-up)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="clip length, s")
    ap.add_argument("--period", type=float, default=10.0, help="one circle, s")
    ap.add_argument("--runs", type=int, default=5, help="counted runs per figure (>= 1)")
    ap.add_argument("--sizes", default="720x480,1920x1080")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "wmrlab-bench-track")
    args = ap.parse_args()
    print(f"benchmarks/track.py: {load()}, {os.cpu_count()} CPUs")
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        folder = args.work / f"{w}x{h}-{args.seconds:g}s-{args.period:g}"
        clip = make_clip(folder, w, h, args.seconds, args.period)
        camera = folder / "camera.toml"
        series(f"{w}x{h} H.264, decode + detect + track", clip, camera, False, args.runs)
        series(
            f"{w}x{h} H.264, the same without smoothed.csv (--no-smooth)",
            clip,
            camera,
            False,
            args.runs,
            ["--no-smooth"],
        )
        series(f"{w}x{h} H.264, with overlay.mp4 and recording.rrd", clip, camera, True, args.runs)
    print(f"benchmarks/track.py: {load()}")


if __name__ == "__main__":
    main()
