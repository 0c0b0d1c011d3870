"""Scenarios: frozen dataclasses, loaded from TOML and validated once, registered by name.

A scenario says what to run: the reference, the robot's start, its parameters, the kinematic
gains, the gains of every dynamic controller (one of them selected), the conditions (parameter
changes and disturbances, one selected), the timing and the metric windows. ``to_dict`` gives
the fully resolved form written to a run's ``config.toml``; loading that file reproduces the run.

Units: SI throughout; angles in radians (``start = [x, y, theta]``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from control import (
    COMMAND_RATE_MODES,
    CONTROLLERS,
    ControlConfigError,
    KanayamaGains,
    ParameterChange,
    RandomDisturbance,
    RobotParams,
    make_controller,
    make_trajectory,
)
from control.dynamic import DynamicController
from control.encoders import EncoderSpec
from control.trajectories import Trajectory
from experiments import vision_setup
from experiments.errors import ScenarioError, check_number
from experiments.links import LatencyModel, RadioLink

SENSING_MODES = ("ideal", "camera")


@dataclass(frozen=True)
class Condition:
    """Plant conditions: true-parameter changes and an optional random disturbance."""

    parameter_changes: tuple[ParameterChange, ...] = ()
    disturbance: RandomDisturbance | None = None

    def event_times(self) -> list[float]:
        times = [c.t for c in self.parameter_changes]
        if self.disturbance is not None:
            times.append(self.disturbance.t_start)
        return sorted(set(times))


@dataclass(frozen=True)
class Timing:
    """Rates of the loop.

    control_dt : robot controller period, s (default 1 kHz).
    plant_substeps : Simpson sub-intervals of the plant per controller period.
    host_period : kinematic (host) controller period, s; must be a whole number of controller
        periods; 0 means every controller period (the paper's pure simulations).
    """

    control_dt: float = 0.001
    plant_substeps: int = 1
    host_period: float = 0.0

    def host_every(self) -> int:
        if self.host_period == 0:
            return 1
        return max(int(round(self.host_period / self.control_dt)), 1)


@dataclass(frozen=True)
class Scenario:
    name: str
    trajectory: str
    trajectory_params: dict = field(default_factory=dict)
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration: float = 40.0
    seed: int = 0
    description: str = ""
    controller: str = "asmdc"
    condition: str = "nominal"
    sensing: str = "ideal"
    command_rate: str = "analytic"
    command_rate_time_constant: float = 0.01
    windows: tuple[float, ...] | None = None
    robot: RobotParams = field(default_factory=RobotParams)
    kinematic: KanayamaGains = field(default_factory=KanayamaGains)
    controllers: dict = field(default_factory=dict)
    conditions: dict = field(default_factory=lambda: {"nominal": Condition()})
    timing: Timing = field(default_factory=Timing)
    encoders: EncoderSpec = field(default_factory=lambda: EncoderSpec(counts_per_rev=0))
    radio: RadioLink = field(default_factory=RadioLink)
    processing: LatencyModel = field(default_factory=LatencyModel)
    latency_compensation: bool = True
    camera: dict = field(default_factory=dict)
    sensor: dict = field(default_factory=dict)
    marker: dict = field(default_factory=dict)
    tracker: dict = field(default_factory=dict)
    vision_params: str = ""

    # -- derived objects -------------------------------------------------------------------
    def make_trajectory(self) -> Trajectory:
        return make_trajectory(self.trajectory, **self.trajectory_params)

    def make_controller(self, name: str | None = None) -> DynamicController:
        name = self.controller if name is None else name
        return make_controller(name, **self.controllers.get(name, {}))

    def selected_condition(self) -> Condition:
        return self.conditions[self.condition]

    def window_edges(self) -> list[float]:
        """Edges of the metric windows, from 0 to ``duration``."""
        inner = self.windows
        if inner is None:
            inner = self.selected_condition().event_times()
        inner = [w for w in inner if 0 < w < self.duration]
        return [0.0, *sorted(inner), self.duration]

    def with_options(self, **changes) -> Scenario:
        """A copy with top-level fields changed (``None`` values are ignored), re-validated."""
        changes = {k: v for k, v in changes.items() if v is not None}
        return validate(replace(self, **changes))

    # -- serialisation -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        out: dict = {
            "name": self.name,
            "description": self.description,
            "trajectory": self.trajectory,
            "start": list(self.start),
            "duration": self.duration,
            "seed": self.seed,
            "controller": self.controller,
            "condition": self.condition,
            "sensing": self.sensing,
            "command_rate": self.command_rate,
            "command_rate_time_constant": self.command_rate_time_constant,
        }
        if self.windows is not None:
            out["windows"] = list(self.windows)
        out["trajectory_params"] = dict(self.trajectory_params)
        out["robot"] = {
            k: v for k, v in _dataclass_dict(self.robot).items() if v is not None
        }
        out["kinematic"] = _dataclass_dict(self.kinematic)
        out["timing"] = _dataclass_dict(self.timing)
        out["encoders"] = _dataclass_dict(self.encoders)
        out["radio"] = _dataclass_dict(self.radio)
        out["processing"] = _dataclass_dict(self.processing)
        out["latency_compensation"] = self.latency_compensation
        if self.sensing == "camera":
            out["vision_params"] = self.vision_params
            out.update(vision_setup.resolved(self))
        # Every registered controller with its gains, so switching --controller on a rerun
        # of this file stays reproducible too.
        out["controllers"] = {
            name: make_controller(name, **self.controllers.get(name, {})).gains()
            for name in sorted(CONTROLLERS)
        }
        out["conditions"] = {name: _condition_dict(c) for name, c in self.conditions.items()}
        return out


def _dataclass_dict(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def _condition_dict(c: Condition) -> dict:
    out: dict = {"parameter_changes": [_dataclass_dict(p) for p in c.parameter_changes]}
    if c.disturbance is not None:
        d = _dataclass_dict(c.disturbance)
        d["bound"] = list(d["bound"])
        if math.isinf(d["t_end"]):
            del d["t_end"]
        out["disturbance"] = d
    return out


# -- loading and validation -------------------------------------------------------------------

_TOP_KEYS = {f.name for f in fields(Scenario)}


def _check_keys(table: dict, allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            prefix = f"{where}." if where else ""
            raise ScenarioError(
                f"unknown key {prefix}{key!r}, expected one of {sorted(allowed)}"
            )


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{where} = {value!r} is invalid, expected a table")
    return value


def _build(cls, table: dict, where: str):
    """Construct a config dataclass from a TOML table, naming the key on any error."""
    _check_keys(table, {f.name for f in fields(cls)}, where)
    for key, value in table.items():
        if isinstance(value, list):
            table = {**table, key: tuple(value)}
    try:
        return cls(**table)
    except ControlConfigError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    except TypeError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def scenario_from_dict(data: dict, base: Scenario | None = None) -> Scenario:
    """Build and validate a scenario from a TOML-like dict.

    Keys absent from ``data`` take the values of ``base`` (a built-in scenario named by the
    file's ``base`` key), else the dataclass defaults.
    """
    data = dict(data)
    base_name = data.pop("base", None)
    if base_name is not None:
        base = get_scenario(base_name)
    _check_keys(data, _TOP_KEYS, "")
    kw: dict = {}
    for key in ("name", "description", "trajectory", "controller", "condition", "sensing",
                "command_rate"):
        if key in data:
            if not isinstance(data[key], str):
                raise ScenarioError(f"{key} = {data[key]!r} is invalid, expected a string")
            kw[key] = data[key]
    if "duration" in data:
        kw["duration"] = float(check_number(data["duration"], "duration", 0, strict_low=True))
    if "seed" in data:
        kw["seed"] = int(check_number(data["seed"], "seed", 0, integer=True))
    if "command_rate_time_constant" in data:
        kw["command_rate_time_constant"] = float(
            check_number(data["command_rate_time_constant"], "command_rate_time_constant", 0)
        )
    if "start" in data:
        s = data["start"]
        if not (isinstance(s, list | tuple) and len(s) == 3):
            raise ScenarioError(f"start = {s!r} is invalid, expected [x, y, theta] (m, m, rad)")
        kw["start"] = tuple(float(check_number(v, f"start[{i}]")) for i, v in enumerate(s))
    if "windows" in data:
        w = data["windows"]
        if not isinstance(w, list | tuple):
            raise ScenarioError(f"windows = {w!r} is invalid, expected a list of times (s)")
        kw["windows"] = tuple(float(check_number(v, f"windows[{i}]", 0)) for i, v in enumerate(w))
    if "trajectory_params" in data:
        kw["trajectory_params"] = dict(_table(data["trajectory_params"], "trajectory_params"))
    if "robot" in data:
        # Keys merge into the base's robot (a file setting m keeps the base's drive).
        table = _table(data["robot"], "robot")
        if base is not None:
            _check_keys(table, {f.name for f in fields(RobotParams)}, "robot")
            table = {**_dataclass_dict(base.robot), **table}
        kw["robot"] = _build(RobotParams, table, "robot")
    if "kinematic" in data:
        kw["kinematic"] = _build(KanayamaGains, _table(data["kinematic"], "kinematic"),
                                 "kinematic")
    for key, cls in (("timing", Timing), ("encoders", EncoderSpec), ("radio", RadioLink),
                     ("processing", LatencyModel)):
        if key in data:
            kw[key] = _build(cls, _table(data[key], key), key)
    for key in ("camera", "sensor", "marker", "tracker"):
        if key in data:
            kw[key] = dict(_table(data[key], key))
    if "vision_params" in data:
        if not isinstance(data["vision_params"], str):
            raise ScenarioError(
                f"vision_params = {data['vision_params']!r} is invalid, expected a file path"
            )
        kw["vision_params"] = data["vision_params"]
    if "latency_compensation" in data:
        if not isinstance(data["latency_compensation"], bool):
            raise ScenarioError(
                f"latency_compensation = {data['latency_compensation']!r} is invalid, "
                "expected true or false"
            )
        kw["latency_compensation"] = data["latency_compensation"]
    if "controllers" in data:
        ctrls = dict(base.controllers) if base else {}
        for name, gains in _table(data["controllers"], "controllers").items():
            if name not in CONTROLLERS:
                raise ScenarioError(
                    f"unknown controller 'controllers.{name}', expected one of "
                    f"{sorted(CONTROLLERS)}"
                )
            # Keys merge into the base's (a file setting rho keeps the base's adaptation).
            ctrls[name] = {**ctrls.get(name, {}), **_table(gains, f"controllers.{name}")}
        kw["controllers"] = ctrls
    if "conditions" in data:
        conds = {}
        for name, table in _table(data["conditions"], "conditions").items():
            conds[name] = _condition_from_dict(_table(table, f"conditions.{name}"),
                                               f"conditions.{name}")
        kw["conditions"] = conds
    if base is None:
        if "name" not in kw or "trajectory" not in kw:
            raise ScenarioError(
                "a scenario file needs 'name' and 'trajectory' (or 'base', a built-in scenario)"
            )
        scenario = Scenario(**kw)
    else:
        scenario = replace(base, **kw)
    return validate(scenario)


def _condition_from_dict(table: dict, where: str) -> Condition:
    _check_keys(table, {"parameter_changes", "disturbance"}, where)
    changes = []
    for i, ch in enumerate(table.get("parameter_changes", [])):
        changes.append(_build(ParameterChange, _table(ch, f"{where}.parameter_changes[{i}]"),
                              f"{where}.parameter_changes[{i}]"))
    disturbance = None
    if "disturbance" in table:
        sub = f"{where}.disturbance"
        disturbance = _build(RandomDisturbance, _table(table["disturbance"], sub), sub)
    return Condition(tuple(changes), disturbance)


def validate(s: Scenario) -> Scenario:
    """Check cross-field consistency; returns the scenario unchanged or raises ScenarioError."""
    if s.controller not in CONTROLLERS:
        raise ScenarioError(
            f"unknown controller {s.controller!r}, expected one of {sorted(CONTROLLERS)}"
        )
    if s.condition not in s.conditions:
        raise ScenarioError(
            f"unknown condition {s.condition!r} for scenario {s.name!r}, expected one of "
            f"{sorted(s.conditions)}"
        )
    if s.sensing not in SENSING_MODES:
        raise ScenarioError(f"sensing = {s.sensing!r}, expected one of {list(SENSING_MODES)}")
    if s.command_rate not in COMMAND_RATE_MODES:
        raise ScenarioError(
            f"command_rate = {s.command_rate!r}, expected one of {list(COMMAND_RATE_MODES)}"
        )
    t = s.timing
    check_number(t.control_dt, "timing.control_dt", 0, strict_low=True, high=0.1)
    check_number(t.plant_substeps, "timing.plant_substeps", 1, integer=True, high=1000)
    check_number(t.host_period, "timing.host_period", 0, high=10.0)
    if t.host_period > 0:
        ratio = t.host_period / t.control_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise ScenarioError(
                f"timing.host_period = {t.host_period!r} must be a whole multiple of "
                f"timing.control_dt = {t.control_dt!r}"
            )
    if s.duration / t.control_dt > 5e7:
        raise ScenarioError(f"duration = {s.duration!r} s is too long for control_dt")
    if s.sensing == "camera":
        vision_setup.check(s)
    try:
        s.make_trajectory()
        for name, gains in s.controllers.items():
            make_controller(name, **gains)
    except ControlConfigError as exc:
        raise ScenarioError(str(exc)) from None
    return s


def load_scenario_file(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    # Files named in the scenario are relative to the scenario file's folder.
    base_dir = path.resolve().parent
    camera = data.get("camera")
    if isinstance(camera, dict):
        for key in ("file", "vision_file"):
            if isinstance(camera.get(key), str) and camera[key]:
                camera[key] = str(base_dir / camera[key])
    if isinstance(data.get("vision_params"), str) and data["vision_params"]:
        data["vision_params"] = str(base_dir / data["vision_params"])
    try:
        return scenario_from_dict(data)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def resolve_scenario(name_or_file: str) -> Scenario:
    """A built-in scenario by name, or a scenario file by path (``*.toml``)."""
    if name_or_file.endswith(".toml") or Path(name_or_file).is_file():
        if not Path(name_or_file).is_file():
            raise ScenarioError(f"scenario file {name_or_file!r} does not exist")
        return load_scenario_file(name_or_file)
    return get_scenario(name_or_file)


# -- registry of built-in scenarios -------------------------------------------------------------

SCENARIOS: dict[str, Callable[[], Scenario]] = {}


def register(name: str):
    """Decorator: register a factory of a built-in scenario under ``name``."""

    def deco(factory: Callable[[], Scenario]):
        SCENARIOS[name] = factory
        return factory

    return deco


def get_scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise ScenarioError(f"unknown scenario {name!r}, expected one of {sorted(SCENARIOS)}")
    return validate(SCENARIOS[name]())
