"""The camera description file: TOML text to and from a :class:`~wmrlab.vision.camera.Camera`.

The file has exactly the keys ``width``, ``height``, ``fps``, ``K`` (3x3 list, pixels),
``dist`` (5 values ``k1, k2, p1, p2, k3``), ``rvec`` (3, radians) and ``tvec`` (3, metres) of
``X_camera = R(rvec) X_field + tvec``; floats are written at full precision (``repr``), so a
camera survives the round trip bit for bit. See ``docs/camera.md``. Text only: reading and
writing the file is the caller's business (the ``wmrlab`` commands do it).
"""

from __future__ import annotations

import tomllib

from wmrlab.vision.camera import CAMERA_KEYS, Camera

__all__ = ["CAMERA_KEYS", "camera_from_toml", "camera_to_toml"]


def _fmt(x: float) -> str:
    return repr(float(x))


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
    K = cam.K
    lines = [
        "# wmrlab camera description (see docs/camera.md).",
        "# Pixels: OpenCV convention. Pose: X_camera = R(rvec) X_field + tvec, metres;",
        "# field frame: origin at the field centre, x along the 3 m side, z up.",
        f"width = {int(cam.width)}",
        f"height = {int(cam.height)}",
        f"fps = {_fmt(cam.fps)}",
        "K = [",
        *(f"    [{_fmt(K[i, 0])}, {_fmt(K[i, 1])}, {_fmt(K[i, 2])}]," for i in range(3)),
        "]",
        "# k1, k2, p1, p2, k3",
        "dist = [" + ", ".join(_fmt(v) for v in cam.dist) + "]",
        "rvec = [" + ", ".join(_fmt(v) for v in cam.rvec) + "]",
        "tvec = [" + ", ".join(_fmt(v) for v in cam.tvec) + "]",
    ]
    return "\n".join(lines) + "\n"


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
    tomllib.TOMLDecodeError
        If the text is not TOML.
    VisionError
        If a key is unknown or missing, or a value is invalid.
    """
    return Camera.from_dict(tomllib.loads(text))
