"""Rotations: rotation vectors (Rodrigues) and rotation matrices, as OpenCV defines them.

A rotation vector is the rotation axis times the angle, radians; ``rodrigues`` and
``rotation_to_rvec`` agree with ``cv2.Rodrigues`` in both directions.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["axis_rotation", "rodrigues", "rotation_to_rvec"]


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis times angle), as ``cv2.Rodrigues``.

    Parameters
    ----------
    rvec : ndarray of shape (3,), radians

    Returns
    -------
    ndarray of shape (3, 3)
    """
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    theta = math.sqrt(float(r @ r))
    if theta < 1e-12:
        kx = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        return np.eye(3) + kx
    k = r / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx)


def rotation_to_rvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, radians) of a rotation matrix, as ``cv2.Rodrigues``.

    Parameters
    ----------
    R : ndarray of shape (3, 3), orthonormal with determinant +1

    Returns
    -------
    ndarray of shape (3,)
    """
    R = np.asarray(R, dtype=np.float64)
    cos_t = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    theta = math.acos(cos_t)
    if theta < 1e-12:
        return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if math.pi - theta < 1e-6:
        # Near 180 degrees the antisymmetric part vanishes: use the symmetric part.
        M = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(M), 0.0, None))
        i = int(np.argmax(axis))
        axis = M[i] / axis[i]
        axis /= np.linalg.norm(axis)
        return axis * theta
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * (theta / (2.0 * math.sin(theta)))


def axis_rotation(axis: int, deg: float) -> np.ndarray:
    """Rotation about one coordinate axis (0 = x, 1 = y, 2 = z) by ``deg`` degrees
    (right-handed), ndarray of shape (3, 3)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R
