"""``wmrlab locate``: the robot's pose in still images.

    wmrlab locate IMAGE... --camera CAMERA.toml [--marker-dict NAME] [--marker-id N]
                  [--marker-size M] [--marker-height H] [--marker-offset FWD LEFT]
                  [--params FILE] [--json]

With ``--json`` prints one JSON object per line per image::

    {"image": PATH, "found": true, "x": ..., "y": ..., "theta": ..., "corners_px": [[u, v], ...]}

(metres, radians, field frame; corners in pixels, ArUco order), or ``{"image": PATH, "found":
false}``. Without ``--json`` prints one readable line per image. The camera file, params file
and every image path are checked before the first line is printed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2

from vision.camera import camera_from_toml
from vision.errors import VisionError
from vision.locate import MarkerLocator
from vision.markers import MARKER_FAMILIES, MarkerSpec
from vision.params import DetectorParams, params_from_toml


def register(sub) -> None:
    p = sub.add_parser("locate", help="measure the robot's pose in images")
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="image files")
    p.add_argument("--camera", type=Path, required=True, help="camera description (TOML)")
    add_marker_arguments(p)
    p.add_argument("--params", type=Path, help="detector settings file (from tune-vision)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=run)


def add_marker_arguments(p) -> None:
    """The marker options shared by locate, render and tune-vision (defaults: MarkerSpec's)."""
    m = MarkerSpec()
    p.add_argument("--marker-dict", default=m.dictionary,
                   help=f"marker dictionary: {', '.join(MARKER_FAMILIES)} (tested), or any "
                   "OpenCV DICT_... name")
    p.add_argument("--marker-id", type=int, default=m.id, help="marker id")
    p.add_argument("--marker-size", type=float, default=m.size,
                   help="black square side, metres")
    p.add_argument("--marker-height", type=float, default=m.height,
                   help="marker plane above the floor, metres")
    p.add_argument("--marker-offset", type=float, nargs=2, default=(0.0, 0.0),
                   metavar=("FWD", "LEFT"),
                   help="marker centre from the axle midpoint, robot frame, metres")


def marker_from_args(args) -> MarkerSpec:
    return MarkerSpec(
        dictionary=args.marker_dict, id=args.marker_id, size=args.marker_size,
        height=args.marker_height, offset=tuple(args.marker_offset),
    )


def read_params(path: Path | None) -> DetectorParams:
    """Detector settings from a params file, or the defaults."""
    if path is None:
        return DetectorParams()
    try:
        return params_from_toml(path.read_text())
    except VisionError as exc:
        raise VisionError(f"{path}: {exc}") from exc


def read_camera(path: Path):
    try:
        return camera_from_toml(path.read_text())
    except VisionError as exc:
        raise VisionError(f"{path}: {exc}") from exc


def read_image(path: Path):
    """An image file as an array (grey or BGR), or OSError."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise OSError(f"cannot read image {path} (missing or not an image format OpenCV reads)")
    return image


def run(args) -> int:
    camera = read_camera(args.camera)
    marker = marker_from_args(args)
    params = read_params(args.params)
    for path in args.images:
        if not path.is_file():
            raise OSError(f"image {path} does not exist or is not a file")
    locator = MarkerLocator(camera, [marker], params)
    for path in args.images:
        image = read_image(path)
        result = locator.locate(image)
        meas = result.measurements.get(marker.id)
        if args.json:
            record = {"image": str(path), "found": meas is not None}
            if meas is not None:
                record.update(
                    x=meas.x, y=meas.y, theta=meas.theta,
                    corners_px=[[float(u), float(v)] for u, v in meas.corners_px],
                )
            print(json.dumps(record), flush=True)
        elif meas is None:
            print(f"{path}: not found", flush=True)
        else:
            print(
                f"{path}: x = {meas.x:.4f} m, y = {meas.y:.4f} m, theta = "
                f"{meas.theta:.4f} rad ({math.degrees(meas.theta):.2f} deg), residual "
                f"{meas.residual_px:.2f} px, side {meas.side_px:.1f} px",
                flush=True,
            )
    return 0
