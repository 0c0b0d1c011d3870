"""The renderer's compiled building blocks against hand-computed answers: the corner
interpolation, the robot geometry layout and its surfaces, the sub-pixel pattern."""

from __future__ import annotations

import numpy as np
import pytest

from wmrlab.sim_camera import kernels
from wmrlab.sim_camera.sampling import spread_order, subsample_weights
from wmrlab.sim_camera.scene import RobotSpec
from wmrlab.vision.markers import MarkerSpec


def test_corner_lerp_is_bilinear_interpolation():
    rng = np.random.default_rng(4)
    F = rng.normal(size=(3, 4, 2))
    ss_w = subsample_weights(4)
    f = (np.arange(4) + 0.5) / 4
    for q in range(ss_w.shape[0]):
        # Recover the sub-pixel position (fu, fv) from the weights and interpolate by hand.
        fu = ss_w[q, 1] + ss_w[q, 3]
        fv = ss_w[q, 2] + ss_w[q, 3]
        assert fu in f and fv in f
        r, c = 1, 2
        top = (1 - fu) * F[r, c] + fu * F[r, c + 1]
        bot = (1 - fu) * F[r + 1, c] + fu * F[r + 1, c + 1]
        want = (1 - fv) * top + fv * bot
        assert kernels.corner_lerp(F, r, c, ss_w, q) == pytest.approx(tuple(want), abs=1e-14)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_subsamples_are_the_stratified_grid_in_symmetric_pairs(n):
    w = subsample_weights(n)
    assert w.shape == (n * n, 4) and np.allclose(w.sum(axis=1), 1.0, atol=1e-15)
    order = spread_order(n)
    assert sorted(order.tolist()) == list(range(n * n))
    fu, fv = w[:, 1] + w[:, 3], w[:, 2] + w[:, 3]
    start = n % 2  # odd n: the centre comes first, alone
    if start:
        assert (fu[0], fv[0]) == pytest.approx((0.5, 0.5))
    # Each following pair is point-symmetric about the pixel centre.
    assert np.allclose(fu[start::2] + fu[start + 1 :: 2], 1.0)
    assert np.allclose(fv[start::2] + fv[start + 1 :: 2], 1.0)


def test_robot_geometry_layout_and_surfaces_seen_straight_down():
    spec = RobotSpec(marker=MarkerSpec(size=0.15, height=0.12, offset=(0.0, 0.0)))
    boxes = spec.boxes()
    half_paper = 0.15 / 2 + spec.appearance.paper_margin
    geo = kernels.robot_geometry(boxes, (0.0, 0.0, 0.15, half_paper))
    assert len(geo) == kernels.GEO_SIZE
    assert geo[kernels.GEO_CHASSIS + kernels.BOX_ZTOP] == 0.12
    assert geo[kernels.GEO_LEFT_WHEEL + kernels.BOX_Y0] == boxes[1, 2]
    assert geo[kernels.GEO_BOUND + kernels.BOX_X1] == boxes[:, 1].max()
    assert geo[kernels.GEO_MARKER + kernels.MARKER_PAPER_HALF] == half_paper
    cells = spec.marker.cells()
    n = cells.shape[0]
    bits = sum(1 << k for k, b in enumerate(cells.astype(bool).ravel()) if b)
    mlo, mhi = np.uint64(bits & (2**64 - 1)), np.uint64(bits >> 64)
    # Robot at (0.4, -0.2) heading +90 degrees: robot x (forward) is field +y, robot y is -x.
    px, py, cs, sn = 0.4, -0.2, 0.0, 1.0

    def seen(forward, left):
        ax, ay = px - left, py + forward  # field point of robot-frame (forward, left)
        return kernels.robot_material(ax, ay, 0.0, 0.0, px, py, cs, sn, geo, mlo, mhi, n)

    a = spec.appearance
    assert seen(0.0, 0.0) in (kernels.ROBOT_INK, kernels.ROBOT_PAPER)
    # The outer cells of a marker are its black border; its paper margin is white.
    assert seen(0.15 / 2 - 1e-4, 0.0) == kernels.ROBOT_INK
    assert seen(0.15 / 2 + 0.01, 0.0) == kernels.ROBOT_PAPER
    assert seen(a.plate_front - 0.005, 0.0) == kernels.ROBOT_PLATE
    # A vertical ray outside the plate but over a wheel sees the wheel's top.
    assert seen(0.0, a.wheel_track / 2 + a.wheel_width / 2 - 1e-3) == kernels.ROBOT_LEFT_WHEEL_TOP
    assert seen(0.0, -(a.wheel_track / 2 + a.wheel_width / 2 - 1e-3)) == (
        kernels.ROBOT_RIGHT_WHEEL_TOP
    )
    assert seen(a.plate_front + 0.05, 0.0) == kernels.ROBOT_NONE
    assert len(kernels.ROBOT_MATERIALS) == kernels.ROBOT_RIGHT_WHEEL_SIDE + 1


def test_floor_surfaces_by_name():
    fparams = np.array([1.5, 1.25, 0.03, 0.3, 0.05])  # half length, half width, line, circle, band
    none = np.zeros((0, 6)), np.ones((0, 1, 1), np.uint8), np.ones(0, np.int64)

    def floor(x, y):
        return kernels.floor_material(x, y, fparams, *none)

    assert floor(0.7, 0.6) == kernels.FLOOR_FIELD
    assert floor(0.0, 0.6) == kernels.FLOOR_LINE  # centre line
    assert floor(0.3, 0.0) == kernels.FLOOR_LINE  # centre circle
    assert floor(1.52, 0.0) == kernels.FLOOR_BOUNDARY
    assert floor(1.7, 0.0) == kernels.FLOOR_SURROUND
    assert len(kernels.FLOOR_MATERIALS) == kernels.FLOOR_INK + 1
