"""Robot-side safety: the watchdog, the field and divergence bounds, the recorded outcome and
the exit codes; strict JSON in metrics.json."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wmrlab.experiments.cli.main import main
from wmrlab.experiments.config.load import get_scenario, scenario_from_dict
from wmrlab.experiments.outputs.tables import strict_json
from wmrlab.experiments.sim.loop import COLUMNS, simulate


def _strict_load(path):
    def refuse(name):
        raise AssertionError(f"bare {name} in {path}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _scenario(**tables):
    return scenario_from_dict({"base": "field-round-rectangle-ideal", **tables})


def test_watchdog_stops_the_robot_between_slow_commands():
    """Host commands every 0.5 s, watchdog 0.1 s: after 0.1 s without a new command the
    robot's command is zero until the next one arrives (exactly, in the recorded series)."""
    s = _scenario(duration=2.0, timing={"host_period": 0.5}, safety={"watchdog": 0.1})
    r = simulate(s, [0])
    t = r.column("t")[0]
    cmd = np.hypot(r.column("v_c")[0], r.column("omega_c")[0])
    phase = np.round(t / 0.001).astype(int) % 500  # periods since the last command
    assert np.all(cmd[phase >= 100] == 0.0)
    assert np.all(cmd[phase < 100] > 0.0)
    assert r.outcome == "failsafe" and r.watchdog_stops == 4
    assert r.outcome_t == pytest.approx(0.1)
    assert r.t_end == pytest.approx(2.0)  # the run goes on to its end
    # Without the watchdog the robot keeps the held command.
    r0 = simulate(s.with_options(safety=type(s.safety)(watchdog=0.0)), [0])
    assert r0.outcome == "ok" and r0.watchdog_stops == 0
    cmd0 = np.hypot(r0.column("v_c")[0], r0.column("omega_c")[0])
    assert np.all(cmd0 > 0.0)


@pytest.mark.slow
def test_watchdog_failsafe_run_exits_3_with_its_folder(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        'base = "field-round-rectangle-ideal"\nduration = 1.0\n'
        "[timing]\nhost_period = 0.5\n[safety]\nwatchdog = 0.1\n"
    )
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 3
    m = _strict_load(tmp_path / "o" / "metrics.json")
    assert m["outcome"] == "failsafe" and "watchdog" in m["outcome_reason"]
    assert "outcome: failsafe" in capsys.readouterr().out


@pytest.mark.slow
def test_leaving_the_field_ends_the_run_exit_4(tmp_path):
    """paper-straight starts at (-3, -1): outside the field (1.5 + 0.5 m) from the start."""
    path = tmp_path / "s.toml"
    path.write_text('base = "paper-straight"\n[safety]\nfield = "on"\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 4
    m = _strict_load(tmp_path / "o" / "metrics.json")
    assert m["outcome"] == "left_field"
    assert m["t_end"] == pytest.approx(0.01)  # the first check, 10 ms in
    rows = np.loadtxt(tmp_path / "o" / "timeseries.csv", delimiter=",", skiprows=1)
    assert rows.shape == (10, len(COLUMNS))


@pytest.mark.slow
def test_torque_bound_ends_the_run_as_diverged_exit_5(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('base = "paper-straight"\n[safety]\nmax_torque = 1.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 5
    m = _strict_load(tmp_path / "o" / "metrics.json")
    assert m["outcome"] == "diverged" and "safety.max_torque" in m["outcome_reason"]
    assert m["t_end"] < 40.0
    assert max(m["peak_torque"].values()) > 1.0


def test_unstable_gains_end_as_diverged_not_nan():
    """A kinematic gain at the top of its range drives the discrete loop unstable: the run
    stops as "diverged" with a finite series instead of filling it with NaN."""
    s = get_scenario("paper-straight").with_options(
        kinematic=type(get_scenario("paper-straight").kinematic)(k1=1e6, k2=1e6, k3=1e6)
    )
    r = simulate(s, [0])
    assert r.outcome == "diverged"
    assert np.isfinite(r.records).all()
    assert r.t_end < 1.0


@pytest.mark.parametrize("name", ["paper-straight", "paper-round-rectangle"])
@pytest.mark.parametrize("controller", ["smdc", "asmdc"])
@pytest.mark.parametrize("condition", ["nominal", "disturbed"])
def test_bounds_never_trigger_on_the_paper_simulations(paper_run, name, controller, condition):
    r = paper_run(name, controller, condition)
    assert r.outcome == "ok" and r.watchdog_stops == 0
    assert r.records.shape[1] == 40000


def test_strict_json_replaces_non_finite_numbers():
    data = {
        "a": math.nan,
        "b": [1.0, math.inf, {"c": -math.inf}],
        "d": np.float64("nan"),
        "e": np.int64(3),
        "f": None,
        "g": "nan",
    }
    out = strict_json(data)
    assert out == {
        "a": None,
        "b": [1.0, None, {"c": None}],
        "d": None,
        "e": 3,
        "f": None,
        "g": "nan",
    }
    json.dumps(out, allow_nan=False)


@pytest.mark.slow
def test_camera_run_with_every_frame_dropped_writes_strict_json(tmp_path):
    """No frame processed: the median vision time is missing -> null, not NaN."""
    path = tmp_path / "s.toml"
    path.write_text(
        'base = "field-round-rectangle"\nduration = 0.3\nstart = [0.0, -0.95, 0.0]\n'
        "[camera]\nblackout = [[0.0, 10.0]]\n"
    )
    code = main(
        ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-video", "--no-rerun"]
    )
    assert code in (0, 3)
    m = _strict_load(tmp_path / "o" / "metrics.json")
    assert m["vision"]["latency"]["vision_compute_median_ms"] is None
    assert m["vision"]["found"] == 0


@pytest.mark.slow
def test_reported_unstable_camera_loop_is_left_field(tmp_path):
    """processing.mean = 2 s and radio.latency = 2 s: the loop goes unstable and the robot
    leaves the field (at 14.4 s with seed 0); the run says so (it exited 0 before)."""
    path = tmp_path / "s.toml"
    path.write_text(
        'base = "field-round-rectangle"\nduration = 20.0\n'
        "[processing]\nmean = 2.0\n[radio]\nlatency = 2.0\n"
    )
    assert (
        main(
            ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-video", "--no-rerun"]
        )
        == 4
    )
    m = _strict_load(tmp_path / "o" / "metrics.json")
    assert m["outcome"] == "left_field" and m["t_end"] < 20.0


@pytest.mark.slow
def test_reported_lossy_radio_is_failsafe(tmp_path):
    """radio.loss = 0.99: the robot used to keep its last command and leave the field; its
    watchdog now stops it and the run is a recorded "failsafe"."""
    path = tmp_path / "s.toml"
    path.write_text('base = "field-round-rectangle"\nduration = 8.0\n[radio]\nloss = 0.99\n')
    assert (
        main(
            ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-video", "--no-rerun"]
        )
        == 3
    )
    m = _strict_load(tmp_path / "o" / "metrics.json")
    assert m["outcome"] == "failsafe" and m["watchdog_stops"] >= 1
    rows = np.loadtxt(tmp_path / "o" / "timeseries.csv", delimiter=",", skiprows=1)
    x, y = rows[:, COLUMNS.index("x")], rows[:, COLUMNS.index("y")]
    assert np.all(np.abs(x) <= 1.5) and np.all(np.abs(y) <= 1.25)  # stayed in the field
