"""Robot parameters of the differential-drive WMR (docs/model.md, "Robot model"; paper Table 1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.errors import ControlConfigError

#: Accepted ranges of the physical parameters (kg, kg m^2, m, m): beyond them the model's
#: matrices (1/m, R/I, 1/r) overflow or underflow in double precision long before the
#: parameters describe any robot.
PARAM_RANGES = {"m": (1e-3, 1e4), "I": (1e-6, 1e4), "R": (1e-3, 10.0), "r": (1e-3, 10.0)}


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the robot, SI units.

    Attributes
    ----------
    m : float
        Mass, kg.
    I : float
        Yaw inertia about the centre (axle midpoint), kg m^2.
    R : float
        Half the distance between the driven wheels, m (the track is 2R).
    r : float
        Wheel radius, m.
    tau_max : float or None
        Per-wheel torque limit, N m; None means unlimited (the paper's scenarios).
    wheel_speed_max : float or None
        Per-wheel angular speed limit, rad/s; None means unlimited.
    """

    m: float = 4.0
    I: float = 2.5
    R: float = 0.15
    r: float = 0.03
    tau_max: float | None = None
    wheel_speed_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("m", "I", "R", "r"):
            value = getattr(self, name)
            low, high = PARAM_RANGES[name]
            if not (isinstance(value, int | float) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                raise ControlConfigError(
                    f"robot parameter {name} = {value!r} is invalid, must be a finite number > 0"
                )
            if not low <= value <= high:
                raise ControlConfigError(
                    f"robot parameter {name} = {value!r} is out of range, expected "
                    f"{low:g} to {high:g}"
                )
        for name in ("tau_max", "wheel_speed_max"):
            value = getattr(self, name)
            if value is not None and not (
                isinstance(value, int | float) and not isinstance(value, bool)
                and math.isfinite(value) and value > 0
            ):
                raise ControlConfigError(
                    f"robot parameter {name} = {value!r} is invalid, must be > 0 or absent"
                )

    def limits(self) -> tuple[float, float]:
        """(tau_max, wheel_speed_max) with ``inf`` standing for "no limit"."""
        return (
            math.inf if self.tau_max is None else float(self.tau_max),
            math.inf if self.wheel_speed_max is None else float(self.wheel_speed_max),
        )


#: The paper's nominal robot (Table 1).
NOMINAL = RobotParams()
