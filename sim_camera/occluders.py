"""Thin dark objects lying on a robot's top plate (a cable, a strap, a finger of tape).

An :class:`Occluder` is a flat strip in the robot frame (x forward, y left, metres) from
``start`` to ``end``, ``width`` wide, lying ``lift`` metres above the marker plate. It moves
with the robot, so it is motion-blurred with it. It is drawn over whatever the renderer drew
beneath it (marker paper, black border, plate), which is how a cable lying across the
marker's white quiet zone, or an object clipping one of its corners, looks from above.

Rendering (:func:`draw_occluders`): per exposure time sample the strip's outline (both long
sides sampled along its length, so lens distortion bends it like the real thing) is projected
through the exact camera model and filled on an 8x supersampled canvas of the strip's image
box; the coverage is averaged over the time samples and composited as
``signal * (1 - a) + a * gain * colour``. Using the exposure-averaged image beneath the strip
(rather than the image beneath it at each instant) is an approximation only where the strip
and the surface beneath it move differently in the image, i.e. never for a strip lying on the
robot; at the strip's own blurred edges it mixes the time samples of the surface beneath.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wmrlab.checks import check_number
from wmrlab.sim_camera.errors import SceneError

__all__ = ["Occluder", "draw_occluders"]

# Supersampling of the coverage canvas along each axis (fillPoly's sub-pixel shift is 3 bits).
_SS = 8
_SHIFT = 3
# Points along each long side of a strip's outline.
_OUTLINE_POINTS = 12


def _num(what: str, value: object) -> float:
    return float(check_number(value, f"occluder {what}", error=SceneError))


def _pair(what: str, value: object) -> tuple[float, float]:
    try:
        a, b = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise SceneError(f"occluder {what} must be (forward, left) metres, got {value!r}") from None
    return _num(what, a), _num(what, b)


@dataclass(frozen=True)
class Occluder:
    """A dark strip lying on the robot's top plate.

    Parameters
    ----------
    start, end : tuple of float
        Ends of the strip's centre line in the robot frame ``(forward, left)``, metres.
    width : float
        Strip width, metres (> 0; a cable is 0.01-0.02).
    colour : tuple of float
        BGR colour before lighting, 0..255 (a black cable: about 30).
    lift : float
        Height of the strip above the marker plate, metres (>= 0; about half the cable's
        thickness).
    """

    start: tuple[float, float]
    end: tuple[float, float]
    width: float = 0.015
    colour: tuple[float, float, float] = (30.0, 30.0, 32.0)
    lift: float = 0.005

    def __post_init__(self) -> None:
        s = _pair("start", self.start)
        e = _pair("end", self.end)
        if math.hypot(e[0] - s[0], e[1] - s[1]) <= 0.0:
            raise SceneError(f"occluder start {self.start!r} and end {self.end!r} must differ")
        w = _num("width", self.width)
        if w <= 0.0:
            raise SceneError(f"occluder width = {self.width!r} m must be > 0")
        lift = _num("lift", self.lift)
        if lift < 0.0:
            raise SceneError(f"occluder lift = {self.lift!r} m must be >= 0")
        try:
            c = tuple(float(v) for v in self.colour)
        except (TypeError, ValueError):
            c = ()
        if len(c) != 3 or not all(0.0 <= v <= 255.0 for v in c):
            raise SceneError(f"occluder colour must be a BGR triple in 0..255, got {self.colour!r}")
        object.__setattr__(self, "start", s)
        object.__setattr__(self, "end", e)
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "lift", lift)
        object.__setattr__(self, "colour", c)

    def outline(self) -> np.ndarray:
        """The strip's outline in the robot frame, ndarray of shape (2 * 12, 2), metres."""
        s = np.array(self.start)
        e = np.array(self.end)
        d = (e - s) / np.linalg.norm(e - s)
        n = np.array([-d[1], d[0]]) * (self.width / 2.0)
        f = np.linspace(0.0, 1.0, _OUTLINE_POINTS)[:, None]
        line = s + f * (e - s)
        return np.concatenate([line + n, (line - n)[::-1]], axis=0)


def draw_occluders(
    signal: np.ndarray,
    occluders: tuple[Occluder, ...],
    plate_height: float,
    poses: np.ndarray,
    camera,
    gain: np.ndarray,
    row_parity: int = -1,
) -> tuple[int, int, int, int] | None:
    """Composite a robot's occluders, motion-blurred, into a lit image (in place); the
    ``(v0, v1, u0, u1)`` box of rows and columns drawn into, None if nothing was.

    Parameters
    ----------
    signal : ndarray of shape (H, W, C), float32
        Lit image (DN), modified in place.
    occluders : tuple of Occluder
    plate_height : float
        Height of the robot's top plate (the marker plane) above the floor, metres.
    poses : ndarray of shape (T, 3)
        Robot poses ``(x, y, theta)`` at the T time samples of the exposure.
    camera : wmrlab.vision.camera.Camera
    gain : ndarray of shape (H, W), float32
        Lighting gain applied to the occluder colour.
    row_parity : int
        -1 for every row, 0 or 1 to draw only rows of that parity (one interlaced field).
    """
    if not occluders:
        return None
    H, W = signal.shape[:2]
    C = signal.shape[2]
    box = None
    for occ in occluders:
        local = occ.outline()
        c = np.cos(poses[:, 2])[:, None]
        s = np.sin(poses[:, 2])[:, None]
        X = poses[:, 0:1] + c * local[:, 0] - s * local[:, 1]
        Y = poses[:, 1:2] + s * local[:, 0] + c * local[:, 1]
        Z = np.full_like(X, plate_height + occ.lift)
        px = camera.project(np.stack([X, Y, Z], axis=-1).reshape(-1, 3)).reshape(len(poses), -1, 2)
        ok = np.all(np.isfinite(px), axis=(1, 2))
        if not np.any(ok):
            continue
        px = px[ok]
        u0 = max(0, int(math.floor(px[..., 0].min())) - 1)
        v0 = max(0, int(math.floor(px[..., 1].min())) - 1)
        u1 = min(W, int(math.ceil(px[..., 0].max())) + 2)
        v1 = min(H, int(math.ceil(px[..., 1].max())) + 2)
        if u1 <= u0 or v1 <= v0:
            continue
        acc = np.zeros(((v1 - v0) * _SS, (u1 - u0) * _SS), np.float32)
        canvas = np.zeros_like(acc, dtype=np.uint8)
        for poly in px:
            canvas[:] = 0
            # Pixel (u, v) covers [u - 0.5, u + 0.5]; supersample k of it sits at (k + 0.5) / SS.
            q = (poly - [u0 - 0.5, v0 - 0.5]) * _SS - 0.5
            pts = np.rint(q * (1 << _SHIFT)).astype(np.int32)
            cv2.fillPoly(canvas, [pts], 1, lineType=cv2.LINE_8, shift=_SHIFT)
            acc += canvas
        alpha = cv2.resize(acc, (u1 - u0, v1 - v0), interpolation=cv2.INTER_AREA) / len(px)
        if row_parity >= 0:
            rows = (np.arange(v0, v1) % 2) != row_parity
            alpha[rows] = 0.0
        lit = gain[v0:v1, u0:u1, None] * _colour_row(occ.colour, C)[None, None, :]
        a = alpha[:, :, None]
        patch = signal[v0:v1, u0:u1]
        patch[:] = patch * (1.0 - a) + a * lit
        if box is None:
            box = (v0, v1, u0, u1)
        else:
            box = (min(box[0], v0), max(box[1], v1), min(box[2], u0), max(box[3], u1))
    return box


def _colour_row(bgr: tuple[float, float, float], channels: int) -> np.ndarray:
    if channels == 1:
        b, g, r = bgr
        return np.array([0.114 * b + 0.587 * g + 0.299 * r], np.float32)
    return np.array(bgr, np.float32)
