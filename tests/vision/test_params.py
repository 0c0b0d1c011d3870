"""Detector settings: validation, dict and params-file round trips."""

from __future__ import annotations

import pytest

from wmrlab.vision.errors import VisionError
from wmrlab.vision.params import DetectorParams, params_from_toml, params_to_toml


def test_defaults_round_trip_through_toml():
    p = DetectorParams()
    assert params_from_toml(params_to_toml(p)) == p


def test_changed_values_round_trip():
    p = DetectorParams(
        adaptive_window_min=3,
        adaptive_window_max=23,
        prefilter="median",
        corner_refinement="subpix",
        use_aruco3=True,
        roi_margin_px=20,
    )
    q = params_from_toml(params_to_toml(p))
    assert q == p
    assert isinstance(q.roi_margin_px, float)


def test_partial_file_keeps_defaults():
    p = params_from_toml("[detector]\nadaptive_window_min = 7\n")
    assert p.adaptive_window_min == 7
    assert p.corner_refinement == DetectorParams().corner_refinement


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[detector]\nadaptive_window_min = 2\n", "adaptive_window_min"),
        ("[detector]\ncorner_refinement = 'magic'\n", "corner_refinement"),
        ("[detector]\nprefilter_size = 4\n", "odd"),
        ("[detector]\nbogus = 1\n", "bogus"),
        ("[detector]\nmin_perimeter_px = 'x'\n", "min_perimeter_px"),
        ("[detector]\nmin_perimeter_px = 100.0\nmax_perimeter_px = 50.0\n", "max_perimeter_px"),
        ("[detector]\nuse_aruco3 = 1\n", "use_aruco3"),
        ("[other]\na = 1\n", "[detector]"),
        ("not toml = = 3", "TOML"),
    ],
)
def test_bad_files_name_the_problem(text, fragment):
    with pytest.raises(VisionError, match=None) as info:
        params_from_toml(text)
    assert fragment in str(info.value)


def test_replace_validates():
    with pytest.raises(VisionError):
        DetectorParams().replace(edge_margin=0.9)
    with pytest.raises(VisionError):
        DetectorParams().replace(no_such_field=1)
    assert DetectorParams().replace(edge_samples=8).edge_samples == 8
