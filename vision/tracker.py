"""Pose tracking: an extended Kalman filter on a unicycle model, with latency compensation.

Every measurement carries the time it belongs to: a camera pose the exposure mid-time of its
image, an odometry sample the time of its encoder reading. The filter state is explicit:

- :mod:`wmrlab.vision.ekf` holds the filter itself as pure functions on a frozen
  :class:`~wmrlab.vision.ekf.FilterState` (its names are re-exported here).
- :class:`PoseTracker` keeps a short, visible log of measurements and the state after each, so
  a measurement that arrives late (a camera pose after odometry of later times) is inserted in
  time order and the later ones are replayed; :meth:`PoseTracker.pose_at` answers the pose at any
  requested time (prediction forward from the last state before it), e.g. "now" on the host to
  compensate the processing and radio latency.
- :class:`VisionTracker` ties the marker locator (ROI search around each robot's predicted pose)
  to one :class:`PoseTracker` per marker id: feed it images with their exposure times and ask it
  for poses at any time.

The tracker coasts on the motion model (and odometry) through missed detections; once the last
accepted pose is more than ``coast_time`` old it reports ``"lost"`` and the next detection
re-initialises it.

Units: metres, radians, seconds; field frame; theta from +x towards +y.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from wmrlab.vision.camera import Camera
from wmrlab.vision.ekf import (
    FilterState,
    PoseEstimate,
    TrackerConfig,
    estimate_from_state,
    initialise,
    predict,
    update_odometry,
    update_pose,
    update_pose_covariance,
)
from wmrlab.vision.errors import VisionError
from wmrlab.vision.estimator import checked_covariance, checked_pose
from wmrlab.vision.locate import FrameResult, MarkerLocator
from wmrlab.vision.markers import MarkerSpec
from wmrlab.vision.params import DetectorParams

__all__ = [
    "FilterState",
    "LoggedMeasurement",
    "PoseEstimate",
    "PoseTracker",
    "TrackerConfig",
    "VisionTracker",
    "estimate_from_state",
    "initialise",
    "predict",
    "update_odometry",
    "update_pose",
]


# --------------------------------------------------------------------------------------------
# One robot: measurement log with late insertion
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoggedMeasurement:
    """One measurement in the tracker's log.

    Attributes
    ----------
    t : float
        Time it belongs to, seconds.
    kind : str
        ``"pose"`` (``values`` = x, y, theta, sigma_x, sigma_y, sigma_theta), ``"pose-cov"``
        (``values`` = x, y, theta and the 9 entries of its covariance, row by row) or
        ``"odometry"`` (``values`` = v, omega).
    values : tuple of float
    """

    t: float
    kind: str
    values: tuple[float, ...]


@dataclass
class PoseTracker:
    """Filter for one robot, taking measurements in any time order within ``history``.

    Attributes (all visible, nothing hidden)
    ----------------------------------------
    config : TrackerConfig
    base : FilterState
        State before the first logged measurement.
    log : list of LoggedMeasurement
        Measurements of the last ``history`` seconds, in time order.
    states : list of FilterState
        ``states[i]`` is the state right after ``log[i]``.
    accepted : list of bool
        ``accepted[i]`` tells whether ``log[i]`` (a pose) passed the gate.
    """

    config: TrackerConfig = field(default_factory=TrackerConfig)
    base: FilterState = field(default_factory=lambda: FilterState(-math.inf))
    log: list[LoggedMeasurement] = field(default_factory=list)
    states: list[FilterState] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)

    @property
    def state(self) -> FilterState:
        """The state after the latest measurement."""
        return self.states[-1] if self.states else self.base

    def add_pose(
        self,
        t: float,
        pose: np.ndarray,
        sigma: np.ndarray | None = None,
        covariance: np.ndarray | None = None,
    ) -> bool:
        """Add a camera pose measured at time ``t`` (exposure mid-time).

        Parameters
        ----------
        t : float
            Seconds.
        pose : ndarray of shape (3,)
            ``(x, y, theta)``: m, m, rad.
        sigma : ndarray of shape (3,), optional
            Standard deviations; the configured defaults if omitted.
        covariance : ndarray of shape (3, 3), optional
            The pose's full covariance (m^2, m rad, rad^2), in place of ``sigma``.

        Returns
        -------
        bool
            True if the pose was fused, False if it was gated out or older than the history.
        """
        cfg = self.config
        if covariance is not None:
            cov = checked_covariance(covariance, "?")
            values = tuple(float(v) for v in np.concatenate([np.ravel(pose), cov.ravel()]))
            if len(values) != 12 or not all(math.isfinite(v) for v in values[:3]):
                raise VisionError(f"pose must be 3 finite numbers, got {values[:3]}")
            index = self._insert(LoggedMeasurement(_time(t), "pose-cov", values))
            return index is not None and self.accepted[index]
        if sigma is None:
            sigma = (cfg.position_sigma, cfg.position_sigma, cfg.heading_sigma)
        values = tuple(float(v) for v in np.concatenate([np.ravel(pose), np.ravel(sigma)]))
        if len(values) != 6 or not all(math.isfinite(v) for v in values):
            raise VisionError(f"pose and sigma must be 3 finite numbers each, got {values}")
        index = self._insert(LoggedMeasurement(_time(t), "pose", values))
        return index is not None and self.accepted[index]

    def add_odometry(self, t: float, v: float, omega: float) -> bool:
        """Add a wheel-odometry velocity (m/s, rad/s) measured at time ``t`` (s).

        Returns
        -------
        bool
            False if older than the history (dropped).
        """
        values = (float(v), float(omega))
        if not all(math.isfinite(x) for x in values):
            raise VisionError(f"odometry (v, omega) must be finite, got {values}")
        return self._insert(LoggedMeasurement(_time(t), "odometry", values)) is not None

    def pose_at(self, t: float) -> PoseEstimate:
        """The pose at time ``t`` (s): filtered up to ``t`` and predicted to it.

        Measurements later than ``t`` are not used. Times before the history window are
        answered from the oldest state kept.
        """
        t = _time(t)
        i = bisect.bisect_right([m.t for m in self.log], t)
        state = self.states[i - 1] if i > 0 else self.base
        if t < state.t:  # before everything kept
            return estimate_from_state(state, self.config)
        return estimate_from_state(predict(state, t, self.config), self.config)

    def _insert(self, item: LoggedMeasurement) -> int | None:
        times = [m.t for m in self.log]
        if item.t < self.base.t:
            return None
        i = bisect.bisect_right(times, item.t)
        self.log.insert(i, item)
        del self.states[i:]
        del self.accepted[i:]
        state = self.states[i - 1] if i > 0 else self.base
        for m in self.log[i:]:
            state, ok = self._apply(state, m)
            self.states.append(state)
            self.accepted.append(ok)
        dropped = self._trim()
        return i - dropped if i >= dropped else None

    def _apply(self, state: FilterState, m: LoggedMeasurement) -> tuple[FilterState, bool]:
        if m.kind == "pose":
            return update_pose(
                state, m.t, np.array(m.values[:3]), np.array(m.values[3:]), self.config
            )
        if m.kind == "pose-cov":
            cov = np.array(m.values[3:]).reshape(3, 3)
            return update_pose_covariance(state, m.t, np.array(m.values[:3]), cov, self.config)
        return update_odometry(state, m.t, m.values[0], m.values[1], self.config), True

    def _trim(self) -> int:
        """Drop measurements older than the history; returns how many."""
        horizon = self.log[-1].t - self.config.history
        k = bisect.bisect_left([m.t for m in self.log], horizon)
        if k > 0:
            self.base = self.states[k - 1]
            del self.log[:k], self.states[:k], self.accepted[:k]
        return k


@dataclass(frozen=True)
class TrackSnapshot:
    """One robot's filter state at a moment (:meth:`VisionTracker.snapshot`)."""

    state: FilterState
    config: TrackerConfig

    def at(self, t: float) -> PoseEstimate:
        """The estimate at ``t`` (s), predicted forward (never back before the state)."""
        state = predict(self.state, max(float(t), self.state.t), self.config)
        return estimate_from_state(state, self.config)


def _time(t: float) -> float:
    if isinstance(t, bool) or not isinstance(t, int | float | np.floating | np.integer):
        raise VisionError(f"time must be a number of seconds, got {t!r}")
    t = float(t)
    if not math.isfinite(t):
        raise VisionError(f"time must be finite, got {t}")
    return t


# --------------------------------------------------------------------------------------------
# Camera + filters: the closed-loop vision stage
# --------------------------------------------------------------------------------------------


class VisionTracker:
    """Locate markers in each frame (ROI around the prediction first) and track each robot.

    Parameters
    ----------
    camera : Camera
        Calibrated camera.
    markers : iterable of MarkerSpec
        One marker per robot (distinct ids).
    params : DetectorParams, optional
        Detector settings (of the default estimator).
    config : TrackerConfig, optional
        Filter settings.
    estimator : PoseEstimator, optional
        What measures the poses in each image (:mod:`wmrlab.vision.estimator`); default the
        project's :class:`~wmrlab.vision.locate.MarkerLocator` on ``camera``, ``markers`` and
        ``params``.

    Examples
    --------
    In the closed loop, per camera frame exposed at ``t_exp`` (processing done at a later
    host time ``t_host``)::

        tracker.process(frame.image, t_exp)      # detect, fuse, stamped with t_exp
        est = tracker.pose_at(marker_id, t_host)  # predicted to "now": latency compensated
        if est.valid: ...
    """

    def __init__(
        self,
        camera: Camera,
        markers: Iterable[MarkerSpec],
        params: DetectorParams | None = None,
        config: TrackerConfig | None = None,
        estimator=None,
    ):
        markers = tuple(markers)
        self.estimator = (
            estimator if estimator is not None else MarkerLocator(camera, markers, params)
        )
        if not callable(getattr(self.estimator, "estimate", None)):
            raise VisionError(
                f"estimator {self.estimator!r:.60} has no estimate(image, t, predictions) method"
            )
        self.config = config if config is not None else TrackerConfig()
        ids = [m.id for m in markers]
        if not ids or len(set(ids)) != len(ids):
            raise VisionError(f"marker ids must be distinct and at least one, got {ids}")
        self.trackers: dict[int, PoseTracker] = {i: PoseTracker(self.config) for i in ids}

    def predictions(self, t: float) -> dict[int, np.ndarray]:
        """Predicted poses at ``t`` of the robots currently tracked or coasting."""
        out = {}
        for marker_id, tracker in self.trackers.items():
            est = tracker.pose_at(t)
            if est.valid:
                out[marker_id] = est.pose
        return out

    def process(self, image: np.ndarray, t: float) -> FrameResult:
        """Locate the markers in an image exposed at ``t`` (s) and fuse the accepted poses.

        Returns
        -------
        FrameResult
            The frame's raw measurements (see :class:`wmrlab.vision.locate.FrameResult`), including
            any the filter then rejects as outliers.
        """
        t = _time(t)
        result = self.estimator.estimate(image, t, self.predictions(t))
        measurements = getattr(result, "measurements", None)
        if not isinstance(measurements, dict):
            raise VisionError(
                f"estimator returned {type(result).__name__}, expected an object with a "
                "'measurements' dict (marker id -> measurement)"
            )
        for marker_id, meas in measurements.items():
            tracker = self.trackers.get(marker_id)
            if tracker is None:
                continue
            pose = checked_pose(meas)
            covariance = getattr(meas, "covariance", None)
            if covariance is not None:
                tracker.add_pose(t, pose, covariance=covariance)
            else:
                tracker.add_pose(t, pose, self.measurement_sigma(meas))
        return result

    def add_odometry(self, marker_id: int, t: float, v: float, omega: float) -> bool:
        """Fuse wheel odometry of one robot: forward speed (m/s), turn rate (rad/s) at ``t``."""
        return self._tracker(marker_id).add_odometry(t, v, omega)

    def pose_at(self, marker_id: int, t: float) -> PoseEstimate:
        """Pose of robot ``marker_id`` at time ``t`` (s), see :meth:`PoseTracker.pose_at`."""
        return self._tracker(marker_id).pose_at(t)

    def snapshot(self, marker_id: int) -> TrackSnapshot:
        """The filter of robot ``marker_id`` as it is now (immutable): predicts it to any
        later time without the tracker."""
        tracker = self._tracker(marker_id)
        return TrackSnapshot(tracker.state, tracker.config)

    def measurement_covariance(self, meas) -> np.ndarray:
        """The covariance (3, 3) a camera pose is fused with: its own, or the diagonal of
        :meth:`measurement_sigma`."""
        covariance = getattr(meas, "covariance", None)
        if covariance is not None:
            return np.array(covariance, dtype=np.float64).reshape(3, 3)
        return np.diag(self.measurement_sigma(meas) ** 2)

    def measurement_sigma(self, meas) -> np.ndarray:
        """Standard deviations given to a camera pose without a covariance: the configured
        ones, inflated when the reprojection residual exceeds 0.3 px (none given: 0)."""
        residual = getattr(meas, "residual_px", None)
        k = max(1.0, (0.0 if residual is None else float(residual)) / 0.3)
        cfg = self.config
        return np.array([cfg.position_sigma, cfg.position_sigma, cfg.heading_sigma]) * k

    def _tracker(self, marker_id: int) -> PoseTracker:
        try:
            return self.trackers[int(marker_id)]
        except (KeyError, TypeError, ValueError):
            raise VisionError(
                f"marker id {marker_id!r} is not tracked; expected one of {sorted(self.trackers)}"
            ) from None
