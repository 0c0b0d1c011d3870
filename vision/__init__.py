"""Cameras and markers as geometry, detection, pose, tracking, calibration.

Knows nothing of simulation: everything here must work on a real camera's images.
"""

from vision.calibration import (
    CalibrationResult,
    FloorMarkerPosition,
    calibrate_camera,
    calibrate_extrinsics,
    calibrate_intrinsics,
)
from vision.camera import Camera, default_camera
from vision.camera_file import camera_from_toml, camera_to_toml
from vision.detect import DetectionResult, MarkerDetection, MarkerDetector, detection_stages
from vision.errors import VisionError
from vision.locate import FrameResult, MarkerLocator
from vision.markers import (
    MARKER_FAMILIES,
    MarkerSpec,
    aruco_dictionary,
    dictionary_names,
    marker_cells,
)
from vision.params import DetectorParams, params_from_toml, params_to_toml
from vision.pose import MarkerMeasurement, measure_pose
from vision.targets import (
    BoardSpec,
    FloorMarker,
    default_floor_layout,
    floor_layout_from_toml,
    floor_layout_to_toml,
)
from vision.tracker import PoseEstimate, PoseTracker, TrackerConfig, VisionTracker

__all__ = [
    "MARKER_FAMILIES",
    "Camera",
    "MarkerSpec",
    "VisionError",
    "aruco_dictionary",
    "camera_from_toml",
    "camera_to_toml",
    "default_camera",
    "dictionary_names",
    "marker_cells",
    "BoardSpec",
    "CalibrationResult",
    "DetectionResult",
    "DetectorParams",
    "FloorMarker",
    "FloorMarkerPosition",
    "FrameResult",
    "MarkerDetection",
    "MarkerDetector",
    "MarkerLocator",
    "MarkerMeasurement",
    "PoseEstimate",
    "PoseTracker",
    "TrackerConfig",
    "VisionTracker",
    "calibrate_camera",
    "calibrate_extrinsics",
    "calibrate_intrinsics",
    "default_floor_layout",
    "detection_stages",
    "floor_layout_from_toml",
    "floor_layout_to_toml",
    "measure_pose",
    "params_from_toml",
    "params_to_toml",
]
