"""Robot model, reference trajectories, kinematic and dynamic controllers, disturbances.

Pure computation on numpy arrays with a leading batch axis; knows nothing of cameras or files.

The names below are imported from their modules when first used (``from control import
kanayama_command`` imports :mod:`wmrlab.control.kinematic` then): most of these modules import numba
(0.3-0.5 s), which a process that needs only, say, :mod:`wmrlab.control.trajectories` (the figure
process) does not pay.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: Where each public name is defined.
_HOME = {
    "DISTRIBUTIONS": "wmrlab.control.disturbance",
    "ParameterChange": "wmrlab.control.disturbance",
    "ParameterSchedule": "wmrlab.control.disturbance",
    "RandomDisturbance": "wmrlab.control.disturbance",
    "ASMDC": "wmrlab.control.dynamic",
    "CONTROLLERS": "wmrlab.control.dynamic",
    "SMDC": "wmrlab.control.dynamic",
    "ComputedTorque": "wmrlab.control.dynamic",
    "DynamicController": "wmrlab.control.dynamic",
    "DynamicState": "wmrlab.control.dynamic",
    "Ideal": "wmrlab.control.dynamic",
    "KinematicPI": "wmrlab.control.dynamic",
    "dynamic_step": "wmrlab.control.dynamic",
    "make_controller": "wmrlab.control.dynamic",
    "ControlConfigError": "wmrlab.control.errors",
    "COMMAND_RATE_MODES": "wmrlab.control.kinematic",
    "KanayamaGains": "wmrlab.control.kinematic",
    "error_dynamics": "wmrlab.control.kinematic",
    "filtered_difference": "wmrlab.control.kinematic",
    "kanayama": "wmrlab.control.kinematic",
    "kanayama_command": "wmrlab.control.kinematic",
    "kanayama_rate": "wmrlab.control.kinematic",
    "lyapunov_v1": "wmrlab.control.kinematic",
    "posture_error": "wmrlab.control.kinematic",
    "wrap_angle": "wmrlab.control.kinematic",
    "body_velocity": "wmrlab.control.model",
    "dynamics": "wmrlab.control.model",
    "input_matrix": "wmrlab.control.model",
    "input_matrix_inverse": "wmrlab.control.model",
    "plant_step": "wmrlab.control.model",
    "wheel_speeds": "wmrlab.control.model",
    "NOMINAL": "wmrlab.control.params",
    "RobotParams": "wmrlab.control.params",
    "robot_step": "wmrlab.control.robot",
    "TRAJECTORIES": "wmrlab.control.trajectories",
    "Circle": "wmrlab.control.trajectories",
    "FigureEight": "wmrlab.control.trajectories",
    "PiecewiseArcs": "wmrlab.control.trajectories",
    "Reference": "wmrlab.control.trajectories",
    "Trajectory": "wmrlab.control.trajectories",
    "make_trajectory": "wmrlab.control.trajectories",
}
#: The modules, reachable as attributes of the package (``wmrlab.control.dynamic``) as before.
_SUBMODULES = frozenset(
    ("disturbance", "dynamic", "encoders", "errors", "kinematic", "model", "params")
    + ("robot", "trajectories")
)

if TYPE_CHECKING:  # what static tools see: the same names, imported eagerly
    from wmrlab.control.disturbance import (
        DISTRIBUTIONS,
        ParameterChange,
        ParameterSchedule,
        RandomDisturbance,
    )
    from wmrlab.control.dynamic import (
        ASMDC,
        CONTROLLERS,
        SMDC,
        ComputedTorque,
        DynamicController,
        DynamicState,
        Ideal,
        KinematicPI,
        dynamic_step,
        make_controller,
    )
    from wmrlab.control.errors import ControlConfigError
    from wmrlab.control.kinematic import (
        COMMAND_RATE_MODES,
        KanayamaGains,
        error_dynamics,
        filtered_difference,
        kanayama,
        kanayama_command,
        kanayama_rate,
        lyapunov_v1,
        posture_error,
        wrap_angle,
    )
    from wmrlab.control.model import (
        body_velocity,
        dynamics,
        input_matrix,
        input_matrix_inverse,
        plant_step,
        wheel_speeds,
    )
    from wmrlab.control.params import NOMINAL, RobotParams
    from wmrlab.control.robot import robot_step
    from wmrlab.control.trajectories import (
        TRAJECTORIES,
        Circle,
        FigureEight,
        PiecewiseArcs,
        Reference,
        Trajectory,
        make_trajectory,
    )


def __getattr__(name: str):
    home = _HOME.get(name)
    if home is not None:
        value = getattr(importlib.import_module(home), name)
    elif name in _SUBMODULES:  # ``import control; wmrlab.control.dynamic``, as before
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # the next lookup does not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOME))


__all__ = [
    "ASMDC",
    "COMMAND_RATE_MODES",
    "CONTROLLERS",
    "Circle",
    "ComputedTorque",
    "ControlConfigError",
    "DISTRIBUTIONS",
    "DynamicController",
    "DynamicState",
    "FigureEight",
    "Ideal",
    "KanayamaGains",
    "KinematicPI",
    "NOMINAL",
    "ParameterChange",
    "ParameterSchedule",
    "PiecewiseArcs",
    "RandomDisturbance",
    "Reference",
    "RobotParams",
    "SMDC",
    "TRAJECTORIES",
    "Trajectory",
    "body_velocity",
    "dynamic_step",
    "dynamics",
    "error_dynamics",
    "filtered_difference",
    "input_matrix",
    "input_matrix_inverse",
    "kanayama",
    "kanayama_command",
    "kanayama_rate",
    "lyapunov_v1",
    "make_controller",
    "make_trajectory",
    "plant_step",
    "posture_error",
    "robot_step",
    "wheel_speeds",
    "wrap_angle",
]
