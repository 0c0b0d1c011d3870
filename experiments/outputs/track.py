"""``poses.csv`` and ``track.json`` of ``wmrlab track``.

``poses.csv``: one row per frame and tracked marker id, in frame order, written as the frames
come (a long capture is never held in memory). Columns (:data:`POSE_COLUMNS`):

- ``frame``: the frame's index in the source; ``t``: its time, s (presentation time, capture
  clock, or the ``--timestamps`` table's);
- ``marker_id``; ``status``: ``found`` (measured in this frame), ``predicted`` (not measured,
  the filter's prediction), ``lost`` (no pose);
- ``x``, ``y``, ``theta``: the filter's pose at ``t`` after this frame (m, m, rad; empty when
  lost); ``sigma_x``, ``sigma_y``, ``sigma_theta``: its standard deviations (the square roots of
  the covariance's diagonal);
- ``x_meas``, ``y_meas``, ``theta_meas``: the frame's own measurement (found only: what
  ``frames.csv`` of a run calls ``x_est``...); ``residual_px``: its RMS reprojection
  residual, pixels; ``search``: ``roi``, ``predicted`` or ``full``;
- ``x_true``, ``y_true``, ``theta_true``: the truth at ``t`` (with ``--truth`` only).

``smoothed.csv`` (footage files and image sequences, unless ``--no-smooth``; live cameras with
``--smooth``): ``frame``, ``t``, ``marker_id``, and ``x``, ``y``, ``theta``, ``sigma_x``,
``sigma_y``, ``sigma_theta`` of the smoothed track (:mod:`wmrlab.vision.smoother`): the same
filter run over the whole footage, each frame's pose estimated from the frames before and
after it. ``poses.csv``'s pose is what the tracker knew at the frame (as in the loop).

Floats at full precision (``repr``); an empty cell is a value that does not exist.
``track.json``: :meth:`wmrlab.experiments.studies.track.TrackSummary.to_dict` plus the source,
the settings and the reading counts, strict JSON (``null`` for a missing number).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from wmrlab.experiments.files import strict_json

POSE_COLUMNS = (
    "frame",
    "t",
    "marker_id",
    "status",
    "x",
    "y",
    "theta",
    "sigma_x",
    "sigma_y",
    "sigma_theta",
    "x_meas",
    "y_meas",
    "theta_meas",
    "residual_px",
    "search",
    "x_true",
    "y_true",
    "theta_true",
)


def _num(v) -> str:
    v = float(v)
    return repr(v) if math.isfinite(v) else ""


class PosesWriter:
    """``poses.csv`` written frame by frame: an observer (``on_frame(record, series)``,
    :meth:`close`) of :class:`~wmrlab.experiments.studies.track.TrackedFrame` records."""

    def __init__(self, path: Path):
        self._fh = open(path, "w", newline="")
        self._fh.write(",".join(POSE_COLUMNS) + "\n")

    def on_frame(self, record, series=None) -> None:
        lines = []
        for m in record.markers:
            est = m.estimate
            has_pose = m.status != "lost"
            pose = [est.x, est.y, est.theta] if has_pose else [math.nan] * 3
            sigma = (
                [math.sqrt(max(est.cov[i, i], 0.0)) for i in range(3)]
                if has_pose
                else [math.nan] * 3
            )
            meas = m.measurement
            measured = [meas.x, meas.y, meas.theta, meas.residual_px] if meas else [math.nan] * 4
            truth = list(m.truth) if m.truth is not None else [math.nan] * 3
            cells = [
                str(record.index),
                repr(float(record.t)),
                str(m.marker_id),
                m.status,
                *(_num(v) for v in (*pose, *sigma, *measured)),
                m.search,
                *(_num(v) for v in truth),
            ]
            lines.append(",".join(cells))
        self._fh.write("\n".join(lines) + "\n")

    def close(self) -> None:
        self._fh.close()

    abort = close


#: ``smoothed.csv``'s columns: the frame, the marker and ``poses.csv``'s pose and sigmas.
SMOOTHED_COLUMNS = POSE_COLUMNS[:3] + POSE_COLUMNS[4:10]


def write_smoothed(path: Path, summary) -> None:
    """``smoothed.csv``: per frame and marker id, in ``poses.csv``'s order, the smoothed pose
    (:meth:`wmrlab.experiments.studies.track.TrackSummary.smoothed`) and its standard
    deviations; empty where the track is lost."""
    tracks = summary.smoothed()
    lines = [",".join(SMOOTHED_COLUMNS)]
    for k, (index, t) in enumerate(zip(summary.indices, summary.times, strict=True)):
        for marker_id in summary.ids:
            track = tracks[marker_id]
            sigma = np.sqrt(np.maximum(np.diagonal(track.cov[k]), 0.0))
            cells = [str(index), repr(float(t)), str(marker_id)]
            cells += [_num(v) for v in (*track.pose[k], *sigma)]
            lines.append(",".join(cells))
    Path(path).write_text("\n".join(lines) + "\n")


def write_track_json(path: Path, data: dict) -> None:
    """``track.json``: strict JSON, ``null`` for a number that does not exist."""
    Path(path).write_text(json.dumps(strict_json(data), indent=2, allow_nan=False) + "\n")
