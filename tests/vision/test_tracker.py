"""The pose filter: fusion, latency compensation, late measurements, coasting, loss, gating;
and the closed-loop vision tracker on rendered frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrlab.sim_camera.motion import constant_twist
from wmrlab.sim_camera.render import Renderer
from wmrlab.sim_camera.scene import default_scene
from wmrlab.sim_camera.sensor import SensorSpec
from wmrlab.vision.camera import default_camera
from wmrlab.vision.ekf import FilterState, TrackerConfig, predict, update_pose
from wmrlab.vision.errors import VisionError
from wmrlab.vision.markers import MarkerSpec
from wmrlab.vision.tracker import PoseTracker, VisionTracker

V, W, TH0 = 0.5, 0.8, 0.3
FPS = 30.0
SIGMA = np.array([0.001, 0.001, 0.005])


def truth(t):
    """Exact unicycle arc through the origin, heading TH0 at t = 0."""
    th = TH0 + W * t
    return np.array([V / W * (np.sin(th) - np.sin(TH0)), -V / W * (np.cos(th) - np.cos(TH0)), th])


def pos_err(est, t):
    return float(np.hypot(*(est.pose[:2] - truth(t)[:2])))


def run_camera(tracker, rng, n=60, start=0):
    for k in range(start, start + n):
        t = k / FPS
        tracker.add_pose(t, truth(t) + rng.normal(0, SIGMA))


def test_filter_converges_and_predicts_ahead():
    rng = np.random.default_rng(0)
    tracker = PoseTracker()
    filtered, ahead, raw = [], [], []
    for k in range(90):
        t = k / FPS
        z = truth(t) + rng.normal(0, SIGMA)
        tracker.add_pose(t, z)
        if k >= 30:
            filtered.append(pos_err(tracker.pose_at(t), t))
            ahead.append(pos_err(tracker.pose_at(t + 0.1), t + 0.1))  # 100 ms latency
            raw.append(np.hypot(*(z[:2] - truth(t)[:2])))
    est = tracker.pose_at(89 / FPS)
    assert est.status == "tracking"
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    assert rms(filtered) < 0.85 * rms(raw)
    assert rms(ahead) < 8e-3
    assert abs(est.v - V) < 0.06 and abs(est.omega - W) < 0.2
    # Holding the last measurement instead would be 5 cm off.
    assert np.hypot(*(truth(3.0)[:2] - truth(2.9)[:2])) > 0.045


def test_odometry_sharpens_the_prediction():
    rng = np.random.default_rng(1)
    plain, fused = PoseTracker(), PoseTracker()
    errs_plain, errs_fused = [], []
    for k in range(90):
        t = k / FPS
        z = truth(t) + rng.normal(0, SIGMA)
        plain.add_pose(t, z)
        for j in range(4):  # encoders at 120 Hz, arriving before the (late) camera pose
            fused.add_odometry(t + 0.1 + j / 120, V + rng.normal(0, 0.01), W + rng.normal(0, 0.03))
        fused.add_pose(t, z)
        if k > 20:
            errs_plain.append(pos_err(plain.pose_at(t + 0.1), t + 0.1))
            errs_fused.append(pos_err(fused.pose_at(t + 0.1), t + 0.1))
    assert np.sqrt(np.mean(np.square(errs_fused))) < 0.5 * np.sqrt(np.mean(np.square(errs_plain)))
    assert np.sqrt(np.mean(np.square(errs_fused))) < 2e-3


def test_late_measurements_equal_in_order_processing():
    rng = np.random.default_rng(2)
    events = []
    for k in range(40):
        t = k / FPS
        events.append((t, "pose", truth(t) + rng.normal(0, SIGMA)))
        events.append((t + 0.005, "odo", (V + rng.normal(0, 0.01), W + rng.normal(0, 0.03))))
    in_order, shuffled = PoseTracker(), PoseTracker()
    for t, kind, z in sorted(events, key=lambda e: e[0]):
        in_order.add_pose(t, z) if kind == "pose" else in_order.add_odometry(t, *z)
    # Camera poses reach the filter 3 frames late, odometry on time.
    delayed = sorted(events, key=lambda e: e[0] + (0.1 if e[1] == "pose" else 0.0))
    for t, kind, z in delayed:
        shuffled.add_pose(t, z) if kind == "pose" else shuffled.add_odometry(t, *z)
    a, b = in_order.pose_at(1.5), shuffled.pose_at(1.5)
    assert np.allclose(a.pose, b.pose, atol=1e-12) and np.allclose(a.cov, b.cov, atol=1e-15)


def test_coasting_then_lost_then_reacquired():
    rng = np.random.default_rng(3)
    cfg = TrackerConfig(fresh_time=0.05, coast_time=0.5)
    tracker = PoseTracker(cfg)
    assert tracker.pose_at(0.0).status == "uninitialised"
    assert not tracker.pose_at(0.0).valid
    run_camera(tracker, rng, 30)
    t_last = 29 / FPS
    assert tracker.pose_at(t_last + 0.02).status == "tracking"
    coast = tracker.pose_at(t_last + 0.3)
    assert coast.status == "coasting" and coast.valid and math.isclose(coast.age, 0.3)
    assert pos_err(coast, t_last + 0.3) < 0.03
    lost = tracker.pose_at(t_last + 0.6)
    assert lost.status == "lost" and not lost.valid
    # Reacquired far away after the loss: the filter re-initialises on it.
    t_new = t_last + 2.0
    assert tracker.add_pose(t_new, np.array([1.0, -1.0, 0.0]))
    est = tracker.pose_at(t_new)
    assert est.status == "tracking" and np.allclose(est.pose, [1.0, -1.0, 0.0], atol=1e-9)


def test_outliers_are_gated_and_a_kidnapped_robot_is_reacquired():
    rng = np.random.default_rng(4)
    cfg = TrackerConfig(reinit_after=3)
    tracker = PoseTracker(cfg)
    run_camera(tracker, rng, 30)
    t = 30 / FPS
    assert not tracker.add_pose(t, truth(t) + [0.3, 0.0, 0.0])  # a wild measurement
    assert pos_err(tracker.pose_at(t), t) < 0.01
    jumped = np.array([-1.0, 0.5, 2.0])
    results = [tracker.add_pose(t + k / FPS, jumped) for k in range(1, 5)]
    assert results == [False, False, True, True]
    assert np.allclose(tracker.pose_at(t + 4 / FPS).pose[:2], jumped[:2], atol=1e-3)


def test_pure_steps_leave_their_input_alone():
    cfg = TrackerConfig()
    s0 = FilterState(0.0)
    s1, ok = update_pose(s0, 0.0, np.array([0.1, 0.2, 0.3]), SIGMA, cfg)
    assert ok and s0.mean is None and s1.initialised
    s2 = predict(s1, 0.5, cfg)
    assert s2.t == 0.5 and s1.t == 0.0
    with pytest.raises(VisionError):
        predict(s2, 0.1, cfg)


def test_history_is_bounded():
    rng = np.random.default_rng(5)
    tracker = PoseTracker(TrackerConfig(history=0.5))
    run_camera(tracker, rng, 90)
    assert len(tracker.log) <= 0.5 * FPS + 2
    assert not tracker.add_pose(0.0, truth(0.0))  # older than the history: dropped


@pytest.mark.parametrize(
    "call",
    [
        lambda tr: tr.add_pose(0.0, [np.nan, 0.0, 0.0]),
        lambda tr: tr.add_pose(float("inf"), [0.0, 0.0, 0.0]),
        lambda tr: tr.add_pose("now", [0.0, 0.0, 0.0]),
        lambda tr: tr.add_pose(0.0, [0.0, 0.0]),
        lambda tr: tr.add_odometry(0.0, np.nan, 0.0),
    ],
)
def test_bad_measurements_raise(call):
    with pytest.raises(VisionError):
        call(PoseTracker())


def test_bad_config_raises():
    with pytest.raises(VisionError):
        TrackerConfig(coast_time=0.01, fresh_time=0.1)
    with pytest.raises(VisionError):
        TrackerConfig(position_sigma=0.0)
    with pytest.raises(VisionError):
        TrackerConfig(reinit_after=0)


@pytest.mark.slow
def test_vision_tracker_on_rendered_frames_uses_roi_and_compensates_latency():
    camera = default_camera()
    sensor = SensorSpec(read_noise=3.0, shot_noise_gain=0.0, exposure=1.0 / 60.0)
    renderer = Renderer(camera, default_scene(1), sensor)
    motion = constant_twist(np.array([[-0.8, -0.4, 0.3]]), 0.5, 0.6)
    tracker = VisionTracker(camera, [MarkerSpec()])
    rng = np.random.default_rng(6)
    searches, errs = [], []
    latency = 0.1
    for k in range(45):
        t = k / camera.fps
        if 20 <= k < 26:  # frames lost: the tracker coasts
            assert tracker.pose_at(0, t).status in ("tracking", "coasting")
            continue
        frame = renderer.render(t, motion, rng)
        result = tracker.process(frame.image, frame.t)
        searches.append(result.searches[0])
        if k > 10:
            est = tracker.pose_at(0, t + latency)
            true_later = motion(np.array([t + latency]))[0, 0]
            errs.append(np.hypot(est.x - true_later[0], est.y - true_later[1]))
    assert searches[0] == "full" and searches[1:].count("roi") == len(searches) - 1
    assert np.sqrt(np.mean(np.square(errs))) < 5e-3
    with pytest.raises(VisionError):
        tracker.pose_at(3, 0.0)
