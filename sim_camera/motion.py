"""True robot motion for the renderer: functions ``pose_at(times) -> poses``.

The renderer asks for poses at arbitrary instants (the exposure window's time samples), so
motion is given as a function of time:

    pose_at(times: ndarray (T,)) -> ndarray (T, n_robots, 3)    (x, y, theta): m, m, rad

The closed-loop experiment passes an interpolant of its simulated trajectory; this module
offers the exact constant-twist motion and a static scene.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from wmrlab.sim_camera.errors import SceneError

__all__ = ["PoseAt", "constant_twist", "static_poses"]

#: ``pose_at(times (T,)) -> poses (T, n_robots, 3)``.
PoseAt = Callable[[np.ndarray], np.ndarray]


def _poses(poses0: np.ndarray) -> np.ndarray:
    p = np.asarray(poses0, dtype=np.float64)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise SceneError(f"poses must be finite (x, y, theta) rows, got {np.asarray(poses0)!r}")
    return p


def constant_twist(
    poses0: np.ndarray,
    v: float | np.ndarray = 0.0,
    omega: float | np.ndarray = 0.0,
    t0: float = 0.0,
) -> PoseAt:
    """Robots driving at constant linear and angular velocity (exact unicycle arcs).

    Parameters
    ----------
    poses0 : ndarray of shape (n_robots, 3) or (3,)
        Poses ``(x, y, theta)`` at time ``t0``: metres, metres, radians.
    v : float or ndarray of shape (n_robots,)
        Linear velocity, m/s.
    omega : float or ndarray of shape (n_robots,)
        Angular velocity, rad/s.
    t0 : float
        Time of ``poses0``, seconds.

    Returns
    -------
    PoseAt
        ``pose_at(times (T,)) -> (T, n_robots, 3)``; theta is not wrapped.
    """
    p0 = _poses(poses0)
    n = p0.shape[0]
    v_ = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
    w_ = np.broadcast_to(np.asarray(omega, dtype=np.float64), (n,)).copy()
    if not (np.all(np.isfinite(v_)) and np.all(np.isfinite(w_))):
        raise SceneError(f"speed {v!r} and omega {omega!r} must be finite")

    def pose_at(times: np.ndarray) -> np.ndarray:
        tau = np.asarray(times, dtype=np.float64).reshape(-1, 1) - t0  # (T, 1)
        half = 0.5 * w_ * tau  # (T, n)
        # Chord of the arc: length v tau sinc(omega tau / 2) at heading theta0 + omega tau / 2.
        chord = v_ * tau * np.sinc(half / np.pi)
        mid = p0[:, 2] + half
        out = np.empty((tau.shape[0], n, 3))
        out[..., 0] = p0[:, 0] + chord * np.cos(mid)
        out[..., 1] = p0[:, 1] + chord * np.sin(mid)
        out[..., 2] = p0[:, 2] + w_ * tau
        return out

    return pose_at


def static_poses(poses: np.ndarray) -> PoseAt:
    """Robots standing still at ``poses`` (n_robots, 3)."""
    return constant_twist(poses, 0.0, 0.0)
