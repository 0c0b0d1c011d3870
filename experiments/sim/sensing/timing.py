"""When a camera frame is exposed, complete, and at the host: pure arithmetic, in seconds.

Frame i is exposed around its mid-time t_i = t0 + i / fps, with t0 = exposure / 2 so the first
exposure starts at 0. An interlaced sensor exposes its two fields at offsets from t_i
(``wmrlab.sim_camera.SensorSpec.field_offsets``): the image is complete when the later field's
exposure has ended, ``ready_after`` s after t_i, and the earliest instant it shows is the
earlier field's exposure start, ``shows_from`` s from t_i (negative). The vision result
reaches the host ``latency`` s after the image is complete
(``wmrlab.experiments.config.links.LatencyModel`` draws it).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FrameTiming:
    """The frame clock of one camera (all times in s)."""

    period: float  # 1 / fps
    t0: float  # mid-time of frame 0's exposure
    ready_after: float  # from t_i to the end of the image's exposure
    shows_from: float  # from t_i to the start of the image's exposure (<= 0)

    @classmethod
    def of(cls, fps: float, exposure: float, field_offsets) -> FrameTiming:
        """The clock of a camera at ``fps`` frames/s exposing each field ``exposure`` s at
        ``field_offsets`` s from the frame's mid-time."""
        return cls(
            1.0 / fps,
            exposure / 2.0,
            max(field_offsets) + exposure / 2.0,
            min(field_offsets) - exposure / 2.0,
        )

    def mid_time(self, i: int) -> float:
        """t_i, the instant frame i's measurement describes."""
        return i * self.period + self.t0

    def ready_time(self, i: int) -> float:
        """When frame i's image is complete (the simulation may render it once past)."""
        return i * self.period + self.t0 + self.ready_after

    def first_shown(self, t_mid: float) -> float:
        """The earliest instant a frame of mid-time ``t_mid`` shows."""
        return t_mid + self.shows_from

    def available(self, t_mid: float, latency: float) -> float:
        """When the result of a frame of mid-time ``t_mid`` reaches the host."""
        return t_mid + self.ready_after + latency
