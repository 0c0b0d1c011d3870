"""The lens: OpenCV's five-coefficient distortion model ``(k1, k2, p1, p2, k3)``.

Coordinates here are *normalised*: ``(x, y) = (X/Z, Y/Z)`` in the camera frame (OpenCV: x
right, y down, z along the optical axis), before the intrinsic matrix. With
``r2 = x^2 + y^2`` the model is

    radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y

written once, in :func:`radial_factor` and :func:`distort_point` (compiled, callable from other
compiled code: the camera's projection uses them); everything else here builds on those two.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "distort_normalized",
    "distort_point",
    "radial_factor",
    "radial_profile",
    "undistort_normalized",
]

_JIT = {"cache": True, "nogil": True}


@njit(**_JIT)
def radial_factor(r2, k1, k2, k3):
    """Radial distortion factor ``1 + k1 r2 + k2 r2^2 + k3 r2^3`` (Horner form) at squared
    normalised radius ``r2``."""
    return 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))


@njit(**_JIT)
def distort_point(x, y, k1, k2, p1, p2, k3):
    """Distorted normalised coordinates ``(x_d, y_d)`` of one undistorted point ``(x, y)``."""
    r2 = x * x + y * y
    radial = radial_factor(r2, k1, k2, k3)
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


@njit(**_JIT)
def _distort_points(xy, k1, k2, p1, p2, k3, out):
    for i in range(xy.shape[0]):
        out[i, 0], out[i, 1] = distort_point(xy[i, 0], xy[i, 1], k1, k2, p1, p2, k3)


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's lens distortion to normalised (undistorted) image coordinates.

    Parameters
    ----------
    xy : ndarray of shape (N, 2)
        Undistorted normalised coordinates ``(X/Z, Y/Z)`` in the camera frame.
    dist : ndarray of shape (5,)
        ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    ndarray of shape (N, 2)
        Distorted normalised coordinates (before the intrinsic matrix).
    """
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    out = np.empty_like(xy)
    _distort_points(xy, k1, k2, p1, p2, k3, out)
    return out


@njit(**_JIT)
def _radial_profile(r, k1, k2, k3, out):
    for i in range(r.shape[0]):
        out[i] = r[i] * radial_factor(r[i] * r[i], k1, k2, k3)


def radial_profile(r: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Distorted radius ``r * radial(r^2)`` of undistorted normalised radii ``r``.

    Parameters
    ----------
    r : ndarray of shape (N,)
        Undistorted normalised radii.
    dist : ndarray of shape (5,)
        ``(k1, k2, p1, p2, k3)`` (the tangential terms do not enter).

    Returns
    -------
    ndarray of shape (N,)
    """
    k1, k2, _, _, k3 = (float(c) for c in dist)
    r = np.ascontiguousarray(np.asarray(r, dtype=np.float64).reshape(-1))
    out = np.empty_like(r)
    _radial_profile(r, k1, k2, k3, out)
    return out


def undistort_normalized(
    xy_d: np.ndarray, dist: np.ndarray, iterations: int = 20, tol: float = 1e-15
) -> np.ndarray:
    """Invert :func:`distort_normalized` by Newton's method.

    Parameters
    ----------
    xy_d : ndarray of shape (N, 2)
        Distorted normalised coordinates.
    dist : ndarray of shape (5,)
        ``(k1, k2, p1, p2, k3)``.
    iterations : int
        Maximum number of Newton steps.
    tol : float
        Stop when every residual is below this (normalised units).

    Returns
    -------
    ndarray of shape (N, 2)
        Undistorted normalised coordinates; NaN where Newton's method did not converge (the
        distortion model folds over there).
    """
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    xy_d = np.ascontiguousarray(np.asarray(xy_d, dtype=np.float64).reshape(-1, 2))
    out = np.empty_like(xy_d)
    _undistort_points(xy_d, k1, k2, p1, p2, k3, int(iterations), float(tol), out)
    return out


@njit(**_JIT)
def _undistort_points(xy_d, k1, k2, p1, p2, k3, iterations, tol, out):
    """Newton's method point by point (compiled; see :func:`undistort_normalized`)."""
    for i in range(xy_d.shape[0]):
        xd, yd = xy_d[i, 0], xy_d[i, 1]
        x, y = xd, yd
        res = np.inf
        for _ in range(iterations):
            ex, ey = distort_point(x, y, k1, k2, p1, p2, k3)
            fx = ex - xd
            fy = ey - yd
            res = max(abs(fx), abs(fy))
            if not res > tol:  # converged (or NaN: stays NaN)
                break
            # Jacobian of distort_point; dradial = d radial / d r2.
            r2 = x * x + y * y
            radial = radial_factor(r2, k1, k2, k3)
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            j11 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
            j12 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
            j21 = j12
            j22 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
            det = j11 * j22 - j12 * j21
            if det == 0.0:
                res = np.nan
                break
            x = x - (j22 * fx - j12 * fy) / det
            y = y - (j11 * fy - j21 * fx) / det
        if res <= 1e-9:
            out[i, 0], out[i, 1] = x, y
        else:
            out[i, 0], out[i, 1] = np.nan, np.nan
