"""Exceptions for user mistakes: the CLI turns each into one line and exit code 2."""


class ScenarioError(ValueError):
    """A scenario file, scenario name, option or CLI value is invalid."""
