"""150 s of the default field experiment (camera in the loop, pure timing): the ASMDC's
bounded adaptation keeps the tracking steady, the torques within the actuator limit and the
gains bounded. The 600 s version with every controller is benchmarks/soak.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from wmrlab.experiments.config.load import get_scenario

_SPEC = importlib.util.spec_from_file_location(
    "soak", Path(__file__).resolve().parents[2] / "benchmarks" / "soak.py"
)
soak = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(soak)


@pytest.mark.slow
def test_default_experiment_stays_stable_for_150_s():
    s = get_scenario("field-round-rectangle")
    ctrl = s.make_controller("asmdc")
    assert ctrl.adaptation == "bounded"
    c_max = ctrl.law(s.robot)["c_max"]
    r = soak.soak_run("asmdc", "nominal", 150.0, seed=0)
    assert r["outcome"] == "ok"
    # Tracking does not degrade over the run: the bounds.
    assert r["rms_last_60"] <= 1.5 * r["rms_5_60"]
    assert r["rms_last_60"] <= 0.005
    # Torques within the actuator limit, saturation the exception, gains bounded.
    assert r["peak_torque"] <= s.robot.tau_max + 1e-12
    assert r["saturated"] < 0.1
    assert r["peak_c"][0] <= c_max[0] and r["peak_c"][1] <= c_max[1]
