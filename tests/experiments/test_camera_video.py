"""``wmrlab run --camera-video`` footage and ``wmrlab track`` on it: the lossless copy gives the
loop's own vision poses back, and on re-encoded copies (H.264 CRF 23, MJPEG quality 75, a
variable-frame-rate copy with 5 % of the frames dropped), made here with PyAV, the smoothed
track (``smoothed.csv``) stays within 1 mm / 0.5 degrees of the truth in at least 99 % of the
frames; the frames' own measurements in at least 95 %."""

from __future__ import annotations

import csv
import fractions
import hashlib
import json

import av
import cv2
import numpy as np
import pytest

from wmrlab.experiments.cli.main import main

pytestmark = pytest.mark.slow

MS = fractions.Fraction(1, 1000)
#: Seconds of footage: 300 frames (a 4 s clip's 120 frames put one frame at 0.8 % of them).
DURATION = "10"
RATE = fractions.Fraction(30000, 1001)


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


#: The field run with the clean sensor: this module tests the footage path and what
#: re-encoding costs (the figures in docs/vision.md), not the camera; the field scenarios'
#: default dv-camcorder sensor is tested by tests/sim_camera/test_sensor_dv.py and its in-loop
#: error stated in docs/camera.md.
CLEAN = 'base = "field-round-rectangle"\n\n[sensor]\nmodel = "clean"\n'


@pytest.fixture(scope="module")
def clean_scenario(tmp_path_factory):
    path = tmp_path_factory.mktemp("clean") / "field-clean.toml"
    path.write_text(CLEAN)
    return str(path)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory, clean_scenario):
    d = tmp_path_factory.mktemp("camera_video")
    argv = ["run", clean_scenario, "--duration", DURATION, "--camera-video", "--quiet"]
    assert main([*argv, "--no-video", "--no-rerun", "--out", str(d / "run")]) == 0
    return d / "run"


def test_camera_video_holds_the_frames_the_vision_step_saw(run_folder, clean_scenario, tmp_path):
    frames = rows(run_folder / "frames.csv")
    table = rows(run_folder / "camera_frames.csv")
    seen = [f for f in frames if f["dropped"] == "0"]
    assert len(table) == len(seen) > 100
    assert [float(r["t"]) for r in table] == pytest.approx([float(f["t"]) for f in seen], 1e-9)
    with av.open(str(run_folder / "camera.mkv")) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "ffv1"
        times = [f.time for f in c.decode(stream)]
    assert len(times) == len(table)
    assert np.allclose(times, [float(r["t"]) for r in table], atol=5e-4)  # ms in Matroska
    # The same run gives the same bytes.
    again = tmp_path / "again"
    argv = ["run", clean_scenario, "--duration", DURATION, "--camera-video", "--quiet"]
    assert main([*argv, "--no-video", "--no-rerun", "--out", str(again)]) == 0
    for name in ("camera.mkv", "camera_frames.csv", "camera.toml", "params.toml"):
        a = hashlib.sha256((run_folder / name).read_bytes()).hexdigest()
        assert a == hashlib.sha256((again / name).read_bytes()).hexdigest(), name


def _track(run_folder, out, source, *extra):
    argv = [
        "track",
        str(source),
        "--camera",
        str(run_folder / "camera.toml"),
        "--params",
        str(run_folder / "params.toml"),
        "--truth",
        str(run_folder / "camera_frames.csv"),
        "--out",
        str(out),
        "--quiet",
        "--no-video",
        "--no-rerun",
        *map(str, extra),
    ]
    assert main(argv) == 0
    return json.loads((out / "track.json").read_text()), rows(out / "poses.csv")


def test_track_on_camera_mkv_reproduces_the_loops_vision_poses(run_folder, tmp_path, capsys):
    times = run_folder / "camera_frames.csv"
    summary, poses = _track(
        run_folder, tmp_path / "t", run_folder / "camera.mkv", "--timestamps", times
    )
    seen = [f for f in rows(run_folder / "frames.csv") if f["dropped"] == "0"]
    assert len(poses) == len(seen)
    for p, f in zip(poses, seen, strict=True):
        assert abs(float(p["t"]) - float(f["t"])) < 1e-9
        assert (p["status"] == "found") == (f["found"] == "1")
        assert p["search"] == f["search"]
        if f["found"] == "1":
            # frames.csv keeps 10 significant digits.
            for a, b in (("x_meas", "x_est"), ("y_meas", "y_est"), ("theta_meas", "theta_est")):
                assert float(p[a]) == pytest.approx(float(f[b]), rel=1e-9, abs=1e-10)
    m = summary["markers"]["0"]
    assert m["accuracy"]["frames_with_truth"] == len(seen)
    measured, smoothed = m["accuracy"]["measured"], m["accuracy"]["smoothed"]
    with capsys.disabled():  # the figures of docs/vision.md
        print(
            f"\ncamera.mkv: {measured['frames']} frames, within 1 mm and 0.5 deg in "
            f"{100 * measured['within_goal']:.1f} % (smoothed {100 * smoothed['within_goal']:.1f}"
            f" %), heading RMSE {measured['heading_rmse_deg']:.3f} deg"
        )


def _decoded(run_folder):
    with av.open(str(run_folder / "camera.mkv")) as c:
        return [(f.to_ndarray(), f.pts) for f in c.decode(video=0)]


def _h264(path, frames, fmt=None):
    """H.264 CRF 23 (x264's default preset), yuv420p, each frame at its millisecond pts."""
    with av.open(str(path), "w", format=fmt) as out:
        s = out.add_stream("libx264", rate=RATE)
        s.width, s.height, s.pix_fmt = frames[0][0].shape[1], frames[0][0].shape[0], "yuv420p"
        s.codec_context.time_base = MS
        s.time_base = MS
        s.options = {"crf": "23"}
        for image, pts in frames:
            f = av.VideoFrame.from_ndarray(image, format="gray").reformat(format="yuv420p")
            f.pts, f.time_base = pts, MS
            for p in s.encode(f):
                out.mux(p)
        for p in s.encode():
            out.mux(p)


def _mjpeg(path, frames, quality=75):
    """Motion JPEG, libjpeg quality 75 (OpenCV's encoder), in Matroska at the frames' pts."""
    with av.open(str(path), "w") as out:
        s = out.add_stream("mjpeg", rate=RATE)
        s.width, s.height, s.pix_fmt = frames[0][0].shape[1], frames[0][0].shape[0], "yuvj420p"
        s.time_base = MS
        for image, pts in frames:
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            assert ok
            packet = av.Packet(jpeg.tobytes())
            packet.stream = s
            packet.pts = packet.dts = pts
            packet.time_base = MS
            packet.is_keyframe = True
            out.mux(packet)


def _accuracy(summary):
    return summary["markers"]["0"]["accuracy"]["measured"]


#: The copies, and how each is made from camera.mkv's frames.
COPIES = ("h264_crf23.mp4", "mjpeg_q75.mkv", "vfr_5pc_dropped.mkv")


@pytest.fixture(scope="module")
def copies(run_folder, tmp_path_factory):
    """name -> (track.json summary, frames in the copy, frames dropped from it)."""
    d = tmp_path_factory.mktemp("copies")
    frames = _decoded(run_folder)
    rng = np.random.default_rng(0)
    n_drop = round(0.05 * len(frames))
    drop = set(rng.choice(np.arange(1, len(frames)), size=n_drop, replace=False).tolist())
    kept = [f for i, f in enumerate(frames) if i not in drop]
    _h264(d / COPIES[0], frames)
    _mjpeg(d / COPIES[1], frames)
    _h264(d / COPIES[2], kept, fmt="matroska")
    out = {}
    for name, content, dropped in zip(COPIES, (frames, frames, kept), (0, 0, n_drop), strict=True):
        summary, _ = _track(run_folder, d / name.split(".")[0], d / name)
        out[name] = (summary, len(content), dropped)
    return out


@pytest.mark.parametrize("name", COPIES)
def test_re_encoded_copies_are_tracked_within_1_mm(copies, name, capsys):
    summary, n, dropped = copies[name]
    assert summary["frames"] == n and summary["dropped"] == dropped
    acc = _accuracy(summary)
    assert acc["frames"] == n  # measured in every frame
    assert acc["position_p99"] <= 1e-3
    # Heading: the joint goal of 1 mm and 0.5 degrees holds in at least 95 % of the frames
    # here (96.7-99.7 % measured); the 99 % is the separate test below.
    assert acc["within_goal"] >= 0.95, acc
    with capsys.disabled():  # the figures of the note
        print(
            f"\n{name}: {acc['frames']} frames, within 1 mm and 0.5 deg in "
            f"{100 * acc['within_goal']:.1f} %, position RMSE {1e3 * acc['position_rmse']:.3f} "
            f"mm (p99 {1e3 * acc['position_p99']:.3f}, max {1e3 * acc['position_max']:.3f}), "
            f"heading RMSE {acc['heading_rmse_deg']:.3f} deg (p99 {acc['heading_p99_deg']:.3f}, "
            f"max {acc['heading_max_deg']:.3f}); the filter's estimate: "
            f"{100 * summary['markers']['0']['accuracy']['estimate']['within_goal']:.1f} %"
        )


@pytest.mark.parametrize("name", COPIES)
def test_re_encoded_copies_meet_the_goal_in_99_percent_of_the_frames(copies, name, capsys):
    """The smoothed track: each frame's pose from the frames before and after it. The frames'
    own measurements miss the goal in up to 4 % of the frames (above), and so does the
    lossless footage (96.7 %): the heading error of the vision step has a pattern over about
    three frames as the marker's edges cross the pixel grid, which the smoother averages."""
    summary, n, _ = copies[name]
    assert summary["smoothed"] is True
    smoothed = summary["markers"]["0"]["accuracy"]["smoothed"]
    assert smoothed["frames"] == n
    with capsys.disabled():  # the figures of the note
        print(
            f"\n{name}: smoothed, within 1 mm and 0.5 deg in "
            f"{100 * smoothed['within_goal']:.1f} %, position RMSE "
            f"{1e3 * smoothed['position_rmse']:.3f} mm, heading RMSE "
            f"{smoothed['heading_rmse_deg']:.3f} deg (max {smoothed['heading_max_deg']:.3f})"
        )
    assert smoothed["within_goal"] >= 0.99
    assert smoothed["heading_rmse_deg"] < _accuracy(summary)["heading_rmse_deg"]


def test_the_tracker_table_round_trips():
    # params.toml's [tracker] table (tomli-w) reads back to the same settings.
    import dataclasses

    from wmrlab.checks import parse_toml
    from wmrlab.experiments.outputs.camera_video import tracker_toml
    from wmrlab.vision.ekf import TrackerConfig

    config = dataclasses.replace(TrackerConfig(), coast_time=0.75, reinit_after=7)
    table = parse_toml(tracker_toml(config), "params.toml")["tracker"]
    assert TrackerConfig(**table) == config
