"""Sensing stages: how the host learns the robot's posture.

A sensing stage is polled by the loop once per controller period: ``poll(k, t, x, history)``
(``x`` the true states (N, 5) at t) returns the observations that reach the host during that
period (possibly none). Each
:class:`Observation` is stamped with the instant it describes (``t_meas``: the exposure
mid-time for a camera) and the instant it became available (``t_avail``), and can predict the
posture to a later time (latency compensation). ``history`` holds the true plant states of the
periods so far (shape (T + 1, N, 5)) for stages that need them (a camera renders from the
truth); stages that do not set ``needs_history = False``.

:class:`IdealSensing` (the paper's pure simulations) observes the true posture every host
period with no delay. The camera + vision stage plugs in with the same interface.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Observation:
    """What reaches the host: a posture estimate of N runs.

    Attributes
    ----------
    t_meas : float
        Instant the estimate describes, s.
    t_avail : float
        Instant it reached the host, s.
    pose : ndarray of shape (N, 3) or None
        Estimated posture at ``t_meas``; None when the robot is lost.
    nu : ndarray of shape (N, 2) or None
        Velocity estimate at ``t_meas`` if the stage has one.
    predict : callable(t) -> ndarray (N, 3), optional
        Posture predicted to time t; by default the pose itself (no motion model).
    """

    t_meas: float
    t_avail: float
    pose: np.ndarray | None
    nu: np.ndarray | None = None
    predict: Callable[[float], np.ndarray] | None = None

    @property
    def lost(self) -> bool:
        return self.pose is None

    def pose_at(self, t: float) -> np.ndarray:
        if self.predict is None or t == self.t_meas:
            return self.pose
        return self.predict(t)


class IdealSensing:
    """Exact, instantaneous pose and velocity feedback every ``host_every`` periods."""

    name = "ideal"
    needs_history = False

    def __init__(self, host_every: int = 1):
        self.host_every = host_every

    def poll(self, k: int, t: float, x: np.ndarray, history) -> list[Observation]:
        if k % self.host_every:
            return []
        return [Observation(t, t, x[:, :3].copy(), x[:, 3:5].copy())]

    def finish(self, history) -> None:
        pass

    def report(self) -> dict:
        return {"kind": self.name}


def make_sensing(scenario, seeds, observers=()):
    """The sensing stage a scenario asks for (validated by the scenario already)."""
    if scenario.sensing == "ideal":
        return IdealSensing(scenario.timing.host_every())
    raise ValueError(f"unknown sensing {scenario.sensing!r}")
