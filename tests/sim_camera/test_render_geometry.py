"""Rendered geometry against ground truth: corners, centroids, parallax, detection, multiple
robots, visibility."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wmrlab.sim_camera.motion import constant_twist, static_poses
from wmrlab.sim_camera.render import Renderer
from wmrlab.sim_camera.scene import (
    FieldSpec,
    RobotAppearance,
    RobotSpec,
    Scene,
    default_scene,
    luminance,
)
from wmrlab.sim_camera.sensor import SensorSpec
from wmrlab.vision.camera import default_camera
from wmrlab.vision.markers import MarkerSpec, aruco_dictionary

CAM = default_camera()
CLEAN = SensorSpec(exposure=0.0, read_noise=0.0, shot_noise_gain=0.0)
# Poses over the whole field, including near its corners (strong distortion and parallax).
POSES = [
    (0.0, 0.0, 0.0),
    (0.4, 0.3, 0.5),
    (-1.25, -1.0, 2.0),
    (1.25, 1.0, -1.0),
    (1.3, -1.05, 3.0),
    (-1.3, 1.05, -2.4),
    (0.7, -0.5, 1.2),
]


@pytest.fixture(scope="module")
def clean_renderer():
    return Renderer(CAM, default_scene(), CLEAN)


@pytest.fixture(scope="module")
def noisy_renderer():
    return Renderer(CAM, default_scene(), SensorSpec())


def polygon_centroid(P: np.ndarray) -> tuple[float, np.ndarray]:
    x, y = P[:, 0], P[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return area, np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)


def exact_centroid(marker: MarkerSpec, pose: np.ndarray, dark: np.ndarray, sub: int = 6):
    """Image centroid of the marker cells marked in ``dark`` (n x n bool), by forward
    projection of small squares.

    Independent of the renderer: uses only ``Camera.project`` (the renderer maps pixels to the
    marker plane through undistortion and ray intersection)."""
    n = dark.shape[0]
    h = marker.size / n / sub
    total_area, moment = 0.0, np.zeros(2)
    for i, j in zip(*np.nonzero(dark), strict=True):
        for a in range(sub):
            for b in range(sub):
                x0 = -marker.size / 2 + (j * sub + b) * h
                y0 = marker.size / 2 - (i * sub + a) * h
                sq = np.array([[x0, y0, 0], [x0 + h, y0, 0], [x0 + h, y0 - h, 0], [x0, y0 - h, 0]])
                area, c = polygon_centroid(CAM.project(marker.marker_to_field(pose, sq)))
                total_area += area
                moment += area * c
    return moment / total_area


def exact_dark_centroid(marker: MarkerSpec, pose: np.ndarray) -> np.ndarray:
    """Image centroid of the marker's ink (black cells)."""
    return exact_centroid(marker, pose, marker.cells() == 0)


def weighted_centroid(img: np.ndarray, outline_px: np.ndarray, level: float, grow: float):
    """Centroid of ``max(level - img, 0)`` over pixels inside the outline grown by ``grow``."""
    H, W = img.shape
    c = outline_px.mean(axis=0)
    grown = c + (outline_px - c) * grow
    mask = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(mask, np.round(grown * 16).astype(np.int32), 1, shift=4)
    w = np.clip(level - img.astype(np.float64), 0.0, None) * mask
    v, u = np.mgrid[0:H, 0:W]
    return np.array([(w * u).sum(), (w * v).sum()]) / w.sum()


def detector(refine: bool = True) -> cv2.aruco.ArucoDetector:
    p = cv2.aruco.DetectorParameters()
    if refine:
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        p.cornerRefinementWinSize = 2
        if hasattr(p, "relativeCornerRefinmentWinSize"):
            p.relativeCornerRefinmentWinSize = 1.0
    return cv2.aruco.ArucoDetector(aruco_dictionary("DICT_4X4_50"), p)


def detections(image: np.ndarray) -> dict[int, np.ndarray]:
    corners, ids, _ = detector().detectMarkers(image)
    if ids is None:
        return {}
    return {
        int(i): c.reshape(4, 2).astype(np.float64)
        for i, c in zip(ids.ravel(), corners, strict=True)
    }


@pytest.mark.parametrize("pose", POSES)
def test_truth_corners_match_cv2_project_points(clean_renderer, pose):
    frame = clean_renderer.render(0.0, static_poses(np.array([pose])), np.random.default_rng(0))
    tr = frame.truth[0]
    x, y, th = pose
    s = tr.marker.size / 2
    # Corners written out by hand: robot frame (forward, left) rotated by theta, at the height.
    local = np.array([[-s, s], [s, s], [s, -s], [-s, -s]])
    field = np.column_stack(
        [
            x + np.cos(th) * local[:, 0] - np.sin(th) * local[:, 1],
            y + np.sin(th) * local[:, 0] + np.cos(th) * local[:, 1],
            np.full(4, tr.marker.height),
        ]
    )
    ref, _ = cv2.projectPoints(field, CAM.rvec, CAM.tvec, CAM.K, CAM.dist)
    assert np.max(np.abs(tr.corners_px - ref[:, 0])) < 1e-6
    assert np.array_equal(tr.pose, np.array(pose))
    assert tr.visible and tr.id == 0 and tr.marker == MarkerSpec()


@pytest.mark.slow
def test_truth_pose_is_pose_at_exposure_mid_time():
    r = Renderer(
        CAM, default_scene(), SensorSpec(exposure=1 / 60, read_noise=0.0, shot_noise_gain=0.0)
    )
    motion = constant_twist(np.array([0.2, -0.3, 0.4]), 0.8, 1.5, t0=0.0)
    frame = r.render(1.25, motion, np.random.default_rng(0))
    assert frame.t == 1.25
    assert np.allclose(frame.truth[0].pose, motion(np.array([1.25]))[0, 0], atol=1e-12)
    assert frame.time_samples > 1


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("height", [0.08, 0.12, 0.3])
@pytest.mark.slow
def test_dark_centroid_matches_exact_projection(pose, height):
    marker = MarkerSpec(height=height)
    r = _renderer_for(marker)
    signal, frame = r.render_signal(0.0, static_poses(np.array([pose])))
    tr = frame.truth[0]
    a = RobotAppearance()
    paper = luminance(a.paper_colour)
    measured = weighted_centroid(signal[:, :, 0], tr.corners_px, paper, grow=1.15)
    expected = exact_dark_centroid(marker, np.array(pose))
    assert np.max(np.abs(measured - expected)) < 0.02


_RENDERERS: dict = {}


def _renderer_for(marker: MarkerSpec, appearance: RobotAppearance | None = None) -> Renderer:
    key = (marker, appearance)
    if key not in _RENDERERS:
        spec = RobotSpec(marker=marker, appearance=appearance or RobotAppearance())
        _RENDERERS[key] = Renderer(CAM, Scene(robots=(spec,)), CLEAN)
    return _RENDERERS[key]


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.slow
def test_solid_marker_centroid_at_projected_centre(pose):
    """A marker printed all dark (paper = ink, no margin): its dark region is the marker square,
    symmetric about the marker centre.

    Its intensity-weighted centroid (against the plate) matches the exact image centroid of the
    projected square to 0.02 px everywhere, and the projected marker centre to 0.05 px in the
    middle of the field. (Near the field corners lens distortion moves the true centroid of a
    0.15 m square up to 0.06 px away from the projected centre, so there only the exact
    centroid is a fair reference.)"""
    a = RobotAppearance(paper_colour=RobotAppearance().ink_colour, paper_margin=0.0)
    marker = MarkerSpec()
    r = _renderer_for(marker, a)
    signal, frame = r.render_signal(0.0, static_poses(np.array([pose])))
    tr = frame.truth[0]
    measured = weighted_centroid(
        signal[:, :, 0], tr.corners_px, luminance(a.plate_colour), grow=1.08
    )
    n = marker.bits_per_side
    exact = exact_centroid(marker, np.array(pose), np.ones((n, n), bool))
    assert np.max(np.abs(measured - exact)) < 0.02
    if abs(pose[0]) < 0.8 and abs(pose[1]) < 0.6:
        centre = CAM.project(marker.centre_in_field(np.array(pose)))
        assert np.max(np.abs(measured - centre)) < 0.05


def test_marker_appears_at_its_height_not_on_the_floor(clean_renderer):
    """Parallax: near the field corner the marker's image is displaced outwards by several
    pixels relative to where a floor-level marker would be."""
    pose = np.array([1.25, 1.0, 0.0])
    signal, frame = clean_renderer.render_signal(0.0, static_poses(pose[None]))
    tr = frame.truth[0]
    measured = weighted_centroid(
        signal[:, :, 0], tr.corners_px, luminance(RobotAppearance().paper_colour), grow=1.15
    )
    at_height = exact_dark_centroid(tr.marker, pose)
    on_floor = exact_dark_centroid(MarkerSpec(height=0.0), pose)
    assert np.linalg.norm(at_height - on_floor) > 5.0
    assert np.linalg.norm(measured - at_height) < 0.02


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.slow
def test_aruco_detects_configured_id_with_corners_in_truth_order(noisy_renderer, pose):
    rng = np.random.default_rng(11)
    frame = noisy_renderer.render(0.0, static_poses(np.array([pose])), rng)
    found = detections(frame.image)
    assert 0 in found, f"marker 0 not detected at {pose}"
    err = np.linalg.norm(found[0] - frame.truth[0].corners_px, axis=1)
    # Same order (not mirrored, not rotated): detected corner k is at truth corner k.
    assert np.max(err) < 0.5
    d = np.linalg.norm(found[0][:, None] - frame.truth[0].corners_px[None], axis=2)
    assert np.array_equal(np.argmin(d, axis=1), np.arange(4))


def test_floor_markers_detected_at_their_known_positions(noisy_renderer):
    frame = noisy_renderer.render(
        0.0, static_poses(np.array([[0.0, 0.0, 0.0]])), np.random.default_rng(2)
    )
    found = detections(frame.image)
    for fm in noisy_renderer.scene.floor_markers:
        assert fm.id in found
        expected = CAM.project(fm.corners_in_field())
        # The 0.12 m floor markers are only ~17 px wide (cells under 3 px): OpenCV's corner
        # refinement is then good to about a pixel only; their rendering itself is exact
        # (next test).
        assert np.max(np.linalg.norm(found[fm.id] - expected, axis=1)) < 1.5


@pytest.mark.slow
def test_floor_markers_rendered_exactly(clean_renderer):
    f = clean_renderer.scene.field
    for fm in clean_renderer.scene.floor_markers:
        outline = CAM.project(fm.corners_in_field())
        measured = weighted_centroid(
            clean_renderer.background[:, :, 0], outline, luminance(f.marker_paper_colour), grow=1.15
        )
        # 4 x 4 supersampling of 2.7 px cells: sampling error up to ~0.06 px.
        assert np.max(np.abs(measured - exact_dark_centroid(fm.spec, fm.pose))) < 0.08


@pytest.mark.slow
def test_several_robots_each_detected_with_its_marker():
    scene = Scene(robots=tuple(RobotSpec(id=10 + i, marker=MarkerSpec(id=i)) for i in range(3)))
    r = Renderer(CAM, scene, SensorSpec(exposure=0.0))
    poses = np.array([[-0.8, 0.4, 0.3], [0.1, -0.6, 2.0], [0.9, 0.7, -1.2]])
    frame = r.render(0.0, static_poses(poses), np.random.default_rng(4))
    found = detections(frame.image)
    assert [t.id for t in frame.truth] == [10, 11, 12]
    for tr in frame.truth:
        assert tr.marker.id in found
        assert np.max(np.linalg.norm(found[tr.marker.id] - tr.corners_px, axis=1)) < 0.5


def test_robot_seen_from_above_heading_and_sides():
    """Heading 0: the robot's front (c1-c2 edge of its marker) is to the image right and its
    left (c0-c1) towards the image top; the wheels are dark boxes on both sides."""
    r = Renderer(CAM, default_scene(), CLEAN)
    signal, frame = r.render_signal(0.0, static_poses(np.array([[0.0, 0.0, 0.0]])))
    c = frame.truth[0].corners_px
    assert (c[1, 0] + c[2, 0]) / 2 > (c[0, 0] + c[3, 0]) / 2 + 15
    assert (c[0, 1] + c[1, 1]) / 2 < (c[2, 1] + c[3, 1]) / 2 - 15
    a = RobotAppearance()
    for side in (+1, -1):
        wheel = CAM.project(np.array([0.0, side * a.wheel_track / 2, 2 * a.wheel_radius]))
        u, v = np.round(wheel).astype(int)
        assert signal[v, u, 0] == pytest.approx(luminance(a.wheel_colour), abs=1.0)
    plate = CAM.project(np.array([a.plate_front - 0.01, 0.0, MarkerSpec().height]))
    u, v = np.round(plate).astype(int)
    assert signal[v, u, 0] == pytest.approx(luminance(a.plate_colour), abs=1.0)


def test_visibility_flag():
    # The renderer draws any pose; out of the image the marker is not visible.
    r = Renderer(CAM, default_scene(), CLEAN)
    poses = np.array([[3.6, 0.0, 0.0]])  # far right, beyond the image
    frame = r.render(0.0, static_poses(poses), np.random.default_rng(0))
    assert not frame.truth[0].visible
    signal, _ = r.render_signal(0.0, static_poses(poses))
    assert np.array_equal(signal, r.background)
    # Straddling the image border.
    x_edge = CAM.rays_to_plane(np.array([719.5, 240.0]), 0.12)[0]
    frame = r.render(0.0, static_poses(np.array([[x_edge, 0.0, 0.0]])), np.random.default_rng(0))
    assert not frame.truth[0].visible


def test_background_has_texture_lines_and_dark_boundary(clean_renderer):
    bg = clean_renderer.background[:, :, 0]
    f = FieldSpec()
    centre_line = CAM.project(np.array([0.0, 0.6, 0.0]))
    floor = CAM.project(np.array([0.7, 0.6, 0.0]))
    band = CAM.project(np.array([f.length / 2 + f.boundary_width / 2, 0.0, 0.0]))
    at = lambda p: bg[int(round(p[1])), int(round(p[0]))]  # noqa: E731
    assert at(centre_line) > at(floor) + 60
    assert at(band) < at(floor) - 30
    # Low-contrast texture: a few percent variation on open floor.
    u, v = np.round(CAM.project(np.array([-0.75, -0.6, 0.0]))).astype(int)
    patch = bg[v - 15 : v + 15, u - 15 : u + 15]
    rel = patch.std() / patch.mean()
    assert 0.005 < rel < 0.08
