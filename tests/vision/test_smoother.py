"""The fixed-interval smoother (``wmrlab.vision.smoother``) against the tracker's own filter and
against the truth of simulated measurements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrlab.vision.ekf import FilterState, TrackerConfig, predict, predict_with_jacobian
from wmrlab.vision.errors import VisionError
from wmrlab.vision.smoother import smooth_track
from wmrlab.vision.tracker import PoseTracker

CFG = TrackerConfig()
FPS = 30.0
#: Measurement noise: 0.3 mm and 0.2 degrees, about what the vision step has on footage.
SIGMA = np.array([3e-4, 3e-4, math.radians(0.2)])


def arc(t, v=0.3, w=0.4, x0=-0.5, y0=-0.2, th0=0.3):
    """Exact unicycle poses (N, 3) at times ``t`` at constant ``(v, w)``."""
    th = th0 + w * t
    x = x0 + v / w * (np.sin(th) - math.sin(th0))
    y = y0 - v / w * (np.cos(th) - math.cos(th0))
    return np.stack([x, y, th], axis=1)


def noisy(truth, rng):
    return truth + rng.normal(0.0, 1.0, truth.shape) * SIGMA


def errors(pose, truth):
    d = pose - truth
    return np.hypot(d[:, 0], d[:, 1]), np.abs(np.angle(np.exp(1j * d[:, 2])))


def test_the_jacobian_is_the_predicted_means_derivative():
    state = FilterState(0.0, np.array([0.2, -0.1, 0.3, 0.5, 0.8]), np.eye(5) * 1e-3, 0.0, 0)
    pred, J = predict_with_jacobian(state, 0.073, CFG)
    assert np.array_equal(pred.mean, predict(state, 0.073, CFG).mean)
    assert np.array_equal(pred.cov, predict(state, 0.073, CFG).cov)
    eps = 1e-6
    for j in range(5):
        d = np.zeros(5)
        d[j] = eps
        hi = predict(FilterState(0.0, state.mean + d, state.cov, 0.0, 0), 0.073, CFG).mean
        lo = predict(FilterState(0.0, state.mean - d, state.cov, 0.0, 0), 0.073, CFG).mean
        assert np.allclose(J[:, j], (hi - lo) / (2 * eps), rtol=1e-6, atol=1e-9)


def test_the_forward_pass_is_the_trackers_filter():
    """Given every frame's pose and covariance, the smoother's filtered poses are what a
    PoseTracker fed the same poses answers at each frame: bit for bit up to the first frame
    without a pose; from there to 2e-6 (m, rad), since over a missing frame the tracker
    predicts from its last pose in one go and the smoother frame by frame (the same model in
    sub-steps of other lengths: 9e-7 measured)."""
    rng = np.random.default_rng(1)
    t = np.arange(90) / FPS
    z = noisy(arc(t), rng)
    missing = {20, 21, 50}
    poses = [None if k in missing else z[k] for k in range(len(t))]
    covs = [None if k in missing else np.diag(SIGMA**2) for k in range(len(t))]
    track = smooth_track(t, poses, covs, CFG)
    tracker = PoseTracker(CFG)
    for k, tk in enumerate(t):
        if poses[k] is not None:
            tracker.add_pose(tk, poses[k], SIGMA)
        diff = np.abs(track.filtered[k] - tracker.pose_at(tk).pose).max()
        assert diff == 0.0 if k < min(missing) else diff <= 2e-6, (k, diff)


@pytest.mark.parametrize("v, w", [(0.3, 0.4), (0.2, 1.5), (0.4, 1e-3)])
def test_smoothing_cuts_the_error_of_the_filter_and_of_the_measurements(v, w):
    """A robot driving an arc, measured at 30 frames/s with 0.3 mm / 0.2 deg noise for 10 s:
    the smoothed poses' RMS errors are at most 0.95 of the filter's and 0.85 of the
    measurements' (0.72-0.82 of the measurements' over three seeds and these arcs: the
    tracker's process noise lets the heading turn fast, so few frames are averaged)."""
    rng = np.random.default_rng(2)
    t = np.arange(300) / FPS
    truth = arc(t, v, w)
    z = noisy(truth, rng)
    track = smooth_track(t, list(z), [np.diag(SIGMA**2)] * len(t), CFG)
    skip = slice(15, None)  # the filter's start-up (its velocity starts unknown)
    e_meas = [np.sqrt(np.mean(e[skip] ** 2)) for e in errors(z, truth)]
    e_filt = [np.sqrt(np.mean(e[skip] ** 2)) for e in errors(track.filtered, truth)]
    e_smooth = [np.sqrt(np.mean(e[skip] ** 2)) for e in errors(track.pose, truth)]
    for m, f, s in zip(e_meas, e_filt, e_smooth, strict=True):
        assert s <= 0.95 * f and s <= 0.85 * m, (e_meas, e_filt, e_smooth)
    # Its covariance is consistent with the errors it makes (0.82-0.90 measured).
    sd = np.sqrt(track.cov[skip, 2, 2])
    assert np.all(sd < SIGMA[2])
    heading = errors(track.pose, truth)[1][skip]
    assert np.sqrt(np.mean(heading**2)) == pytest.approx(np.sqrt(np.mean(sd**2)), rel=0.3)


def test_a_restart_splits_the_footage_into_independent_segments():
    """After more than coast_time without a pose the filter restarts: the frames before the
    gap are smoothed as if the footage ended there, and the frames in the gap that the
    track has lost have no pose."""
    rng = np.random.default_rng(3)
    t = np.arange(120) / FPS
    z = noisy(arc(t), rng)
    gap = range(40, 70)  # 1 s without a pose: longer than coast_time (0.5 s)
    poses = [None if k in gap else z[k] for k in range(len(t))]
    covs = [None if k in gap else np.diag(SIGMA**2) for k in range(len(t))]
    whole = smooth_track(t, poses, covs, CFG)
    first = smooth_track(t[:40], poses[:40], covs[:40], CFG)
    assert np.array_equal(whole.pose[:40], first.pose)
    lost = [k for k in gap if t[k] - t[39] > CFG.coast_time]
    assert lost and np.all(np.isnan(whole.pose[lost]))
    assert np.all(np.isfinite(whole.pose[70:]))
    # A time with no measurement before the first pose has no pose either.
    late = smooth_track(t, [None] * 5 + poses[5:], [None] * 5 + covs[5:], CFG)
    assert np.all(np.isnan(late.pose[:5])) and np.all(np.isfinite(late.pose[5:40]))


def test_an_outlier_is_gated_as_the_tracker_gates_it():
    rng = np.random.default_rng(4)
    t = np.arange(60) / FPS
    truth = arc(t)
    z = noisy(truth, rng)
    z[30] += [0.05, 0.0, 0.0]  # 5 cm off: far beyond the gate
    track = smooth_track(t, list(z), [np.diag(SIGMA**2)] * len(t), CFG)
    assert errors(track.pose, truth)[0][30] < 1e-3


def test_bad_input():
    t = np.arange(3) / FPS
    cov = [np.eye(3) * 1e-6] * 3
    with pytest.raises(VisionError, match="3 times, 2 poses and 3 covariances"):
        smooth_track(t, [np.zeros(3)] * 2, cov, CFG)
    with pytest.raises(VisionError, match="non-decreasing"):
        smooth_track(t[::-1], [np.zeros(3)] * 3, cov, CFG)
    empty = smooth_track(np.zeros(0), [], [], CFG)
    assert empty.pose.shape == (0, 3)
