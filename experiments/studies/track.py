"""Tracking markers through footage with the closed loop's vision step (``wmrlab track``).

Each frame of a :class:`~wmrlab.experiments.footage.Footage` goes through the same
:class:`~wmrlab.vision.tracker.VisionTracker` as the loop's frames (ROI search around each
robot's prediction, the predicted-corner fit, the full-frame fallback, the filter), stamped
with the frame's time. Per frame and marker id, one :class:`MarkerFrame`:

- ``"found"``: the marker was measured in this frame;
- ``"predicted"``: not measured, but the track is fresh enough to predict (``tracking`` or
  ``coasting``: the filter's status);
- ``"lost"``: not measured and no pose (``lost`` or ``uninitialised``).

:func:`track_frames` yields the :class:`TrackedFrame` records one by one; :class:`TrackSummary`
counts them (and scores them against a :class:`Truth` table when one is given) for
``track.json``; :func:`run_track` drives a footage source through both and hands each record
to the outputs (``poses.csv``, ``overlay.mp4``, ``recording.rrd``,
:mod:`wmrlab.experiments.outputs.track`).

Units: metres, radians, seconds; field frame.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmrlab.experiments.errors import ScenarioError
from wmrlab.experiments.footage import Footage, FootageFrame, count_gaps, read_ahead
from wmrlab.vision.ekf import PoseEstimate, TrackerConfig
from wmrlab.vision.pose import MarkerMeasurement
from wmrlab.vision.smoother import SmoothedTrack, smooth_track
from wmrlab.vision.tracker import VisionTracker

#: A frame's pose counts as accurate within these of the truth (the pipeline's goals).
ACCURATE_POSITION_M = 1e-3
ACCURATE_HEADING_RAD = math.radians(0.5)

STATUSES = ("found", "predicted", "lost")


@dataclass(frozen=True)
class MarkerFrame:
    """One marker in one frame.

    Attributes
    ----------
    marker_id : int
    status : str
        ``"found"``, ``"predicted"`` or ``"lost"`` (module docstring).
    estimate : PoseEstimate
        The filter's pose at the frame's time, after this frame (NaN when ``"lost"``).
    measurement : MarkerMeasurement or None
        The frame's own measurement (``"found"`` only).
    search : str
        ``"roi"``, ``"predicted"`` or ``"full"`` (how the marker was searched).
    truth : ndarray of shape (3,) or None
        The true pose at the frame's time, where a truth table has one.
    covariance : ndarray of shape (3, 3) or None
        The covariance the tracker fused the measurement with (``"found"`` only).
    """

    marker_id: int
    status: str
    estimate: PoseEstimate
    measurement: MarkerMeasurement | None
    search: str
    truth: np.ndarray | None = None
    covariance: np.ndarray | None = None


@dataclass
class TrackedFrame:
    """One frame of footage after the vision step.

    Attributes
    ----------
    index : int
        The frame's index in the source.
    t : float
        Its time, s.
    image : ndarray or None
        The image (for the overlay and the recording).
    markers : tuple of MarkerFrame
        One per tracked marker id, in the order asked for.
    compute_time : float
        Wall time of the vision step on this frame, s.
    """

    index: int
    t: float
    image: np.ndarray | None
    markers: tuple[MarkerFrame, ...]
    compute_time: float


class Truth:
    """True poses by time (and marker id), e.g. a run's ``camera_frames.csv`` or ``frames.csv``.

    A frame takes the row nearest to its time, if that is within ``tolerance`` s (a quarter
    of the median interval between the table's times, so that a frame never takes its
    neighbour's truth); rows without a ``marker_id`` apply to every marker.

    Parameters
    ----------
    t : ndarray of shape (N,)
    poses : ndarray of shape (N, 3)
        ``(x, y, theta)``, m, m, rad.
    marker_id : ndarray of shape (N,), optional
    """

    def __init__(self, t: np.ndarray, poses: np.ndarray, marker_id: np.ndarray | None = None):
        self._by_id: dict[int | None, tuple[np.ndarray, np.ndarray]] = {}
        ids = [None] if marker_id is None else sorted({int(i) for i in marker_id})
        for i in ids:
            keep = np.ones(len(t), bool) if i is None else (marker_id == i)
            order = np.argsort(t[keep], kind="stable")
            self._by_id[i] = (t[keep][order], poses[keep][order])
        spans = [np.diff(ts) for ts, _ in self._by_id.values() if len(ts) > 1]
        d = np.concatenate(spans) if spans else np.array([])
        d = d[d > 0]
        self.tolerance = 0.25 * float(np.median(d)) if len(d) else 1e-3

    @classmethod
    def from_csv(cls, path: Path) -> Truth:
        """A CSV file with columns ``t, x, y, theta`` (and optionally ``marker_id``)."""
        from wmrlab.experiments.files import read_csv_columns

        cols = read_csv_columns(path, "--truth file", ("t", "x", "y", "theta"), ("marker_id",))
        poses = np.column_stack([cols["x"], cols["y"], cols["theta"]])
        ok = np.isfinite(cols["t"]) & np.all(np.isfinite(poses), axis=1)
        ids = cols.get("marker_id")
        if ids is not None:
            ok &= np.isfinite(ids)
        if not ok.any():
            raise ScenarioError(f"--truth file {str(path)!r} has no row with finite t, x, y, theta")
        return cls(cols["t"][ok], poses[ok], None if ids is None else ids[ok].astype(int))

    @property
    def marker_ids(self) -> list[int] | None:
        """The ids the table has rows for, or None when its rows are for any marker."""
        return None if None in self._by_id else sorted(self._by_id)

    def at(self, t: float, marker_id: int) -> np.ndarray | None:
        """The true pose of ``marker_id`` at ``t`` (s), or None if the table has none then."""
        table = self._by_id.get(None) or self._by_id.get(int(marker_id))
        if table is None:
            return None
        ts, poses = table
        i = int(np.searchsorted(ts, t))
        near = [j for j in (i - 1, i) if 0 <= j < len(ts)]
        if not near:
            return None
        j = min(near, key=lambda j: abs(ts[j] - t))
        return poses[j].copy() if abs(ts[j] - t) <= self.tolerance else None


def track_frames(
    frames: Iterable[FootageFrame],
    tracker: VisionTracker,
    marker_ids: Iterable[int],
    truth: Truth | None = None,
    keep_images: bool = True,
) -> Iterator[TrackedFrame]:
    """Run the vision step over ``frames`` in order, one :class:`TrackedFrame` each.

    Parameters
    ----------
    frames : iterable of FootageFrame
        Increasing times.
    tracker : VisionTracker
        Fresh (no measurement yet), over the markers of ``marker_ids``.
    marker_ids : iterable of int
        The ids reported, in this order.
    truth : Truth, optional
    keep_images : bool
        Keep each frame's image in its record (the overlay and the recording need it).
    """
    ids = [int(i) for i in marker_ids]
    for frame in frames:
        wall0 = time.perf_counter()
        result = tracker.process(frame.image, frame.t)
        markers = []
        for marker_id in ids:
            est = tracker.pose_at(marker_id, frame.t)
            meas = result.measurements.get(marker_id)
            if meas is not None:
                status = "found"
            elif est.valid:
                status = "predicted"
            else:
                status = "lost"
            markers.append(
                MarkerFrame(
                    marker_id,
                    status,
                    est,
                    meas,
                    result.searches.get(marker_id, ""),
                    None if truth is None else truth.at(frame.t, marker_id),
                    None if meas is None else tracker.measurement_covariance(meas),
                )
            )
        compute = time.perf_counter() - wall0
        yield TrackedFrame(
            frame.index, frame.t, frame.image if keep_images else None, tuple(markers), compute
        )


def _angle(d):
    return np.angle(np.exp(1j * np.asarray(d, dtype=np.float64)))


@dataclass
class _MarkerTally:
    counts: dict = field(default_factory=lambda: dict.fromkeys(STATUSES, 0))
    meas_err: list = field(default_factory=list)  # (dpos, dhead) of found frames
    est_err: list = field(default_factory=list)  # (dpos, dhead) of found and predicted frames
    with_truth: int = 0
    searches: dict = field(default_factory=dict)
    # For the smoother: every frame's measured pose and covariance (None: not measured) and
    # truth (None: none).
    poses: list = field(default_factory=list)
    covariances: list = field(default_factory=list)
    truths: list = field(default_factory=list)


class TrackSummary:
    """Counts and (with truth) accuracy of a tracking job, as ``track.json`` holds them.

    :meth:`add` each :class:`TrackedFrame`, then :meth:`to_dict`. With ``smooth``
    (``tracker`` then gives the filter's settings) it keeps every frame's measurements for
    :meth:`smoothed`, and ``to_dict`` scores the smoothed poses too.
    """

    def __init__(
        self,
        marker_ids: Iterable[int],
        smooth: bool = False,
        tracker_config: TrackerConfig | None = None,
    ):
        self.ids = [int(i) for i in marker_ids]
        self.tally = {i: _MarkerTally() for i in self.ids}
        self.times: list[float] = []
        self.indices: list[int] = []
        self.compute: list[float] = []
        self.smooth = smooth
        self.tracker_config = TrackerConfig() if tracker_config is None else tracker_config
        self._smoothed: dict | None = None

    def add(self, frame: TrackedFrame) -> None:
        self.times.append(frame.t)
        self.indices.append(frame.index)
        self.compute.append(frame.compute_time)
        self._smoothed = None
        for m in frame.markers:
            tally = self.tally[m.marker_id]
            if self.smooth:
                meas = m.measurement
                found = meas is not None
                tally.poses.append(np.array([meas.x, meas.y, meas.theta]) if found else None)
                tally.covariances.append(m.covariance if found else None)
                tally.truths.append(m.truth)
            tally.counts[m.status] += 1
            if m.search:
                tally.searches[m.search] = tally.searches.get(m.search, 0) + 1
            if m.truth is None:
                continue
            tally.with_truth += 1
            if m.measurement is not None:
                d = np.array([m.measurement.x, m.measurement.y, m.measurement.theta]) - m.truth
                tally.meas_err.append((math.hypot(d[0], d[1]), float(_angle(d[2]))))
            if m.status != "lost":
                d = m.estimate.pose - m.truth
                tally.est_err.append((math.hypot(d[0], d[1]), float(_angle(d[2]))))

    def smoothed(self) -> dict[int, SmoothedTrack]:
        """Marker id -> the smoothed poses of every frame added (with ``smooth`` only)."""
        if not self.smooth:
            raise ValueError("this summary was made without smooth=True")
        if self._smoothed is None:
            t = np.array(self.times)
            self._smoothed = {
                i: smooth_track(
                    t, self.tally[i].poses, self.tally[i].covariances, self.tracker_config
                )
                for i in self.ids
            }
        return self._smoothed

    def _smoothed_errors(self, marker_id: int) -> list:
        track = self.smoothed()[marker_id]
        out = []
        for k, truth in enumerate(self.tally[marker_id].truths):
            if truth is None or not np.isfinite(track.pose[k, 0]):
                continue
            d = track.pose[k] - truth
            out.append((math.hypot(d[0], d[1]), float(_angle(d[2]))))
        return out

    @staticmethod
    def _accuracy(errors: list, frames: int) -> dict:
        """Error statistics of (position, heading) pairs; ``within_goal`` is the fraction of
        ``frames`` (every frame with truth, so a frame without a pose counts against it)
        within :data:`ACCURATE_POSITION_M` and :data:`ACCURATE_HEADING_RAD`."""
        if not errors:
            return {"frames": 0, "within_goal": 0.0 if frames else None}
        e = np.array(errors)
        pos, head = e[:, 0], np.abs(e[:, 1])
        good = int(np.count_nonzero((pos <= ACCURATE_POSITION_M) & (head <= ACCURATE_HEADING_RAD)))
        return {
            "frames": int(len(e)),
            "position_rmse": float(np.sqrt(np.mean(pos**2))),
            "position_p99": float(np.percentile(pos, 99)),
            "position_max": float(pos.max()),
            "heading_rmse_deg": math.degrees(float(np.sqrt(np.mean(head**2)))),
            "heading_p99_deg": math.degrees(float(np.percentile(head, 99))),
            "heading_max_deg": math.degrees(float(head.max())),
            "within_goal": good / frames if frames else None,
        }

    def to_dict(self) -> dict:
        """The summary: ``frames``, ``t_first``, ``t_last``, ``gaps``, ``dropped``,
        ``period``, ``compute_ms_median``, and per marker id its counts, searches and (with
        truth) ``accuracy`` of the measurements and of the filter's estimates."""
        gaps = count_gaps(self.times)
        out: dict = {
            "frames": len(self.times),
            "t_first": self.times[0] if self.times else None,
            "t_last": self.times[-1] if self.times else None,
            "period": gaps.period,
            "gaps": gaps.gaps,
            "dropped": gaps.dropped,
            "longest_interval": gaps.longest,
            "compute_ms_median": 1e3 * float(np.median(self.compute)) if self.compute else None,
            "smoothed": self.smooth,
            "markers": {},
        }
        for i in self.ids:
            tally = self.tally[i]
            entry: dict = {**tally.counts, "searches": dict(sorted(tally.searches.items()))}
            n = len(self.times)
            entry["detection_rate"] = tally.counts["found"] / n if n else None
            if tally.with_truth:
                entry["accuracy"] = {
                    "frames_with_truth": tally.with_truth,
                    "goal": {"position_m": ACCURATE_POSITION_M, "heading_deg": 0.5},
                    "measured": self._accuracy(tally.meas_err, tally.with_truth),
                    "estimate": self._accuracy(tally.est_err, tally.with_truth),
                }
                if self.smooth:
                    entry["accuracy"]["smoothed"] = self._accuracy(
                        self._smoothed_errors(i), tally.with_truth
                    )
            out["markers"][str(i)] = entry
        return out


def run_track(
    footage: Footage,
    tracker: VisionTracker,
    marker_ids: list[int],
    observers: list,
    truth: Truth | None = None,
    progress: Callable[[int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    keep_images: bool = True,
    smoothed_csv: Path | None = None,
) -> dict:
    """Track ``footage`` through the outputs and return the summary (``track.json``).

    Frames are decoded on a worker thread ahead of the vision step; each record goes to
    every observer (``on_frame(record, None)``, in order) and ``progress(1)``. The job ends
    at the footage's end or, once ``should_stop()`` says so (a live capture's Ctrl-C), when
    the frames read until then are done; the observers are closed by the caller.
    ``keep_images``: the records carry their images (for the overlay and the recording).
    ``smoothed_csv``: smooth every marker's track over the whole footage once it is read
    (:mod:`wmrlab.vision.smoother`), write it there and score it in the summary.
    """
    summary = TrackSummary(marker_ids, smoothed_csv is not None, tracker.config)
    frames = read_ahead(footage.frames(), should_stop=should_stop)
    try:
        for record in track_frames(frames, tracker, marker_ids, truth, keep_images):
            summary.add(record)
            for ob in observers:
                ob.on_frame(record, None)
            if progress is not None:
                progress(1)
    finally:
        close = getattr(frames, "close", None)
        if close is not None:
            close()
    out = summary.to_dict()
    if smoothed_csv is not None:
        from wmrlab.experiments.outputs.track import write_smoothed

        write_smoothed(smoothed_csv, summary)
    counts = footage.counts
    out["source"] = {
        "name": footage.name,
        "kind": footage.kind,
        "description": footage.description,
        "width": footage.width,
        "height": footage.height,
        "nominal_fps": footage.fps,
    }
    out["decode_errors"] = counts.decode_errors
    out["timestamp_errors"] = counts.timestamp_errors
    out["timestamps_estimated"] = counts.timestamps_estimated
    return out
