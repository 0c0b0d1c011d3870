"""``wmrlab track`` end to end: footage rendered by the simulator with known truth, several
markers, a live camera stood in for cv2.VideoCapture (its Ctrl-C keeps what was captured), and
every kind of bad input (one line, exit 2, nothing written)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal

import av
import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader

from wmrlab.experiments.cli.main import main
from wmrlab.experiments.outputs.track import POSE_COLUMNS, SMOOTHED_COLUMNS
from wmrlab.sim_camera import Renderer, RobotSpec, Scene, SensorSpec, constant_twist
from wmrlab.sim_camera.scene import default_scene
from wmrlab.vision.camera import default_camera
from wmrlab.vision.camera_file import camera_to_toml
from wmrlab.vision.markers import MarkerSpec

FPS = 30.0
N_FRAMES = 36
#: Two robots, markers 0 and 3, driving arcs.
POSES0 = np.array([[-0.6, -0.3, 0.2], [0.5, 0.4, 2.5]])
V, OMEGA = np.array([0.3, 0.25]), np.array([0.4, -0.5])


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    """A folder with camera.toml, frames/NNNN.png (two robots), truth.csv (t, marker_id, x,
    y, theta), robots.mkv (FFV1, the same frames) and times.csv (their exact times)."""
    d = tmp_path_factory.mktemp("track")
    cam = default_camera()
    (d / "camera.toml").write_text(camera_to_toml(cam))
    scene = Scene(
        floor_markers=default_scene(0).floor_markers,
        robots=(RobotSpec(0, MarkerSpec(id=0)), RobotSpec(1, MarkerSpec(id=3))),
    )
    renderer = Renderer(cam, scene, SensorSpec(read_noise=2.0, shot_noise_gain=0.0))
    motion = constant_twist(POSES0, V, OMEGA)
    rng = np.random.default_rng(5)
    (d / "frames").mkdir()
    truth = ["t,marker_id,x,y,theta"]
    container = av.open(str(d / "robots.mkv"), "w")
    stream = container.add_stream("ffv1", rate=30)
    stream.width, stream.height, stream.pix_fmt = cam.width, cam.height, "gray"
    for i in range(N_FRAMES):
        t = i / FPS
        frame = renderer.render(t, motion, rng)
        cv2.imwrite(str(d / "frames" / f"{i:04d}.png"), frame.image)
        for robot, marker_id in zip(frame.truth, (0, 3), strict=True):
            x, y, th = (float(v) for v in robot.pose)
            truth.append(f"{t!r},{marker_id},{x!r},{y!r},{th!r}")
        f = av.VideoFrame.from_ndarray(frame.image, format="gray")
        f.pts = i
        for p in stream.encode(f):
            container.mux(p)
    for p in stream.encode():
        container.mux(p)
    container.close()
    (d / "truth.csv").write_text("\n".join(truth) + "\n")
    (d / "times.csv").write_text("t\n" + "".join(f"{i / FPS!r}\n" for i in range(N_FRAMES)))
    return d


def _track(footage, tmp_path, source, *extra):
    out = tmp_path / "out"
    argv = ["track", str(source), "--camera", str(footage / "camera.toml"), "--out", str(out)]
    return main([*argv, "--quiet", *map(str, extra)]), out


def test_two_markers_in_an_image_sequence_one_track_each_against_the_truth(
    footage, tmp_path, capsys
):
    code, out = _track(
        footage,
        tmp_path,
        footage / "frames",
        "--fps",
        "30",
        "--marker-id",
        "0,3",
        "--truth",
        footage / "truth.csv",
    )
    assert code == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [
        ".wmrlab-output.json",
        "overlay.mp4",
        "poses.csv",
        "recording.rrd",
        "smoothed.csv",
        "track.json",
    ]
    table = rows(out / "poses.csv")
    assert list(table[0]) == list(POSE_COLUMNS)
    smoothed = rows(out / "smoothed.csv")
    assert list(smoothed[0]) == list(SMOOTHED_COLUMNS)
    assert [(r["frame"], r["t"], r["marker_id"]) for r in smoothed] == [
        (r["frame"], r["t"], r["marker_id"]) for r in table
    ]
    for r, p in zip(smoothed, table, strict=True):
        d = math.hypot(float(r["x"]) - float(p["x_true"]), float(r["y"]) - float(p["y_true"]))
        assert d < 1e-3 and 0 < float(r["sigma_theta"]) <= float(p["sigma_theta"])  # = at the end
    assert len(table) == 2 * N_FRAMES
    assert [int(r["marker_id"]) for r in table[:4]] == [0, 3, 0, 3]
    for r in table:
        assert r["status"] == "found"
        assert float(r["t"]) == int(r["frame"]) / FPS  # index / --fps
        d = math.hypot(
            float(r["x_meas"]) - float(r["x_true"]), float(r["y_meas"]) - float(r["y_true"])
        )
        assert d < 1e-3
        assert (
            abs(math.remainder(float(r["theta_meas"]) - float(r["theta_true"]), math.tau)) < 0.0087
        )
        assert 0 < float(r["sigma_x"]) < 0.002
    summary = json.loads((out / "track.json").read_text())
    assert summary["frames"] == N_FRAMES and summary["gaps"] == 0
    for marker_id in ("0", "3"):
        m = summary["markers"][marker_id]
        assert (m["found"], m["predicted"], m["lost"]) == (N_FRAMES, 0, 0)
        assert m["accuracy"]["measured"]["within_goal"] == 1.0
        assert m["accuracy"]["measured"]["position_rmse"] < 5e-4
        assert m["accuracy"]["smoothed"]["within_goal"] == 1.0
    assert summary["smoothed"] is True and summary["settings"]["smooth"] is True
    with av.open(str(out / "overlay.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == N_FRAMES
    counts: dict[str, int] = {}
    reader = RrdReader(out / "recording.rrd")
    assert reader.recordings() and reader.blueprints()
    for chunk in reader.stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    assert counts["/camera/image"] == N_FRAMES + 1  # one sample a frame + the codec row
    for entity in ("/poses/0/x", "/poses/3/theta", "/errors/3/position", "/camera/marker/0"):
        assert counts[entity] == N_FRAMES, (entity, sorted(counts))
    assert "marker 3: found 100.0 %" in capsys.readouterr().out


def test_a_video_file_gives_the_same_poses_as_its_frames_as_images(footage, tmp_path):
    # Matroska keeps milliseconds: --timestamps gives back the exact i / 30.
    times = footage / "times.csv"
    code, out = _track(
        footage, tmp_path, footage / "robots.mkv", "--timestamps", times, "--no-video", "--no-rerun"
    )
    assert code == 0
    video = rows(out / "poses.csv")
    (tmp_path / "out").rename(tmp_path / "video")
    code, out = _track(
        footage, tmp_path, footage / "frames", "--fps", "30", "--no-video", "--no-rerun"
    )
    assert code == 0
    images = rows(out / "poses.csv")
    assert len(video) == len(images) == N_FRAMES
    for a, b in zip(video, images, strict=True):
        assert a["t"] == b["t"]
        assert a["x_meas"] == b["x_meas"] and a["theta_meas"] == b["theta_meas"]


def test_no_smooth_writes_no_smoothed_track(footage, tmp_path):
    code, out = _track(
        footage,
        tmp_path,
        footage / "frames",
        "--fps",
        "30",
        "--no-video",
        "--no-rerun",
        "--no-smooth",
        "--truth",
        footage / "truth.csv",
    )
    assert code == 0
    assert not (out / "smoothed.csv").exists()
    summary = json.loads((out / "track.json").read_text())
    assert summary["smoothed"] is False and "smoothed" not in summary["markers"]["0"]["accuracy"]


@pytest.mark.slow
def test_a_corrupt_frame_in_the_middle_is_skipped_and_counted(footage, tmp_path, capsys):
    # H.264: the damaged frame fails to decode (skipped, counted); the frames that reference
    # it decode with the damage concealed, and the tracker predicts through those it cannot
    # measure.
    path = tmp_path / "robots.mp4"
    with av.open(str(footage / "robots.mkv")) as src, av.open(str(path), "w") as dst:
        s = dst.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = 720, 480, "yuv420p"
        s.options = {"crf": "18", "g": "12"}
        for i, f in enumerate(src.decode(video=0)):
            g = av.VideoFrame.from_ndarray(f.to_ndarray(), format="gray").reformat(format="yuv420p")
            g.pts = i
            for p in s.encode(g):
                dst.mux(p)
        for p in s.encode():
            dst.mux(p)
    with av.open(str(path)) as c:
        packets = [(p.pos, p.size) for p in c.demux(video=0) if p.size]
    data = bytearray(path.read_bytes())
    pos, size = packets[N_FRAMES // 2]
    data[pos + 8 : pos + size] = np.random.default_rng(0).bytes(size - 8)
    path.write_bytes(bytes(data))
    code, out = _track(footage, tmp_path, path, "--no-video", "--no-rerun")
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "track.json").read_text())
    assert summary["decode_errors"] >= 1
    assert summary["frames"] + summary["decode_errors"] <= N_FRAMES
    assert summary["frames"] >= N_FRAMES - 12  # at most the rest of its group of pictures
    marker = summary["markers"]["0"]
    assert marker["found"] + marker["predicted"] == summary["frames"]
    assert marker["found"] >= summary["frames"] - 6


class FakeCamera:
    """cv2.VideoCapture stand-in: the rendered frames in a loop, a driver clock at 30
    frames/s; after ``interrupt_after`` reads it sends this process a SIGINT (Ctrl-C)."""

    interrupt_after = 15

    def __init__(self, device):
        self.device = device
        self.frames = [cv2.imread(str(p)) for p in sorted(FakeCamera.folder.glob("*.png"))]
        self.i = 0

    def isOpened(self):
        return self.device == 0

    def set(self, prop, value):
        return True

    def get(self, prop):
        return 1000.0 * (100.0 + self.i / 30.0) if prop == cv2.CAP_PROP_POS_MSEC else 0.0

    def read(self):
        self.i += 1
        if self.i == self.interrupt_after:
            os.kill(os.getpid(), signal.SIGINT)
        return True, self.frames[(self.i - 1) % len(self.frames)]

    def release(self):
        pass


def test_ctrl_c_ends_a_live_capture_and_keeps_everything_up_to_it(
    footage, tmp_path, monkeypatch, capsys
):
    FakeCamera.folder = footage / "frames"
    monkeypatch.setattr(cv2, "VideoCapture", FakeCamera)
    code, out = _track(footage, tmp_path, "0", "--marker-id", "0,3", "--no-rerun")
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "capture ended by Ctrl-C" in captured.out
    summary = json.loads((out / "track.json").read_text())
    assert summary["stopped_by_user"] is True
    assert summary["source"]["kind"] == "camera"
    n = summary["frames"]
    # Every frame read before the Ctrl-C is tracked, none after (the one being read then may
    # go either way).
    assert FakeCamera.interrupt_after - 1 <= n <= FakeCamera.interrupt_after + 1
    table = rows(out / "poses.csv")
    assert len(table) == 2 * n
    assert [float(r["t"]) for r in table[::2][:3]] == pytest.approx([0.0, 1 / 30, 2 / 30])
    with av.open(str(out / "overlay.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == n


def test_a_live_capture_stops_at_its_duration(footage, tmp_path, monkeypatch):
    FakeCamera.folder = footage / "frames"
    monkeypatch.setattr(FakeCamera, "interrupt_after", 10**9)
    monkeypatch.setattr(cv2, "VideoCapture", FakeCamera)
    code, out = _track(footage, tmp_path, "0", "--duration", "0.5", "--no-video", "--no-rerun")
    assert code == 0
    summary = json.loads((out / "track.json").read_text())
    assert summary["frames"] == 16 and summary["stopped_by_user"] is False  # t = 0 .. 0.5 s
    assert summary["smoothed"] is False and not (out / "smoothed.csv").exists()  # live: off
    code, out = _track(
        footage, tmp_path / "b", "0", "--duration", "0.5", "--no-video", "--no-rerun", "--smooth"
    )
    assert code == 0 and len(rows(out / "smoothed.csv")) == 16


# ------------------------------------------------------------------------------------------
# Bad input: one line, exit 2, nothing written
# ------------------------------------------------------------------------------------------


def _refused(footage, tmp_path, capsys, source, *extra, match):
    before = sorted(os.listdir(tmp_path))
    code, out = _track(footage, tmp_path, source, *extra)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wmrlab track: error: "), err
    assert match in lines[0], lines[0]
    assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == before  # no staging folder left either
    return lines[0]


def test_not_a_video(footage, tmp_path, capsys):
    (tmp_path / "notes.mp4").write_text("a text file, not a video\n" * 20)
    _refused(footage, tmp_path, capsys, tmp_path / "notes.mp4", match="not a video")


def test_a_truncated_file(footage, tmp_path, capsys):
    data = (footage / "robots.mkv").read_bytes()
    (tmp_path / "cut.mkv").write_bytes(data[: len(data) // 2])
    _refused(footage, tmp_path, capsys, tmp_path / "cut.mkv", match="truncated")


def test_a_video_with_no_frames(footage, tmp_path, capsys):
    with av.open(str(tmp_path / "empty.mp4"), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = 720, 480, "yuv420p"
        c.start_encoding()
    _refused(footage, tmp_path, capsys, tmp_path / "empty.mp4", match="no video stream")


def test_a_video_whose_frames_all_fail(footage, tmp_path, capsys):
    data = bytearray((footage / "robots.mkv").read_bytes())
    with av.open(str(footage / "robots.mkv")) as c:
        packets = [(p.pos, p.size) for p in c.demux(video=0) if p.size]
    start = packets[0][0]
    data[start:] = bytes(len(data) - start)  # every frame zeroed, the container intact
    (tmp_path / "zeros.mkv").write_bytes(bytes(data))
    _refused(footage, tmp_path, capsys, tmp_path / "zeros.mkv", match="no frames that decode")


def test_a_camera_file_of_another_size_names_both_sizes(footage, tmp_path, capsys):
    with av.open(str(tmp_path / "small.mkv"), "w") as c:
        s = c.add_stream("ffv1", rate=30)
        s.width, s.height, s.pix_fmt = 320, 240, "gray"
        for i in range(3):
            f = av.VideoFrame.from_ndarray(np.zeros((240, 320), np.uint8), format="gray")
            f.pts = i
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    line = _refused(footage, tmp_path, capsys, tmp_path / "small.mkv", match="320x240")
    assert "720x480" in line


def test_a_device_that_does_not_open(footage, tmp_path, capsys):
    _refused(footage, tmp_path, capsys, "/dev/video-none", match="does not open")


def test_an_image_sequence_of_mixed_sizes(footage, tmp_path, capsys):
    seq = tmp_path / "seq"
    seq.mkdir()
    for i in range(4):
        shape = (480, 720) if i != 2 else (480, 640)
        cv2.imwrite(str(seq / f"f{i}.png"), np.full(shape, 128, np.uint8))
    _refused(footage, tmp_path, capsys, seq, match="mixed sizes: f2.png is 640x480")


def test_marker_ids_and_truth_ids_are_checked(footage, tmp_path, capsys):
    _refused(footage, tmp_path, capsys, footage / "frames", "--marker-id", "0,99", match="99")
    (tmp_path / "t.csv").write_text("t,marker_id,x,y,theta\n0,0,0,0,0\n")
    _refused(
        footage,
        tmp_path,
        capsys,
        footage / "frames",
        "--marker-id",
        "0,3",
        "--truth",
        tmp_path / "t.csv",
        match="no rows for marker id 3",
    )


def test_ctrl_c_on_a_file_writes_nothing(footage, tmp_path, monkeypatch, capsys):
    import wmrlab.experiments.footage.video as footage_module

    real = footage_module.frame_image
    count = [0]

    def decode_then_interrupt(frame):
        count[0] += 1
        if count[0] == 10:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the video is being tracked
        return real(frame)

    monkeypatch.setattr(footage_module, "frame_image", decode_then_interrupt)
    before = sorted(os.listdir(tmp_path))
    code, out = _track(footage, tmp_path, footage / "robots.mkv")
    assert code == 130
    assert capsys.readouterr().err.strip() == "wmrlab track: interrupted"
    assert not out.exists() and sorted(os.listdir(tmp_path)) == before


def test_duration_reads_a_file_from_its_first_frame(footage, tmp_path):
    code, out = _track(footage, tmp_path, footage / "robots.mkv", "--duration", "0.5", "--no-video")
    assert code == 0
    summary = json.loads((out / "track.json").read_text())
    assert summary["frames"] == 16  # 0 to 0.5 s at 30 frames/s, both ends
