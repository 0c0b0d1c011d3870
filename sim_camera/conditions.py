"""Named hard imaging conditions for testing and benchmarking marker detection.

Each condition is a recipe for a renderer (scene with one robot, sensor) and a seeded sampler
of the robot's motion, so the project's tests and ``benchmarks/vision.py`` render the same kind
of frames:

- ``clean``: static, 1/60 s exposure, default sensor noise.
- ``fast``: 1 m/s with a turn rate uniform in +-2 rad/s under a 1/30 s exposure (about 7 px of
  smear at the default camera).
- ``dim``: every scene colour at 35 % (paper about 82 DN, ink about 8 DN), same noise.
- ``gradient``: lighting falling by 45 % across the image width and 35 % across its height
  from the centre (gains 0.55..1.45).
- ``jpeg``: JPEG quality 35.
- ``cable``: a dark cable 1-2 cm wide lying across the marker's white quiet zone along one
  side, its near edge 4-18 mm outside the black border (it touches the border's outer contour
  in the thresholded image but hides no bit).
- ``corner``: a dark object 1-2 cm wide lying across one marker corner (covering up to 1 cm of
  the corner along the diagonal).
- ``image_corners``: the robot near a field corner, where the lens distortion is largest.

Units: metres, radians, seconds; robot poses in the field frame.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wmrlab.sim_camera.errors import SceneError
from wmrlab.sim_camera.motion import PoseAt, constant_twist, static_poses
from wmrlab.sim_camera.occluders import Occluder
from wmrlab.sim_camera.scene import FieldSpec, RobotAppearance, RobotSpec, Scene
from wmrlab.sim_camera.sensor import SensorSpec
from wmrlab.vision.markers import MarkerSpec

__all__ = ["CONDITIONS", "ConditionSample", "condition_sample"]

CONDITIONS = ("clean", "fast", "dim", "gradient", "jpeg", "cable", "corner", "image_corners")

_DIM = 0.35


@dataclass(frozen=True)
class ConditionSample:
    """One random instance of a condition.

    Attributes
    ----------
    scene : Scene
        One robot (id 0) carrying ``marker``, with any occluders.
    sensor : SensorSpec
    motion : PoseAt
        The robot's true motion; render at ``t = 0``.
    speed, omega : float
        Its linear (m/s) and angular (rad/s) velocity.
    """

    scene: Scene
    sensor: SensorSpec
    motion: PoseAt
    speed: float
    omega: float


def _scaled(colour, k):
    return tuple(k * c for c in colour)


def _dim_field(k: float) -> FieldSpec:
    f = FieldSpec()
    names = (
        "floor_colour",
        "line_colour",
        "boundary_colour",
        "surround_colour",
        "marker_paper_colour",
        "marker_ink_colour",
    )
    return dataclasses.replace(f, **{n: _scaled(getattr(f, n), k) for n in names})


def _dim_appearance(k: float) -> RobotAppearance:
    a = RobotAppearance()
    names = ("plate_colour", "side_colour", "wheel_colour", "paper_colour", "ink_colour")
    return dataclasses.replace(a, **{n: _scaled(getattr(a, n), k) for n in names})


def _cable(marker: MarkerSpec, rng: np.random.Generator) -> Occluder:
    """A cable along one side, near edge 4-18 mm outside the border, in the robot frame."""
    half = marker.size / 2
    width = float(rng.uniform(0.010, 0.020))
    near = rng.uniform(0.004, 0.018, size=2)  # near-edge distance at the two ends
    side = int(rng.integers(4))
    reach = half + 0.03
    t = np.array([-reach, reach])
    d = half + near + width / 2  # centre-line distance from the marker centre
    ang = side * math.pi / 2
    normal = np.array([math.cos(ang), math.sin(ang)])
    tangent = np.array([-normal[1], normal[0]])
    ends = [d[i] * normal + t[i] * tangent + np.array(marker.offset) for i in range(2)]
    return Occluder(tuple(ends[0]), tuple(ends[1]), width)


def _corner_clip(marker: MarkerSpec, rng: np.random.Generator) -> Occluder:
    """A short dark strip across one marker corner, in the robot frame."""
    half = marker.size / 2
    width = float(rng.uniform(0.010, 0.020))
    k = int(rng.integers(4))
    diag = np.array([(-1, 1), (1, 1), (1, -1), (-1, -1)][k], float) / math.sqrt(2)
    # Centre on the diagonal, from 3 mm inside to 3 mm outside the corner tip.
    centre = diag * (half * math.sqrt(2) + rng.uniform(-0.003, 0.003))
    ang = math.atan2(diag[1], diag[0]) + math.pi / 2 + rng.uniform(-0.35, 0.35)
    along = np.array([math.cos(ang), math.sin(ang)]) * 0.025
    off = np.array(marker.offset)
    return Occluder(tuple(centre - along + off), tuple(centre + along + off), width)


def condition_sample(
    name: str,
    rng: np.random.Generator,
    marker: MarkerSpec | None = None,
    field_margin: float = 0.3,
) -> ConditionSample:
    """A random instance (pose, motion, occluder) of a named condition.

    Parameters
    ----------
    name : str
        One of :data:`CONDITIONS`.
    rng : numpy.random.Generator
        Source of the pose, motion and occluder.
    marker : MarkerSpec, optional
        The robot's marker (default: ``MarkerSpec()``, a 15 cm ``DICT_4X4_50`` marker).
    field_margin : float
        Distance of the pose from the field edge (all but ``image_corners``), metres.

    Returns
    -------
    ConditionSample
    """
    if name not in CONDITIONS:
        raise SceneError(f"unknown condition {name!r}, expected one of {', '.join(CONDITIONS)}")
    marker = MarkerSpec() if marker is None else marker
    f = FieldSpec()
    sensor = SensorSpec()
    field = f
    appearance = RobotAppearance()
    occluders: tuple[Occluder, ...] = ()
    speed = omega = 0.0
    if name == "image_corners":
        sx, sy = rng.choice([-1.0, 1.0], size=2)
        pose = np.array(
            [
                sx * rng.uniform(f.length / 2 - 0.3, f.length / 2 - 0.2),
                sy * rng.uniform(f.width / 2 - 0.3, f.width / 2 - 0.2),
                rng.uniform(-math.pi, math.pi),
            ]
        )
    else:
        pose = np.array(
            [
                rng.uniform(-f.length / 2 + field_margin, f.length / 2 - field_margin),
                rng.uniform(-f.width / 2 + field_margin, f.width / 2 - field_margin),
                rng.uniform(-math.pi, math.pi),
            ]
        )
    if name == "fast":
        speed, omega = 1.0, float(rng.uniform(-2.0, 2.0))
        sensor = SensorSpec(exposure=1.0 / 30.0)
    elif name == "dim":
        field, appearance = _dim_field(_DIM), _dim_appearance(_DIM)
    elif name == "gradient":
        sensor = SensorSpec(lighting_gradient=(-0.45, 0.35))
    elif name == "jpeg":
        sensor = SensorSpec(jpeg_quality=35)
    elif name == "cable":
        occluders = (_cable(marker, rng),)
    elif name == "corner":
        occluders = (_corner_clip(marker, rng),)
    robot = RobotSpec(id=0, marker=marker, appearance=appearance, occluders=occluders)
    scene = Scene(field=field, robots=(robot,))
    motion: Callable = (
        constant_twist(pose[None], speed, omega) if speed or omega else static_poses(pose[None])
    )
    return ConditionSample(scene, sensor, motion, speed, omega)
