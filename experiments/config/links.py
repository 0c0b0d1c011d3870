"""Timing models of the rig: processing latency and the radio link, seeded.

- :class:`LatencyModel`: how long the host's vision step takes to deliver a pose after the
  exposure ends: ``fixed`` (``mean``), ``jitter`` (``mean`` plus a uniform draw in
  [-jitter, +jitter], never below 0) or ``measured`` (the real compute time of the vision step
  on this machine plus ``mean``: realistic, but runs are then not bit-for-bit repeatable).
- :class:`RadioLink`: a command sent at t arrives at t + latency (+ uniform jitter) unless the
  packet is lost (probability ``loss``); the robot keeps the newest command it received.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmrlab.experiments.errors import ScenarioError, check_number

LATENCY_MODES = ("fixed", "jitter", "measured")


@dataclass(frozen=True)
class LatencyModel:
    """Processing latency of the vision step, seconds (see module docstring)."""

    mode: str = "jitter"
    mean: float = 0.03
    jitter: float = 0.005

    def __post_init__(self) -> None:
        if self.mode not in LATENCY_MODES:
            raise ScenarioError(
                f"processing.mode = {self.mode!r}, expected one of {list(LATENCY_MODES)}"
            )
        check_number(self.mean, "processing.mean", 0.0, 2.0)
        check_number(self.jitter, "processing.jitter", 0.0, 1.0)

    def draw(self, rng: np.random.Generator, compute_time: float) -> float:
        if self.mode == "fixed":
            return self.mean
        if self.mode == "jitter":
            return max(self.mean + rng.uniform(-self.jitter, self.jitter), 0.0)
        return self.mean + compute_time


@dataclass(frozen=True)
class RadioLink:
    """Radio from host to robot: ``latency`` s, uniform ``jitter`` s, packet ``loss`` in [0, 1)."""

    latency: float = 0.01
    jitter: float = 0.002
    loss: float = 0.01

    def __post_init__(self) -> None:
        check_number(self.latency, "radio.latency", 0.0, 2.0)
        check_number(self.jitter, "radio.jitter", 0.0, 1.0)
        check_number(self.loss, "radio.loss", 0.0, 0.99)

    def arrival(self, rng: np.random.Generator, t_sent: float) -> float | None:
        """Arrival time of a packet sent at ``t_sent``, or None if it is lost.

        Two draws per packet whatever the outcome, so the stream stays aligned.
        """
        lost = rng.random() < self.loss
        delay = max(self.latency + rng.uniform(-self.jitter, self.jitter), 0.0)
        return None if lost else t_sent + delay


IDEAL_RADIO = RadioLink(latency=0.0, jitter=0.0, loss=0.0)
