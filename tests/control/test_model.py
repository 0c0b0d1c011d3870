"""Robot model: E, E^-1, dynamics, wheel speeds, plant integration."""

import math

import numpy as np
import pytest

from wmrlab.control import (
    RobotParams,
    body_velocity,
    dynamics,
    input_matrix,
    input_matrix_inverse,
    plant_step,
    wheel_speeds,
)
from wmrlab.control.errors import ControlConfigError


@pytest.mark.parametrize("params", [RobotParams(), RobotParams(m=6.0, I=5.0, R=0.2, r=0.05)])
def test_E_times_inverse_is_identity(params):
    np.testing.assert_allclose(
        input_matrix(params) @ input_matrix_inverse(params), np.eye(2), atol=1e-14
    )


def test_E_nominal_values_by_hand():
    # (1/r)[[1/m, 1/m], [R/I, -R/I]] with r = 0.03, m = 4, R = 0.15, I = 2.5.
    E = input_matrix(RobotParams())
    np.testing.assert_allclose(E, [[8.333333333333334, 8.333333333333334], [2.0, -2.0]])


def test_wheel_speeds_round_trip_and_values():
    p = RobotParams()
    nu = np.array([[0.3, 0.0], [0.0, 1.0], [0.5, -2.0]])
    w = wheel_speeds(nu, p)
    np.testing.assert_allclose(w[0], [10.0, 10.0])  # 0.3 / 0.03
    np.testing.assert_allclose(w[1], [5.0, -5.0])  # 0.15 / 0.03
    np.testing.assert_allclose(body_velocity(w, p), nu, atol=1e-14)


def test_dynamics_batch_rows_are_independent():
    p = RobotParams()
    x = np.array([[0, 0, 0, 1.0, 0.0], [1, 2, math.pi / 2, 0.5, 0.2]])
    u = np.array([[0.1, 0.1], [0.2, -0.1]])
    batch = dynamics(0.0, x, u, p)
    for i in range(2):
        np.testing.assert_allclose(batch[i], dynamics(0.0, x[i : i + 1], u[i : i + 1], p)[0])
    # Row 1 by hand: x' = v cos(theta) = 0, y' = 0.5, theta' = 0.2,
    # v' = (0.2 - 0.1) / (0.03 * 4), omega' = 0.15 (0.3) / (0.03 * 2.5).
    np.testing.assert_allclose(batch[1], [0.0, 0.5, 0.2, 0.1 / 0.12, 0.045 / 0.075], atol=1e-15)


def test_plant_step_matches_fine_rk4_of_dynamics():
    p = RobotParams()
    x0 = np.array([[0.1, -0.2, 0.3, 0.8, 1.5]])
    tau = np.array([[0.4, -0.3]])
    d = np.array([[0.5, -1.0]])
    h = 0.01
    x1 = plant_step(x0, tau, d, p.m, p.I, p.R, p.r, np.inf, h, 2)
    # Reference: RK4 with 1000 sub-steps of f(t, x, u, params).
    x = x0.copy()
    n = 1000
    for _ in range(n):
        k1 = dynamics(0, x, tau, p, d)
        k2 = dynamics(0, x + h / n / 2 * k1, tau, p, d)
        k3 = dynamics(0, x + h / n / 2 * k2, tau, p, d)
        k4 = dynamics(0, x + h / n * k3, tau, p, d)
        x = x + h / n / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(x1, x, atol=1e-12)


def test_wheel_speed_limit_clips_wheels():
    p = RobotParams(wheel_speed_max=10.0)
    x0 = np.array([[0, 0, 0, 0.29, 0.0]])
    tau = np.array([[1.0, 1.0]])  # strong forward push
    x1 = plant_step(x0, tau, np.zeros((1, 2)), p.m, p.I, p.R, p.r, 10.0, 0.01, 1)
    np.testing.assert_allclose(wheel_speeds(x1[:, 3:5], p), [[10.0, 10.0]])


@pytest.mark.parametrize(
    "field,value", [("m", 0.0), ("I", -1.0), ("r", float("nan")), ("tau_max", 0.0)]
)
def test_bad_parameters_are_rejected(field, value):
    with pytest.raises(ControlConfigError, match=field):
        RobotParams(**{field: value})


@pytest.mark.slow
def test_encoder_velocity_kernel_matches_counts_and_quantises():
    from wmrlab.control.encoders import (
        EncoderSpec,
        encoder_velocity,
        velocity_from_counts,
        wheel_counts,
    )

    p = RobotParams()
    spec = EncoderSpec(counts_per_rev=4000, window=5)
    dt = 0.001
    v, w = 0.3, 0.4  # constant motion: s = v t, theta = w t
    ring = np.repeat(wheel_counts(np.zeros(1), np.zeros(1), spec, p)[None], spec.window + 1, 0)
    history = []
    for k in range(200):
        t = k * dt
        s, th = np.array([v * t]), np.array([w * t])
        nu = encoder_velocity(
            ring, k % (spec.window + 1), s, th, 4000.0, p.R, p.r, spec.window * dt
        )
        history.append(wheel_counts(s, th, spec, p))
        if k >= spec.window:
            ref = velocity_from_counts(
                history[-1], history[-1 - spec.window], spec.window * dt, spec, p
            )
            np.testing.assert_allclose(nu, ref, atol=1e-12)
    # Averaged over many windows, the quantised estimate is unbiased: one count over 5 ms is
    # 2 pi / 4000 / 0.005 = 0.314 rad/s of wheel speed, i.e. 9.4 mm/s resolution on v.
    assert abs(nu[0, 0] - v) < 0.0095 and abs(nu[0, 1] - w) < 0.0095 / p.R


def test_parameter_schedule_sample_matches_at():
    from wmrlab.control import ParameterChange, ParameterSchedule

    sched = ParameterSchedule(
        RobotParams(),
        (ParameterChange(t=25.0, m=7.0, I=3.0), ParameterChange(t=15.0, m=6.0, I=5.0)),
    )
    t = np.array([0.0, 14.999, 15.0, 20.0, 25.0, 40.0])
    m, inertia = sched.sample(t)
    np.testing.assert_array_equal(m, [sched.at(x).m for x in t])
    np.testing.assert_array_equal(inertia, [sched.at(x).I for x in t])
    np.testing.assert_array_equal(m, [4.0, 4.0, 6.0, 6.0, 7.0, 7.0])
