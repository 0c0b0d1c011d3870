"""Build the camera + vision sensing stage of a scenario from its parsed tables.

The tables themselves (``[camera]``, ``[sensor]``, ``[marker]``, ``[tracker]``,
``vision_params``) are typed and checked when the scenario is loaded
(:mod:`wmrlab.experiments.config.vision`); this module only assembles the renderer and the tracker,
so it is the one that imports the renderer.
"""

from __future__ import annotations

from wmrlab.experiments.errors import ScenarioError
from wmrlab.experiments.registry import ESTIMATORS, PluginError
from wmrlab.sim_camera import Renderer, RobotSpec, Scene, SceneError
from wmrlab.vision import VisionError
from wmrlab.vision.tracker import VisionTracker


def parts(scenario):
    """(renderer, tracker) of a camera scenario: the true camera's
    :class:`wmrlab.sim_camera.Renderer` and the vision :class:`wmrlab.vision.tracker.VisionTracker`,
    without the stage around them (no render process, no worker thread)."""
    camera = scenario.camera
    marker = scenario.marker
    try:
        renderer = Renderer(camera.true, Scene(robots=(RobotSpec(marker=marker),)), scenario.sensor)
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


def build_estimator(config, camera, markers, params):
    """The pose estimator ``config`` (an EstimatorConfig) names, built for this camera and
    these markers; PluginError (one line) if its factory fails or what it builds has no
    ``estimate`` method."""
    factory = ESTIMATORS.get(config.name)
    try:
        estimator = factory(camera, list(markers), params, config.options_dict())
    except (ScenarioError, VisionError) as exc:
        raise ScenarioError(f"estimator {config.name!r}: {exc}") from None
    except Exception as exc:  # noqa: BLE001  (a plugin's factory: its error, in one line)
        raise PluginError(
            f"estimator {config.name!r} could not be built: {type(exc).__name__}: {exc}"
        ) from None
    if not callable(getattr(estimator, "estimate", None)):
        raise PluginError(
            f"estimator {config.name!r} built {type(estimator).__name__}, which has no "
            "estimate(image, t, predictions) method"
        )
    return GuardedEstimator(estimator, config.name)


class GuardedEstimator:
    """An estimator whose failures end the run as an error naming it: what it raises, or a
    measurement it returns without a finite pose or with an invalid covariance, becomes a
    :class:`~wmrlab.experiments.sim.faults.PartFault` (stamped with the image's time).
    Everything else is the estimator's own (attributes are read through)."""

    def __init__(self, estimator, name: str):
        self.inner, self.name = estimator, name

    def __getattr__(self, attr):
        return getattr(self.inner, attr)

    def estimate(self, image, t, predictions):
        from wmrlab.experiments.sim.faults import PartFault
        from wmrlab.vision.estimator import checked_covariance, checked_pose

        try:
            result = self.inner.estimate(image, t, predictions)
            measurements = getattr(result, "measurements", None)
            if not isinstance(measurements, dict):
                raise VisionError(
                    f"returned {type(result).__name__}, expected an object with a "
                    "'measurements' dict (marker id -> measurement)"
                )
            for marker_id, meas in measurements.items():
                checked_pose(meas)
                if getattr(meas, "covariance", None) is not None:
                    checked_covariance(meas.covariance, marker_id)
        except Exception as exc:  # noqa: BLE001  (the run ends, recording what happened)
            raise PartFault("estimator", self.name, "estimate", float(t or 0.0), exc) from exc
        return result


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
