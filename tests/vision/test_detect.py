"""Marker detection and whole-edge corner refinement on synthetic images with known corners.

The images here are made by warping OpenCV's own marker image with a homography into an 8x
supersampled canvas and area-averaging it down, so the true corner positions are known exactly
(pixel-centre convention). Rendered camera frames are tested in test_vision_pose.py.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wmrlab.vision.detect import MarkerDetector, as_gray, detection_stages
from wmrlab.vision.edges import corners_from_edge_points, fit_lines, intersect_lines
from wmrlab.vision.errors import VisionError
from wmrlab.vision.params import DetectorParams

SS = 8  # supersampling factor


def render_marker(
    shape,
    corners,
    marker_id=0,
    dictionary="DICT_4X4_50",
    noise=0.0,
    rng=None,
    background=90.0,
    paper=230.0,
    ink=25.0,
    margin_cells=1.0,
    blur_px=(0.0, 0.0),
):
    """Grey image with one marker whose outer black corners are ``corners`` (4, 2) px.

    ``blur_px`` smears the marker linearly over that displacement (exposure centred on
    ``corners``).
    """
    h, w = shape
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = d.markerSize + 2
    cp = 40
    m = cv2.aruco.generateImageMarker(d, marker_id, cells * cp)
    mc = int(margin_cells * cp)
    tex = np.full((cells * cp + 2 * mc,) * 2, 255, np.uint8)
    tex[mc : mc + cells * cp, mc : mc + cells * cp] = m
    tex = (ink + (paper - ink) * (tex / 255.0)).astype(np.float32)
    e = mc - 0.5
    f = mc + cells * cp - 0.5
    src = np.array([[e, e], [f, e], [f, f], [e, f]], np.float32)
    dst = (np.asarray(corners, np.float64) * SS + (SS - 1) / 2).astype(np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    canvas = np.full((h * SS, w * SS), float(background), np.float32)
    shifts = np.linspace(-0.5, 0.5, 9) if np.any(blur_px) else [0.0]
    acc = np.zeros_like(canvas)
    for s in shifts:
        T = np.array([[1, 0, blur_px[0] * s * SS], [0, 1, blur_px[1] * s * SS], [0, 0, 1]])
        warped = cv2.warpPerspective(
            tex,
            T @ H,
            (w * SS, h * SS),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=-1,
        )
        acc += np.where(warped >= 0, warped, canvas)
    img = cv2.resize(acc / len(shifts), (w, h), interpolation=cv2.INTER_AREA)
    if noise:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def square(cx, cy, side, angle, tilt=0.0):
    """Corners (ArUco order, image coordinates) of a square, optionally foreshortened."""
    c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * side / 2
    c[:, 1] *= np.cos(tilt)
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return c @ R.T + [cx, cy]


def heading_error_deg(found, truth):
    d = found[1] - found[0] + found[2] - found[3]
    t = truth[1] - truth[0] + truth[2] - truth[3]
    err = np.arctan2(d[1], d[0]) - np.arctan2(t[1], t[0])
    return np.degrees(np.angle(np.exp(1j * err)))


# ------------------------------------------------------------------ edge primitives


def test_line_fit_and_intersection_hand_checked():
    pts = np.array([[[0, 1], [1, 1], [2, 1], [3, 1.0]], [[2, 0], [2, 1], [2, 2], [2, 3.0]]])
    lines, rms = fit_lines(pts)
    assert np.allclose(rms, 0, atol=1e-12)
    assert np.allclose(intersect_lines(lines[0], lines[1]), [2.0, 1.0])


def test_line_fit_drops_an_outlier():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 20, 16)
    pts = np.stack([x, 0.5 * x + 3 + rng.normal(0, 0.01, x.size)], axis=1)
    pts[5, 1] += 3.0
    pts[9] = np.nan
    ((a, b, c),) = fit_lines(pts[None])[0]
    assert abs(-a / b - 0.5) < 2e-3
    assert abs(c / b - 3.0) < 2e-2


def test_corners_from_edge_points_of_a_square():
    corners = square(50, 40, 20, 0.3)
    t = np.linspace(0.2, 0.8, 10)
    edges = np.stack(
        [corners[k] + t[:, None] * (corners[(k + 1) % 4] - corners[k]) for k in range(4)]
    )
    found, rms = corners_from_edge_points(edges)
    assert np.allclose(found, corners, atol=1e-9)
    assert rms < 1e-9
    edges[2] = np.nan
    with pytest.raises(VisionError):
        corners_from_edge_points(edges)


# ------------------------------------------------------------------ detection accuracy


@pytest.mark.parametrize("side", [22.0, 30.0, 45.0])
@pytest.mark.slow
def test_edge_refinement_is_sub_pixel_and_beats_aruco(side):
    rng = np.random.default_rng(int(side))
    edges_det = MarkerDetector("DICT_4X4_50", DetectorParams(corner_refinement="edges"))
    subpix_det = MarkerDetector("DICT_4X4_50", DetectorParams(corner_refinement="subpix"))
    err_e, err_s, head_e, head_s = [], [], [], []
    for _ in range(12):
        truth = square(
            rng.uniform(60, 260),
            rng.uniform(60, 180),
            side,
            rng.uniform(-np.pi, np.pi),
            tilt=rng.uniform(0, 0.5),
        )
        img = render_marker((240, 320), truth, noise=3.0, rng=rng)
        for det, err, head in ((edges_det, err_e, head_e), (subpix_det, err_s, head_s)):
            found = det.detect(img).markers
            assert len(found) == 1 and found[0].marker_id == 0
            err.append(found[0].corners_px - truth)
            head.append(heading_error_deg(found[0].corners_px, truth))
    rms_e = np.sqrt(np.mean(np.square(err_e)))
    rms_s = np.sqrt(np.mean(np.square(err_s)))
    assert rms_e < 0.08, rms_e  # pixels
    assert rms_e < 0.5 * rms_s
    assert np.sqrt(np.mean(np.square(head_e))) < 0.2  # degrees
    assert np.sqrt(np.mean(np.square(head_e))) < np.sqrt(np.mean(np.square(head_s)))


@pytest.mark.slow
def test_motion_blur_edge_fit_gives_mid_exposure_corners():
    rng = np.random.default_rng(3)
    det = MarkerDetector("DICT_4X4_50")
    errs = []
    for _ in range(8):
        truth = square(rng.uniform(60, 260), rng.uniform(60, 180), 24, rng.uniform(-3, 3))
        blur = rng.normal(size=2)
        blur *= 1.6 / np.linalg.norm(blur)  # 0.5 m/s for 1/60 s at ~190 px/m
        img = render_marker((240, 320), truth, noise=3.0, rng=rng, blur_px=blur)
        found = det.detect(img).markers
        assert len(found) == 1
        errs.append(found[0].corners_px.mean(axis=0) - truth.mean(axis=0))
        assert abs(heading_error_deg(found[0].corners_px, truth)) < 0.6
    assert np.sqrt(np.mean(np.square(errs))) < 0.08


def test_roi_search_matches_full_frame_and_offsets_coordinates():
    rng = np.random.default_rng(5)
    truth = square(200.3, 130.7, 28, 0.4)
    img = render_marker((240, 320), truth, noise=3.0, rng=rng)
    det = MarkerDetector("DICT_4X4_50")
    full = det.detect(img).markers[0]
    roi = det.detect(img, roi=(160, 90, 245, 175))
    assert roi.roi == (160, 90, 245, 175)
    assert np.allclose(roi.markers[0].corners_px, full.corners_px, atol=1e-9)
    assert det.detect(img, roi=(0, 0, 100, 100)).markers == ()


def test_several_ids_and_id_filter():
    rng = np.random.default_rng(6)
    img = render_marker((240, 320), square(80, 80, 30, 0.2), marker_id=3, noise=2, rng=rng)
    img2 = render_marker((240, 320), square(230, 150, 30, -1.0), marker_id=7, noise=2, rng=rng)
    both = np.where(np.abs(img.astype(int) - 90) > np.abs(img2.astype(int) - 90), img, img2)
    det = MarkerDetector("DICT_4X4_50")
    found = sorted(m.marker_id for m in det.detect(both).markers)
    assert found == [3, 7]
    assert [m.marker_id for m in det.detect(both, ids={7}).markers] == [7]
    assert det.detect(both, ids={5}).markers == ()


@pytest.mark.parametrize("dictionary", ["DICT_4X4_50", "DICT_APRILTAG_36h11"])
def test_wanted_ids_give_the_same_markers_as_the_whole_dictionary(dictionary):
    # With ids given, ArUco decodes against those entries alone: the same markers with the
    # same corners; the other ids' markers are among the rejected candidates.
    rng = np.random.default_rng(8)
    img = render_marker(
        (240, 320), square(80, 80, 36, 0.3), marker_id=3, noise=2, rng=rng, dictionary=dictionary
    )
    img2 = render_marker(
        (240, 320),
        square(230, 150, 36, -0.8),
        marker_id=17,
        noise=2,
        rng=rng,
        dictionary=dictionary,
    )
    both = np.where(np.abs(img.astype(int) - 90) > np.abs(img2.astype(int) - 90), img, img2)
    det = MarkerDetector(dictionary, DetectorParams(robust_fallback=False))
    every = {m.marker_id: m for m in det.detect(both).markers}
    assert sorted(every) == [3, 17]
    for wanted in (3, 17):
        result = det.detect(both, ids={wanted})
        assert [m.marker_id for m in result.markers] == [wanted]
        assert np.array_equal(result.markers[0].corners_px, every[wanted].corners_px)
        # ArUco reports one quad per nested group of candidates it could not decode.
        other = every[20 - wanted].corners_px.mean(axis=0)
        assert any(np.linalg.norm(r.mean(axis=0) - other) < 3.0 for r in result.rejected_px)
    assert det.detect(both, ids={5}).markers == ()
    assert sorted(m.marker_id for m in det.detect(both, ids={3, 17}).markers) == [3, 17]


def test_wrong_dictionary_finds_nothing():
    rng = np.random.default_rng(7)
    img = render_marker(
        (240, 320), square(150, 120, 40, 0.1), dictionary="DICT_6X6_50", noise=2, rng=rng
    )
    assert MarkerDetector("DICT_4X4_50").detect(img).markers == ()
    assert len(MarkerDetector("DICT_6X6_50").detect(img).markers) == 1


def test_detection_stages_are_images():
    rng = np.random.default_rng(8)
    img = render_marker((240, 320), square(150, 120, 30, 0.1), noise=2, rng=rng)
    stages = detection_stages(img, MarkerDetector("DICT_4X4_50"))
    assert set(stages) == {"threshold", "candidates", "rejected", "final"}
    for pic in stages.values():
        assert pic.shape == (240, 320, 3) and pic.dtype == np.uint8
    assert not np.array_equal(stages["final"][:, :, 1], stages["final"][:, :, 0])


# ------------------------------------------------------------------ robustness


def _images():
    rng = np.random.default_rng(9)
    yield "garbage", rng.integers(0, 256, (480, 720), dtype=np.uint8)
    yield "blank", np.zeros((480, 720), np.uint8)
    yield "white", np.full((480, 720), 255, np.uint8)
    yield (
        "saturated marker",
        np.where(render_marker((480, 720), square(300, 200, 30, 0.3)) > 100, 255, 0).astype(
            np.uint8
        ),
    )
    yield "tiny", np.zeros((3, 3), np.uint8)
    yield "one row", np.zeros((1, 720), np.uint8)
    yield "float", rng.random((120, 160))
    yield "uint16", rng.integers(0, 65535, (120, 160), dtype=np.uint16)
    yield "bgr", rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    yield "bgra", rng.integers(0, 256, (120, 160, 4), dtype=np.uint8)
    yield "non-contiguous", rng.integers(0, 256, (240, 320), dtype=np.uint8)[::2, ::2]
    yield "huge noise stripes", np.tile(np.arange(720, dtype=np.uint8)[None] * 37, (480, 1))


@pytest.mark.parametrize("name, image", list(_images()), ids=[n for n, _ in _images()])
def test_odd_images_never_crash(name, image):
    det = MarkerDetector("DICT_4X4_50")
    result = det.detect(image)
    assert all(m.marker_id in range(50) for m in result.markers)
    assert len(result.markers) <= 1


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((10, 10), np.int64),
        np.zeros((10, 10), bool),
        np.zeros((10, 10), complex),
        np.zeros((0, 10), np.uint8),
        np.zeros((10, 10, 2), np.uint8),
        np.zeros((2, 10, 10, 3), np.uint8),
        np.full((10, 10), np.nan),
        [[0, 1], [2, 3]],
        None,
    ],
)
def test_unsupported_images_raise_vision_error(image):
    with pytest.raises(VisionError):
        MarkerDetector("DICT_4X4_50").detect(image)


def test_as_gray_scales_dtypes():
    assert as_gray(np.full((4, 4), 1.0))[0, 0] == 255
    assert as_gray(np.full((4, 4), 65535, np.uint16))[0, 0] == 255
    assert as_gray(np.full((4, 4, 3), 100, np.uint8))[0, 0] == 100


def test_bad_detector_arguments():
    with pytest.raises(VisionError):
        MarkerDetector("DICT_NOPE")
    with pytest.raises(VisionError):
        MarkerDetector("DICT_4X4_50", params={"adaptive_window_min": 3})
