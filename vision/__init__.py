"""Cameras and markers as geometry, detection, pose, tracking, calibration.

Knows nothing of simulation: everything here must work on a real camera's images.

Modules, by layer:

- geometry (no OpenCV detection): :mod:`wmrlab.vision.rotations`, :mod:`wmrlab.vision.lens` (the
  distortion model), :mod:`wmrlab.vision.camera` (:class:`Camera`, the default mount),
  :mod:`wmrlab.vision.camera_file` (the TOML description), :mod:`wmrlab.vision.markers`
  (dictionaries, the marker frame), :mod:`wmrlab.vision.targets` (the ChArUco board, the floor
  markers and their layout file);
- measurement: :mod:`wmrlab.vision.detect`, :mod:`wmrlab.vision.robust`, :mod:`wmrlab.vision.edges`,
  :mod:`wmrlab.vision.pose`, :mod:`wmrlab.vision.locate`, :mod:`wmrlab.vision.params` (detector
  settings);
- estimation: :mod:`wmrlab.vision.ekf` (the pose filter), :mod:`wmrlab.vision.tracker`;
- :mod:`wmrlab.vision.calibration` (intrinsics from board views, pose from the floor markers).

The names below are imported on first use, so ``import wmrlab.vision.camera`` (the simulator does)
loads the geometry only, not detection or calibration.
"""

from __future__ import annotations

import importlib
from typing import Any

# Public name -> the module defining it.
_EXPORTS = {
    "MARKER_FAMILIES": "wmrlab.vision.markers",
    "MarkerSpec": "wmrlab.vision.markers",
    "aruco_dictionary": "wmrlab.vision.markers",
    "dictionary_names": "wmrlab.vision.markers",
    "marker_cells": "wmrlab.vision.markers",
    "Camera": "wmrlab.vision.camera",
    "default_camera": "wmrlab.vision.camera",
    "camera_from_toml": "wmrlab.vision.camera_file",
    "camera_to_toml": "wmrlab.vision.camera_file",
    "VisionError": "wmrlab.vision.errors",
    "BoardSpec": "wmrlab.vision.targets",
    "FloorMarker": "wmrlab.vision.targets",
    "default_floor_layout": "wmrlab.vision.targets",
    "floor_layout_from_toml": "wmrlab.vision.targets",
    "floor_layout_to_toml": "wmrlab.vision.targets",
    "CalibrationResult": "wmrlab.vision.calibration",
    "calibrate_camera": "wmrlab.vision.calibration",
    "calibrate_extrinsics": "wmrlab.vision.calibration",
    "calibrate_intrinsics": "wmrlab.vision.calibration",
    "DetectionResult": "wmrlab.vision.detect",
    "MarkerDetection": "wmrlab.vision.detect",
    "MarkerDetector": "wmrlab.vision.detect",
    "detection_stages": "wmrlab.vision.detect",
    "FrameResult": "wmrlab.vision.locate",
    "MarkerLocator": "wmrlab.vision.locate",
    "DetectorParams": "wmrlab.vision.params",
    "params_from_toml": "wmrlab.vision.params",
    "params_to_toml": "wmrlab.vision.params",
    "MarkerMeasurement": "wmrlab.vision.pose",
    "measure_pose": "wmrlab.vision.pose",
    "PoseEstimate": "wmrlab.vision.ekf",
    "TrackerConfig": "wmrlab.vision.ekf",
    "PoseTracker": "wmrlab.vision.tracker",
    "VisionTracker": "wmrlab.vision.tracker",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        try:  # a submodule, e.g. ``wmrlab.vision.calibration`` after a bare ``import vision``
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
