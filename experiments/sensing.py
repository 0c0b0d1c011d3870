"""Sensing stages: how the host learns the robot's posture.

A sensing stage is polled by the loop once per controller period: ``poll(k, t, x, history)``
(``x`` the true states (N, 5) at t) returns the observations that reach the host during that
period (possibly none), each with ``result()`` giving the :class:`Observation` (a camera's
may still be in the vision step: the loop asks only when it needs the content). Each
:class:`Observation` is stamped with the instant it describes (``t_meas``: the exposure
mid-time for a camera) and the instant it became available (``t_avail``), and can predict the
posture to a later time (latency compensation). ``history`` holds the true plant states of the
periods so far (shape (T + 1, N, 5)) for stages that need them (a camera renders from the
truth); stages that do not set ``needs_history = False``.

:class:`IdealSensing` (the paper's pure simulations) observes the true posture every host
period with no delay. The camera + vision stage plugs in with the same interface.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from experiments import render_worker
from vision.tracker import estimate_from_state, predict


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

    def take_new_frames(self) -> list:
        return []

    def finish(self, history) -> None:
        pass

    def report(self) -> dict:
        return {"kind": self.name}




@dataclass
class FrameRecord:
    """One camera frame as the loop saw it (what ``frames.csv`` and the outputs read).

    Attributes
    ----------
    index : int
        Frame number.
    t : float
        Exposure mid-time, s.
    image : ndarray or None
        The camera image (uint8); handed to observers once, then dropped. None if dropped.
    truth : ndarray of shape (3,)
        True posture at ``t`` (x, y, theta), m and rad.
    found : bool
        The vision step measured the robot's pose in this frame.
    estimate : ndarray of shape (3,) or None
        That measurement (x, y, theta) for the instant ``t``.
    corners_px : ndarray of shape (4, 2) or None
        Detected marker corners, pixels.
    t_available : float
        When the result reached the host (exposure end + processing latency), s.
    status : str
        Tracker status after this frame ("tracking", "coasting", "lost", ...).
    compute_time : float
        Wall time of the vision step (detection, pose, tracking), s.
    dropped : bool
        The frame never reached the host's vision step.
    search : str
        How the marker was searched ("roi", "predicted", "full", or "" when dropped).
    """

    index: int
    t: float
    image: np.ndarray | None
    truth: np.ndarray
    found: bool
    estimate: np.ndarray | None
    corners_px: np.ndarray | None
    t_available: float
    status: str
    compute_time: float
    dropped: bool
    search: str = ""


class _Job:
    """A camera frame on its way through rendering and vision to the host."""

    __slots__ = ("t_avail", "future", "result", "polled")

    def __init__(self, t_avail: float, future):
        self.t_avail = t_avail
        self.future = future
        self.result = None  # (FrameRecord, Observation) once collected
        self.polled = False  # handed to the host


class PendingObservation:
    """A camera frame's observation, due at the host at ``t_avail``: :meth:`result` gives
    it, waiting for the vision step if it is still running."""

    __slots__ = ("_sensing", "_job", "t_avail")

    def __init__(self, sensing: CameraSensing, job: _Job):
        self._sensing = sensing
        self._job = job
        self.t_avail = job.t_avail

    def result(self) -> Observation:
        if self._job.result is None:
            self._sensing._collect_through(self._job)
        return self._job.result[1]


class CameraSensing:
    """The overhead camera and the host's vision pipeline in the loop.

    Frame i is exposed around t_i = t0 + i / fps (t0 = exposure / 2, so the first exposure
    starts at 0). Once the simulation has passed the end of its exposure, the frame is rendered
    from the true trajectory (motion blur over the exposure), the vision tracker processes it
    (stamped with t_i), and the result reaches the host after the processing latency. Each
    frame yields one observation, also a dropped or failed one: the host then learns the
    tracker's coasting estimate, or that the robot is lost (and commands a stop).

    Concurrency (none of it changes a number): frames are rendered in a render process
    (:mod:`experiments.render_worker`, which owns the camera generator) and the vision step
    runs on a worker thread, both in frame order, while the loop simulates on. :meth:`poll`
    hands the host a :class:`PendingObservation` when a frame's result is due; the loop asks
    for its content only when it needs it (when the command made from it reaches the robot),
    so frame i + 1 is rendered while frame i's vision step runs. With
    ``render_process=False`` (or where render processes are not available) the worker
    thread renders too.

    Parameters
    ----------
    renderer : sim_camera.Renderer
        Renders from the TRUE state with the TRUE camera.
    tracker : vision.tracker.VisionTracker
        Built on the camera description vision is given (true or calibrated).
    marker_id : int
        The robot's marker id.
    latency : LatencyModel
    rng_camera, rng_vision : numpy.random.Generator
        Camera noise and drops; processing-latency jitter.
    dt : float
        Controller period of the loop's history, s.
    blackouts : sequence of (t0, t1)
        Intervals (s) in which frames are lost on the way to the host (rendered, then
        discarded, so the camera's random stream does not depend on them).
    render_process : bool
        Render in a render process (default, where available).
    """

    name = "camera"
    needs_history = True

    def __init__(self, renderer, tracker, marker_id: int, latency, rng_camera, rng_vision,
                 dt: float, blackouts=(), render_process: bool = True):
        self.blackouts = tuple(blackouts)
        self.renderer = renderer
        self.tracker = tracker
        self.marker_id = marker_id
        self.latency = latency
        self.rng_camera = rng_camera
        self.rng_vision = rng_vision
        self.dt = dt
        cam = renderer.camera
        sensor = renderer.sensor
        self.period = 1.0 / cam.fps
        self.t0 = sensor.exposure / 2.0
        offsets = sensor.field_offsets(cam.fps)
        # The image is complete when the later field's exposure has ended; the earliest
        # instant it shows is the earlier field's exposure start.
        self.ready_after = max(offsets) + sensor.exposure / 2.0
        self.shows_from = min(offsets) - sensor.exposure / 2.0
        self.next_index = 0
        self.frames: list[FrameRecord] = []
        self._new: list[FrameRecord] = []
        self._next_due = 0.0  # earliest time poll has anything to do, s
        self._jobs: list[_Job] = []  # in frame order, until collected and polled
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="wmrlab-vision")
        self._render = None
        if render_process and render_worker.available():
            try:
                self._render = render_worker.RenderProcess(renderer, rng_camera)
            except OSError:  # no process could be started here: the worker thread renders
                self._render = None

    def next_due(self) -> float:
        """Earliest time (s) at which :meth:`poll` has anything to do."""
        return self._next_due

    def _ready_time(self, i: int) -> float:
        return i * self.period + self.t0 + self.ready_after

    def poll(self, k: int, t: float, x: np.ndarray, history) -> list[PendingObservation]:
        # Called every controller period: the common case (nothing due) returns at once.
        if t + 1e-12 < self._next_due:
            return []
        while self._ready_time(self.next_index) <= t + 1e-12:
            self._submit_frame(k, history)
        due = []
        for job in self._jobs:
            if not job.polled and job.t_avail <= t + 1e-12:
                job.polled = True
                due.append(PendingObservation(self, job))
        self._drop_done()
        self._next_due = min([self._ready_time(self.next_index)]
                             + [j.t_avail for j in self._jobs if not j.polled])
        return due

    def _submit_frame(self, k: int, history) -> None:
        """Start rendering and processing frame ``next_index`` (complete at step k).

        Only history rows <= k are read (copied), which the loop no longer writes.
        Randomness stays in frame order (camera noise where the frame is rendered, latency
        draws here), so runs are repeatable.
        """
        i = self.next_index
        self.next_index += 1
        t_f = i * self.period + self.t0
        pose_at = render_worker.TrueTrajectory.from_history(history, t_f + self.shows_from,
                                                            k, self.dt)
        if self._render is not None:
            self._render.submit(t_f, pose_at)
        future = self._executor.submit(self._process_frame, i, t_f, pose_at)
        compute = future.result()[0].compute_time if self.latency.mode == "measured" else 0.0
        t_avail = t_f + self.ready_after + self.latency.draw(self.rng_vision, compute)
        self._jobs.append(_Job(t_avail, future))

    def _collect_through(self, job: _Job) -> None:
        """Take the results of every outstanding frame up to ``job`` (waiting if needed)."""
        for j in self._jobs:
            if j.result is None:
                record, observation = j.future.result()
                record.t_available = j.t_avail
                observation.t_avail = j.t_avail
                j.result = (record, observation)
                self.frames.append(record)
                self._new.append(record)
            if j is job:
                break

    def _drop_done(self) -> None:
        n = 0
        while n < len(self._jobs) and self._jobs[n].polled and self._jobs[n].result is not None:
            n += 1
        del self._jobs[:n]

    def _process_frame(self, i: int, t_f: float, pose_at) -> tuple[FrameRecord, Observation]:
        """Render frame i (or take it from the render process) and run the vision tracker
        on it (on the worker thread)."""
        if self._render is not None:
            frame = self._render.receive()
        else:
            frame = self.renderer.render(t_f, pose_at, self.rng_camera)
        truth = frame.truth[0].pose.copy()
        measurement, search, compute = None, "", 0.0
        dropped = frame.dropped or any(a <= t_f < b for a, b in self.blackouts)
        if not dropped:
            wall0 = time.perf_counter()
            result = self.tracker.process(frame.image, t_f)
            compute = time.perf_counter() - wall0
            measurement = result.measurements.get(self.marker_id)
            search = result.searches.get(self.marker_id, "")
        tracker = self.tracker.trackers[self.marker_id]
        state, cfg = tracker.state, tracker.config  # a snapshot: FilterState is immutable
        est = estimate_from_state(predict(state, max(t_f, state.t), cfg), cfg)
        found = measurement is not None
        record = FrameRecord(
            index=i, t=t_f, image=None if dropped else frame.image, truth=truth, found=found,
            estimate=None if not found else np.array([measurement.x, measurement.y,
                                                      measurement.theta]),
            corners_px=None if not found else measurement.corners_px.copy(),
            t_available=math.nan, status=est.status, compute_time=compute,
            dropped=dropped, search=search,
        )
        if not est.valid:
            return record, Observation(t_f, math.nan, None)

        def predict_to(t_query, state=state, cfg=cfg):
            e = estimate_from_state(predict(state, max(t_query, state.t), cfg), cfg)
            return e.pose[None, :]

        return record, Observation(t_f, math.nan, est.pose[None, :],
                                   np.array([[est.v, est.omega]]), predict_to)

    def take_new_frames(self) -> list[FrameRecord]:
        """Frames collected since the last call (with their images), for the outputs."""
        new, self._new = self._new, []
        return new

    def finish(self, history) -> None:
        """Collect the frames still in flight at the end of the run and stop the workers."""
        if self._jobs:
            self._collect_through(self._jobs[-1])
        self._jobs.clear()
        self.close()

    def close(self) -> None:
        """Stop the worker thread and hand the render process back (idempotent)."""
        self._executor.shutdown()
        if self._render is not None:
            self._render.close()

    def report(self) -> dict:
        n = len(self.frames)
        found = sum(f.found for f in self.frames)
        return {"kind": self.name, "frames": n, "found": found, "frame_records": self.frames}


def make_sensing(scenario, seeds, rng_for):
    """The sensing stage a scenario asks for (the scenario is validated already).

    ``rng_for(seed, stream)`` gives a run's generator of a named stream.
    """
    if scenario.sensing == "ideal":
        return IdealSensing(scenario.timing.host_every())
    if len(seeds) != 1:
        from experiments.errors import ScenarioError

        raise ScenarioError("camera sensing runs one seed at a time")
    from experiments.vision_setup import build

    return build(scenario, rng_for(seeds[0], "camera"), rng_for(seeds[0], "vision"))
