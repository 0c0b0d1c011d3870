"""Exceptions for user mistakes: the CLI turns each into one line and exit code 2."""

import math


class ScenarioError(ValueError):
    """A scenario file, scenario name, option or CLI value is invalid."""


def check_number(value, where: str, low=None, high=None, strict_low=False,
                 integer=False) -> float:
    """``value`` if it is a finite number (an integer with ``integer``) in range, else a
    ScenarioError naming ``where``, the value and what was expected."""
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value):
        what = "an integer" if integer else "a finite number"
        raise ScenarioError(f"{where} = {value!r} is invalid, expected {what}")
    if low is not None and (value <= low if strict_low else value < low):
        raise ScenarioError(
            f"{where} = {value!r} is out of range, expected {'>' if strict_low else '>='} {low}"
        )
    if high is not None and value > high:
        raise ScenarioError(f"{where} = {value!r} is out of range, expected <= {high}")
    return value
