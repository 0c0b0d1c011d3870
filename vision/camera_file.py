"""The camera description file: TOML text to and from a :class:`~wmrlab.vision.camera.Camera`.

The file has exactly the keys ``width``, ``height``, ``fps``, ``K`` (3x3 list, pixels),
``dist`` (5 values ``k1, k2, p1, p2, k3``), ``rvec`` (3, radians) and ``tvec`` (3, metres) of
``X_camera = R(rvec) X_field + tvec``; floats are written at full precision (tomli-w writes
``repr``), so a camera survives the round trip bit for bit. See ``docs/camera.md``. Text
only: reading and writing the file is the caller's business (the ``wmrlab`` commands do it).
"""

from __future__ import annotations

import tomli_w

from wmrlab.checks import parse_toml
from wmrlab.vision.camera import CAMERA_KEYS, Camera
from wmrlab.vision.errors import VisionError

__all__ = ["CAMERA_KEYS", "camera_from_toml", "camera_to_toml"]


def camera_to_toml(cam: Camera) -> str:
    """Camera description file text (TOML), floats at full precision.

    Parameters
    ----------
    cam : Camera

    Returns
    -------
    str
        TOML text readable by :func:`camera_from_toml`.
    """
    header = (
        "# wmrlab camera description (see docs/camera.md).\n"
        "# Pixels: OpenCV convention. Pose: X_camera = R(rvec) X_field + tvec, metres;\n"
        "# field frame: origin at the field centre, x along the 3 m side, z up.\n"
        "# dist: k1, k2, p1, p2, k3.\n"
    )
    return header + tomli_w.dumps(cam.to_dict())


def camera_from_toml(text: str) -> Camera:
    """Parse a camera description file.

    Parameters
    ----------
    text : str
        TOML text with exactly the keys ``width, height, fps, K, dist, rvec, tvec``.

    Returns
    -------
    Camera

    Raises
    ------
    VisionError
        If the text is not TOML, a key is unknown or missing, or a value is invalid.
    """
    return Camera.from_dict(parse_toml(text, "camera description", VisionError))
