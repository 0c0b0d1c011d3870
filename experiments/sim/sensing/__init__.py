"""Sensing stages: how the host learns the robot's posture.

A sensing stage (:class:`SensingStage`) is polled by the loop at the periods its schedule
stops at: ``poll(k, t, x, history)`` (``x`` the true states (N, 5) at t) returns the
observations that reach the host during that period (possibly none), each with ``result()``
giving the :class:`Observation` (a camera's may still be in the vision step: the loop asks
only when it needs the content). Each :class:`Observation` is stamped with the instant it
describes (``t_meas``: the exposure mid-time for a camera) and the instant it became
available (``t_avail``), and can predict the posture to a later time (latency compensation).
``history`` holds the true plant states of the periods so far (shape (T + 1, N, 5)) for
stages that need them (a camera renders from the truth); stages that do not set
``needs_history = False``.

- :class:`IdealSensing` (the paper's pure simulations, ``stage.py``) observes the true posture
  every host period with no delay.
- :class:`CameraSensing` (``camera.py``) is the overhead camera and the host's vision
  pipeline: its frame clock is :class:`FrameTiming` (``timing.py``, pure arithmetic), the
  work on each frame (render process, vision thread) :class:`FramePipeline` (``pipeline.py``).
"""

from wmrlab.experiments.sim.sensing.camera import CameraSensing, PendingObservation
from wmrlab.experiments.sim.sensing.pipeline import FramePipeline, FrameRecord
from wmrlab.experiments.sim.sensing.stage import IdealSensing, Observation, Pending, SensingStage
from wmrlab.experiments.sim.sensing.timing import FrameTiming

__all__ = [
    "CameraSensing",
    "FramePipeline",
    "FrameRecord",
    "FrameTiming",
    "IdealSensing",
    "Observation",
    "Pending",
    "PendingObservation",
    "SensingStage",
]
