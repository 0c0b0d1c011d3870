"""Marker detection: image checks, ArUco candidates and ids, sub-pixel corners.

:class:`MarkerDetector` wraps ``cv2.aruco.ArucoDetector`` for one dictionary and one set of
:class:`~wmrlab.vision.params.DetectorParams`; :meth:`MarkerDetector.detect` searches the whole
image or a region of interest and returns :class:`MarkerDetection` records in full-image pixels.
:func:`detection_stages` returns pictures of the intermediate stages for tuning.

With ``robust_fallback`` (the default) a detection whose edges are smeared by motion is fitted
as a swept square, and wanted ids ArUco did not return are looked for among quadrilaterals of
straight contour runs (smeared or partly occluded markers); see :mod:`wmrlab.vision.robust`.

Pixels follow the OpenCV convention: ``u`` right, ``v`` down, integer coordinates at pixel
centres. Corner order is ArUco's: top-left, top-right, bottom-right, bottom-left of the marker's
canonical image (marker frame ``(-s/2, +s/2)``, ``(+s/2, +s/2)``, ``(+s/2, -s/2)``,
``(-s/2, -s/2)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wmrlab.vision.edges import refine_corners_by_edges
from wmrlab.vision.errors import VisionError
from wmrlab.vision.markers import aruco_dictionary
from wmrlab.vision.params import DetectorParams
from wmrlab.vision.robust import (
    decode_quad,
    estimate_smear,
    iter_quad_candidates,
    marker_codes,
    refine_robust,
    side_ramps,
)

_ARUCO_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    # The edge fit starts from ArUco's polygon corners.
    "edges": cv2.aruco.CORNER_REFINE_NONE,
}

# Merges the two fields of an interlaced frame (no shift: centred on the row).
_VERTICAL_KERNEL = np.array([[0.25], [0.5], [0.25]], dtype=np.float32)

# Smallest image (either side) in which a marker search makes sense, pixels.
_MIN_IMAGE_SIDE = 8


@dataclass(frozen=True)
class MarkerDetection:
    """One marker found in an image.

    Attributes
    ----------
    marker_id : int
        Id in the detector's dictionary.
    corners_px : ndarray of shape (4, 2), pixels
        Refined corners, ArUco order (distorted image coordinates).
    aruco_corners_px : ndarray of shape (4, 2), pixels
        Corners as ArUco returned them (before the edge fit).
    edge_points_px : ndarray of shape (4, M, 2) or None, pixels
        Sub-pixel points on the four sides (side ``k`` from corner ``k`` to ``k + 1``; NaN
        where rejected), when the ``"edges"`` refinement ran.
    edge_rms_px : float
        RMS distance of the edge points from their fitted lines, pixels (NaN without edge fit).
    side_px : float
        Mean side length, pixels.
    """

    marker_id: int
    corners_px: np.ndarray
    aruco_corners_px: np.ndarray
    edge_points_px: np.ndarray | None
    edge_rms_px: float
    side_px: float


@dataclass(frozen=True)
class DetectionResult:
    """Everything one search found.

    Attributes
    ----------
    markers : tuple of MarkerDetection
        Accepted markers (decoded id, refinement succeeded).
    rejected_px : tuple of ndarray of shape (4, 2)
        Square candidates whose code did not decode, or whose refinement failed, pixels.
    roi : tuple of int or None
        ``(u0, v0, u1, v1)`` searched (half-open, pixels), or None for the whole image.
    """

    markers: tuple[MarkerDetection, ...]
    rejected_px: tuple[np.ndarray, ...]
    roi: tuple[int, int, int, int] | None


def as_gray(image: np.ndarray) -> np.ndarray:
    """The image as a C-contiguous 8-bit grey array, or a clear error.

    Parameters
    ----------
    image : ndarray of shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
        uint8, uint16 (scaled by 1/257), or float (0..1 maps to 0..255, clipped). Colour is
        BGR(A), as OpenCV reads it.

    Returns
    -------
    ndarray of shape (H, W), uint8

    Raises
    ------
    VisionError
        If ``image`` is not an array of a supported dtype and shape, is empty, or holds
        non-finite values.
    """
    if not isinstance(image, np.ndarray):
        raise VisionError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] in (1, 3, 4):
        channels = image.shape[2]
    elif image.ndim == 2:
        channels = 0
    else:
        raise VisionError(
            f"image shape {image.shape} not supported; expected (H, W), (H, W, 1), "
            "(H, W, 3) or (H, W, 4)"
        )
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise VisionError(f"image is empty (shape {image.shape})")
    dtype = image.dtype
    if dtype == np.uint8:
        img = image
    elif dtype == np.uint16:
        img = (image.astype(np.uint32) // 257).astype(np.uint8)
    elif dtype in (np.float16, np.float32, np.float64):
        if not np.all(np.isfinite(image)):
            raise VisionError("image has NaN or infinite values")
        img = np.clip(np.rint(image.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)
    else:
        raise VisionError(
            f"image dtype {dtype} not supported; expected uint8, uint16 or float (0..1)"
        )
    if channels == 1:
        img = img[:, :, 0]
    elif channels == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY)
    elif channels == 4:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGRA2GRAY)
    return np.ascontiguousarray(img)


class MarkerDetector:
    """ArUco detection with sub-pixel corners for one dictionary and one set of settings.

    Built once, then called per frame. Holds no per-frame state.

    Parameters
    ----------
    dictionary : str
        OpenCV predefined dictionary name, e.g. ``"DICT_4X4_50"``.
    params : DetectorParams, optional
        Detector settings (defaults if omitted).
    """

    def __init__(self, dictionary: str = "DICT_4X4_50", params: DetectorParams | None = None):
        self.dictionary_name = str(dictionary)
        self.params = params if params is not None else DetectorParams()
        if not isinstance(self.params, DetectorParams):
            raise VisionError(f"params must be DetectorParams, got {type(self.params).__name__}")
        self.dictionary = aruco_dictionary(self.dictionary_name)
        self.cells = int(self.dictionary.markerSize) + 2  # bits + one border cell each side
        self._aruco_params = _aruco_parameters(self.params)
        self._aruco = cv2.aruco.ArucoDetector(self.dictionary, self._aruco_params)
        # ArUco detectors whose dictionary holds only some wanted ids, with those ids in
        # dictionary order (see _aruco_for).
        self._wanted: dict[frozenset[int], tuple[cv2.aruco.ArucoDetector, np.ndarray]] = {}
        self._codes: dict[int, np.ndarray] = {}
        # Bit errors the fallback decoder accepts (as ArUco: correction bits times the rate).
        self.max_bit_errors = int(
            math.floor(int(self.dictionary.maxCorrectionBits) * self.params.error_correction_rate)
        )

    def detect(
        self,
        image: np.ndarray,
        roi: tuple[int, int, int, int] | None = None,
        ids: set[int] | frozenset[int] | None = None,
        perimeter_px: tuple[float, float] | None = None,
    ) -> DetectionResult:
        """Find markers in ``image`` (or in ``roi`` of it).

        Parameters
        ----------
        image : ndarray
            Grey or colour image, see :func:`as_gray`.
        roi : tuple of int, optional
            ``(u0, v0, u1, v1)``, half-open pixel box to search; clipped to the image.
        ids : set of int, optional
            Only these ids are returned; ArUco then decodes against these ids alone (same
            markers, faster), so markers of other ids end up among ``rejected_px``. The
            fallback for smeared or occluded markers (``robust_fallback``) only runs for
            given ids.
        perimeter_px : tuple of float, optional
            ``(min, max)`` perimeter the wanted markers can have in this image, pixels (e.g.
            from the camera and the marker size); it narrows the fallback's candidates
            (default: ``min_perimeter_px``, ``max_perimeter_px``).

        Returns
        -------
        DetectionResult
            Markers in full-image pixel coordinates.

        Raises
        ------
        VisionError
            On an image of unsupported type or shape.
        """
        gray = as_gray(image)
        h, w = gray.shape
        u0, v0, u1, v1 = 0, 0, w, h
        if roi is not None:
            u0, v0, u1, v1 = (int(round(float(x))) for x in roi)
            u0, v0 = max(u0, 0), max(v0, 0)
            u1, v1 = min(u1, w), min(v1, h)
        if u1 - u0 < _MIN_IMAGE_SIDE or v1 - v0 < _MIN_IMAGE_SIDE:
            return DetectionResult((), (), None if roi is None else (u0, v0, u1, v1))
        sub = gray[v0:v1, u0:u1]
        prepared = _prefilter(sub, self.params)
        aruco, id_map = self._aruco_for(ids)
        self._set_rates(aruco, max(sub.shape))
        corners, found_ids, rejected = aruco.detectMarkers(prepared)
        if found_ids is not None and id_map is not None:
            found_ids = id_map[found_ids.ravel()]
        offset = np.array([u0, v0], dtype=np.float64)
        markers: list[MarkerDetection] = []
        rejected_px = [np.asarray(r, dtype=np.float64).reshape(4, 2) + offset for r in rejected]
        if found_ids is not None:
            for c, marker_id in zip(corners, found_ids.ravel(), strict=True):
                mid = int(marker_id)
                quad = np.asarray(c, dtype=np.float64).reshape(4, 2) + offset
                if ids is not None and mid not in ids:
                    continue
                det = self._refine(gray, mid, quad)
                if det is None:
                    det = self._refine_robust(gray, mid, quad)
                if det is None:
                    rejected_px.append(quad)
                else:
                    markers.append(det)
        if self.params.robust_fallback and ids:
            missing = set(ids) - {m.marker_id for m in markers}
            if missing:
                markers.extend(self._fallback(gray, prepared, offset, missing, perimeter_px))
        return DetectionResult(
            tuple(markers), tuple(rejected_px), None if roi is None else (u0, v0, u1, v1)
        )

    def refine(
        self, image: np.ndarray, marker_id: int, corners_px: np.ndarray
    ) -> MarkerDetection | None:
        """Sub-pixel refinement of given corners.

        Parameters
        ----------
        image : ndarray
            Grey or colour image, see :func:`as_gray`.
        marker_id : int
            Id to record.
        corners_px : ndarray of shape (4, 2), pixels
            Initial corners (full-image coordinates, ArUco order).

        Returns
        -------
        MarkerDetection or None
            None if the refinement fails (too few edge points, corners moving too far).
        """
        return self._refine(as_gray(image), int(marker_id), np.asarray(corners_px, float))

    def _refine(self, gray: np.ndarray, marker_id: int, quad: np.ndarray) -> MarkerDetection | None:
        p = self.params
        side = float(np.mean(np.linalg.norm(np.roll(quad, -1, axis=0) - quad, axis=1)))
        if p.corner_refinement != "edges":
            return MarkerDetection(marker_id, quad, quad, None, float("nan"), side)
        if p.robust_fallback:
            smear = estimate_smear(gray, quad, side / self.cells, p.min_contrast)
            if not smear <= p.smear_threshold_px:
                # Smeared by motion (or not measurable): the whole-edge profiles are too short
                # for the ramp; fit the swept square instead.
                return self._refine_robust(gray, marker_id, quad, polish=False)
        fit = self._edge_fit(gray, quad, side / self.cells)
        if fit is None:
            return None
        corners, edges, rms = fit
        side = float(np.mean(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)))
        return MarkerDetection(marker_id, corners, quad, edges, rms, side)

    def refine_predicted(
        self, image: np.ndarray, marker_id: int, corners_px: np.ndarray
    ) -> MarkerDetection | None:
        """A marker fitted from predicted corners (e.g. a tracker's), its code verified.

        Parameters
        ----------
        image : ndarray
            Grey or colour image, see :func:`as_gray`.
        marker_id : int
            The id expected there.
        corners_px : ndarray of shape (4, 2), pixels
            Predicted corners, ArUco order (within about half a cell of the truth).

        Returns
        -------
        MarkerDetection or None
            None if the consensus fit fails or the fitted quad does not show ``marker_id``.
        """
        quad = np.asarray(corners_px, np.float64).reshape(4, 2)
        if not np.all(np.isfinite(quad)):
            return None
        return self._refine_robust(as_gray(image), int(marker_id), quad)

    def codes(self, ids) -> dict[int, np.ndarray]:
        """Inner bits of some ids (cached), see :func:`wmrlab.vision.robust.marker_codes`."""
        for i in ids:
            if i not in self._codes:
                self._codes.update(marker_codes(self.dictionary, [i]))
        return {i: self._codes[i] for i in ids}

    def verify(self, gray: np.ndarray, marker_id: int, corners_px: np.ndarray) -> bool:
        """Whether the quad shows marker ``marker_id`` in the expected rotation (decoded
        through the smear model when its edges are smeared, see
        :func:`wmrlab.vision.robust.decode_quad`)."""
        corners_px = np.asarray(corners_px, np.float64)
        side = float(np.mean(np.linalg.norm(np.roll(corners_px, -1, axis=0) - corners_px, axis=1)))

        def ramps():
            return side_ramps(gray, corners_px, side / self.cells, self.params.min_contrast)

        dec = decode_quad(
            gray,
            corners_px,
            self.codes([marker_id]),
            self.max_bit_errors,
            self.params.min_contrast,
            ramps,
        )
        return dec is not None and np.max(np.abs(dec[1] - corners_px)) < 1e-9

    def _fallback(self, gray, prepared, offset, missing, perimeter_px=None):
        """Smeared or occluded markers ArUco did not return, see :mod:`wmrlab.vision.robust`.

        Returns a list of MarkerDetection."""
        p = self.params
        lo, hi = p.min_perimeter_px, p.max_perimeter_px
        if perimeter_px is not None:
            lo, hi = max(lo, float(perimeter_px[0])), min(hi, float(perimeter_px[1]))
            if hi <= lo:
                return []
        out: list[MarkerDetection] = []
        codes = self.codes(sorted(missing))
        # Two thresholds: a wide window keeps a smeared marker one dark blob, ArUco's own
        # largest window separates a marker from a nearby dark object. (The second's quads
        # are often the first's again within a pixel, but a pixel can make a smeared marker
        # decode: they are all decoded.)
        for window, constant in (
            (p.robust_window, p.robust_threshold_constant),
            (p.adaptive_window_max, p.adaptive_constant),
        ):
            # One blob's quads at a time, decoded before the next blob is traced: the search
            # stops at the wanted marker.
            for quads in iter_quad_candidates(prepared, window, constant, lo, hi):
                self._decode_candidates(gray, quads, offset, codes, out)
                if not codes:
                    return out
        return out

    def _decode_candidates(self, gray, quads, offset, codes, out) -> None:
        """Decode and fit candidate quads (ROI pixels, ``+ offset``); each marker found is
        appended to ``out`` and its id popped from ``codes``."""
        p = self.params
        for q in quads:
            if not codes:
                break
            quad = q + offset
            side = float(np.mean(np.linalg.norm(np.roll(quad, -1, axis=0) - quad, axis=1)))

            def ramps(quad=quad, side=side):
                return side_ramps(gray, quad, side / self.cells, p.min_contrast)

            dec = decode_quad(gray, quad, codes, self.max_bit_errors, p.min_contrast, ramps)
            if dec is None:
                continue
            mid, corners = dec
            det = self._refine_robust(gray, mid, corners)
            if det is None:
                continue
            out.append(det)
            codes.pop(mid, None)

    def _refine_robust(
        self, gray: np.ndarray, marker_id: int, quad: np.ndarray, polish: bool = True
    ) -> MarkerDetection | None:
        p = self.params
        side = float(np.mean(np.linalg.norm(np.roll(quad, -1, axis=0) - quad, axis=1)))
        try:
            corners, edges, rms = refine_corners_robust(gray, quad, side / self.cells, p)
        except VisionError:
            return None
        if not self.verify(gray, marker_id, corners):
            return None
        side = float(np.mean(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)))
        if polish and p.corner_refinement == "edges":
            polished = self._polish(gray, corners, side)
            if polished is not None:
                corners, edges, rms = polished
                side = float(
                    np.mean(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1))
                )
        return MarkerDetection(marker_id, corners, quad, edges, rms, side)

    def _polish(self, gray, corners, side):
        """The whole-edge fit started from consensus corners, for a marker that is not smeared.

        The consensus fit locates each profile's 50 % crossing on the bilinear interpolation
        of the pixels. For a sharp (pixel-wide) edge that crossing depends on where the edge
        falls within its pixel, by up to about 0.1 px; the whole-edge fit's area measure does
        not. It needs corners within about a third of a cell to start from, which ArUco's
        polygon corners of a small-celled marker (3 px cells) often miss by a pixel, but the
        consensus corners meet. Returns ``(corners, edge_points, rms)``, or None when the
        marker is smeared (the consensus fit is the model then), the fit fails, or it moves a
        corner by more than ``robust_tolerance_px`` (profiles an occluder spoils that the
        consensus fit had rejected).
        """
        p = self.params
        cell = side / self.cells
        smear = estimate_smear(gray, corners, cell, p.min_contrast)
        if not smear <= p.smear_threshold_px:
            return None
        fit = self._edge_fit(gray, corners, cell)
        if fit is None:
            return None
        if np.max(np.linalg.norm(fit[0] - corners, axis=1)) > p.robust_tolerance_px:
            return None
        return fit

    def _edge_fit(self, gray, corners, cell_px):
        """The whole-edge fit (:func:`wmrlab.vision.edges.refine_corners_by_edges`) from ``corners``
        with the detector's edge settings: ``(corners, edge_points, rms)``, or None where it
        fails."""
        p = self.params
        try:
            return refine_corners_by_edges(
                gray,
                corners,
                cell_px=cell_px,
                n_samples=p.edge_samples,
                margin=p.edge_margin,
                half_width=p.edge_half_width,
                iterations=p.edge_iterations,
                min_contrast=p.min_contrast,
            )
        except VisionError:
            return None

    def _aruco_for(self, ids) -> tuple[cv2.aruco.ArucoDetector, np.ndarray | None]:
        """The ArUco detector to search for ``ids`` with, and the ids of its dictionary's
        entries (None: the whole dictionary, entry = id).

        ArUco compares every candidate's bits with every entry of its dictionary in the four
        rotations, which for AprilTag 36h11 (587 entries) is a good part of a full-frame
        search. Given wanted ids, a dictionary of those entries alone gives the same
        markers: the accepted bit errors (``error_correction_rate`` times the full
        dictionary's correction bits, kept) are fewer than half the distance between any two
        entries, so a candidate within them of a wanted entry is nearest to it in the full
        dictionary too. Markers of other ids are then among the rejected candidates.
        """
        if not ids:
            return self._aruco, None
        key = frozenset(int(i) for i in ids)
        entry = self._wanted.get(key)
        if entry is None:
            n = int(self.dictionary.bytesList.shape[0])
            wanted = np.array(sorted(key), dtype=np.int64)
            if wanted.min() < 0 or wanted.max() >= n:
                return self._aruco, None  # ids the dictionary does not have: as given
            small = cv2.aruco.Dictionary(
                self.dictionary.bytesList[wanted],
                int(self.dictionary.markerSize),
                int(self.dictionary.maxCorrectionBits),
            )
            entry = (cv2.aruco.ArucoDetector(small, self._aruco_params), wanted)
            if len(self._wanted) >= 16:  # a bound, for callers that keep changing the ids
                self._wanted.clear()
            self._wanted[key] = entry
        return entry

    def _set_rates(self, aruco: cv2.aruco.ArucoDetector, size_px: int) -> None:
        # ArUco's perimeter limits are rates of the larger image side; ours are pixels.
        p = self._aruco_params
        p.minMarkerPerimeterRate = float(self.params.min_perimeter_px) / size_px
        p.maxMarkerPerimeterRate = float(self.params.max_perimeter_px) / size_px
        aruco.setDetectorParameters(p)


def refine_corners_robust(gray, quad, cell_px, params: DetectorParams):
    """:func:`wmrlab.vision.robust.refine_robust` with the detector's settings."""
    return refine_robust(
        gray,
        quad,
        cell_px,
        n_samples=params.robust_samples,
        min_contrast=params.min_contrast,
        tol_px=params.robust_tolerance_px,
    )


def _aruco_parameters(params: DetectorParams) -> cv2.aruco.DetectorParameters:
    p = cv2.aruco.DetectorParameters()
    p.adaptiveThreshWinSizeMin = params.adaptive_window_min
    p.adaptiveThreshWinSizeMax = params.adaptive_window_max
    p.adaptiveThreshWinSizeStep = params.adaptive_window_step
    p.adaptiveThreshConstant = params.adaptive_constant
    p.polygonalApproxAccuracyRate = params.polygon_accuracy
    p.errorCorrectionRate = params.error_correction_rate
    p.cornerRefinementMethod = _ARUCO_REFINE[params.corner_refinement]
    p.cornerRefinementWinSize = params.subpix_window
    p.useAruco3Detection = params.use_aruco3
    # Our markers are small (tens of pixels): let candidates get close to the image border
    # of an ROI and to each other.
    p.minDistanceToBorder = 1
    return p


def _prefilter(gray: np.ndarray, params: DetectorParams) -> np.ndarray:
    if params.prefilter == "gaussian":
        k = params.prefilter_size
        return cv2.GaussianBlur(gray, (k, k), 0)
    if params.prefilter == "median":
        return cv2.medianBlur(gray, params.prefilter_size)
    if params.prefilter == "vertical":
        return cv2.filter2D(gray, -1, _VERTICAL_KERNEL, borderType=cv2.BORDER_REPLICATE)
    return gray


def detection_stages(image: np.ndarray, detector: MarkerDetector) -> dict[str, np.ndarray]:
    """Pictures of the detection stages, for tuning and documentation.

    Parameters
    ----------
    image : ndarray
        Grey or colour image, see :func:`as_gray`.
    detector : MarkerDetector
        The detector whose settings are shown.

    Returns
    -------
    dict of str to ndarray of shape (H, W, 3), uint8 BGR
        ``"threshold"``: the adaptive threshold (smallest window) ArUco starts from;
        ``"candidates"``: every contour of the threshold image (grey) and the square
        candidates (yellow); ``"rejected"``: candidates whose code did not decode (red);
        ``"final"``: accepted markers with ids, ArUco corners (blue) and refined corners
        and edge points (green).
    """
    gray = as_gray(image)
    p = detector.params
    prepared = _prefilter(gray, p)
    win = p.adaptive_window_min | 1
    thresh = cv2.adaptiveThreshold(
        prepared, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, win, p.adaptive_constant
    )
    result = detector.detect(gray)
    base = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)

    candidates = base.copy()
    contours, _ = cv2.findContours(thresh, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(candidates, contours, -1, (128, 128, 128), 1)
    quads = [m.aruco_corners_px for m in result.markers] + list(result.rejected_px)
    for q in quads:
        cv2.polylines(candidates, [np.rint(q).astype(np.int32)], True, (0, 255, 255), 1)

    rejected = base.copy()
    for q in result.rejected_px:
        cv2.polylines(rejected, [np.rint(q).astype(np.int32)], True, (0, 0, 255), 1)

    final = base.copy()
    for m in result.markers:
        cv2.polylines(final, [np.rint(m.aruco_corners_px).astype(np.int32)], True, (255, 0, 0), 1)
        if m.edge_points_px is not None:
            pts = m.edge_points_px.reshape(-1, 2)
            for u, v in pts[np.all(np.isfinite(pts), axis=1)]:
                final[int(round(v)) % final.shape[0], int(round(u)) % final.shape[1]] = (0, 200, 0)
        for u, v in m.corners_px:
            cv2.circle(final, (int(round(u)), int(round(v))), 2, (0, 255, 0), 1)
        u, v = m.corners_px[0]
        cv2.putText(
            final,
            str(m.marker_id),
            (int(u), int(v) - 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 255, 0),
            1,
        )
    return {
        "threshold": cv2.cvtColor(thresh, cv2.COLOR_GRAY2BGR),
        "candidates": candidates,
        "rejected": rejected,
        "final": final,
    }
