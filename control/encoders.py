"""Wheel encoders: quantised wheel angles and the velocity the robot's DSP derives from them.

The wheel angles follow from the robot's travelled arc length s and its (continuous) heading
theta: phi_right = (s + R theta) / r, phi_left = (s - R theta) / r. An encoder reports
floor(phi / (2 pi) * counts_per_rev); the robot estimates each wheel's speed from the count
difference over the last ``window`` controller periods (the M method), then nu from the wheels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from wmrlab.control.errors import ControlConfigError
from wmrlab.control.params import RobotParams


@dataclass(frozen=True)
class EncoderSpec:
    """Encoder resolution and velocity-estimation window.

    counts_per_rev : counts per WHEEL revolution (a 500-line quadrature encoder on the motor,
        x4 decoding, behind a 20:1 gearbox gives 40000); 0 means ideal (exact velocity).
    window : controller periods over which counts are differenced (>= 1).
    """

    counts_per_rev: int = 40000
    window: int = 5

    def __post_init__(self) -> None:
        if (
            isinstance(self.counts_per_rev, bool)
            or not isinstance(self.counts_per_rev, int)
            or self.counts_per_rev < 0
        ):
            raise ControlConfigError(
                f"encoder counts_per_rev = {self.counts_per_rev!r} must be an integer >= 0"
            )
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ControlConfigError(f"encoder window = {self.window!r} must be an integer >= 1")

    @property
    def ideal(self) -> bool:
        return self.counts_per_rev == 0


def wheel_counts(
    s: np.ndarray, theta: np.ndarray, spec: EncoderSpec, params: RobotParams
) -> np.ndarray:
    """Encoder counts (right, left) for arc lengths s (N,) m and headings theta (N,) rad."""
    scale = spec.counts_per_rev / (2.0 * math.pi * params.r)
    return np.floor(
        np.stack([(s + params.R * theta) * scale, (s - params.R * theta) * scale], axis=-1)
    )


def velocity_from_counts(
    counts_now: np.ndarray,
    counts_then: np.ndarray,
    span: float,
    spec: EncoderSpec,
    params: RobotParams,
) -> np.ndarray:
    """nu = (v, omega), shape (N, 2), from count differences over ``span`` seconds."""
    wheel = (counts_now - counts_then) * (2.0 * math.pi / spec.counts_per_rev) / span
    wr, wl = wheel[:, 0], wheel[:, 1]
    return np.stack([params.r * (wr + wl) / 2.0, params.r * (wr - wl) / (2.0 * params.R)], axis=-1)


@njit(cache=True)
def encoder_velocity(ring, slot, s, theta, counts_per_rev, R, r, span):
    """Read the encoders at this period and estimate nu (compiled per-period kernel).

    ``ring`` (W + 1, N, 2) holds the counts of the last W + 1 periods; ``slot`` is where this
    period's counts go (the oldest entry, W periods back, is overwritten after being read).
    Returns nu, shape (N, 2), from the count difference over ``span`` = W periods.
    """
    n = s.shape[0]
    w1 = ring.shape[0]
    old = (slot + 1) % w1
    nu = np.empty((n, 2))
    scale = counts_per_rev / (2.0 * math.pi * r)
    to_rad = 2.0 * math.pi / counts_per_rev / span
    for i in range(n):
        cr = math.floor((s[i] + R * theta[i]) * scale)
        cl = math.floor((s[i] - R * theta[i]) * scale)
        ring[slot, i, 0] = cr
        ring[slot, i, 1] = cl
        wr = (cr - ring[old, i, 0]) * to_rad
        wl = (cl - ring[old, i, 1]) * to_rad
        nu[i, 0] = r * (wr + wl) / 2.0
        nu[i, 1] = r * (wr - wl) / (2.0 * R)
    return nu
