"""The paper's qualitative results (docs/model.md, "Paper results"), with explicit margins.

Metric windows are those of the paper's events: 0-15 s, 15-25 s (mass and inertia changed),
25-40 s (random disturbance added). Position errors in metres.
"""

import numpy as np
import pytest

from wmrlab.experiments.outputs.tables import metrics

PAPER = ["paper-straight", "paper-round-rectangle"]


def _window_rms(result, w):
    return metrics(result)["windows"][w]["position_rms"]


@pytest.mark.parametrize("name", PAPER)
def test_nominal_both_track(paper_run, name):
    for controller in ("smdc", "asmdc"):
        r = paper_run(name, controller, "nominal")
        # After the initial transient (starts metres away), tracking within 5 mm RMS.
        assert _window_rms(r, 1) < 5e-3 and _window_rms(r, 2) < 5e-3


def test_nominal_asmdc_smaller_heading_error_at_corners(paper_run):
    peaks = {}
    for controller in ("smdc", "asmdc"):
        r = paper_run("paper-round-rectangle", controller, "nominal")
        t, e3 = r.column("t")[0], r.column("e3")[0]
        peaks[controller] = np.abs(e3[t > 10.0]).max()  # corners at 10, 20, 30 s
    assert peaks["asmdc"] * 2.0 < peaks["smdc"]


@pytest.mark.parametrize("name", PAPER)
def test_parameter_change_slight_on_smdc_almost_none_on_asmdc(paper_run, name):
    increase = {}
    for controller in ("smdc", "asmdc"):
        nominal = _window_rms(paper_run(name, controller, "nominal"), 1)
        changed = _window_rms(paper_run(name, controller, "disturbed"), 1)
        increase[controller] = changed - nominal
        # "slight": stays within 1 cm RMS for both.
        assert changed < 1e-2
    assert increase["asmdc"] < 1e-3  # almost none: below 1 mm
    # Wherever the change is visible at all on SMDC, ASMDC's is at least 5 times smaller.
    assert increase["asmdc"] <= max(increase["smdc"] / 5.0, 1e-5)


@pytest.mark.parametrize("name", PAPER)
def test_disturbance_degrades_smdc_not_asmdc(paper_run, name):
    smdc = paper_run(name, "smdc", "disturbed")
    asmdc = paper_run(name, "asmdc", "disturbed")
    # SMDC degrades sharply: RMS after 25 s at least 5 times its RMS of 15-25 s and above 2 cm.
    assert _window_rms(smdc, 2) > 5.0 * _window_rms(smdc, 1)
    assert _window_rms(smdc, 2) > 2e-2
    # ASMDC keeps tracking: at least 10 times smaller than SMDC after 25 s, below 2 mm.
    assert _window_rms(asmdc, 2) * 10.0 < _window_rms(smdc, 2)
    assert _window_rms(asmdc, 2) < 2e-3


@pytest.mark.parametrize("name", PAPER)
def test_adaptive_gains_settle_to_finite_values(paper_run, name):
    r = paper_run(name, "asmdc", "disturbed")
    t = r.column("t")[0]
    for col in ("c1", "c2"):
        c = r.column(col)[0]
        assert np.isfinite(c).all()
        # Growth over the last 5 s is under 10 % of the gain: the paper's law (no leakage)
        # keeps creeping under a persistent disturbance, but slowly.
        c35 = c[np.searchsorted(t, 35.0)]
        assert c[-1] - c35 < 0.1 * c35
