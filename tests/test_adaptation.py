"""The ASMDC's adaptation laws: the paper's and the bounded default of the field scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control import ASMDC, ControlConfigError, RobotParams, dynamic_step, robot_step
from control.dynamic import ASMDC_KIND, BOUNDED_SIGMA
from experiments.errors import ScenarioError
from experiments.scenario import get_scenario, scenario_from_dict

P = RobotParams()
DT = 0.001


def _adapt(ctrl: ASMDC, s: tuple[float, float], steps: int, params: RobotParams = P,
           c0=None) -> np.ndarray:
    """Gains after ``steps`` periods with the sliding variables held at ``s`` (integral 0,
    velocity error s, no command rate), shape (steps + 1, 2)."""
    g = ctrl.packed(params)
    c = np.array([ctrl.c0 if c0 is None else c0], float)
    nu = np.zeros((1, 2))
    nu_c = np.array([s], float)  # e_c = s with a zero integral
    out = [c[0].copy()]
    for _ in range(steps):
        _, _, c, _ = dynamic_step(ASMDC_KIND, g, nu_c, np.zeros((1, 2)), nu, np.zeros((1, 2)),
                                  c, DT, params.m, params.I, params.R, params.r)
        out.append(c[0].copy())
    return np.array(out)


def test_paper_law_one_step_matches_formula():
    # c_i' = rho_i s_i sat(s_i, eps), explicit Euler; sat(s, eps) = s / eps inside the layer.
    ctrl = ASMDC(rho=(50.0, 20.0), eps=0.05)
    s = (0.02, -0.3)
    c = _adapt(ctrl, s, 1)
    expected = np.array(ctrl.c0) + DT * np.array([50.0 * 0.02 * 0.02 / 0.05, 20.0 * 0.3 * 1.0])
    np.testing.assert_allclose(c[1], expected, rtol=1e-15)


def test_paper_law_has_no_bound_and_no_leak():
    c = _adapt(ASMDC(adaptation="paper"), (0.5, 0.5), 2000, RobotParams(tau_max=0.1))
    assert np.all(np.diff(c, axis=0) > 0)  # keeps growing whatever the torque limit
    np.testing.assert_allclose(c[-1], 2.0 + 2.0 * 50.0 * 0.5, rtol=1e-9)  # c0 + t rho |s|


def test_bounded_dead_zone_stops_learning_inside_the_boundary_layer():
    # Inside |s| <= eps, only the leakage acts, and at c = c0 it is zero: the gains stay put.
    c = _adapt(ASMDC(adaptation="bounded"), (0.049, -0.03), 1000)
    np.testing.assert_array_equal(c[-1], [2.0, 2.0])


def test_bounded_leakage_relaxes_to_c0_geometrically():
    # With s inside the dead zone, c_k - c0 = (c(0) - c0) (1 - sigma dt)^k.
    c = _adapt(ASMDC(adaptation="bounded"), (0.0, 0.0), 5000, c0=(8.0, 5.0))
    k = np.arange(5001)[:, None]
    expected = 2.0 + (np.array([8.0, 5.0]) - 2.0) * (1 - BOUNDED_SIGMA * DT) ** k
    np.testing.assert_allclose(c, expected, rtol=1e-12)


def test_bounded_projection_onto_the_torque_derived_bound():
    p = RobotParams(tau_max=2.5)
    ctrl = ASMDC(adaptation="bounded")
    a11, a12 = 0.5 * p.r * p.m, 0.5 * p.r * p.I / p.R
    law = ctrl.law(p)
    assert law["c_max"] == pytest.approx((2.5 / a11, 2.5 / a12))
    assert law["c_max"] == pytest.approx((2 * 2.5 / (p.r * p.m), 2 * 2.5 * p.R / (p.r * p.I)))
    c = _adapt(ctrl, (1.0, 1.0), 3000, p)
    np.testing.assert_allclose(c.max(axis=0), law["c_max"], rtol=1e-12)
    assert np.all(c <= np.array(law["c_max"]) + 1e-12)
    # No torque limit: no projection (the leakage and dead zone still act).
    assert ASMDC(adaptation="bounded").law(P)["c_max"] == (math.inf, math.inf)


def test_options_override_the_law_defaults():
    law = ASMDC(adaptation="bounded", sigma=0.0, dead_zone=False, c_max=[5.0, 7.0]).law(P)
    assert law == {"dead_zone": False, "sigma": 0.0, "c_max": (5.0, 7.0)}
    assert ASMDC().law(P) == {"dead_zone": False, "sigma": 0.0, "c_max": (math.inf, math.inf)}


def test_adaptation_holds_while_a_wheel_is_at_its_limit():
    # A large velocity error with a tiny torque limit: the bounded law keeps c, the paper's
    # law learns from the clipped error.
    p = RobotParams(tau_max=0.01)
    x = np.zeros((1, 5))
    nu_c = np.array([[0.5, 0.5]])
    for law, grows in (("bounded", False), ("paper", True)):
        ctrl = ASMDC(adaptation=law)
        c0 = np.array([ctrl.c0], float)
        _, tau, _, c, _, sat, _ = robot_step(
            ASMDC_KIND, ctrl.packed(p), nu_c, np.zeros((1, 2)), np.zeros((1, 2)), x,
            np.zeros((1, 2)), c0, np.zeros((1, 2)), DT, p.m, p.I, p.R, p.r, p.m, p.I,
            p.drive(), 1)
        assert sat[0].max() == 1.0 and np.abs(tau).max() == pytest.approx(0.01)
        assert bool(np.all(c > c0)) is grows
        if not grows:
            np.testing.assert_array_equal(c, c0)


def test_scenario_defaults_of_the_law():
    for name in ("paper-straight", "paper-round-rectangle"):
        assert get_scenario(name).make_controller("asmdc").adaptation == "paper"
    for name in ("field-round-rectangle", "field-circle", "field-figure-eight",
                 "field-round-rectangle-ideal"):
        assert get_scenario(name).make_controller("asmdc").adaptation == "bounded"


def test_config_key_selects_the_paper_law_and_round_trips():
    s = scenario_from_dict({"base": "field-round-rectangle",
                            "controllers": {"asmdc": {"adaptation": "paper", "rho": [10, 10]}}})
    ctrl = s.make_controller("asmdc")
    assert ctrl.adaptation == "paper" and ctrl.rho == (10.0, 10.0)
    # A file changing only the gains keeps the base's bounded law.
    t = scenario_from_dict({"base": "field-round-rectangle",
                            "controllers": {"asmdc": {"rho": [10, 10]}}})
    assert t.make_controller("asmdc").adaptation == "bounded"
    # The resolved config reproduces the law.
    for sc in (s, t):
        again = scenario_from_dict(sc.to_dict())
        assert again.make_controller("asmdc") == sc.make_controller("asmdc")


@pytest.mark.parametrize("gains,word", [({"adaptation": "robust"}, "adaptation"),
                                        ({"c_max": [1.0]}, "c_max"),
                                        ({"c_max": -1.0}, "c_max"),
                                        ({"sigma": float("nan")}, "sigma")])
def test_bad_adaptation_options_are_rejected(gains, word):
    with pytest.raises(ControlConfigError, match=word):
        ASMDC(**gains)
    with pytest.raises(ScenarioError, match=word):
        scenario_from_dict({"base": "field-round-rectangle",
                            "controllers": {"asmdc": gains}})
