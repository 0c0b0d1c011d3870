"""Robot model, reference trajectories, kinematic and dynamic controllers, disturbances.

Pure computation on numpy arrays with a leading batch axis; knows nothing of cameras or files.
"""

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
