"""``comparison.mp4``: the overlay videos of several runs tiled side by side, H.264.

Each tile shows the frame of its run for the same exposure instant: frames are matched by their
time in the run's ``frames.csv`` (a video holds the frames that reached the host, so a dropped
frame leaves a gap; the camera's drops do not depend on the controller, and a tile whose run has
no frame at an instant keeps its previous one). A label bar above each tile names the run.
Encoded like ``overlay.mp4`` (libx264, yuv420p, ``+faststart``, the camera's frame rate).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import av
import cv2
import numpy as np

from wmrlab.experiments.outputs.video import frame_rate

#: Widest output, pixels: three 720-pixel tiles side by side.
MAX_WIDTH = 2160
#: Height of the label bar above each tile, pixels.
LABEL_BAR = 28


def _frame_times(frames_csv: Path, n_video: int) -> np.ndarray:
    """Exposure time (s) of each of the ``n_video`` frames of an overlay video."""
    with open(frames_csv) as fh:
        rows = list(csv.DictReader(fh))
    t_all = np.array([float(r["t"]) for r in rows])
    kept = np.array([r["dropped"] == "0" for r in rows], bool)
    if n_video == kept.sum():
        return t_all[kept]
    if n_video == len(rows):  # a video that shows dropped frames too
        return t_all
    return t_all[kept][:n_video] if n_video < kept.sum() else t_all[:n_video]


def _count_frames(path: Path) -> int:
    with av.open(str(path)) as c:
        n = c.streams.video[0].frames  # from the mp4 index; 0 if the container does not say
        return n if n > 0 else sum(1 for _ in c.decode(video=0))


def tile_videos(path: Path, videos: list[tuple[str, Path, Path]], crf: int = 26) -> int:
    """Tile ``videos`` (label, overlay.mp4, frames.csv) into ``path``; returns frames written.

    Up to three tiles per row; tiles are scaled down so the output is at most
    :data:`MAX_WIDTH` pixels wide.
    """
    containers = [av.open(str(v)) for _, v, _ in videos]
    try:
        streams = [c.streams.video[0] for c in containers]
        w, h = streams[0].codec_context.width, streams[0].codec_context.height
        fps = float(streams[0].average_rate or 30000 / 1001)
        counts = [_count_frames(v) for _, v, _ in videos]
        times = [_frame_times(f, n) for (_, _, f), n in zip(videos, counts, strict=True)]
        n = len(videos)
        cols = min(n, 3)
        rows = math.ceil(n / cols)
        scale = min(1.0, MAX_WIDTH / (cols * w))
        tw, th = int(w * scale) // 2 * 2, int(h * scale) // 2 * 2
        out_w, out_h = cols * tw, rows * (th + LABEL_BAR)
        out = av.open(str(path), "w", options={"movflags": "+faststart"})
        stream = out.add_stream("libx264", rate=frame_rate(fps))
        stream.width, stream.height = out_w, out_h
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": str(crf), "preset": "ultrafast"}
        stream.codec_context.thread_count = 1
        decoders = [c.decode(video=0) for c in containers]
        current = [np.zeros((th, tw, 3), np.uint8) for _ in videos]
        index = [0] * n
        clock = np.unique(np.concatenate(times)) if any(len(t) for t in times) else []
        written = 0
        canvas = np.zeros((out_h, out_w, 3), np.uint8)
        for t in clock:
            for i in range(n):
                # Advance tile i to its last frame exposed at or before t.
                while index[i] < len(times[i]) and times[i][index[i]] <= t + 1e-9:
                    frame = next(decoders[i], None)
                    index[i] += 1
                    if frame is not None:
                        img = frame.to_ndarray(format="bgr24")
                        current[i] = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
            canvas[:] = 0
            for i, (label, _, _) in enumerate(videos):
                r, c = divmod(i, cols)
                y0, x0 = r * (th + LABEL_BAR), c * tw
                canvas[y0 + LABEL_BAR : y0 + LABEL_BAR + th, x0 : x0 + tw] = current[i]
                cv2.putText(
                    canvas,
                    label,
                    (x0 + 8, y0 + LABEL_BAR - 8),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.65,
                    (255, 255, 255),
                    1,
                    cv2.LINE_AA,
                )
            cv2.putText(
                canvas,
                f"t = {t:6.2f} s",
                (out_w - 150, LABEL_BAR - 8),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.6,
                (200, 200, 200),
                1,
                cv2.LINE_AA,
            )
            vf = av.VideoFrame.from_numpy_buffer(  # wraps the new array, no copy
                cv2.cvtColor(canvas, cv2.COLOR_BGR2YUV_I420), format="yuv420p"
            )
            for packet in stream.encode(vf):
                out.mux(packet)
            written += 1
        for packet in stream.encode():
            out.mux(packet)
        out.close()
    finally:
        for c in containers:
            c.close()
    return written
