"""Motion blur: the edge spread along the motion equals speed x exposure in pixels."""

from __future__ import annotations

import numpy as np
import pytest

from wmrlab.sim_camera.blur import exposure_times, interleaved_schedule, time_samples_needed
from wmrlab.sim_camera.motion import constant_twist
from wmrlab.sim_camera.render import Renderer
from wmrlab.sim_camera.scene import FieldSpec, RobotAppearance, RobotSpec, Scene
from wmrlab.sim_camera.sensor import SensorSpec
from wmrlab.vision.camera import default_camera

CAM = default_camera()
FRONT = 0.22  # long plate: its front edge is far from the marker paper
HEIGHT = 0.12
SCENE = Scene(
    field=FieldSpec(texture_contrast=0.0),
    robots=(RobotSpec(appearance=RobotAppearance(plate_front=FRONT, plate_colour=(200,) * 3)),),
)
# In front of the camera's nadir and heading away from it: the front wall is hidden, so the
# plate's front edge is a clean plate/floor edge.
POSE = np.array([0.6, 0.05, 0.2])


_RENDERERS: dict[float, Renderer] = {}


def render_signal(speed: float, exposure: float) -> tuple[np.ndarray, int]:
    if exposure not in _RENDERERS:
        sensor = SensorSpec(exposure=exposure, read_noise=0.0, shot_noise_gain=0.0)
        _RENDERERS[exposure] = Renderer(CAM, SCENE, sensor)
    r = _RENDERERS[exposure]
    signal, frame = r.render_signal(0.0, constant_twist(POSE, speed, 0.0))
    return signal[:, :, 0].astype(np.float64), frame.time_samples


def front_edge_px(speed: float, exposure: float) -> np.ndarray:
    """Image points of the plate's front edge: centre at -e/2, +e/2, 0; ends at 0."""
    x, y, th = POSE
    c, s = np.cos(th), np.sin(th)

    def point(fwd, left):
        return [x + fwd * c - left * s, y + fwd * s + left * c, HEIGHT]

    d = speed * exposure / 2
    return CAM.project(
        np.array(
            [
                point(FRONT - d, 0),
                point(FRONT + d, 0),
                point(FRONT, 0),
                point(FRONT, -0.06),
                point(FRONT, 0.06),
            ]
        )
    )


def spread_moments(img: np.ndarray, pts: np.ndarray, direction: np.ndarray):
    """Mean and variance of the line-spread function along ``direction`` (slanted-edge
    method), px and px^2 from the edge's mid-exposure position.

    Every pixel near the middle of the edge is binned by its distance to the edge line,
    measured along ``direction``; the binned edge-spread function is differentiated."""
    mid, a, b = pts[2], pts[3], pts[4]
    t_e = (b - a) / np.linalg.norm(b - a)
    n_e = np.array([-t_e[1], t_e[0]])
    H, W = img.shape
    v, u = np.mgrid[0:H, 0:W]
    rel = np.stack([u - mid[0], v - mid[1]], -1)
    along = rel @ t_e
    dist = (rel @ n_e) / (direction @ n_e)
    sel = (np.abs(along) < 0.3 * np.linalg.norm(b - a)) & (np.abs(dist) < 10)
    bins = np.arange(-10, 10.01, 0.25)
    idx = np.digitize(dist[sel], bins)
    values = img[sel]
    esf = np.array([values[idx == k].mean() for k in range(1, len(bins))])
    f = (esf - esf[-1]) / (esf[0] - esf[-1])
    w = -np.diff(f)
    s = bins[1:-1]
    mu = (w * s).sum() / w.sum()
    return float(mu), float((w * (s - mu) ** 2).sum() / w.sum())


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5])
def test_blur_extent_matches_speed_times_exposure(speed):
    exposure = 1.0 / 30.0
    pts = front_edge_px(speed, exposure)
    length = np.linalg.norm(pts[1] - pts[0])  # analytic blur extent, px
    direction = (pts[1] - pts[0]) / length
    sharp, n_sharp = render_signal(speed, 0.0)
    blurred, n_t = render_signal(speed, exposure)
    assert n_sharp == 1 and n_t >= 4
    measured = np.sqrt(
        12.0
        * (spread_moments(blurred, pts, direction)[1] - spread_moments(sharp, pts, direction)[1])
    )
    # n_t box-shutter samples spread over the window: variance (n^2 - 1) / (12 n^2) L^2.
    expected = length * np.sqrt((n_t**2 - 1) / n_t**2)
    assert measured == pytest.approx(expected, rel=0.03)
    assert length == pytest.approx(speed * exposure * 154.0, rel=0.06)  # ~154 px/m up there


def test_blur_is_centred_on_the_mid_exposure_position():
    exposure = 1.0 / 30.0
    pts = front_edge_px(1.0, exposure)
    direction = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
    sharp, _ = render_signal(1.0, 0.0)
    blurred, _ = render_signal(1.0, exposure)
    mu_sharp = spread_moments(sharp, pts, direction)[0]
    mu_blurred = spread_moments(blurred, pts, direction)[0]
    assert abs(mu_sharp) < 0.05  # the edge is where the truth projects it
    assert abs(mu_blurred - mu_sharp) < 0.05  # the blur is centred on the frame time


def test_static_robot_uses_one_time_sample_and_motion_more():
    assert render_signal(0.0, 1 / 60)[1] == 1
    assert render_signal(0.3, 0.0)[1] == 1
    n_slow, n_fast = render_signal(0.3, 1 / 60)[1], render_signal(1.5, 1 / 60)[1]
    assert 1 < n_slow < n_fast


def test_exposure_sampling_helpers():
    t = exposure_times(2.0, 0.01, 4)
    assert np.allclose(t, [1.99625, 1.99875, 2.00125, 2.00375])
    assert np.allclose(exposure_times(1.0, 0.02, 1), [1.0])
    assert time_samples_needed(0.0, 0.5, 64) == 1
    assert time_samples_needed(2.2, 0.5, 64) == 5
    assert time_samples_needed(1000.0, 0.5, 64) == 64
    # 16 subsamples = 8 symmetric pairs: fewer time samples divide 8, more use one pair each.
    assert interleaved_schedule(1, 16, 64) == (1, 16)
    assert interleaved_schedule(3, 16, 64) == (4, 4)
    assert interleaved_schedule(5, 16, 64) == (8, 2)
    assert interleaved_schedule(11, 16, 64) == (11, 2)
    assert interleaved_schedule(100, 16, 64) == (64, 2)
    assert interleaved_schedule(5, 9, 64) == (5, 9)
