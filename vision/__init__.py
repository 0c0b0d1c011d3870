"""Cameras and markers as geometry, detection, pose, tracking, calibration.

Knows nothing of simulation: everything here must work on a real camera's images.
"""

from vision.camera import Camera, camera_from_toml, camera_to_toml, default_camera
from vision.errors import VisionError
from vision.markers import MarkerSpec, aruco_dictionary, dictionary_names, marker_cells

__all__ = [
    "Camera",
    "MarkerSpec",
    "VisionError",
    "aruco_dictionary",
    "camera_from_toml",
    "camera_to_toml",
    "default_camera",
    "dictionary_names",
    "marker_cells",
]
