"""Robot model, reference trajectories, kinematic and dynamic controllers, disturbances.

Pure computation on numpy arrays with a leading batch axis; knows nothing of cameras or files.

The names below are imported from their modules when first used (``from control import
kanayama_command`` imports :mod:`control.kinematic` then): most of these modules import numba
(0.3-0.5 s), which a process that needs only, say, :mod:`control.trajectories` (the figure
process) does not pay.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: Where each public name is defined.
_HOME = {
    "DISTRIBUTIONS": "control.disturbance",
    "ParameterChange": "control.disturbance",
    "ParameterSchedule": "control.disturbance",
    "RandomDisturbance": "control.disturbance",
    "ASMDC": "control.dynamic",
    "CONTROLLERS": "control.dynamic",
    "SMDC": "control.dynamic",
    "ComputedTorque": "control.dynamic",
    "DynamicController": "control.dynamic",
    "DynamicState": "control.dynamic",
    "Ideal": "control.dynamic",
    "KinematicPI": "control.dynamic",
    "dynamic_step": "control.dynamic",
    "make_controller": "control.dynamic",
    "ControlConfigError": "control.errors",
    "COMMAND_RATE_MODES": "control.kinematic",
    "KanayamaGains": "control.kinematic",
    "error_dynamics": "control.kinematic",
    "filtered_difference": "control.kinematic",
    "kanayama": "control.kinematic",
    "kanayama_command": "control.kinematic",
    "kanayama_rate": "control.kinematic",
    "lyapunov_v1": "control.kinematic",
    "posture_error": "control.kinematic",
    "wrap_angle": "control.kinematic",
    "body_velocity": "control.model",
    "dynamics": "control.model",
    "input_matrix": "control.model",
    "input_matrix_inverse": "control.model",
    "plant_step": "control.model",
    "wheel_speeds": "control.model",
    "NOMINAL": "control.params",
    "RobotParams": "control.params",
    "robot_step": "control.robot",
    "TRAJECTORIES": "control.trajectories",
    "Circle": "control.trajectories",
    "FigureEight": "control.trajectories",
    "PiecewiseArcs": "control.trajectories",
    "Reference": "control.trajectories",
    "Trajectory": "control.trajectories",
    "make_trajectory": "control.trajectories",
}
#: The modules, reachable as attributes of the package (``control.dynamic``) as before.
_SUBMODULES = frozenset(
    ("disturbance", "dynamic", "encoders", "errors", "kinematic", "model", "params")
    + ("robot", "trajectories")
)

if TYPE_CHECKING:  # what static tools see: the same names, imported eagerly
    from control.disturbance import (
        DISTRIBUTIONS,
        ParameterChange,
        ParameterSchedule,
        RandomDisturbance,
    )
    from control.dynamic import (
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
    from control.errors import ControlConfigError
    from control.kinematic import (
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
    from control.model import (
        body_velocity,
        dynamics,
        input_matrix,
        input_matrix_inverse,
        plant_step,
        wheel_speeds,
    )
    from control.params import NOMINAL, RobotParams
    from control.robot import robot_step
    from control.trajectories import (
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
    elif name in _SUBMODULES:  # ``import control; control.dynamic``, as before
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
