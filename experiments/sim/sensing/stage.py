"""The interface of a sensing stage, what it hands the host, and the ideal stage.

Times are simulated seconds; postures (x, y, theta) are in the field frame (m, rad) and
velocities (v, omega) in m/s, rad/s, one row per run (N rows).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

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
        Velocity estimate at ``t_meas`` (required unless lost: the host's analytic command
        rate uses it).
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

    def result(self) -> Observation:
        """The observation itself (a camera's may be pending: see PendingObservation)."""
        return self

    def pose_at(self, t: float) -> np.ndarray:
        if self.predict is None or t == self.t_meas:
            return self.pose
        return self.predict(t)


@runtime_checkable
class Pending(Protocol):
    """An observation as :meth:`SensingStage.poll` hands it over: its content may still be
    being computed; :meth:`result` waits for it."""

    def result(self) -> Observation: ...


@runtime_checkable
class SensingStage(Protocol):
    """How the host learns the robot's posture, as the loop drives it.

    Attributes
    ----------
    name : str
        The scenario's ``sensing`` value ("ideal", "camera").
    needs_history : bool
        Whether :meth:`poll` reads ``history``, the true plant states of the periods so far
        (T + 1, N, 5) (a camera renders from them); the loop keeps it only then.
    """

    name: str
    needs_history: bool

    def poll(self, k: int, t: float, x: np.ndarray, history) -> list[Pending]:
        """Period k at t = k dt (s), true states ``x`` (N, 5): the observations that reach
        the host in this period (possibly none)."""

    def next_due(self) -> float:
        """Earliest time (s) at which :meth:`poll` has anything to do; the loop runs the
        periods before it in one compiled call (0: poll every period)."""

    def take_new_frames(self) -> list:
        """Records for the outputs produced since the last call (camera frames), or []."""

    def finish(self, history) -> None:
        """The run's periods are done (``history`` complete, or None): collect what is in
        flight."""

    def close(self) -> None:
        """Release workers and processes (idempotent; also after an error)."""

    def report(self) -> dict:
        """What the metrics say about the stage (``kind`` and stage-specific counts)."""


class IdealSensing:
    """Exact, instantaneous pose and velocity feedback every ``host_every`` periods.

    The loop runs an ideal-sensing run in compiled code (``wmrlab.experiments.sim.step.ideal_run``)
    that does what :meth:`poll` says, so a pure simulation does not return to Python at
    every host period.
    """

    name = "ideal"
    needs_history = False

    def __init__(self, host_every: int = 1):
        self.host_every = host_every

    def poll(self, k: int, t: float, x: np.ndarray, history) -> list[Observation]:
        if k % self.host_every:
            return []
        return [Observation(t, t, x[:, :3].copy(), x[:, 3:5].copy())]

    def next_due(self) -> float:
        return 0.0  # polled every period (cheap)

    def take_new_frames(self) -> list:
        return []

    def finish(self, history) -> None:
        pass

    def close(self) -> None:
        pass

    def report(self) -> dict:
        return {"kind": self.name}
