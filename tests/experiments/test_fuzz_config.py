"""Property-based fuzzing of the three input files (scenario, camera, detector params): any
document, valid TOML or not, gives either a valid result or the documented user error (one
of ``wmrlab.experiments.cli.main.USER_ERRORS``, printed as one line with exit code 2), never another
exception. Accepted scenarios with ideal sensing are also run for 0.05 s and must give a
finite time series, a known outcome and strict JSON metrics.

Fast by construction (validation, plus 50-period runs); the examples are derandomised so CI
sees the same cases every time. ``WMRLAB_FUZZ_EXAMPLES=2000 WMRLAB_FUZZ_RANDOM=1`` explores
further.
"""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from wmrlab.experiments.cli.locate import read_camera, read_params
from wmrlab.experiments.cli.main import USER_ERRORS, user_error_message
from wmrlab.experiments.config.load import SCENARIOS, get_scenario, load_scenario_file
from wmrlab.experiments.config.scenario import Scenario
from wmrlab.experiments.outputs.tables import metrics, strict_json
from wmrlab.experiments.sim.loop import OUTCOMES, simulate
from wmrlab.vision.camera import Camera, default_camera
from wmrlab.vision.params import DetectorParams

EXAMPLES = int(os.environ.get("WMRLAB_FUZZ_EXAMPLES", "120"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize=not os.environ.get("WMRLAB_FUZZ_RANDOM"),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

# Values that sit on or beyond the edges the review found.
EDGES = [
    0,
    1,
    -1,
    0.0,
    -0.0,
    1e-300,
    -1e-300,
    1e300,
    -1e300,
    1e-12,
    1e-9,
    0.0004,
    1e11,
    49999.0,
    2**63 - 1,
    -(2**63),
    10**30,
    math.inf,
    -math.inf,
    math.nan,
    "",
    "abc",
    "nominal",
    "camera",
    "ideal",
    "asmdc",
    "circle",
    True,
    False,
    [],
    [1],
    [1e308, 0, 0],
    [[0.0, 1.0]],
    {},
    {"a": 1},
]

scalars = st.one_of(
    st.sampled_from(EDGES),
    st.integers(min_value=-(2**64), max_value=2**64),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-10, max_value=10),
    st.text(max_size=6),
    st.booleans(),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)


def _paths(node, prefix=()):
    """Every key path of a resolved scenario (tables and leaves)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))


BASES = sorted(SCENARIOS)
PATHS = sorted(
    {p for name in BASES for p in _paths(get_scenario(name).to_dict())}
    | {
        ("base",),
        ("safety",),
        ("windows",),
        ("trajectory_params", "radius"),
        ("trajectory_params", "length"),
        ("trajectory_params", "period"),
        ("camera", "file"),
        ("camera", "blackout"),
        ("tracker", "max_step"),
        ("marker", "height"),
        ("no_such_key",),
    }
)


def _set(doc: dict, path: tuple, value) -> None:
    node = doc
    for key in path[:-1]:
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    node[path[-1]] = value


def _write(tmp_path, text: str | bytes):
    path = tmp_path / "fuzz.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def _accept_or_user_error(load, path):
    try:
        result = load(path)
    except USER_ERRORS as exc:
        line = user_error_message(exc)  # what the CLI prints after "wmrlab CMD: error: "
        assert line and "\n" not in line, repr(exc)
        event("user error")
        return None
    event("accepted")
    return result


def _check_run(s: Scenario) -> None:
    """A short run of an accepted ideal-sensing scenario: finite, known outcome, strict JSON."""
    s = s.with_options(duration=max(0.05, s.timing.control_dt))
    r = simulate(s, [s.seed], record=True)
    assert r.outcome in OUTCOMES
    if r.outcome != "diverged":
        assert np.isfinite(r.records).all()
    json.dumps(strict_json(metrics(r)), allow_nan=False)


@st.composite
def scenario_docs(draw):
    """A resolved built-in scenario (or just its ``base``) with a few keys changed."""
    name = draw(st.sampled_from(BASES))
    if draw(st.booleans()):
        doc = {"base": name}
    else:
        doc = copy.deepcopy(get_scenario(name).to_dict())
        doc.pop("camera", None)  # keep file paths out of it
    for _ in range(draw(st.integers(1, 4))):
        _set(doc, draw(st.sampled_from(PATHS)), draw(values))
    return doc


@FUZZ
@given(doc=scenario_docs())
@pytest.mark.slow
def test_fuzz_scenario_documents(tmp_path_factory, doc):
    tmp = tmp_path_factory.mktemp("fuzz")
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable as TOML (e.g. a key that is not a string)
    s = _accept_or_user_error(load_scenario_file, _write(tmp, text))
    if s is not None:
        assert isinstance(s, Scenario)
        if s.sensing == "ideal":
            _check_run(s)


@FUZZ
@given(data=st.one_of(st.binary(max_size=200), st.text(max_size=200)))
def test_fuzz_scenario_arbitrary_bytes(tmp_path_factory, data):
    tmp = tmp_path_factory.mktemp("fuzz")
    s = _accept_or_user_error(load_scenario_file, _write(tmp, data))
    assert s is None or isinstance(s, Scenario)


@settings(FUZZ, max_examples=min(EXAMPLES, 30))
@given(depth=st.integers(2, 5000), kind=st.sampled_from(["[", "{x = "]))
def test_fuzz_nesting_depth(tmp_path_factory, depth, kind):
    tmp = tmp_path_factory.mktemp("fuzz")
    close = "]" if kind == "[" else "}"
    text = 'base = "paper-straight"\nwindows = ' + kind * depth + "1" + close * depth + "\n"
    assert _accept_or_user_error(load_scenario_file, _write(tmp, text)) is None


CAMERA = default_camera().to_dict()


@st.composite
def camera_docs(draw):
    doc = copy.deepcopy(CAMERA)
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from([*CAMERA, "extra"]))
        if key in ("K", "dist", "rvec", "tvec") and draw(st.booleans()):
            value = copy.deepcopy(CAMERA[key])
            flat = value if not isinstance(value[0], list) else value[draw(st.integers(0, 2))]
            flat[draw(st.integers(0, len(flat) - 1))] = draw(scalars)
            doc[key] = value
        else:
            doc[key] = draw(values)
    return doc


@FUZZ
@given(doc=camera_docs())
def test_fuzz_camera_files(tmp_path_factory, doc):
    tmp = tmp_path_factory.mktemp("fuzz")
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return
    cam = _accept_or_user_error(read_camera, _write(tmp, text))
    if cam is not None:
        assert isinstance(cam, Camera)
        assert np.isfinite(cam.centre_in_field()).all()


PARAMS = DetectorParams().to_dict()


@st.composite
def params_docs(draw):
    table = copy.deepcopy(PARAMS)
    for _ in range(draw(st.integers(1, 3))):
        table[draw(st.sampled_from([*PARAMS, "extra"]))] = draw(values)
    return {"detector": table} if draw(st.integers(0, 9)) else {"other": table}


@FUZZ
@given(doc=params_docs())
def test_fuzz_params_files(tmp_path_factory, doc):
    tmp = tmp_path_factory.mktemp("fuzz")
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return
    params = _accept_or_user_error(read_params, _write(tmp, text))
    assert params is None or isinstance(params, DetectorParams)


IDEAL_BASES = [n for n in BASES if get_scenario(n).sensing == "ideal"]


def _numeric_paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _numeric_paths(v, (*prefix, k))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield prefix


@st.composite
def near_valid_docs(draw):
    """A resolved ideal-sensing built-in scenario with a few numbers scaled by 0-3x (or
    negated): mostly plausible values, so the run path is exercised, not only validation."""
    doc = copy.deepcopy(get_scenario(draw(st.sampled_from(IDEAL_BASES))).to_dict())
    paths = sorted(_numeric_paths(doc))
    for _ in range(draw(st.integers(1, 4))):
        path = draw(st.sampled_from(paths))
        node = doc
        for key in path[:-1]:
            node = node[key]
        old = node[path[-1]]
        factor = draw(st.one_of(st.floats(0.0, 3.0), st.sampled_from([-1.0, 0.0, 1e-3, 1e3])))
        node[path[-1]] = type(old)(old * factor) if isinstance(old, int) else old * factor
    return doc


@FUZZ
@given(doc=near_valid_docs())
@pytest.mark.slow
def test_fuzz_near_valid_scenarios_run_or_are_refused(tmp_path_factory, doc):
    tmp = tmp_path_factory.mktemp("fuzz")
    s = _accept_or_user_error(load_scenario_file, _write(tmp, tomli_w.dumps(doc)))
    if s is not None:
        _check_run(s)
