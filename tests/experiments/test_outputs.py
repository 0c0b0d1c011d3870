"""Outputs written faster or streamed keep their bytes: timeseries.csv against numpy.savetxt."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest

from wmrlab.experiments.outputs.tables import TimeseriesWriter, format_rows, write_timeseries
from wmrlab.experiments.sim.loop import COLUMNS

# Whole CLI runs (shared module fixtures): left out of the fast subset.
pytestmark = pytest.mark.slow


def _rows(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, len(COLUMNS))) * 10.0 ** rng.integers(-12, 12, size=(n, 1))
    rows[:, 0] = np.arange(n) * 1e-3
    if n > 4:
        rows[1, 2], rows[2, 2], rows[3, 2], rows[4, 2] = np.nan, np.inf, -np.inf, -0.0
        rows[:, 5] = 0.0
    return rows


def _savetxt(rows: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savetxt(buf, rows, fmt="%.10g", delimiter=",", header=",".join(COLUMNS), comments="")
    return buf.getvalue()


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 1000])
def test_write_timeseries_bytes_equal_savetxt(tmp_path, n):
    rows = _rows(n, seed=n)
    path = tmp_path / "timeseries.csv"
    write_timeseries(path, SimpleNamespace(records=rows[None]))
    assert path.read_bytes() == _savetxt(rows)
    assert format_rows(rows).count("\n") == n


def test_streamed_timeseries_equals_the_file_written_at_the_end(tmp_path):
    rows = _rows(2000, seed=1)
    path = tmp_path / "timeseries.csv"
    writer = TimeseriesWriter(path)
    for k in (0, 1, 33, 34, 500, 500, 1999):  # frames see growing prefixes of the rows
        writer.on_frame(None, rows[:k])
    writer.finish(SimpleNamespace(records=rows[None]))
    assert path.read_bytes() == _savetxt(rows)


def test_streamed_timeseries_rewritten_when_the_result_is_cut_shorter(tmp_path):
    rows = _rows(300, seed=2)
    path = tmp_path / "timeseries.csv"
    writer = TimeseriesWriter(path)
    writer.on_frame(None, rows[:250])
    writer.finish(SimpleNamespace(records=rows[None, :200]))  # trimmed (a diverged run)
    assert path.read_bytes() == _savetxt(rows[:200])


# -- recording.rrd's video stream: one encode shared with overlay.mp4, or its own -------------

ON_PATH = 'base = "field-round-rectangle"\nstart = [0.0, -0.95, 0.0]\nduration = 2.0\n'


def _rrd_video(path):
    """(codec name, samples, keyframe flags, times in ns) of ``camera/image`` in an .rrd."""
    from rerun.chunk import RrdReader

    samples, keys, times, codec = [], [], [], None
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != "/camera/image":
            continue
        batch = chunk.to_record_batch()
        if chunk.is_static:
            codec = batch.column("VideoStream:codec").to_pylist()[0][0]
            continue
        samples += [bytes(x[0]) for x in batch.column("VideoStream:sample").to_pylist()]
        keys += [x[0] for x in batch.column("VideoStream:is_keyframe").to_pylist()]
        times += batch.column("sim_time").cast("int64").to_pylist()
    return codec, samples, keys, times


def _decode(codec: str, samples):
    import av

    cc = av.CodecContext.create(codec, "r")
    frames = []
    for s in samples:
        frames += [f.to_ndarray(format="gray") for f in cc.decode(av.Packet(s))]
    frames += [f.to_ndarray(format="gray") for f in cc.decode(None)]
    return frames


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from wmrlab.experiments.cli.main import main

    tmp = tmp_path_factory.mktemp("rrd")
    scenario = tmp / "s.toml"
    scenario.write_text(ON_PATH)
    out = {}
    for name, flags in (
        ("shared", []),
        ("own", ["--no-video"]),
        ("av1", ["--no-video", "--rerun-codec", "av1", "--duration", "0.5"]),
    ):
        assert main(["run", str(scenario), "--out", str(tmp / name), "--quiet", *flags]) == 0
        out[name] = tmp / name
    return out


def _frame_times(folder):
    import csv

    with open(folder / "frames.csv") as fh:
        return [float(r["t"]) for r in csv.DictReader(fh) if r["dropped"] == "0"]


@pytest.mark.slow
def test_rrd_logs_the_overlay_videos_packets(runs):
    import av
    import rerun as rr

    codec, samples, keys, times = _rrd_video(runs["shared"] / "recording.rrd")
    assert codec == rr.VideoCodec.H264.value
    t = _frame_times(runs["shared"])
    assert len(samples) == len(t) == 60
    # Timestamps: each frame's exposure time (ns on the sim_time timeline).
    np.testing.assert_allclose(np.array(times) * 1e-9, t, atol=1e-9)
    # Keyframes carry their SPS (NAL type 7) in Annex B form: a viewer can start there.
    assert keys[0] and all(s.startswith((b"\x00\x00\x00\x01", b"\x00\x00\x01")) for s in samples)
    assert all((b"\x00\x00\x00\x01\x67" in s) == k for s, k in zip(samples, keys, strict=True))
    decoded = _decode("h264", samples)
    with av.open(str(runs["shared"] / "overlay.mp4")) as c:
        mp4 = [f.to_ndarray(format="gray") for f in c.decode(video=0)]
    # The same encoded frames: decoded, identical to the MP4's pixel for pixel.
    assert len(decoded) == len(mp4) == 60
    assert all(np.array_equal(a, b) for a, b in zip(decoded, mp4, strict=True))


def test_rrd_without_video_encodes_the_camera_frames_in_h264(runs):
    codec, samples, keys, times = _rrd_video(runs["own"] / "recording.rrd")
    assert not (runs["own"] / "overlay.mp4").exists()
    t = _frame_times(runs["own"])
    assert len(samples) == len(t) == 60
    np.testing.assert_allclose(np.array(times) * 1e-9, t, atol=1e-9)
    assert sum(keys) == 2  # a keyframe every second (30 frames) of the 2 s run
    decoded = _decode("h264", samples)
    assert len(decoded) == 60
    assert decoded[0].shape == (480, 720)  # the raw camera view: no band below, no overlays


def test_rrd_av1_switch(runs):
    import rerun as rr

    codec, samples, keys, _ = _rrd_video(runs["av1"] / "recording.rrd")
    assert codec == rr.VideoCodec.AV1.value
    n = len(_frame_times(runs["av1"]))
    assert len(samples) == n == 15 and keys[0]
    assert len(_decode("libdav1d", samples)) == n
