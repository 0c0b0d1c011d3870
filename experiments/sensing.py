"""Sensing stages: how the host learns the robot's posture.

A sensing stage answers ``measure(t, x)`` with the posture the host controller sees at host time
``t`` for true plant states ``x`` (N, 5). :class:`IdealSensing` (the paper's pure simulations)
returns the true posture at that instant; the camera + vision stage of the closed-loop
experiment plugs in here with the same call.
"""

from __future__ import annotations

import numpy as np


class IdealSensing:
    """Exact, instantaneous pose feedback."""

    name = "ideal"

    def measure(self, t: float, x: np.ndarray) -> np.ndarray:
        """Posture (x, y, theta) of each run at time t, shape (N, 3), field frame."""
        return x[:, :3].copy()


def make_sensing(name: str):
    if name == "ideal":
        return IdealSensing()
    raise ValueError(f"unknown sensing {name!r}")  # validated earlier by the scenario
