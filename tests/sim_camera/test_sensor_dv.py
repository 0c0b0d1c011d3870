"""The named sensor models and the DV camcorder's parts: the optics blur's point-spread function
against the analytic edge, DV compression at DV's rate, the CCD noise against its variance
model, interlaced fields blurred as whole images, and ``clean`` the historical defaults."""

from __future__ import annotations

import dataclasses
import math
from statistics import NormalDist

import cv2
import numpy as np
import pytest

from wmrlab.sim_camera.errors import SceneError
from wmrlab.sim_camera.motion import constant_twist, static_poses
from wmrlab.sim_camera.occluders import Occluder
from wmrlab.sim_camera.render import Renderer, RenderQuality
from wmrlab.sim_camera.scene import FieldSpec, RobotSpec, Scene, default_scene
from wmrlab.sim_camera.sensor import (
    DV_JPEG_QUALITY,
    DV_LUMA_BITS_PER_PIXEL,
    SENSOR_MODELS,
    SensorSpec,
    dv_roundtrip,
    psf_blur,
    psf_kernel,
)
from wmrlab.vision.camera import default_camera
from wmrlab.vision.markers import MarkerSpec

CAM = default_camera()
DV = SensorSpec(model="dv-camcorder")


def test_clean_is_the_historical_default_and_models_fill_unset_fields():
    assert SensorSpec() == SensorSpec(model="clean")
    old_defaults = dict(
        exposure=1.0 / 60.0,
        read_noise=1.5,
        shot_noise_gain=0.05,
        vignetting=0.0,
        lighting_gradient=(0.0, 0.0),
        jpeg_quality=None,
        interlaced=False,
        field_order="bottom_first",
        drop_probability=0.0,
        output="gray",
    )
    assert {k: getattr(SensorSpec(), k) for k in old_defaults} == old_defaults
    assert SensorSpec().psf_sigma == 0.0 and SensorSpec().compression == "none"
    assert {k: getattr(DV, k) for k in SENSOR_MODELS["dv-camcorder"]} == {
        k: tuple(v) if isinstance(v, list) else v for k, v in SENSOR_MODELS["dv-camcorder"].items()
    }
    assert DV.interlaced and DV.compression == "dv" and DV.psf_sigma > 0
    # A field given overrides the model; the others stay the model's.
    louder = SensorSpec(model="dv-camcorder", read_noise=3.0)
    assert louder.read_noise == 3.0
    assert dataclasses.replace(louder, read_noise=DV.read_noise) == DV


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"model": "camcorder"}, "sensor model = 'camcorder', expected one of"),
        ({"psf_sigma": -0.1}, "psf_sigma = -0.1 is out of range"),
        ({"psf_sigma": math.nan}, "psf_sigma = nan is invalid, expected a finite number"),
        ({"compression": "mpeg2"}, "compression = 'mpeg2', expected one of"),
    ],
)
def test_bad_model_settings(kwargs, message):
    with pytest.raises(SceneError, match=message):
        SensorSpec(**kwargs)


def test_clean_model_renders_the_bytes_of_the_historical_sensor():
    """Same seed, same bytes: the clean model is the renderer's sensor of before."""
    pose = constant_twist(np.array([0.3, -0.2, 0.5]), 0.3, 0.2)
    explicit = SensorSpec(exposure=1.0 / 60.0, read_noise=1.5, shot_noise_gain=0.05)
    a = Renderer(CAM, default_scene(), SensorSpec(model="clean"))
    b = Renderer(CAM, default_scene(), explicit)
    fa = a.render(0.0, pose, np.random.default_rng(5))
    fb = b.render(0.0, pose, np.random.default_rng(5))
    assert np.array_equal(fa.image, fb.image)


@pytest.mark.parametrize(("sigma", "tol"), [(0.6, 0.035), (1.0, 0.01), (1.5, 0.005)])
def test_psf_blur_of_a_step_edge_has_the_analytic_width(sigma, tol):
    """A sharp vertical step at a pixel boundary becomes the Gaussian's distribution
    function: its first differences (the line-spread function) have mean 0 and variance
    sigma^2 (to 1e-5 px^2: the analytic width), and the profile is Phi((u - edge) / sigma) at
    the pixel centres within ``tol`` of the step (measured 3.1 %, 0.8 % and 0.5 % at 0.6, 1
    and 1.5 px: a kernel sampled at pixel centres cannot follow a sub-pixel Gaussian
    exactly; its variance is made exact instead)."""
    h, w, edge = 32, 64, 32
    step = np.zeros((h, w, 1), np.float32)
    step[:, edge:] = 200.0
    out = psf_blur(step, sigma)[h // 2, :, 0].astype(np.float64) / 200.0
    assert np.array_equal(psf_blur(step, sigma)[3], psf_blur(step, sigma)[h - 4])  # per column
    d = np.diff(out)  # d[i] = out[i+1] - out[i]: the line-spread function about the step
    x = np.arange(d.size) + 0.5 - (edge - 0.5)
    assert d.sum() == pytest.approx(1.0, abs=1e-6)
    assert float(np.sum(x * d)) == pytest.approx(0.0, abs=1e-6)
    assert float(np.sum(x**2 * d)) == pytest.approx(sigma**2, abs=1e-5)
    phi = NormalDist().cdf
    for u in range(edge - 8, edge + 8):
        assert out[u] == pytest.approx(phi((u - (edge - 0.5)) / sigma), abs=tol), u


def test_psf_kernel_has_the_exact_variance_and_is_symmetric():
    for sigma in (0.3, 0.6, 2.0):
        k = psf_kernel(sigma)
        i = np.arange(k.size) - k.size // 2
        assert k.sum() == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(k, k[::-1])
        assert float(np.sum(i**2 * k)) == pytest.approx(sigma**2, rel=1e-9)


def _dv_frames(n: int = 3) -> list[np.ndarray]:
    sensor = dataclasses.replace(DV, compression="none")
    r = Renderer(CAM, default_scene(n_robots=1), sensor)
    rng = np.random.default_rng(0)
    poses = [(0.3, -0.2, 0.5), (-1.0, 0.8, 2.0), (1.1, -0.9, -1.0)][:n]
    return [r.render(0.0, constant_twist(np.array(p), 0.3, 0.2), rng).image for p in poses]


def test_dv_compression_codes_at_dvs_rate():
    """DV gives luma 1.75 bits per pixel (56 of each 32 x 8 macroblock's 77 bytes); the JPEG
    quality standing in for DV's rate control codes the field camera's dv-camcorder frames at
    that rate within 15 % (measured 1.80 bits per pixel at quality 94; 93 gives 1.55, 95
    2.08)."""
    assert DV_LUMA_BITS_PER_PIXEL == pytest.approx(1.75)
    for image in _dv_frames():
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, DV_JPEG_QUALITY])
        bpp = 8 * buf.size / image.size
        assert bpp == pytest.approx(DV_LUMA_BITS_PER_PIXEL, rel=0.15), bpp
        # 8 bits a sample before coding: the luma ratio is 8 / 1.75 = 4.6:1.
        assert 8 / bpp == pytest.approx(8 / 1.75, rel=0.15)
        coded = dv_roundtrip(image)
        err = coded.astype(float) - image
        # Lossy, and no worse than the camera's own noise (a few DN).
        assert 0.3 < err.std() < 3.0


def test_dv_compression_of_colour_uses_411_chroma():
    """BGR frames are coded with 4:1:1 chroma: a one-pixel-wide colour stripe loses most of
    its chroma (quarter horizontal chroma resolution) while its luma survives."""
    img = np.full((64, 64, 3), 128, np.uint8)
    img[:, 30] = (40, 40, 220)  # a red column, BGR
    out = dv_roundtrip(img, 100).astype(float)
    ycc_in = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb).astype(float)
    ycc_out = cv2.cvtColor(out.astype(np.uint8), cv2.COLOR_BGR2YCrCb).astype(float)
    cr_contrast_in = ycc_in[32, 30, 1] - ycc_in[32, 20, 1]
    cr_contrast_out = ycc_out[32, 30, 1] - ycc_out[32, 20, 1]
    assert cr_contrast_out < 0.5 * cr_contrast_in
    assert abs(ycc_out[32, 30, 0] - ycc_in[32, 30, 0]) < 0.2 * abs(
        ycc_in[32, 30, 0] - ycc_in[32, 20, 0]
    )


def test_dv_noise_variance_is_read_squared_plus_gain_times_signal():
    """On a flat floor (no texture) the dv-camcorder's noise, before DV coding, has variance
    read_noise^2 + shot_noise_gain * signal + 1/12 (rounding) within 4 % (25600 samples: the
    variance's standard error is 0.9 %)."""
    sensor = dataclasses.replace(DV, compression="none", exposure=0.0)
    r = Renderer(CAM, Scene(field=FieldSpec(texture_contrast=0.0)), sensor)
    poses = static_poses(np.array([[0.3, -0.2, 0.7]]))
    signal, _ = r.render_signal(0.0, poses)
    image = r.render(0.0, poses, np.random.default_rng(3)).image.astype(np.float64)
    u, v = np.round(CAM.project(np.array([-0.75, 0.5, 0.0]))).astype(int)
    rows, cols = slice(v - 80, v + 80), slice(u - 80, u + 80)
    s = signal[rows, cols, 0].astype(np.float64)
    residual = image[rows, cols] - s
    expected = sensor.read_noise**2 + sensor.shot_noise_gain * s.mean() + 1.0 / 12.0
    assert residual.var() == pytest.approx(expected, rel=0.04)
    assert abs(residual.mean()) < 0.05


def test_interlaced_fields_are_blurred_as_whole_images():
    """Each field's rows come from that field's whole image, blurred: a robot standing still
    gives the progressive blurred frame; a moving one gives, in the even rows, the blurred
    image at the even field's instant and in the odd rows the odd field's (instantaneous
    exposures, so the two renders sample the same instants)."""
    base = SensorSpec(exposure=0.0, read_noise=0.0, shot_noise_gain=0.0, psf_sigma=0.8)
    inter = dataclasses.replace(base, interlaced=True)
    still = static_poses(np.array([[0.3, -0.2, 0.7]]))
    progressive, _ = Renderer(CAM, default_scene(), base).render_signal(0.0, still)
    interlaced, _ = Renderer(CAM, default_scene(), inter).render_signal(0.0, still)
    np.testing.assert_allclose(interlaced, progressive, atol=1e-3)
    moving = constant_twist(np.array([0.3, -0.2, 0.0]), 1.0, 0.0)
    frame_signal, frame = Renderer(CAM, default_scene(), inter).render_signal(0.0, moving)
    t_even, t_odd = frame.field_times
    r = Renderer(CAM, default_scene(), base)
    even_whole, _ = r.render_signal(t_even, moving)
    odd_whole, _ = r.render_signal(t_odd, moving)
    np.testing.assert_allclose(frame_signal[0::2], even_whole[0::2], atol=1e-3)
    np.testing.assert_allclose(frame_signal[1::2], odd_whole[1::2], atol=1e-3)
    assert np.abs(even_whole - odd_whole).max() > 50  # the fields really differ


@pytest.mark.parametrize("sigma", [0.3, 0.6, 1.5])
@pytest.mark.parametrize("interlaced", [False, True])
def test_local_blur_gives_the_whole_image_blur(sigma, interlaced):
    """Blurring only the robots' regions over the background blurred once is the whole image
    blurred (the blur is linear, the background static), up to float rounding: for two moving
    robots, one carrying an occluder and one half out of the image (its window clipped at the
    image's edge, where both mirror the image)."""
    occ = Occluder((0.085, -0.09), (0.085, 0.09), 0.015)
    scene = Scene(
        robots=(
            RobotSpec(id=0, marker=MarkerSpec(id=0), occluders=(occ,)),
            RobotSpec(id=1, marker=MarkerSpec(id=1)),
        )
    )
    sensor = dataclasses.replace(DV, psf_sigma=sigma, interlaced=interlaced)
    start = np.array([[0.3, -0.2, 0.4], [0.0, 0.0, 0.0]])
    twist = np.array([[0.8, 0.0, 2.0], [0.0, 0.0, 0.0]])
    frames = []
    for x_edge in (0.0, 2.62):  # the second robot at the centre, then partly out of view
        start[1, 0] = x_edge
        moving = constant_twist(start.copy(), twist[:, 0], twist[:, 2])
        pair = [
            Renderer(CAM, scene, sensor, RenderQuality(local_blur=local)).render_signal(0.1, moving)
            for local in (True, False)
        ]
        frames.append(pair)
    _, frame = frames[1][0]
    u = frame.truth[1].corners_px[:, 0]
    assert u.min() < CAM.width - 1 < u.max()  # the second robot crosses the image's edge
    background, _ = Renderer(CAM, Scene(robots=()), sensor).render_signal(0.1, None)
    for (local, _), (whole, _) in frames:
        assert np.abs(whole - local).max() <= 1e-3
        assert np.abs(whole - background).max() > 50  # the robots are drawn


def test_local_blur_must_be_a_bool():
    with pytest.raises(SceneError, match="local_blur = 1, expected true or false"):
        RenderQuality(local_blur=1)
