"""Exceptions of the control package."""


class ControlConfigError(ValueError):
    """Invalid gains, robot parameters, trajectory or controller name."""
