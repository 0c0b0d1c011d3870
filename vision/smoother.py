"""A fixed-interval smoother for recorded footage: the tracker's filter run forward, then a
Rauch-Tung-Striebel pass back.

The tracker's estimate of a frame (``poses.csv``'s ``x``, ``y``, ``theta``) uses the frames up
to it only, as a live system must. Recorded footage has the frames after it as well; the
smoother's estimate uses all of them. Its forward pass is the tracker's own filter
(:mod:`wmrlab.vision.ekf`: the same prediction, gate and re-initialisations, given the same
camera poses and covariances), so its filtered poses are the tracker's; the backward pass
(Rauch, Tung and Striebel, 1965) then corrects each frame's state with the smoothed state of
the next frame:

``C_k = P_k F_k^T (P_{k+1|k})^-1``, ``m_k^s = m_k + C_k (m_{k+1}^s - m_{k+1|k})``,
``P_k^s = P_k + C_k (P_{k+1}^s - P_{k+1|k}) C_k^T``

with ``F_k`` the Jacobian of the prediction from frame k to frame k + 1. A re-initialisation
splits the footage into segments, each smoothed on its own; a frame whose track is lost has no
smoothed pose either.

Units: metres, radians, seconds; field frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmrlab.vision.ekf import (
    FilterState,
    TrackerConfig,
    estimate_from_state,
    fuse_pose,
    predict_with_jacobian,
    reinitialise,
    restarts,
)
from wmrlab.vision.errors import VisionError
from wmrlab.vision.pose import wrap_angle

__all__ = ["SmoothedTrack", "smooth_track"]


@dataclass(frozen=True)
class SmoothedTrack:
    """One marker's smoothed poses, one per frame given.

    Attributes
    ----------
    pose : ndarray of shape (N, 3)
        ``(x, y, theta)`` (theta in ``(-pi, pi]``), NaN where the track is lost.
    cov : ndarray of shape (N, 3, 3)
        Their covariance, NaN where lost.
    filtered : ndarray of shape (N, 3)
        The forward pass's poses: the tracker's, NaN where lost.
    """

    pose: np.ndarray
    cov: np.ndarray
    filtered: np.ndarray


def smooth_track(
    times: np.ndarray,
    poses: list[np.ndarray | None],
    covariances: list[np.ndarray | None],
    cfg: TrackerConfig,
) -> SmoothedTrack:
    """Smooth one marker's camera poses over a whole recording.

    Parameters
    ----------
    times : ndarray of shape (N,)
        The frames' times, non-decreasing, s.
    poses : list of N ndarray of shape (3,) or None
        Each frame's measured ``(x, y, theta)``, None where the marker was not measured.
    covariances : list of N ndarray of shape (3, 3) or None
        Their covariances, as the tracker took them (m^2, m rad, rad^2).
    cfg : TrackerConfig

    Returns
    -------
    SmoothedTrack
    """
    t = np.asarray(times, dtype=np.float64)
    n = len(t)
    if len(poses) != n or len(covariances) != n:
        raise VisionError(f"{n} times, {len(poses)} poses and {len(covariances)} covariances")
    if n and (not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0)):
        raise VisionError("frame times must be finite and non-decreasing")
    mean = np.full((n, 5), np.nan)
    cov = np.full((n, 5, 5), np.nan)
    prior_mean = np.full((n, 5), np.nan)
    prior_cov = np.full((n, 5, 5), np.nan)
    jac = np.full((n, 5, 5), np.nan)
    linked = np.zeros(n, dtype=bool)  # frame k's prior was predicted from frame k - 1's state
    valid = np.zeros(n, dtype=bool)
    state = FilterState(-math.inf)
    for k in range(n):
        tk = float(t[k])
        if state.initialised:
            prior, J = predict_with_jacobian(state, tk, cfg)
        else:
            prior, J = FilterState(tk, None, None, state.last_pose_t, state.n_gated), None
        post = prior
        if poses[k] is not None:
            z = np.asarray(poses[k], dtype=np.float64)
            R = np.asarray(covariances[k], dtype=np.float64)
            if restarts(prior, tk, cfg):
                post, J = reinitialise(prior, tk, z, None, R, cfg), None
            else:
                post, _ = fuse_pose(prior, tk, z, R, cfg)
        if J is not None:
            linked[k] = True
            prior_mean[k], prior_cov[k], jac[k] = prior.mean, prior.cov, J
        if post.initialised:
            mean[k], cov[k] = post.mean, post.cov
            valid[k] = estimate_from_state(post, cfg).valid
        state = post
    s_mean, s_cov = mean.copy(), cov.copy()
    for k in range(n - 2, -1, -1):
        if not (linked[k + 1] and np.isfinite(mean[k, 0])):
            continue
        C = np.linalg.solve(prior_cov[k + 1].T, (cov[k] @ jac[k + 1].T).T).T
        s_mean[k] = mean[k] + C @ (s_mean[k + 1] - prior_mean[k + 1])
        s_cov[k] = cov[k] + C @ (s_cov[k + 1] - prior_cov[k + 1]) @ C.T
    pose = s_mean[:, :3].copy()
    pose[:, 2] = wrap_angle(pose[:, 2])
    filtered = mean[:, :3].copy()
    filtered[:, 2] = wrap_angle(filtered[:, 2])
    pose[~valid] = np.nan
    filtered[~valid] = np.nan
    out_cov = s_cov[:, :3, :3].copy()
    out_cov[~valid] = np.nan
    return SmoothedTrack(pose, out_cov, filtered)
