"""Motion blur: how the exposure window is sampled in time.

A frame integrates the scene over the exposure window ``[t - e/2, t + e/2]`` with a box
(global-shutter) weighting. The renderer approximates the integral by the mean of sharp
renders at ``n`` stratified instants (the midpoints of ``n`` equal sub-intervals), choosing
``n`` so that no image point moves more than ``step_px`` between consecutive samples.

Edge pixels are supersampled with ``S`` rays per pixel in total, not per time sample: each time
sample takes a different subset of the ``S`` sub-pixel positions (interleaved space-time
sampling). The subsets are made of point-symmetric pairs and every pair is used equally often
(:func:`interleaved_schedule`), so sub-pixel position and time stay uncorrelated and the blur
extent is unbiased.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["exposure_times", "interleaved_schedule", "time_samples_needed"]


def exposure_times(t_mid: float, exposure: float, n: int) -> np.ndarray:
    """Sample instants of an exposure window.

    Parameters
    ----------
    t_mid : float
        Exposure mid-time, seconds.
    exposure : float
        Exposure time, seconds (>= 0).
    n : int
        Number of samples (>= 1).

    Returns
    -------
    ndarray of shape (n,), seconds
        ``t_mid - e/2 + (k + 1/2) e / n`` for ``k = 0..n-1`` (just ``t_mid`` if ``n == 1``).
    """
    k = np.arange(n, dtype=np.float64)
    return t_mid - 0.5 * exposure + (k + 0.5) * (exposure / n)


def time_samples_needed(displacement_px: float, step_px: float, max_samples: int) -> int:
    """Number of time samples so that consecutive samples move at most ``step_px``.

    Parameters
    ----------
    displacement_px : float
        Largest image displacement of any point of the moving object over the exposure, px.
    step_px : float
        Allowed displacement between samples, px.
    max_samples : int
        Upper bound.

    Returns
    -------
    int in ``1..max_samples``
    """
    if not math.isfinite(displacement_px) or displacement_px <= 0.0:
        return 1
    return int(min(max_samples, max(1, math.ceil(displacement_px / step_px))))


def interleaved_schedule(needed: int, n_subsamples: int, max_samples: int) -> tuple[int, int]:
    """Time samples and subsamples per time sample for interleaved space-time sampling.

    With ``P = n_subsamples / 2`` symmetric pairs: below ``P`` time samples, ``needed`` is
    raised to the next divisor of ``P`` and each time sample uses ``n_subsamples / n_t``
    positions, so all pairs are used equally; from ``P`` on, each time sample uses one pair
    (cycling), which keeps every time sample's subsample centroid at the pixel centre. For an
    odd ``n_subsamples`` (no pairs) every time sample uses all positions.

    Parameters
    ----------
    needed : int
        Time samples required by the motion (see :func:`time_samples_needed`).
    n_subsamples : int
        Sub-pixel positions per pixel, ``S``.
    max_samples : int
        Upper bound on the time samples.

    Returns
    -------
    n_t : int
        Time samples.
    per_t : int
        Subsamples of an edge pixel per time sample.
    """
    needed = max(1, int(needed))
    S = int(n_subsamples)
    if needed == 1 or S % 2:
        return min(needed, max_samples), S
    pairs = S // 2
    n = needed
    while n < pairs and pairs % n:
        n += 1
    n = min(n, max_samples)
    per_t = S // n if n <= pairs and pairs % n == 0 else 2
    return n, per_t
