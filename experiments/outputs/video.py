"""``overlay.mp4``: the camera frames with the experiment drawn over them, H.264.

H.264 (libx264 through PyAV; OpenCV's pip wheel can only write mp4v, which browsers do not
play), yuv420p, ``+faststart`` so a browser can start playing before the whole file is loaded.
Overlays, in the distorted image through the camera model:

- the reference path (dashed light blue), the trail of the true positions (green) and of the vision
  estimates (red), all drawn at the marker's height so they sit on the marker, not on the floor;
- the detected marker outline (yellow) and heading arrows (true green, estimated red);
- a HUD: time, controller, condition, position and heading errors, adaptive gains, and the
  vision status of the frame.
"""

from __future__ import annotations

import fractions
from pathlib import Path

import av
import cv2
import numpy as np

from experiments.loop import COLUMNS

_COL = {name: i for i, name in enumerate(COLUMNS)}
# BGR colours of the overlays.
GREEN, RED, YELLOW, WHITE = (60, 200, 60), (60, 60, 230), (0, 220, 255), (255, 255, 255)
REFERENCE = (255, 200, 0)  # light blue


def frame_rate(fps: float) -> fractions.Fraction:
    """29.97 -> 30000/1001 (NTSC); other rates as the closest fraction with denominator <= 1001."""
    if abs(fps - 30000 / 1001) < 1e-3:
        return fractions.Fraction(30000, 1001)
    return fractions.Fraction(fps).limit_denominator(1001)


class OverlayVideo:
    """Encode frames with overlays as they come (``on_frame``), then ``close``.

    Parameters
    ----------
    path : Path
        Output ``.mp4``.
    camera : vision.Camera
        The camera model used to project field points into the image.
    reference_xy : ndarray of shape (M, 2)
        The reference path in the field, m.
    marker_height : float
        Height at which paths are drawn, m.
    label : str
        Controller and condition for the HUD.
    """

    def __init__(self, path: Path, camera, reference_xy: np.ndarray, marker_height: float,
                 label: str, crf: int = 23):
        self.camera = camera
        self.height_z = marker_height
        self.label = label
        self._container = av.open(str(path), "w", options={"movflags": "+faststart"})
        self._stream = self._container.add_stream("libx264", rate=frame_rate(camera.fps))
        self._stream.width, self._stream.height = camera.width, camera.height
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(crf), "preset": "ultrafast"}
        # One encoder thread: the loop and the other output already keep both cores busy.
        self._stream.codec_context.thread_count = 1
        # The reference path never changes: draw it once into a layer, paste it per frame.
        layer = np.zeros((camera.height, camera.width, 3), np.uint8)
        _polyline(layer, self._to_px(reference_xy), REFERENCE, dashed=True)
        self._ref_mask = layer.any(axis=2)
        self._ref_pixels = layer[self._ref_mask]
        self._true_trail = _Trail()
        self._est_trail = _Trail()
        self.frames_written = 0

    def _to_px(self, xy: np.ndarray) -> np.ndarray:
        pts = np.column_stack([xy, np.full(len(xy), self.height_z)])
        return self.camera.project(pts)

    def _arrow(self, img, pose, colour, length=0.12):
        tip = pose[:2] + length * np.array([np.cos(pose[2]), np.sin(pose[2])])
        p = self._to_px(np.array([pose[:2], tip]))
        cv2.arrowedLine(img, _pt(p[0]), _pt(p[1]), colour, 2, cv2.LINE_AA, tipLength=0.3)

    def on_frame(self, fr, series: np.ndarray) -> None:
        """Draw and encode one frame record; ``series`` the time-series rows so far (k, C)."""
        if fr.image is None:
            return  # dropped frame: nothing reached the host, nothing to show
        img = fr.image.copy() if fr.image.ndim == 3 else cv2.cvtColor(fr.image,
                                                                       cv2.COLOR_GRAY2BGR)
        img[self._ref_mask] = self._ref_pixels
        self._true_trail.append(self._to_px(fr.truth[None, :2])[0])
        self._true_trail.draw(img, GREEN)
        if fr.found:
            self._est_trail.append(self._to_px(fr.estimate[None, :2])[0])
        self._est_trail.draw(img, RED)
        if fr.corners_px is not None:
            cv2.polylines(img, [np.round(fr.corners_px * 16).astype(np.int32)], True, YELLOW, 1,
                          cv2.LINE_AA, shift=4)
        self._arrow(img, fr.truth, GREEN)
        if fr.found:
            self._arrow(img, fr.estimate, RED)
        row = series[-1] if len(series) else None  # the controller's state at this frame
        lines = [f"t = {fr.t:6.2f} s   {self.label}"]
        if row is not None:
            pos = np.hypot(row[_COL["e1"]], row[_COL["e2"]]) * 1000
            lines.append(f"pos err {pos:6.1f} mm   heading err {np.degrees(row[_COL['e3']]):6.2f}"
                         f" deg")
            lines.append(f"c = ({row[_COL['c1']]:.2f}, {row[_COL['c2']]:.2f})   v_c "
                         f"{row[_COL['v_c']]:.2f} m/s")
        status = "found" if fr.found else "NOT FOUND"
        lines.append(f"vision: {status}, tracker {fr.status}")
        # HUD on a darkened panel, top left.
        width = max(cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0]
                    for text in lines) + 12
        panel = img[: 10 + 18 * len(lines), :width]
        panel //= 3
        for i, text in enumerate(lines):
            cv2.putText(img, text, (6, 18 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, WHITE, 1,
                        cv2.LINE_AA)
        # I420 conversion by OpenCV is several times faster than PyAV's software scaler.
        frame = av.VideoFrame.from_ndarray(cv2.cvtColor(img, cv2.COLOR_BGR2YUV_I420),
                                           format="yuv420p")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames_written += 1

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()


def _pt(p) -> tuple[int, int]:
    return int(round(p[0])), int(round(p[1]))


class _Trail:
    """A growing polyline kept in OpenCV's fixed-point pixels (4 fractional bits)."""

    def __init__(self):
        self._pts = np.empty((1024, 2), np.int32)
        self._n = 0

    def append(self, px: np.ndarray) -> None:
        if self._n == len(self._pts):
            self._pts = np.concatenate([self._pts, np.empty_like(self._pts)])
        self._pts[self._n] = np.round(px * 16)
        self._n += 1

    def draw(self, img, colour) -> None:
        if self._n > 1:
            cv2.polylines(img, [self._pts[: self._n]], False, colour, 1, cv2.LINE_AA, shift=4)


def _polyline(img, px: np.ndarray, colour, dashed: bool = False) -> None:
    if len(px) < 2:
        return
    pts = np.round(px * 16).astype(np.int32)
    if not dashed:
        cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA, shift=4)
        return
    for i in range(0, len(pts) - 1, 2):
        cv2.line(img, tuple(pts[i]), tuple(pts[i + 1]), colour, 1, cv2.LINE_AA, shift=4)
