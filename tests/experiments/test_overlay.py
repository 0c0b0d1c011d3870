"""The overlay video's drawing (wmrlab.experiments.outputs.video) on rendered frames.

Ground truth: the rendered frame itself. An overlay pixel must be a blend of the frame's pixel
and the overlay colour, ``out = (1 - a) frame + a colour`` with one ``a`` for the three channels,
so anti-aliased edges fade into the image, never into black. The text panel must not cover the
field: its boxes are checked against the projected field corners and floor-marker corners.
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from wmrlab.control import make_trajectory
from wmrlab.experiments.outputs import video
from wmrlab.experiments.outputs.video import REFERENCE, OverlayDrawer
from wmrlab.experiments.sim.loop import COLUMNS
from wmrlab.sim_camera import Renderer, RobotSpec, Scene, constant_twist
from wmrlab.vision.camera import default_camera

HEIGHT = 0.12  # marker height of the default scenario, m


@pytest.fixture(scope="module")
def setup():
    camera = default_camera()
    renderer = Renderer(camera, Scene(robots=(RobotSpec(),)))
    traj = make_trajectory("field-round-rectangle")
    ref = traj.evaluate(np.linspace(0.0, 40.0, 2000))
    return camera, renderer, np.column_stack([ref.x, ref.y])


def record(renderer, t, pose, found=True, status="tracking", offset=(0.004, 0.003, 0.01)):
    frame = renderer.render(t, constant_twist(pose, 0.3, 0.0, t), np.random.default_rng(1))
    est = pose + np.asarray(offset)
    return SimpleNamespace(
        t=t,
        image=frame.image,
        truth=pose,
        found=found,
        estimate=est if found else None,
        corners_px=frame.truth[0].corners_px if found else None,
        status=status,
    )


def row(**values):
    r = np.zeros(len(COLUMNS))
    for k, v in values.items():
        r[COLUMNS.index(k)] = v
    return r


def test_reference_path_blends_with_the_frame_no_dark_fringe(setup):
    camera, renderer, ref_xy = setup
    drawer = OverlayDrawer(camera, ref_xy, HEIGHT, "smdc, nominal")
    pose = np.array([-0.3, -0.95, 0.0])  # on the bottom side of the path
    fr = record(renderer, 0.0, pose, found=False, status="uninitialised")
    base = cv2.cvtColor(fr.image, cv2.COLOR_GRAY2BGR).astype(np.float64)
    out = drawer.draw(fr, row()).astype(np.float64)
    assert out.shape == base.shape
    # Pixels within 3 px of the reference path, away from the robot's arrow and the text panel.
    px = camera.project(np.column_stack([ref_xy, np.full(len(ref_xy), HEIGHT)]))
    near = np.zeros(camera.height * camera.width, bool).reshape(camera.height, camera.width)
    cv2.polylines(near.view(np.uint8), [np.round(px).astype(np.int32)], False, 1, 7)
    robot_px = camera.project(np.array([[*pose[:2], HEIGHT]]))[0]
    v, u = np.mgrid[: camera.height, : camera.width]
    near &= np.hypot(u - robot_px[0], v - robot_px[1]) > 40
    for x0, y0, x1, y1 in drawer.panel.boxes:
        near[y0:y1, x0:x1] = False
    changed = near & np.any(np.abs(out - base) > 0.5, axis=2)
    assert changed.sum() > 1000  # the path is drawn (about 2 x 4 m of dashes)
    o, f = out[changed], base[changed]
    c = np.asarray(REFERENCE, np.float64)
    # Each channel between the frame and the colour (1 DN of rounding either way).
    lo, hi = np.minimum(f, c) - 1.0, np.maximum(f, c) + 1.0
    assert np.all((o >= lo) & (o <= hi))
    # One coverage for all channels: estimated where the colour differs enough from the frame.
    a = (o - f) / (c - f)
    ok = np.abs(c - f) > 40
    spread = np.where(ok, a, np.nan)
    both = np.sum(ok, axis=1) >= 2
    assert np.nanmax(np.nanmax(spread[both], axis=1) - np.nanmin(spread[both], axis=1)) < 0.05
    # Anti-aliased: partial coverage at the edges, not only 0 or 1.
    partial = np.nanmean(spread, axis=1)
    assert np.sum((partial > 0.15) & (partial < 0.85)) > 200
    # No near-black pixel appeared where the frame was not near-black.
    dark = np.all(out < 25, axis=2) & ~np.all(base < 25, axis=2)
    assert not np.any(dark & near)


def test_truth_and_estimate_both_visible_where_they_coincide(setup):
    camera, renderer, ref_xy = setup
    drawer = OverlayDrawer(camera, ref_xy, HEIGHT, "asmdc, nominal", adaptive_gains=True)
    traj = make_trajectory("field-round-rectangle")
    ts = np.arange(0.0, 4.0, 1 / 29.97)
    e = traj.evaluate(ts)
    for k, t in enumerate(ts):
        pose = np.array([e.x[k], e.y[k], e.theta[k]])
        # The estimate exactly on the truth: the worst case for hiding one under the other.
        fr = (
            record(renderer, t, pose, offset=(0.0, 0.0, 0.0))
            if k == len(ts) - 1
            else _grey_frame(camera, t, pose)
        )
        out = drawer.draw(fr, row(e1=0.001))
    # Along the first metre of the trail (away from the robot at the end), count pixels that
    # are clearly green (truth), clearly red (estimate) and clearly blue (the reference, which
    # coincides with both here). The reference's dashes lie on top, half the path's length:
    # the truth shows between them, the dots (3 px) on either side of them.
    green, red, blue = _clear_colours(out, camera, e)
    assert green.sum() > 20 and red.sum() > 20 and blue.sum() > 20, (green.sum(), red.sum())


def _grey_frame(camera, t, pose):
    """A tracking frame at ``t`` on a grey image, its estimate exactly on the truth ``pose``."""
    return SimpleNamespace(
        t=t,
        image=np.full((camera.height, camera.width), 90, np.uint8),
        truth=pose,
        found=True,
        estimate=pose.copy(),
        corners_px=None,
        status="tracking",
    )


def _clear_colours(out, camera, e, n: int = 60):
    """Pixels near the first ``n`` samples of the path ``e`` that are clearly green, red and
    the reference's blue."""
    b, g, r = (out[..., i].astype(int) for i in range(3))
    trail = np.zeros(out.shape[:2], bool)
    pts = camera.project(np.column_stack([e.x[:n], e.y[:n], np.full(n, HEIGHT)]))
    cv2.polylines(trail.view(np.uint8), [np.round(pts).astype(np.int32)], False, 1, 9)
    green = trail & (g > r + 60) & (g > b + 60)
    red = trail & (r > g + 60) & (r > b + 60)
    blue = trail & (b > g + 40) & (b > r + 100)
    return green, red, blue


def _follow(drawer, camera, e, ts, offset=(0.0, 0.0)):
    """Draw frames of a robot on the path ``e`` at times ``ts`` (grey frames), the estimate
    and the truth ``offset`` (m) off the reference; returns the last image."""
    for k, t in enumerate(ts):
        pose = np.array([e.x[k] + offset[0], e.y[k] + offset[1], e.theta[k]])
        out = drawer.draw(_grey_frame(camera, t, pose), row(x_r=e.x[k], y_r=e.y[k]))
    return out


def test_reference_stays_visible_over_the_trails_after_a_lap(setup):
    camera, _, ref_xy = setup
    traj = make_trajectory("field-round-rectangle")
    ts = np.arange(0.0, 4.0, 1 / 29.97)
    e = traj.evaluate(ts)
    # Truth and estimates 1 mm off the reference (a good run's tracking error, 0.15 px): where
    # the trails run along the reference, the reference (drawn over them) still shows.
    out = _follow(OverlayDrawer(camera, ref_xy, HEIGHT, "smdc, nominal"), camera, e, ts, (0.001, 0))
    green, red, blue = _clear_colours(out, camera, e)
    assert blue.sum() > 20 and green.sum() > 20 and red.sum() > 20
    # Where a dash covers the truth line, the pixel is the reference's colour: on the path's
    # centre line, a fifth of the pixels at least are clearly blue (the dashes cover half of
    # it, anti-aliased; with the reference under the trails, next to none are).
    centre = camera.project(np.column_stack([e.x[:60], e.y[:60], np.full(60, HEIGHT)]))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(centre, axis=0).T))])
    along = np.arange(0.0, s[-1], 1.0)
    u = np.round(np.interp(along, s, centre[:, 0])).astype(int)
    v = np.round(np.interp(along, s, centre[:, 1])).astype(int)
    assert blue[v, u].mean() > 0.2, blue[v, u].mean()


def test_ring_marks_the_current_reference_point(setup):
    camera, renderer, ref_xy = setup
    drawer = OverlayDrawer(camera, ref_xy, HEIGHT, "asmdc, nominal", adaptive_gains=True)
    pose = np.array([0.2, -0.95, 0.0])
    fr = record(renderer, 2.0, pose, found=False, status="coasting")
    ref_point = (0.2 - 0.06, -0.95 + 0.05)  # the reference 6 cm behind and 5 cm beside
    r = row(x_r=ref_point[0], y_r=ref_point[1])
    px = drawer.project(fr, r)
    expected = camera.project(np.array([[*ref_point, HEIGHT]]))[0]
    assert np.allclose(px[4], expected, atol=1e-9)
    assert np.all(np.isnan(drawer.project(fr)[4]))  # no row, no reference point
    out = drawer.draw(fr, r).astype(int)
    base = cv2.cvtColor(fr.image, cv2.COLOR_GRAY2BGR).astype(int)
    # On the ring (radius RING_RADIUS around the point) the pixels moved towards the
    # reference's colour; at its centre, inside the ring, nothing was drawn.
    a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    u = np.round(expected[0] + video.RING_RADIUS * np.cos(a)).astype(int)
    v = np.round(expected[1] + video.RING_RADIUS * np.sin(a)).astype(int)
    bluer = (out[v, u, 0] - base[v, u, 0]) - (out[v, u, 2] - base[v, u, 2])
    assert np.mean(bluer > 40) > 0.8, bluer
    cu, cv = np.round(expected).astype(int)
    assert (
        np.abs(out[cv - 1 : cv + 2, cu - 1 : cu + 2] - base[cv - 1 : cv + 2, cu - 1 : cu + 2]).max()
        < 3
    )


@pytest.mark.parametrize(
    ("label", "adaptive"),
    [("kinematic-pi, nominal", False), ("smdc, nominal", False), ("asmdc, disturbed", True)],
)
def test_one_legend_in_one_place(setup, label, adaptive):
    camera, renderer, ref_xy = setup
    drawer = OverlayDrawer(camera, ref_xy, HEIGHT, label, adaptive_gains=adaptive)
    fr = record(renderer, 1.0, np.array([0.0, -0.95, 0.0]))
    items = drawer._items(fr, row(e1=0.002))
    legends = [text for text, _ in items if isinstance(text, tuple)]
    assert legends == [video.LEGEND]
    assert not any(isinstance(t, str) and "(green)" in t for t, _ in items)
    assert [c for _, c in video.LEGEND] == [video.GREEN, video.RED, REFERENCE]
    # The legend's slot and its whole width lie in one of the panel's boxes.
    k = [i for i, (text, _) in enumerate(items) if isinstance(text, tuple)][0]
    x, y = drawer.panel.slots[k]
    width = video._text_width(video.LEGEND)
    inside = [b for b in drawer.panel.boxes if b[0] <= x and x + width <= b[2] and b[1] <= y < b[3]]
    assert len(inside) == 1
    # In the drawn frame, each legend colour's text is there, on the legend's line.
    out = drawer.draw(fr, row(e1=0.002)).astype(int)
    line = out[y - 10 : y + 3, x : x + width]
    for colour in (video.GREEN, video.RED, REFERENCE):
        near = np.linalg.norm(line - np.asarray(colour), axis=2) < 60
        assert near.sum() > 10, colour


def test_text_panel_hides_nothing_of_the_field(setup):
    camera, _, ref_xy = setup
    from wmrlab.sim_camera import FieldSpec
    from wmrlab.sim_camera.scene import default_floor_markers

    drawer = OverlayDrawer(camera, ref_xy, HEIGHT, "asmdc, disturbed", adaptive_gains=True)
    assert drawer.extra_rows == 0  # the default camera leaves room around the field
    assert len(drawer.panel.boxes) >= 1
    field = FieldSpec()
    hx, hy = field.length / 2 + field.boundary_width, field.width / 2 + field.boundary_width
    outer = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]])
    pts = [camera.project(outer)]
    pts += [camera.project(m.corners_in_field()) for m in default_floor_markers()]
    pts = np.concatenate(pts)
    for x0, y0, x1, y1 in drawer.panel.boxes:
        inside = (
            (pts[:, 0] >= x0 - 1)
            & (pts[:, 0] < x1 + 1)
            & (pts[:, 1] >= y0 - 1)
            & (pts[:, 1] < y1 + 1)
        )
        assert not np.any(inside), (x0, y0, x1, y1)
        # And no pixel of the field's image: the box lies outside the projected field quad.
        quad = camera.project(outer).astype(np.float32)
        for u, v in ((x0, y0), (x1 - 1, y0), (x0, y1 - 1), (x1 - 1, y1 - 1)):
            assert cv2.pointPolygonTest(quad, (float(u), float(v)), True) < -1.0


def test_panel_shows_only_what_applies_to_the_controller(setup):
    camera, renderer, ref_xy = setup
    fr = record(renderer, 1.0, np.array([0.0, -0.95, 0.0]))
    r = row(e1=0.002, c1=3.0, c2=4.0, v_c=0.3)
    smdc = [t for t, _ in OverlayDrawer(camera, ref_xy, HEIGHT, "smdc, nominal")._items(fr, r)]
    asmdc = [
        t
        for t, _ in OverlayDrawer(
            camera, ref_xy, HEIGHT, "asmdc, nominal", adaptive_gains=True
        )._items(fr, r)
    ]
    assert not any("gain" in t or "c = " in t for t in smdc)
    assert "adaptive gain c1 3.0" in asmdc and "adaptive gain c2 4.0" in asmdc
    assert "vision: marker found" in smdc and not any("tracker" in t for t in smdc)
    lost = SimpleNamespace(**{**vars(fr), "found": False, "status": "lost"})
    assert "vision: robot lost" in [
        t for t, _ in OverlayDrawer(camera, ref_xy, HEIGHT, "smdc, nominal")._items(lost, r)
    ]


def test_small_camera_gets_a_band_below_even_height():
    camera = default_camera(320, 240)
    ref = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0]])
    drawer = OverlayDrawer(camera, ref, HEIGHT, "asmdc, nominal", adaptive_gains=True)
    assert drawer.extra_rows > 0 and (camera.height + drawer.extra_rows) % 2 == 0
    fr = SimpleNamespace(
        t=0.0,
        image=np.full((240, 320), 90, np.uint8),
        truth=np.zeros(3),
        found=False,
        estimate=None,
        corners_px=None,
        status="uninitialised",
    )
    out = drawer.draw(fr, None)
    assert out.shape == (240 + drawer.extra_rows, 320, 3)
    assert len(drawer.panel.slots) == len(drawer._templates())  # every item has its place
    assert video.DOT_SPACING > 0
