"""A simulated overhead camera: renders the true scene and returns ground truth with it.

Builds on :mod:`vision`'s camera model and marker definitions (one source of truth for
projection, distortion, the camera file and the marker frame). Computation only: nothing here
reads or writes files.
"""

import importlib
import sys
import types

from wmrlab.sim_camera.errors import SceneError
from wmrlab.sim_camera.motion import PoseAt, constant_twist, static_poses
from wmrlab.sim_camera.occluders import Occluder
from wmrlab.sim_camera.scene import (
    FieldSpec,
    FloorMarker,
    RobotAppearance,
    RobotSpec,
    Scene,
    check_field_in_view,
    default_floor_markers,
    default_scene,
)
from wmrlab.sim_camera.sensor import SensorSpec

__all__ = [
    "CalibrationViews",
    "FieldSpec",
    "FloorMarker",
    "Frame",
    "Occluder",
    "PoseAt",
    "RenderQuality",
    "Renderer",
    "RobotAppearance",
    "RobotSpec",
    "RobotTruth",
    "Scene",
    "SceneError",
    "SensorSpec",
    "calibration_views",
    "check_field_in_view",
    "constant_twist",
    "default_floor_markers",
    "default_scene",
    "random_board_poses",
    "static_poses",
]

# The renderer and the calibration views built on it load on first use (PEP 562), so code that
# only needs the specs (a scenario's [sensor] table is a SensorSpec) does not import them.
_LAZY = {
    **dict.fromkeys(
        ("Frame", "Renderer", "RenderQuality", "RobotTruth"), "wmrlab.sim_camera.render"
    ),
    **dict.fromkeys(
        ("CalibrationViews", "calibration_views", "random_board_poses"),
        "wmrlab.sim_camera.calibration_views",
    ),
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sim_camera' has no attribute {name!r}")


class _Package(types.ModuleType):
    # Importing the submodule wmrlab.sim_camera.calibration_views binds it on the package, over the
    # function of the same name: keep the function there, as the eager import always did.
    def __setattr__(self, name, value):
        if name == "calibration_views" and isinstance(value, types.ModuleType):
            value = value.calibration_views
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
