"""Camera calibration from images alone: intrinsics from a ChArUco board, the floor plane from
fixed floor markers.

1. :func:`calibrate_intrinsics`: ChArUco corners of several views of a board
   (:class:`wmrlab.vision.targets.BoardSpec`) feed ``cv2.calibrateCamera``; the RMS reprojection
   error is reported.
2. :func:`calibrate_extrinsics`: the floor markers (:class:`wmrlab.vision.targets.FloorMarker`, at
   known field positions, :func:`~wmrlab.vision.targets.default_floor_layout` or a layout file, see
   :mod:`wmrlab.vision.targets`) are detected in one image of the field, their corners refined by
   whole-edge line fits in undistorted coordinates, and ``cv2.solvePnP`` gives the camera pose
   ``camera_from_field``.
3. :func:`calibrate_camera` does both and returns a :class:`~wmrlab.vision.camera.Camera`, ready for
   :func:`~wmrlab.vision.camera_file.camera_to_toml`.

The targets (board, floor markers, layout file) live in :mod:`wmrlab.vision.targets`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from wmrlab.vision.camera import Camera
from wmrlab.vision.detect import MarkerDetector, as_gray
from wmrlab.vision.edges import corners_from_edge_points
from wmrlab.vision.errors import VisionError
from wmrlab.vision.lens import undistort_normalized
from wmrlab.vision.params import DetectorParams
from wmrlab.vision.targets import (
    BoardSpec,
    FloorMarker,
    default_floor_layout,
    floor_layout_from_toml,
    floor_layout_to_toml,
)

__all__ = [
    "MIN_BOARD_CORNERS",
    "MIN_VIEWS",
    "BoardSpec",
    "BoardView",
    "CalibrationResult",
    "ExtrinsicsResult",
    "FloorMarker",
    "IntrinsicsResult",
    "calibrate_camera",
    "calibrate_extrinsics",
    "calibrate_intrinsics",
    "default_floor_layout",
    "detect_board",
    "floor_layout_from_toml",
    "floor_layout_to_toml",
    "refine_saddle_points",
]

# Fewest ChArUco corners a view needs to count, and fewest views for a calibration.
MIN_BOARD_CORNERS = 8
MIN_VIEWS = 3


@dataclass(frozen=True)
class BoardView:
    """ChArUco corners found in one image.

    Attributes
    ----------
    object_points : ndarray of shape (N, 3), metres
        Corner positions on the board.
    image_points : ndarray of shape (N, 2), pixels
    ids : ndarray of shape (N,), int
    """

    object_points: np.ndarray
    image_points: np.ndarray
    ids: np.ndarray


def refine_saddle_points(
    gray: np.ndarray, points_px: np.ndarray, sigma: float = 1.0, iterations: int = 6
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel chessboard corners as saddle points of the smoothed image.

    A quadratic ``a x^2 + b x y + c y^2 + d x + e y + f`` is fitted (least squares) to the
    Gaussian-smoothed image on a 3 x 3 grid of one-pixel spacing around each point, the point is
    moved to the quadratic's stationary point, and this repeats. On ChArUco boards the tight
    window keeps the markers inside the white squares out of the fit; on rendered views this
    is about five times more accurate than ``cornerSubPix``.

    Parameters
    ----------
    gray : ndarray of shape (H, W), uint8
    points_px : ndarray of shape (N, 2), pixels
        Initial corners (within about a pixel).
    sigma : float
        Standard deviation of the Gaussian smoothing, pixels.
    iterations : int
        Refinement passes.

    Returns
    -------
    points : ndarray of shape (N, 2), pixels
    ok : ndarray of shape (N,), bool
        False where the fit is not a saddle or wandered more than 1.5 px.
    """
    g = cv2.GaussianBlur(np.asarray(gray, dtype=np.float32), (0, 0), float(sigma))
    dy, dx = (a.ravel().astype(np.float64) for a in np.mgrid[-1:2, -1:2])
    design = np.stack([dx * dx, dx * dy, dy * dy, dx, dy, np.ones(9)], axis=1)
    solve = np.linalg.pinv(design)  # (6, 9)
    start = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    pts = start.copy()
    ok = np.ones(len(pts), dtype=bool)
    for _ in range(iterations):
        map_x = (pts[:, 0:1] + dx[None, :]).astype(np.float32)
        map_y = (pts[:, 1:2] + dy[None, :]).astype(np.float32)
        patch = cv2.remap(g, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        a, b, c, d, e, _ = (patch.astype(np.float64) @ solve.T).T
        det = 4.0 * a * c - b * b  # saddle: negative
        ok &= det < -1e-9
        safe = np.where(ok, det, -1.0)
        step_x = (-2.0 * c * d + b * e) / safe
        step_y = (-2.0 * a * e + b * d) / safe
        step = np.stack([step_x, step_y], axis=1)
        step[~ok] = 0.0
        step = np.clip(step, -0.5, 0.5)
        pts = pts + step
    ok &= np.all(np.abs(pts - start) <= 1.5, axis=1)
    return pts, ok


def detect_board(image: np.ndarray, board: BoardSpec) -> BoardView:
    """ChArUco corners of ``board`` in ``image`` (possibly none).

    Parameters
    ----------
    image : ndarray
        Grey or colour image (see :func:`wmrlab.vision.detect.as_gray`).
    board : BoardSpec

    Returns
    -------
    BoardView
        Empty arrays when the board is not found.
    """
    gray = as_gray(image)
    b = board.cv_board()
    detector = cv2.aruco.CharucoDetector(b)
    corners, ids, _, _ = detector.detectBoard(gray)
    if corners is None or ids is None or len(ids) == 0:
        return BoardView(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0, dtype=int))
    ids = ids.ravel().astype(int)
    pts, ok = refine_saddle_points(gray, np.asarray(corners, dtype=np.float64).reshape(-1, 2))
    obj = np.asarray(b.getChessboardCorners(), dtype=np.float64)[ids[ok]]
    return BoardView(obj, pts[ok], ids[ok])


@dataclass(frozen=True)
class IntrinsicsResult:
    """Outcome of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    K : ndarray of shape (3, 3)
        Intrinsic matrix, pixels.
    dist : ndarray of shape (5,)
        ``(k1, k2, p1, p2, k3)``.
    rms_px : float
        RMS reprojection error over all corners, pixels.
    view_rms_px : ndarray of shape (n_views,)
        RMS reprojection error per view used, pixels.
    views_used : tuple of int
        Indices (into the images given) of the views used.
    n_points : int
        ChArUco corners used.
    image_size : tuple of int
        ``(width, height)``, pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    view_rms_px: np.ndarray
    views_used: tuple[int, ...]
    n_points: int
    image_size: tuple[int, int]


def calibrate_intrinsics(
    images: Sequence[np.ndarray], board: BoardSpec, fix_k3: bool = True
) -> IntrinsicsResult:
    """Intrinsics and distortion from views of a ChArUco board.

    Parameters
    ----------
    images : sequence of ndarray
        Views of the board at varied poses, all of one size.
    board : BoardSpec
    fix_k3 : bool
        Keep the sixth-order radial coefficient at zero (recommended unless the lens is strongly
        distorted and the views cover the image corners).

    Returns
    -------
    IntrinsicsResult

    Raises
    ------
    VisionError
        With fewer than ``MIN_VIEWS`` usable views, or images of different sizes.
    """
    obj_list, img_list, used = [], [], []
    size = None
    for i, image in enumerate(images):
        gray = as_gray(image)
        if size is None:
            size = (gray.shape[1], gray.shape[0])
        elif size != (gray.shape[1], gray.shape[0]):
            raise VisionError(
                f"board image {i} is {gray.shape[1]}x{gray.shape[0]}, expected "
                f"{size[0]}x{size[1]} like the first"
            )
        view = detect_board(gray, board)
        if len(view.ids) < MIN_BOARD_CORNERS or _collinear(view.object_points):
            continue
        obj_list.append(view.object_points.astype(np.float32).reshape(-1, 1, 3))
        img_list.append(view.image_points.astype(np.float32).reshape(-1, 1, 2))
        used.append(i)
    if len(used) < MIN_VIEWS:
        raise VisionError(
            f"only {len(used)} of {len(images)} board images show at least "
            f"{MIN_BOARD_CORNERS} ChArUco corners, need {MIN_VIEWS} (is the board "
            f"{board.squares_x}x{board.squares_y} {board.dictionary} right?)"
        )
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
        obj_list, img_list, size, None, None, flags=flags, criteria=criteria
    )
    dist = np.asarray(dist, dtype=np.float64).ravel()
    dist = np.concatenate([dist, np.zeros(5)])[:5]
    K = np.asarray(K, dtype=np.float64)
    K[0, 1] = 0.0
    return IntrinsicsResult(
        K,
        dist,
        float(rms),
        np.asarray(per_view, dtype=np.float64).ravel(),
        tuple(used),
        int(sum(len(o) for o in obj_list)),
        size,
    )


def _collinear(points: np.ndarray) -> bool:
    d = points[:, :2] - points[:, :2].mean(axis=0)
    s = np.linalg.svd(d, compute_uv=False)
    return bool(len(s) < 2 or s[1] < 1e-6 * max(s[0], 1e-12))


@dataclass(frozen=True)
class ExtrinsicsResult:
    """Outcome of :func:`calibrate_extrinsics`.

    Attributes
    ----------
    rvec, tvec : ndarray of shape (3,)
        ``camera_from_field``: ``X_camera = R(rvec) X_field + tvec``, radians and metres.
    rms_px : float
        RMS reprojection error of the floor-marker corners, pixels.
    marker_ids : tuple of int
        Floor markers found and used.
    """

    rvec: np.ndarray
    tvec: np.ndarray
    rms_px: float
    marker_ids: tuple[int, ...]


def calibrate_extrinsics(
    image: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    layout: Sequence[FloorMarker] | None = None,
    params: DetectorParams | None = None,
) -> ExtrinsicsResult:
    """Camera pose over the field from the fixed floor markers seen in one image.

    Parameters
    ----------
    image : ndarray
        An image of the field showing the floor markers (no need for robots to be absent).
    K : ndarray of shape (3, 3)
        Intrinsic matrix, pixels.
    dist : ndarray of shape (5,)
        Distortion ``(k1, k2, p1, p2, k3)``.
    layout : sequence of FloorMarker, optional
        Known marker positions (:func:`default_floor_layout` if omitted).
    params : DetectorParams, optional
        Detector settings (the ``"edges"`` refinement is used whatever they say).

    Returns
    -------
    ExtrinsicsResult

    Raises
    ------
    VisionError
        If fewer than two floor markers are found (8 corners).
    """
    layout = tuple(default_floor_layout() if layout is None else layout)
    if not layout:
        raise VisionError("the floor-marker layout is empty")
    p = (params or DetectorParams()).replace(corner_refinement="edges")
    K = np.asarray(K, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64)
    gray = as_gray(image)
    obj, norm, used = [], [], []
    for name in sorted({m.dictionary for m in layout}):
        markers = {m.id: m for m in layout if m.dictionary == name}
        result = MarkerDetector(name, p).detect(gray, ids=set(markers))
        for det in result.markers:
            if det.marker_id in used:
                raise VisionError(f"floor marker {det.marker_id} appears twice in the image")
            pts = det.edge_points_px.reshape(-1, 2)
            xy = _undistort(pts, K, dist).reshape(det.edge_points_px.shape)
            try:
                corners_xy, _ = corners_from_edge_points(xy)
            except VisionError:
                continue
            obj.append(markers[det.marker_id].corners_in_field())
            norm.append(corners_xy)
            used.append(det.marker_id)
    if len(used) < 2:
        raise VisionError(
            f"found {len(used)} of the {len(layout)} floor markers (ids "
            f"{sorted(m.id for m in layout)}), need at least 2 to place the camera"
        )
    obj_pts = np.concatenate(obj).astype(np.float64)
    img_pts = np.concatenate(norm).astype(np.float64)
    eye, zero = np.eye(3), np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(obj_pts, img_pts, eye, zero, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise VisionError("solvePnP failed on the floor markers")
    rvec, tvec = cv2.solvePnPRefineLM(obj_pts, img_pts, eye, zero, rvec, tvec)
    proj, _ = cv2.projectPoints(obj_pts, rvec, tvec, eye, zero)
    f = 0.5 * (K[0, 0] + K[1, 1])
    rms = float(f * np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img_pts) ** 2, axis=1))))
    return ExtrinsicsResult(rvec.ravel(), tvec.ravel(), rms, tuple(used))


def _undistort(px: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    out = np.full(px.shape, np.nan)
    ok = np.all(np.isfinite(px), axis=1)
    xy_d = np.stack([(px[ok, 0] - K[0, 2]) / K[0, 0], (px[ok, 1] - K[1, 2]) / K[1, 1]], axis=1)
    out[ok] = undistort_normalized(xy_d, dist)
    return out


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of :func:`calibrate_camera`: the camera and both reports."""

    camera: Camera
    intrinsics: IntrinsicsResult
    extrinsics: ExtrinsicsResult


def calibrate_camera(
    board_images: Sequence[np.ndarray],
    floor_image: np.ndarray,
    board: BoardSpec | None = None,
    layout: Sequence[FloorMarker] | None = None,
    fps: float = 29.97,
    fix_k3: bool = True,
    params: DetectorParams | None = None,
) -> CalibrationResult:
    """Full calibration: intrinsics from board views, pose from the floor markers.

    Parameters
    ----------
    board_images : sequence of ndarray
        ChArUco board views.
    floor_image : ndarray
        A view of the field with the floor markers, same size as the board views.
    board : BoardSpec, optional
        The board (default :class:`BoardSpec`).
    layout : sequence of FloorMarker, optional
        Floor-marker positions (default :func:`default_floor_layout`).
    fps : float
        Frame rate to record in the camera description, frames per second.
    fix_k3 : bool
        See :func:`calibrate_intrinsics`.
    params : DetectorParams, optional
        Detector settings for the floor markers.

    Returns
    -------
    CalibrationResult
    """
    intr = calibrate_intrinsics(board_images, board or BoardSpec(), fix_k3=fix_k3)
    gray = as_gray(floor_image)
    if (gray.shape[1], gray.shape[0]) != intr.image_size:
        raise VisionError(
            f"floor image is {gray.shape[1]}x{gray.shape[0]}, expected "
            f"{intr.image_size[0]}x{intr.image_size[1]} like the board images"
        )
    extr = calibrate_extrinsics(gray, intr.K, intr.dist, layout, params)
    camera = Camera(
        width=intr.image_size[0],
        height=intr.image_size[1],
        fps=fps,
        K=intr.K,
        dist=intr.dist,
        rvec=extr.rvec,
        tvec=extr.tvec,
    )
    return CalibrationResult(camera, intr, extr)
