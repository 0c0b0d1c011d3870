"""Build the camera + vision sensing stage of a scenario from its parsed tables.

The tables themselves (``[camera]``, ``[sensor]``, ``[marker]``, ``[tracker]``,
``vision_params``) are typed and checked when the scenario is loaded
(:mod:`wmrlab.experiments.config.vision`); this module only assembles the renderer and the tracker,
so it is the one that imports the renderer.
"""

from __future__ import annotations

from wmrlab.experiments.errors import ScenarioError
from wmrlab.experiments.processes.helper import enabled
from wmrlab.experiments.sim.estimators import build_estimator
from wmrlab.sim_camera import Renderer, RenderQuality, RobotSpec, Scene, SceneError
from wmrlab.vision import VisionError
from wmrlab.vision.tracker import VisionTracker


def parts(scenario):
    """(renderer, tracker) of a camera scenario: the true camera's
    :class:`wmrlab.sim_camera.Renderer` and the vision :class:`wmrlab.vision.tracker.VisionTracker`,
    without the stage around them (no render process, no worker thread)."""
    camera = scenario.camera
    marker = scenario.marker
    try:
        renderer = Renderer(
            camera.true,
            Scene(robots=(RobotSpec(marker=marker),)),
            scenario.sensor,
            RenderQuality(local_blur=enabled("local-blur")),
        )
    except (SceneError, VisionError) as exc:
        raise ScenarioError(f"camera setup: {exc}") from None
    estimator = build_estimator(
        scenario.estimator, camera.vision, [marker], scenario.vision_params.params
    )
    try:
        tracker = VisionTracker(
            camera.vision, [marker], scenario.vision_params.params, scenario.tracker, estimator
        )
    except VisionError as exc:
        raise ScenarioError(f"camera setup: {exc}") from None
    return renderer, tracker


def build(scenario, rng_camera, rng_vision):
    """The :class:`wmrlab.experiments.sim.sensing.CameraSensing` stage of a camera scenario.

    ``rng_camera`` draws the sensor noise and frame drops, ``rng_vision`` the processing
    latencies (both :class:`numpy.random.Generator`).
    """
    from wmrlab.experiments.sim.sensing import CameraSensing

    renderer, tracker = parts(scenario)
    return CameraSensing(
        renderer,
        tracker,
        scenario.marker.id,
        scenario.processing,
        rng_camera,
        rng_vision,
        scenario.timing.control_dt,
        scenario.camera.blackout_intervals(),
    )
