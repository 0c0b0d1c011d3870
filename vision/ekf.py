"""The pose filter: an extended Kalman filter on a unicycle model, as pure functions.

State :class:`FilterState` (frozen): time, mean ``(x, y, theta, v, omega)``, covariance, time
of the last accepted camera pose, consecutive gated poses. :func:`predict`,
:func:`update_pose`, :func:`update_odometry` and :func:`initialise` map states to states;
:func:`estimate_from_state` reads a :class:`PoseEstimate` (pose, covariance, status) off one.
The bookkeeping around it (late measurements, several robots, the camera) is
:mod:`wmrlab.vision.tracker`.

Process model: the unicycle driven by white along-track and angular accelerations plus a small
sideways noise (slip); camera poses measure ``(x, y, theta)``, odometry ``(v, omega)``.

Units: metres, radians, seconds; field frame; theta from +x towards +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from wmrlab.checks import check_number
from wmrlab.vision.errors import VisionError
from wmrlab.vision.pose import wrap_angle

__all__ = [
    "FilterState",
    "PoseEstimate",
    "TrackerConfig",
    "estimate_from_state",
    "fuse_pose",
    "initialise",
    "predict",
    "predict_with_jacobian",
    "reinitialise",
    "restarts",
    "update_odometry",
    "update_pose",
    "update_pose_covariance",
]


@dataclass(frozen=True)
class TrackerConfig:
    """Noise model and bookkeeping of the pose filter.

    Parameters
    ----------
    accel_psd : float
        Spectral density of the white along-track acceleration, m^2/s^3.
    alpha_psd : float
        Spectral density of the white angular acceleration, rad^2/s^3.
    lateral_psd : float
        Spectral density of sideways position noise (slip), m^2/s.
    position_sigma : float
        Default standard deviation of a camera position measurement, metres.
    heading_sigma : float
        Default standard deviation of a camera heading measurement, radians.
    speed_sigma : float
        Standard deviation of an odometry forward speed, m/s.
    turn_rate_sigma : float
        Standard deviation of an odometry turn rate, rad/s.
    initial_speed_sigma, initial_turn_rate_sigma : float
        Prior standard deviations of the velocities at initialisation, m/s and rad/s.
    fresh_time : float
        A pose is ``"tracking"`` while the last accepted camera pose is at most this old, s.
    coast_time : float
        Beyond ``fresh_time`` and up to this age the tracker is ``"coasting"``; older is
        ``"lost"``, s.
    gate : float
        Mahalanobis distance beyond which a camera pose is rejected as an outlier.
    reinit_after : int
        After this many consecutive rejected poses the filter re-initialises on the next one.
    history : float
        How far back (s) late measurements may be inserted and past poses answered.
    max_step : float
        Longest prediction sub-step, s.
    """

    accel_psd: float = 1.0
    alpha_psd: float = 10.0
    lateral_psd: float = 1e-6
    position_sigma: float = 0.001
    heading_sigma: float = 0.005
    speed_sigma: float = 0.01
    turn_rate_sigma: float = 0.05
    initial_speed_sigma: float = 1.0
    initial_turn_rate_sigma: float = 4.0
    fresh_time: float = 0.05
    coast_time: float = 0.5
    gate: float = 6.0
    reinit_after: int = 3
    history: float = 1.0
    max_step: float = 0.01

    def __post_init__(self) -> None:
        for name in (
            "accel_psd",
            "alpha_psd",
            "lateral_psd",
            "position_sigma",
            "heading_sigma",
            "speed_sigma",
            "turn_rate_sigma",
            "initial_speed_sigma",
            "initial_turn_rate_sigma",
            "fresh_time",
            "coast_time",
            "gate",
            "history",
            "max_step",
        ):
            check_number(getattr(self, name), f"tracker {name}", low=0, error=VisionError)
        for name in (
            "position_sigma",
            "heading_sigma",
            "speed_sigma",
            "turn_rate_sigma",
            "max_step",
            "gate",
        ):
            if getattr(self, name) <= 0:
                raise VisionError(f"tracker {name} ({getattr(self, name)!r}) must be > 0")
        if self.coast_time < self.fresh_time:
            raise VisionError(
                f"tracker coast_time ({self.coast_time}) must be >= fresh_time ({self.fresh_time})"
            )
        if (
            isinstance(self.reinit_after, bool)
            or not isinstance(self.reinit_after, int)
            or (self.reinit_after < 1)
        ):
            raise VisionError(f"tracker reinit_after ({self.reinit_after!r}) must be an int >= 1")


@dataclass(frozen=True)
class FilterState:
    """The filter's complete state at time ``t``.

    Attributes
    ----------
    t : float
        Time of the estimate, seconds.
    mean : ndarray of shape (5,) or None
        ``(x, y, theta, v, omega)``: m, m, rad (not wrapped), m/s, rad/s; None before the first
        pose.
    cov : ndarray of shape (5, 5) or None
        Covariance of ``mean``.
    last_pose_t : float or None
        Time of the last accepted camera pose, seconds.
    n_gated : int
        Consecutive camera poses rejected by the gate.
    """

    t: float
    mean: np.ndarray | None = None
    cov: np.ndarray | None = None
    last_pose_t: float | None = None
    n_gated: int = 0

    @property
    def initialised(self) -> bool:
        return self.mean is not None


@dataclass(frozen=True)
class PoseEstimate:
    """The tracker's answer for one robot at one time.

    Attributes
    ----------
    t : float
        The time asked for, seconds.
    x, y, theta : float
        Pose (m, m, rad in ``(-pi, pi]``); NaN while ``"uninitialised"``.
    v, omega : float
        Forward speed (m/s) and turn rate (rad/s).
    cov : ndarray of shape (3, 3)
        Covariance of ``(x, y, theta)``.
    status : str
        ``"uninitialised"`` (never seen), ``"tracking"`` (a camera pose at most
        ``fresh_time`` old), ``"coasting"`` (predicting through missed detections) or
        ``"lost"`` (no camera pose for more than ``coast_time``).
    age : float
        Time since the last accepted camera pose, seconds (inf if none).
    """

    t: float
    x: float
    y: float
    theta: float
    v: float
    omega: float
    cov: np.ndarray
    status: str
    age: float

    @property
    def pose(self) -> np.ndarray:
        """``(x, y, theta)``, ndarray of shape (3,)."""
        return np.array([self.x, self.y, self.theta])

    @property
    def valid(self) -> bool:
        """True while tracking or coasting."""
        return self.status in ("tracking", "coasting")


# --------------------------------------------------------------------------------------------
# Pure filter steps
# --------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _unicycle_step(m, P, F, Q, FP, h, qa, qw, ql):
    """One prediction step of length ``h`` (s), in place: ``m``, ``P`` move on; ``F`` is left
    holding the step's Jacobian (``Q``, ``FP`` are scratch)."""
    x, y, th, v, w = m[0], m[1], m[2], m[3], m[4]
    thm = th + 0.5 * w * h
    c, s = math.cos(thm), math.sin(thm)
    m[0] = x + v * h * c
    m[1] = y + v * h * s
    m[2] = th + w * h
    F[0, 2] = -v * h * s
    F[0, 3] = h * c
    F[0, 4] = -0.5 * v * h * h * s
    F[1, 2] = v * h * c
    F[1, 3] = h * s
    F[1, 4] = 0.5 * v * h * h * c
    F[2, 4] = h
    a3 = qa * h**3 / 3.0
    Q[0, 0] = a3 * c * c + ql * h * s * s
    Q[0, 1] = Q[1, 0] = a3 * c * s - ql * h * s * c
    Q[1, 1] = a3 * s * s + ql * h * c * c
    Q[0, 3] = Q[3, 0] = qa * h**2 / 2.0 * c
    Q[1, 3] = Q[3, 1] = qa * h**2 / 2.0 * s
    Q[3, 3] = qa * h
    Q[2, 2] = qw * h**3 / 3.0
    Q[2, 4] = Q[4, 2] = qw * h**2 / 2.0
    Q[4, 4] = qw * h
    _matmul5(F, P, FP)
    for i in range(5):
        for j in range(5):
            acc = 0.0
            for k in range(5):
                acc += FP[i, k] * F[j, k]
            P[i, j] = acc + Q[i, j]


@njit(cache=True, nogil=True)
def _matmul5(A, B, out):
    """``out = A @ B`` for (5, 5) arrays, summed in index order."""
    for i in range(5):
        for j in range(5):
            acc = 0.0
            for k in range(5):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc


@njit(cache=True, nogil=True)
def _predict_steps(mean, cov, h, n, qa, qw, ql):
    """``n`` prediction steps of length ``h`` (s): the unicycle with white along-track and
    angular accelerations (spectral densities ``qa``, ``qw``) and sideways noise ``ql``.

    Returns the new mean (5,) and covariance (5, 5) (compiled; the inputs are not changed).
    """
    m = mean.copy()
    P = cov.copy()
    F = np.eye(5)
    Q = np.zeros((5, 5))
    FP = np.empty((5, 5))
    for _ in range(n):
        _unicycle_step(m, P, F, Q, FP, h, qa, qw, ql)
    return m, P


@njit(cache=True, nogil=True)
def _predict_steps_jacobian(mean, cov, h, n, qa, qw, ql):
    """:func:`_predict_steps` and the Jacobian (5, 5) of the new mean by the old one (the
    product of the steps' Jacobians), which the smoother needs."""
    m = mean.copy()
    P = cov.copy()
    F = np.eye(5)
    Q = np.zeros((5, 5))
    FP = np.empty((5, 5))
    J = np.eye(5)
    JJ = np.empty((5, 5))
    for _ in range(n):
        _unicycle_step(m, P, F, Q, FP, h, qa, qw, ql)
        _matmul5(F, J, JJ)
        J[:, :] = JJ
    return m, P, J


def _substeps(dt: float, cfg: TrackerConfig) -> tuple[float, int]:
    """The prediction's sub-step length (s) and count over ``dt`` (s)."""
    n = max(1, int(math.ceil(dt / cfg.max_step)))
    return dt / n, n


def predict_with_jacobian(
    state: FilterState, t: float, cfg: TrackerConfig
) -> tuple[FilterState, np.ndarray]:
    """:func:`predict` of an initialised state, and the Jacobian (5, 5) of the predicted mean
    by ``state``'s (the identity for ``t == state.t``)."""
    dt = float(t) - state.t
    if dt < -1e-12:
        raise VisionError(f"cannot predict backwards from t = {state.t} s to {t} s")
    if dt <= 0:
        return FilterState(float(t), state.mean, state.cov, state.last_pose_t, state.n_gated), (
            np.eye(5)
        )
    h, n = _substeps(dt, cfg)
    mean, cov, jac = _predict_steps_jacobian(
        state.mean,
        state.cov,
        h,
        n,
        float(cfg.accel_psd),
        float(cfg.alpha_psd),
        float(cfg.lateral_psd),
    )
    return FilterState(float(t), mean, cov, state.last_pose_t, state.n_gated), jac


def predict(state: FilterState, t: float, cfg: TrackerConfig) -> FilterState:
    """The state predicted (or held, before initialisation) to time ``t``.

    Parameters
    ----------
    state : FilterState
    t : float
        Target time, seconds; earlier than ``state.t`` is an error.
    cfg : TrackerConfig

    Returns
    -------
    FilterState
        At time ``t``.
    """
    dt = float(t) - state.t
    if dt < -1e-12:
        raise VisionError(f"cannot predict backwards from t = {state.t} s to {t} s")
    if not state.initialised or dt <= 0:
        return FilterState(float(t), state.mean, state.cov, state.last_pose_t, state.n_gated)
    h, n = _substeps(dt, cfg)
    mean, cov = _predict_steps(
        state.mean,
        state.cov,
        h,
        n,
        float(cfg.accel_psd),
        float(cfg.alpha_psd),
        float(cfg.lateral_psd),
    )
    return FilterState(float(t), mean, cov, state.last_pose_t, state.n_gated)


def initialise(
    t: float,
    pose: np.ndarray,
    sigma: np.ndarray | None,
    cfg: TrackerConfig,
    velocity: np.ndarray | None = None,
    covariance: np.ndarray | None = None,
) -> FilterState:
    """A state from a first camera pose.

    Parameters
    ----------
    t : float
        Time of the pose, seconds.
    pose : ndarray of shape (3,)
        ``(x, y, theta)``: m, m, rad.
    sigma : ndarray of shape (3,) or None
        Standard deviations of the pose (m, m, rad).
    cfg : TrackerConfig
    velocity : ndarray of shape (2,), optional
        Known ``(v, omega)`` (e.g. from the previous estimate), else zero with the prior
        uncertainty.
    covariance : ndarray of shape (3, 3), optional
        The pose's full covariance, in place of ``sigma``.
    """
    vel = np.zeros(2) if velocity is None else np.asarray(velocity, dtype=np.float64)
    mean = np.concatenate([np.asarray(pose, dtype=np.float64), vel])
    if covariance is not None:
        cov = np.zeros((5, 5))
        cov[:3, :3] = covariance
        cov[3, 3] = cfg.initial_speed_sigma**2
        cov[4, 4] = cfg.initial_turn_rate_sigma**2
        return FilterState(float(t), mean, cov, float(t), 0)
    cov = np.diag(
        np.concatenate(
            [
                np.asarray(sigma, dtype=np.float64) ** 2,
                [cfg.initial_speed_sigma**2, cfg.initial_turn_rate_sigma**2],
            ]
        )
    )
    return FilterState(float(t), mean, cov, float(t), 0)


def _kalman(mean, cov, H, innovation, R):
    S = H @ cov @ H.T + R
    K = np.linalg.solve(S, H @ cov).T  # cov H^T S^-1 (S, cov symmetric)
    I_KH = np.eye(len(mean)) - K @ H
    new_cov = I_KH @ cov @ I_KH.T + K @ R @ K.T  # Joseph form: stays symmetric positive
    return mean + K @ innovation, new_cov, S


def update_pose(
    state: FilterState, t: float, pose: np.ndarray, sigma: np.ndarray, cfg: TrackerConfig
) -> tuple[FilterState, bool]:
    """Fuse a camera pose taken at time ``t``.

    Parameters
    ----------
    state : FilterState
        At or before ``t``.
    t : float
        Exposure mid-time of the image, seconds.
    pose : ndarray of shape (3,)
        Measured ``(x, y, theta)``: m, m, rad.
    sigma : ndarray of shape (3,)
        Its standard deviations.
    cfg : TrackerConfig

    Returns
    -------
    state : FilterState
        At time ``t``.
    accepted : bool
        False if the pose failed the gate (the state is then only predicted).
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    return _update_pose(state, t, pose, sigma, None, cfg)


def update_pose_covariance(
    state: FilterState, t: float, pose: np.ndarray, covariance: np.ndarray, cfg: TrackerConfig
) -> tuple[FilterState, bool]:
    """:func:`update_pose` with the pose's full (3, 3) covariance (m^2, m rad, rad^2) in place
    of its standard deviations."""
    return _update_pose(state, t, pose, None, np.asarray(covariance, dtype=np.float64), cfg)


def _update_pose(state, t, pose, sigma, covariance, cfg) -> tuple[FilterState, bool]:
    pose = np.asarray(pose, dtype=np.float64)
    prior = predict(state, t, cfg)
    if restarts(prior, t, cfg):
        return reinitialise(prior, t, pose, sigma, covariance, cfg), True
    R = np.diag(sigma**2) if covariance is None else covariance
    return fuse_pose(prior, t, pose, R, cfg)


def fuse_pose(
    prior: FilterState, t: float, pose: np.ndarray, R: np.ndarray, cfg: TrackerConfig
) -> tuple[FilterState, bool]:
    """The Kalman update of ``prior`` (initialised, predicted to ``t``; see :func:`restarts`)
    by a camera pose with covariance ``R`` (3, 3), through the gate: :func:`update_pose`'s
    ``(state, accepted)``."""
    pose = np.asarray(pose, dtype=np.float64)
    H = np.zeros((3, 5))
    H[0, 0] = H[1, 1] = H[2, 2] = 1.0
    innov = pose - prior.mean[:3]
    innov[2] = float(wrap_angle(innov[2]))
    S = H @ prior.cov @ H.T + R
    d2 = float(innov @ np.linalg.solve(S, innov))
    if d2 > cfg.gate**2:
        return FilterState(
            prior.t, prior.mean, prior.cov, prior.last_pose_t, prior.n_gated + 1
        ), False
    mean, cov, _ = _kalman(prior.mean, prior.cov, H, innov, R)
    return FilterState(float(t), mean, cov, float(t), 0), True


def restarts(prior: FilterState, t: float, cfg: TrackerConfig) -> bool:
    """Whether a camera pose at ``t`` (s) re-initialises the filter (``prior`` predicted to
    ``t``) rather than updating it: before the first pose, after ``coast_time`` without one,
    or after ``reinit_after`` gated ones."""
    return not prior.initialised or _lost(prior, t, cfg) or prior.n_gated >= cfg.reinit_after


def _lost(prior: FilterState, t: float, cfg: TrackerConfig) -> bool:
    """No camera pose accepted within ``coast_time`` before ``t``."""
    return prior.last_pose_t is None or t - prior.last_pose_t > cfg.coast_time


def reinitialise(prior, t, pose, sigma, covariance, cfg) -> FilterState:
    """The state a camera pose starts where :func:`restarts` says so (the velocity kept
    unless the track was lost); ``sigma`` (3,) or ``covariance`` (3, 3) as in
    :func:`initialise`."""
    vel = None if not prior.initialised or _lost(prior, t, cfg) else prior.mean[3:]
    return initialise(t, pose, sigma, cfg, vel, covariance)


def update_odometry(
    state: FilterState, t: float, v: float, omega: float, cfg: TrackerConfig
) -> FilterState:
    """Fuse a wheel-odometry velocity ``(v, omega)`` measured at time ``t``.

    Before the first camera pose there is nothing to correct and the state is only moved
    to ``t``.
    """
    prior = predict(state, t, cfg)
    if not prior.initialised:
        return prior
    H = np.zeros((2, 5))
    H[0, 3] = H[1, 4] = 1.0
    innov = np.array([float(v), float(omega)]) - prior.mean[3:]
    R = np.diag([cfg.speed_sigma**2, cfg.turn_rate_sigma**2])
    mean, cov, _ = _kalman(prior.mean, prior.cov, H, innov, R)
    return FilterState(prior.t, mean, cov, prior.last_pose_t, prior.n_gated)


def estimate_from_state(state: FilterState, cfg: TrackerConfig) -> PoseEstimate:
    """The :class:`PoseEstimate` of a state (its time, pose, covariance and status)."""
    if not state.initialised:
        return PoseEstimate(
            state.t,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            np.full((3, 3), np.nan),
            "uninitialised",
            math.inf,
        )
    age = math.inf if state.last_pose_t is None else state.t - state.last_pose_t
    if age <= cfg.fresh_time:
        status = "tracking"
    elif age <= cfg.coast_time:
        status = "coasting"
    else:
        status = "lost"
    m = state.mean
    return PoseEstimate(
        state.t,
        float(m[0]),
        float(m[1]),
        float(wrap_angle(m[2])),
        float(m[3]),
        float(m[4]),
        state.cov[:3, :3].copy(),
        status,
        age,
    )
