"""Calibration views: cv2.calibrateCamera on rendered ChArUco views recovers the camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wmrlab.sim_camera.calibration_views import calibration_views, random_board_poses
from wmrlab.sim_camera.errors import SceneError
from wmrlab.vision.camera import default_camera
from wmrlab.vision.targets import BoardSpec


@pytest.fixture(scope="module")
def views():
    return calibration_views(default_camera(), np.random.default_rng(1), n_views=15)


@pytest.mark.slow
def test_calibrate_camera_recovers_intrinsics_and_board_poses(views):
    cam = views.camera
    board = views.board.cv_board()
    det = cv2.aruco.CharucoDetector(board)
    objs, imgs, used = [], [], []
    for k, image in enumerate(views.images):
        corners, ids, _, _ = det.detectBoard(image)
        assert ids is not None and len(ids) >= 12, f"view {k}: board not found"
        obj, img = board.matchImagePoints(corners, ids)
        objs.append(obj)
        imgs.append(img)
        used.append(k)
        # Detected chessboard corners sit where the true board pose projects them (to the
        # accuracy of OpenCV's corner refinement on 16-35 px squares).
        truth, _ = cv2.projectPoints(
            views.board.chessboard_corners()[ids.ravel()],
            views.rvecs[k],
            views.tvecs[k],
            cam.K,
            cam.dist,
        )
        err = np.linalg.norm(corners.reshape(-1, 2) - truth.reshape(-1, 2), axis=1)
        assert np.median(err) < 0.3
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        objs, imgs, (cam.width, cam.height), None, None
    )
    assert rms < 0.3
    assert K[0, 0] == pytest.approx(cam.K[0, 0], rel=0.005)
    assert K[1, 1] == pytest.approx(cam.K[1, 1], rel=0.005)
    assert K[0, 2] == pytest.approx(cam.K[0, 2], abs=2.0)
    assert K[1, 2] == pytest.approx(cam.K[1, 2], abs=2.0)
    assert dist.ravel()[0] == pytest.approx(cam.dist[0], abs=0.01)
    for k, r, t in zip(used, rvecs, tvecs, strict=True):
        assert np.allclose(r.ravel(), views.rvecs[k], atol=0.02)
        assert np.allclose(t.ravel(), views.tvecs[k], atol=0.01)


@pytest.mark.slow
def test_views_are_varied_and_in_view(views):
    cam = views.camera
    assert len(views.images) == 15
    assert all(im.shape == (cam.height, cam.width) and im.dtype == np.uint8 for im in views.images)
    tilts = np.degrees(np.linalg.norm(views.rvecs, axis=1))
    assert tilts.max() - tilts.min() > 15
    assert np.ptp(views.tvecs[:, 2]) > 0.3
    sx, sy = views.board.size
    for r, t in zip(views.rvecs, views.tvecs, strict=True):
        px, _ = cv2.projectPoints(np.array([[0, 0, 0], [sx, sy, 0.0]]), r, t, cam.K, cam.dist)
        assert np.all(px >= 0) and np.all(px[:, 0, 0] < cam.width)


def test_views_are_deterministic():
    cam = default_camera()
    a = calibration_views(cam, np.random.default_rng(3), n_views=2)
    b = calibration_views(cam, np.random.default_rng(3), n_views=2)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a.images, b.images, strict=True))
    assert np.array_equal(a.rvecs, b.rvecs)


def test_bad_board_poses():
    with pytest.raises(SceneError, match="could not place"):
        random_board_poses(
            default_camera(),
            BoardSpec(square_size=0.5, marker_size=0.4),
            1,
            np.random.default_rng(0),
            distance=(0.5, 0.6),
        )
