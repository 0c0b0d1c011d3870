"""Build the camera + vision sensing stage of a scenario (reads the files it names).

Scenario keys (all optional; defaults in brackets):

- ``[camera]``: ``width`` [720], ``height`` [480], ``fps`` [29.97] of the default overhead
  mount (:func:`vision.default_camera`), or ``file``: a camera description TOML for the TRUE
  camera the simulator renders with; ``vision_file``: the description the vision pipeline is
  given (e.g. one written by ``wmrlab calibrate``) [the true camera: perfect calibration];
  ``blackout``: list of ``[t0, t1]`` intervals (s) in which no frame reaches the host (a
  camera or grabber outage; for testing the tracker's coasting and the fail-safe) [none].
- ``[sensor]``: :class:`sim_camera.SensorSpec` fields (exposure, noise, vignetting, JPEG,
  interlacing, drops) [1/60 s exposure, read noise 1.5 DN, shot-noise gain 0.05].
- ``[marker]``: :class:`vision.MarkerSpec` fields of the robot's marker [DICT_4X4_50 id 0,
  0.15 m, 0.12 m above the floor, centred on the axle].
- ``[tracker]``: :class:`vision.tracker.TrackerConfig` fields.
- ``vision_params``: a detector params file (as written by ``wmrlab tune-vision``) [defaults].
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from experiments.errors import ScenarioError, check_number
from sim_camera import Renderer, RobotSpec, Scene, SceneError, SensorSpec
from vision import Camera, MarkerSpec, VisionError, default_camera
from vision.params import DetectorParams
from vision.tracker import TrackerConfig, VisionTracker

CAMERA_KEYS = ("width", "height", "fps", "file", "vision_file", "blackout")


def _construct(cls, table: dict, where: str):
    allowed = {f.name for f in fields(cls)}
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"unknown key {where}.{key!r}, expected one of {sorted(allowed)}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    try:
        return cls(**values)
    except (SceneError, VisionError) as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:  # a value of the wrong type for the field
        raise ScenarioError(f"{where}: invalid value ({exc})") from None


def _read_camera(path, what: str) -> Camera:
    from experiments.cmd_locate import read_camera

    if not isinstance(path, str):
        raise ScenarioError(f"{what} = {path!r} is invalid, expected a file path")
    return read_camera(Path(path), what)


#: Shortest tracker prediction sub-step accepted, s (the control period): shorter ones only
#: multiply the work of every prediction (1e-9 s made a run hang).
MIN_TRACKER_STEP = 1e-3
#: Longest tracker history accepted, s.
MAX_TRACKER_HISTORY = 10.0


def true_camera(camera: dict) -> Camera:
    for key in camera:
        if key not in CAMERA_KEYS:
            raise ScenarioError(f"unknown key camera.{key!r}, expected one of {list(CAMERA_KEYS)}")
    try:
        if camera.get("file"):
            if any(k in camera for k in ("width", "height", "fps")):
                raise ScenarioError("camera: give either file or width/height/fps, not both")
            return _read_camera(camera["file"], "camera.file")
        for key, low, high, integer in (("width", 16, 8192, True), ("height", 16, 8192, True),
                                        ("fps", 0.1, 1000.0, False)):
            if key in camera:
                check_number(camera[key], f"camera.{key}", low, high=high, integer=integer)
        return default_camera(camera.get("width", 720), camera.get("height", 480),
                              camera.get("fps", 29.97))
    except VisionError as exc:
        raise ScenarioError(f"camera: {exc}") from None


def blackouts(camera: dict) -> tuple[tuple[float, float], ...]:
    value = camera.get("blackout", [])
    ok = isinstance(value, list | tuple) and len(value) <= 100 and all(
        isinstance(w, list | tuple) and len(w) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in w)
        and 0 <= w[0] < w[1] for w in value
    )
    if not ok:
        raise ScenarioError(
            f"camera.blackout = {value!r:.80} is invalid, expected a list of at most 100 "
            "[t0, t1] with 0 <= t0 < t1 (s)"
        )
    return tuple((float(a), float(b)) for a, b in value)


def vision_camera(camera: dict, true: Camera) -> Camera:
    if not camera.get("vision_file"):
        return true
    try:
        cam = _read_camera(camera["vision_file"], "camera.vision_file")
    except VisionError as exc:
        raise ScenarioError(f"camera.vision_file: {exc}") from None
    if (cam.width, cam.height) != (true.width, true.height):
        raise ScenarioError(
            f"camera.vision_file is {cam.width}x{cam.height} but the camera renders "
            f"{true.width}x{true.height}"
        )
    return cam


def detector_params(path: str | None) -> DetectorParams:
    if not path:
        return DetectorParams()
    from experiments.cmd_locate import read_params

    try:
        return read_params(Path(path), "vision_params file")
    except VisionError as exc:
        raise ScenarioError(f"vision_params {path!r}: {exc}") from None


def check(scenario) -> None:
    """Validate the camera-related tables without rendering anything."""
    cam = true_camera(scenario.camera)
    vision_camera(scenario.camera, cam)
    blackouts(scenario.camera)
    _construct(SensorSpec, scenario.sensor, "sensor")
    marker = _construct(MarkerSpec, scenario.marker, "marker")
    tracker = _construct(TrackerConfig, scenario.tracker, "tracker")
    if tracker.max_step < MIN_TRACKER_STEP:
        raise ScenarioError(
            f"tracker.max_step = {tracker.max_step!r} s is out of range, expected >= "
            f"{MIN_TRACKER_STEP} s"
        )
    if tracker.history > MAX_TRACKER_HISTORY:
        raise ScenarioError(
            f"tracker.history = {tracker.history!r} s is out of range, expected <= "
            f"{MAX_TRACKER_HISTORY} s"
        )
    from experiments.cmd_locate import check_marker_below

    check_marker_below(cam, marker, "marker.height")
    detector_params(scenario.vision_params)


def resolved(scenario) -> dict:
    """The camera-related tables with every default filled in (for ``config.toml``)."""

    def full(cls, table, where):
        obj = _construct(cls, table, where)
        out = {}
        for f in fields(obj):
            v = getattr(obj, f.name)
            if v is None:
                continue  # TOML has no null: absent means the default (None)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    return {
        "camera": dict(scenario.camera),
        "sensor": full(SensorSpec, scenario.sensor, "sensor"),
        "marker": full(MarkerSpec, scenario.marker, "marker"),
        "tracker": full(TrackerConfig, scenario.tracker, "tracker"),
    }


def build(scenario, rng_camera, rng_vision):
    """The :class:`experiments.sensing.CameraSensing` stage of a scenario."""
    from experiments.sensing import CameraSensing

    cam = true_camera(scenario.camera)
    vcam = vision_camera(scenario.camera, cam)
    sensor = _construct(SensorSpec, scenario.sensor, "sensor")
    marker = _construct(MarkerSpec, scenario.marker, "marker")
    cfg = _construct(TrackerConfig, scenario.tracker, "tracker")
    params = detector_params(scenario.vision_params)
    try:
        renderer = Renderer(cam, Scene(robots=(RobotSpec(marker=marker),)), sensor)
        tracker = VisionTracker(vcam, [marker], params, cfg)
    except (SceneError, VisionError) as exc:
        raise ScenarioError(f"camera setup: {exc}") from None
    return CameraSensing(renderer, tracker, marker.id, scenario.processing, rng_camera,
                         rng_vision, scenario.timing.control_dt, blackouts(scenario.camera))
