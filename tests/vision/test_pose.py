"""Pose measurement on rendered frames against the renderer's ground truth.

A sweep in the style of OpenCV's ArUco perspective tests (marker sizes in the image, camera
tilts, marker rotations, positions across the field), but with sub-pixel and sub-millimetre
tolerances; then the parallax correction, marker offset, several robots, wrong ids, implausible
detections, motion blur, lighting and the ROI search. The camera here is the true one; the
calibrated camera is tested in test_vision_calibration.py and by benchmarks/vision.py.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

from wmrlab.sim_camera.motion import constant_twist, static_poses
from wmrlab.sim_camera.render import Renderer
from wmrlab.sim_camera.scene import (
    FieldSpec,
    RobotSpec,
    Scene,
    default_floor_markers,
    default_scene,
)
from wmrlab.sim_camera.sensor import SensorSpec
from wmrlab.vision.camera import Camera, default_camera
from wmrlab.vision.locate import MarkerLocator
from wmrlab.vision.markers import MarkerSpec
from wmrlab.vision.params import DetectorParams

NOISE = SensorSpec(read_noise=3.0, shot_noise_gain=0.0, exposure=0.0)


def look_at_camera(length: float, tilt_deg: float, width=720, height=480, fill=0.92):
    """A camera 2.8 m from the field centre, tilted by ``tilt_deg`` (about field x), zoomed so
    a field ``length`` long (and 0.83 of that wide) fills the image; mild barrel distortion."""
    field = FieldSpec(length=length, width=0.83 * length)
    t = np.radians(tilt_deg)
    centre = np.array([0.0, -2.8 * np.sin(t), 2.8 * np.cos(t)])
    z = -centre / np.linalg.norm(centre)
    x = np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    x = np.cross(y, z)
    R = np.stack([x, y, z])  # camera from field
    hx, hy = field.length / 2 + 0.1, field.width / 2 + 0.1
    pts = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]])
    cam_pts = (pts - centre) @ R.T
    xy = cam_pts[:, :2] / cam_pts[:, 2:]
    f = fill * min((width / 2) / np.abs(xy[:, 0]).max(), (height / 2) / np.abs(xy[:, 1]).max())
    K = np.array([[f, 0, (width - 1) / 2 + 2.0], [0, f, (height - 1) / 2 - 1.5], [0, 0, 1]])
    rvec = cv2.Rodrigues(R)[0].ravel()
    cam = Camera(
        width, height, 30.0, K, np.array([-0.06, 0.01, 2e-4, -1e-4, 0.0]), rvec, -R @ centre
    )
    return cam, field


@functools.cache
def sweep_renderer(length: float, tilt_deg: float):
    cam, field = look_at_camera(length, tilt_deg)
    markers = default_floor_markers(field) if length >= 2.5 else ()
    scene = Scene(field=field, floor_markers=markers, robots=(RobotSpec(),))
    return Renderer(cam, scene, NOISE)


@functools.cache
def default_renderer(n_robots=1, exposure=0.0):
    sensor = SensorSpec(read_noise=3.0, shot_noise_gain=0.0, exposure=exposure)
    return Renderer(default_camera(), default_scene(n_robots), sensor)


def heading_error(a, b):
    return float(np.angle(np.exp(1j * (a - b))))


# marker side in the image: about 23 px (the default field), 33 px and 50 px
@pytest.mark.parametrize("length", [3.0, 2.0, 1.4])
@pytest.mark.parametrize("tilt", [0.0, 20.0])
@pytest.mark.slow
def test_pose_sweep_sub_pixel(length, tilt):
    renderer = sweep_renderer(length, tilt)
    cam = renderer.camera
    locator = MarkerLocator(cam, [MarkerSpec()])
    rng = np.random.default_rng(int(10 * length + tilt))
    hx, hy = 0.5 * length - 0.16, 0.5 * 0.83 * length - 0.16
    spots = [(0.0, 0.0), (hx, hy), (-hx, 0.3 * hy), (0.4 * hx, -hy)]
    pos_err, head_err, corner_err, sides = [], [], [], []
    for k, heading in enumerate(np.radians(np.arange(0, 360, 30) + 7.0)):
        x, y = spots[k % len(spots)]
        frame = renderer.render(0.0, static_poses(np.array([[x, y, heading]])), rng)
        truth = frame.truth[0]
        meas = locator.locate(frame.image).measurements[0]
        pos_err.append(np.hypot(meas.x - truth.pose[0], meas.y - truth.pose[1]))
        head_err.append(heading_error(meas.theta, truth.pose[2]))
        corner_err.append(meas.corners_px - truth.corners_px)
        sides.append(meas.side_px)
    pos_err, head_err = np.array(pos_err), np.degrees(head_err)
    corner_rms = np.sqrt(np.mean(np.square(corner_err)))
    assert corner_rms < 0.06, (corner_rms, np.mean(sides))  # pixels
    assert np.sqrt(np.mean(pos_err**2)) < 0.3e-3 and pos_err.max() < 0.8e-3  # metres
    assert np.sqrt(np.mean(head_err**2)) < 0.15 and np.abs(head_err).max() < 0.4  # degrees


@pytest.mark.slow
def test_each_stage_on_a_rendered_frame():
    from wmrlab.vision.detect import MarkerDetector, detection_stages

    renderer = default_renderer(exposure=1.0 / 60.0)
    rng = np.random.default_rng(9)
    frame = renderer.render(0.0, constant_twist(np.array([[0.9, -0.6, 2.2]]), 0.5, 0.5), rng)
    truth = frame.truth[0]
    det = MarkerDetector("DICT_4X4_50")
    found = {m.marker_id: m for m in det.detect(frame.image).markers}
    assert set(found) == {0, 40, 41, 42, 43}  # the robot and the four floor markers
    robot = found[0]
    # ArUco's corners are within a pixel; the edge fit (in distorted pixels) within 0.1 px.
    assert np.max(np.abs(robot.aruco_corners_px - truth.corners_px)) < 1.0
    assert np.max(np.abs(robot.corners_px - truth.corners_px)) < 0.1
    assert robot.edge_rms_px < 0.1 and 20 < robot.side_px < 26
    stages = detection_stages(frame.image, det)
    u, v = np.rint(truth.corners_px.mean(axis=0)).astype(int)
    # The marker's black border is "on" in the threshold image, inverted as ArUco does.
    side = int(robot.side_px / 2)
    assert stages["threshold"][v - side : v + side, u - side : u + side].max() == 255
    meas = MarkerLocator(renderer.camera, [MarkerSpec()]).locate(frame.image).measurements[0]
    assert meas.residual_px < 0.2 and abs(meas.size_error) < 0.01
    assert np.max(np.abs(meas.corners_px - truth.corners_px)) < 0.1


def test_marker_height_parallax_is_corrected():
    renderer = default_renderer()
    rng = np.random.default_rng(1)
    pose = np.array([1.3, 1.05, 0.4])  # near a field corner
    frame = renderer.render(0.0, static_poses(pose[None]), rng)
    right = MarkerLocator(renderer.camera, [MarkerSpec()]).locate(frame.image).measurements[0]
    floor = MarkerLocator(renderer.camera, [MarkerSpec(height=0.0)]).locate(frame.image)
    wrong = floor.measurements[0]
    assert np.hypot(right.x - pose[0], right.y - pose[1]) < 1e-3
    # Projecting onto the floor instead of the marker plane is off by centimetres here.
    assert np.hypot(wrong.x - pose[0], wrong.y - pose[1]) > 0.05


@pytest.mark.slow
def test_marker_offset_gives_the_axle_midpoint():
    marker = MarkerSpec(offset=(0.03, -0.015))
    scene = Scene(robots=(RobotSpec(marker=marker),))
    renderer = Renderer(default_camera(), scene, NOISE)
    rng = np.random.default_rng(2)
    for pose in ([0.3, -0.4, 2.0], [-1.1, 0.8, -0.7]):
        frame = renderer.render(0.0, static_poses(np.array([pose])), rng)
        meas = MarkerLocator(renderer.camera, [marker]).locate(frame.image).measurements[0]
        assert np.hypot(meas.x - pose[0], meas.y - pose[1]) < 1e-3
        assert abs(heading_error(meas.theta, pose[2])) < np.radians(0.3)
        centre = marker.centre_in_field(np.array(pose))
        assert np.allclose(meas.marker_xy, centre[:2], atol=1e-3)


def test_several_robots_in_one_frame():
    renderer = default_renderer(3)
    rng = np.random.default_rng(3)
    poses = np.array([[-0.8, 0.5, 0.1], [0.2, -0.6, 2.5], [1.0, 0.7, -1.9]])
    frame = renderer.render(0.0, static_poses(poses), rng)
    markers = [t.marker for t in frame.truth]
    result = MarkerLocator(renderer.camera, markers).locate(frame.image, t=frame.t)
    assert sorted(result.measurements) == [0, 1, 2]
    for truth in frame.truth:
        meas = result.measurements[truth.marker.id]
        assert meas.t == frame.t
        assert np.hypot(meas.x - truth.pose[0], meas.y - truth.pose[1]) < 1e-3


def test_wrong_ids_are_not_reported_and_floor_markers_are_ignored():
    renderer = default_renderer(3)
    rng = np.random.default_rng(4)
    poses = np.array([[-0.8, 0.5, 0.1], [0.2, -0.6, 2.5], [1.0, 0.7, -1.9]])
    frame = renderer.render(0.0, static_poses(poses), rng)
    result = MarkerLocator(renderer.camera, [MarkerSpec(id=1), MarkerSpec(id=9)]).locate(
        frame.image
    )
    assert sorted(result.measurements) == [1]
    assert result.rejected == ()


def test_implausible_size_is_rejected():
    renderer = default_renderer()
    rng = np.random.default_rng(5)
    frame = renderer.render(0.0, static_poses(np.array([[0.2, 0.1, 0.3]])), rng)
    result = MarkerLocator(renderer.camera, [MarkerSpec(size=0.10)]).locate(frame.image)
    assert result.measurements == {}
    assert len(result.rejected) == 1 and "size" in result.rejected[0].reason


def test_motion_blur_measures_the_mid_exposure_pose():
    renderer = default_renderer(exposure=1.0 / 60.0)
    locator = MarkerLocator(renderer.camera, [MarkerSpec()])
    rng = np.random.default_rng(6)
    pos, head = [], []
    for _ in range(12):
        pose = np.array([rng.uniform(-1.3, 1.3), rng.uniform(-1.05, 1.05), rng.uniform(-3, 3)])
        frame = renderer.render(0.0, constant_twist(pose[None], 0.5, rng.uniform(-1, 1)), rng)
        meas = locator.locate(frame.image).measurements[0]
        truth = frame.truth[0].pose
        pos.append(np.hypot(meas.x - truth[0], meas.y - truth[1]))
        head.append(heading_error(meas.theta, truth[2]))
    assert np.sqrt(np.mean(np.square(pos))) < 0.5e-3
    assert np.degrees(np.sqrt(np.mean(np.square(head)))) < 0.3


@pytest.mark.parametrize(
    "sensor",
    [
        SensorSpec(read_noise=3.0, vignetting=0.35, lighting_gradient=(0.25, -0.2)),
        SensorSpec(read_noise=3.0, jpeg_quality=70),
        SensorSpec(read_noise=8.0, shot_noise_gain=0.2),
    ],
    ids=["lighting", "jpeg", "heavy-noise"],
)
def test_lighting_compression_and_noise(sensor):
    renderer = Renderer(default_camera(), default_scene(1), sensor)
    locator = MarkerLocator(renderer.camera, [MarkerSpec()])
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(6):
        pose = np.array([rng.uniform(-1.3, 1.3), rng.uniform(-1.05, 1.05), rng.uniform(-3, 3)])
        frame = renderer.render(0.0, constant_twist(pose[None], 0.3, 0.2), rng)
        meas = locator.locate(frame.image).measurements[0]
        errs.append(np.hypot(meas.x - frame.truth[0].pose[0], meas.y - frame.truth[0].pose[1]))
    assert max(errs) < 3e-3


def test_roi_search_equals_full_frame_and_falls_back():
    renderer = default_renderer()
    rng = np.random.default_rng(8)
    pose = np.array([0.7, -0.5, 1.0])
    frame = renderer.render(0.0, static_poses(pose[None]), rng)
    locator = MarkerLocator(renderer.camera, [MarkerSpec()])
    full = locator.locate(frame.image)
    near = locator.locate(frame.image, predictions={0: pose + [0.01, -0.01, 0.05]})
    far = locator.locate(frame.image, predictions={0: np.array([-1.0, 1.0, 0.0])})
    assert full.searches == {0: "full"} and near.searches == {0: "roi"}
    assert far.searches == {0: "full"} and 0 in far.measurements
    u0, v0, u1, v1 = near.rois[0]
    assert (u1 - u0) * (v1 - v0) < 0.05 * 720 * 480
    assert np.allclose(near.measurements[0].pose, full.measurements[0].pose, atol=2e-5)


def test_locator_checks_its_inputs():
    from wmrlab.vision.errors import VisionError

    cam = default_camera()
    with pytest.raises(VisionError):
        MarkerLocator(cam, [])
    with pytest.raises(VisionError):
        MarkerLocator(cam, [MarkerSpec(id=1), MarkerSpec(id=1)])
    locator = MarkerLocator(cam, [MarkerSpec()], DetectorParams())
    with pytest.raises(VisionError, match="does not match"):
        locator.locate(np.zeros((240, 320), np.uint8))
    assert locator.locate(np.zeros((480, 720), np.uint8)).measurements == {}
