"""``recording.rrd``: a Rerun recording of the experiment with a saved blueprint.

Timeline ``sim_time`` (simulated seconds). Entities:

- ``camera/image``: the camera frames as an AV1 video stream (``rr.VideoStream``), encoded with
  SVT-AV1 in low-delay mode (no frame reordering). AV1 because the native Rerun viewer decodes
  it by itself, while H.264 would need a system ffmpeg; the web viewer plays both.
- ``camera/reference``, ``camera/truth``, ``camera/estimate``, ``camera/marker``: overlays in
  pixel coordinates (reference path, true and estimated positions with heading arrows, the
  detected marker outline).
- ``field/...``: a top view of the field (boundary, reference, true and estimated poses), m.
- ``errors/...``, ``velocity/...``, ``torque/...``, ``gains/...``: the controller's time series
  (decimated to ``series_rate`` Hz); ``vision/...``: per-frame vision error against the truth.

The recording is written to the file as it goes and closed (footer written) by :meth:`close`.
"""

from __future__ import annotations

import os
from pathlib import Path

import av
import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from experiments.loop import COLUMNS
from experiments.outputs.video import frame_rate

_COL = {name: i for i, name in enumerate(COLUMNS)}


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera", name="camera (overlays)"),
                rrb.Spatial2DView(origin="field", name="field, top view (m)"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="errors", name="tracking errors (m, rad)"),
                rrb.TimeSeriesView(origin="vision", name="vision error (m, rad)"),
                rrb.TimeSeriesView(origin="velocity", name="velocities (m/s, rad/s)"),
                rrb.TimeSeriesView(origin="torque", name="wheel torques (N m)"),
                rrb.TimeSeriesView(origin="gains", name="adaptive gains"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class _Av1Encoder:
    """Frames in, AV1 low-overhead-bitstream samples out (one per frame, no reordering)."""

    def __init__(self, width: int, height: int, fps: float):
        av.logging.set_level(av.logging.ERROR)
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's own logger: errors only
        self.cc = av.CodecContext.create("libsvtav1", "w")
        self.cc.width, self.cc.height = width, height
        self.cc.pix_fmt = "yuv420p"
        rate = frame_rate(fps)
        self.cc.time_base = 1 / rate
        self.cc.framerate = rate
        self.cc.gop_size = max(int(round(fps)), 1)  # a keyframe every second: seekable
        self.cc.options = {"preset": "12", "crf": "35",
                           "svtav1-params": "pred-struct=1:rtc=1:lp=1"}
        self.n = 0
        self._chroma = None

    def encode(self, image: np.ndarray) -> list[bytes]:
        if image.ndim == 2:
            # Grey: the luma plane is the image, chroma planes are neutral.
            if self._chroma is None or self._chroma.shape[1] != image.shape[1]:
                h, w = image.shape
                self._chroma = np.full((h // 2, w), 128, np.uint8)
            yuv = np.concatenate([image, self._chroma])
        else:
            yuv = cv2.cvtColor(image, cv2.COLOR_BGR2YUV_I420)
        frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        frame.pts = self.n
        self.n += 1
        return [bytes(p) for p in self.cc.encode(frame)]

    def flush(self) -> list[bytes]:
        return [bytes(p) for p in self.cc.encode(None)]


class RerunRecorder:
    """Log the run to an ``.rrd`` file: frames as they come, the time series at the end."""

    def __init__(self, path: Path, camera, field_corners: np.ndarray, reference_xy: np.ndarray,
                 marker_height: float, series_rate: float = 200.0, application_id="wmrlab"):
        self.camera = camera
        self.height_z = marker_height
        self.series_rate = series_rate
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(path), default_blueprint=blueprint())
        self._enc = _Av1Encoder(camera.width, camera.height, camera.fps)
        self._frame_times: list[float] = []
        self._vision: list[tuple[float, float, float]] = []
        self.frames_logged = 0
        rec = self.rec
        rec.log("camera/image", rr.VideoStream(codec=rr.VideoCodec.AV1), static=True)
        ref_px = self._to_px(reference_xy)
        rec.log("camera/reference", rr.LineStrips2D([ref_px], colors=[(170, 170, 170)]),
                static=True)
        corners = np.asarray(field_corners)[:, :2]
        boundary = np.vstack([corners, corners[:1]])
        rec.log("field/boundary", rr.LineStrips2D([boundary], colors=[(255, 255, 255)]),
                static=True)
        rec.log("field/reference", rr.LineStrips2D([reference_xy], colors=[(170, 170, 170)]),
                static=True)

    def _to_px(self, xy: np.ndarray) -> np.ndarray:
        return self.camera.project(np.column_stack([xy, np.full(len(xy), self.height_z)]))

    def on_frame(self, fr, series: np.ndarray) -> None:
        rec = self.rec
        rec.set_time("sim_time", duration=fr.t)
        if fr.image is not None:
            for sample in self._enc.encode(fr.image):
                rec.log("camera/image", rr.VideoStream.from_fields(sample=sample))
            self.frames_logged += 1
        head = 0.12 * np.array([np.cos(fr.truth[2]), np.sin(fr.truth[2])])
        true_px = self._to_px(np.array([fr.truth[:2], fr.truth[:2] + head]))
        rec.log("camera/truth", rr.Arrows2D(origins=[true_px[0]], vectors=[true_px[1] - true_px[0]],
                                            colors=[(60, 200, 60)]))
        rec.log("field/truth", rr.Arrows2D(origins=[fr.truth[:2]], vectors=[head],
                                           colors=[(60, 200, 60)]))
        if fr.found:
            e = fr.estimate
            head_e = 0.12 * np.array([np.cos(e[2]), np.sin(e[2])])
            est_px = self._to_px(np.array([e[:2], e[:2] + head_e]))
            rec.log("camera/estimate", rr.Arrows2D(origins=[est_px[0]],
                                                   vectors=[est_px[1] - est_px[0]],
                                                   colors=[(230, 60, 60)]))
            rec.log("field/estimate", rr.Points2D([e[:2]], colors=[(230, 60, 60)], radii=0.02))
            dpos = float(np.hypot(*(e[:2] - fr.truth[:2])))
            dth = float(np.angle(np.exp(1j * (e[2] - fr.truth[2]))))
            self._vision.append((fr.t, dpos, dth))
        else:
            rec.log("camera/estimate", rr.Clear(recursive=False))
            rec.log("field/estimate", rr.Clear(recursive=False))
        if fr.corners_px is not None:
            rec.log("camera/marker", rr.LineStrips2D([np.vstack([fr.corners_px,
                                                                 fr.corners_px[:1]])],
                                                     colors=[(255, 220, 0)]))
        else:
            rec.log("camera/marker", rr.Clear(recursive=False))

    def finish(self, result) -> None:
        """Log the time series of run 0 of ``result`` and close the file."""
        rows = result.records[0]
        dt = result.scenario.timing.control_dt
        every = max(int(round(1.0 / (self.series_rate * dt))), 1)
        rows = rows[::every]
        t = rows[:, _COL["t"]]
        col = {name: rows[:, i] for name, i in _COL.items()}
        series = {
            "errors/position": np.hypot(col["e1"], col["e2"]),
            "errors/e1": col["e1"],
            "errors/e2": col["e2"],
            "errors/heading": col["e3"],
            "velocity/v": col["v"],
            "velocity/v_c": col["v_c"],
            "velocity/omega": col["omega"],
            "velocity/omega_c": col["omega_c"],
            "torque/right": col["tau_r"],
            "torque/left": col["tau_l"],
            "gains/c1": col["c1"],
            "gains/c2": col["c2"],
        }
        for entity, values in series.items():
            self.rec.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=t)],
                                  columns=rr.Scalars.columns(scalars=values))
        if self._vision:
            v = np.array(self._vision)
            for entity, values in (("vision/position_error", v[:, 1]),
                                   ("vision/heading_error", v[:, 2])):
                self.rec.send_columns(entity, indexes=[rr.TimeColumn("sim_time",
                                                                     duration=v[:, 0])],
                                      columns=rr.Scalars.columns(scalars=values))
        self.close()

    def close(self) -> None:
        for sample in self._enc.flush():
            self.rec.log("camera/image", rr.VideoStream.from_fields(sample=sample))
        self.rec.disconnect()
