"""Cameras and markers as geometry, detection, pose, tracking, calibration.

Knows nothing of simulation: everything here must work on a real camera's images.

Modules, by layer:

- geometry (no OpenCV detection): :mod:`vision.rotations`, :mod:`vision.lens` (the distortion
  model), :mod:`vision.camera` (:class:`Camera`, the default mount), :mod:`vision.camera_file`
  (the TOML description), :mod:`vision.markers` (dictionaries, the marker frame),
  :mod:`vision.targets` (the ChArUco board, the floor markers and their layout file);
- measurement: :mod:`vision.detect`, :mod:`vision.robust`, :mod:`vision.edges`,
  :mod:`vision.pose`, :mod:`vision.locate`, :mod:`vision.params` (detector settings);
- estimation: :mod:`vision.ekf` (the pose filter), :mod:`vision.tracker`;
- :mod:`vision.calibration` (intrinsics from board views, pose from the floor markers).

The names below are imported on first use, so ``import vision.camera`` (the simulator does)
loads the geometry only, not detection or calibration.
"""

from __future__ import annotations

import importlib
from typing import Any

# Public name -> the module defining it.
_EXPORTS = {
    "MARKER_FAMILIES": "vision.markers",
    "MarkerSpec": "vision.markers",
    "aruco_dictionary": "vision.markers",
    "dictionary_names": "vision.markers",
    "marker_cells": "vision.markers",
    "Camera": "vision.camera",
    "default_camera": "vision.camera",
    "camera_from_toml": "vision.camera_file",
    "camera_to_toml": "vision.camera_file",
    "VisionError": "vision.errors",
    "BoardSpec": "vision.targets",
    "FloorMarker": "vision.targets",
    "default_floor_layout": "vision.targets",
    "floor_layout_from_toml": "vision.targets",
    "floor_layout_to_toml": "vision.targets",
    "CalibrationResult": "vision.calibration",
    "FloorMarkerPosition": "vision.calibration",
    "calibrate_camera": "vision.calibration",
    "calibrate_extrinsics": "vision.calibration",
    "calibrate_intrinsics": "vision.calibration",
    "DetectionResult": "vision.detect",
    "MarkerDetection": "vision.detect",
    "MarkerDetector": "vision.detect",
    "detection_stages": "vision.detect",
    "FrameResult": "vision.locate",
    "MarkerLocator": "vision.locate",
    "DetectorParams": "vision.params",
    "params_from_toml": "vision.params",
    "params_to_toml": "vision.params",
    "MarkerMeasurement": "vision.pose",
    "measure_pose": "vision.pose",
    "PoseEstimate": "vision.ekf",
    "TrackerConfig": "vision.ekf",
    "PoseTracker": "vision.tracker",
    "VisionTracker": "vision.tracker",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        try:  # a submodule, e.g. ``vision.calibration`` after a bare ``import vision``
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
