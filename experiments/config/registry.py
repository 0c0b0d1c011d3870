"""The names a scenario can use: built-in scenarios, registered by name.

A registry is a plain dict filled by :func:`register`; nothing here imports the built-ins
(:mod:`wmrlab.experiments.config.load` does, so that any lookup sees them).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from wmrlab.experiments.config.scenario import Scenario

#: Built-in scenarios: name -> factory returning a (not yet validated) Scenario.
SCENARIOS: dict[str, Callable[[], Scenario]] = {}


def register(name: str):
    """Decorator: register a factory of a built-in scenario under ``name``."""

    def deco(factory: Callable[[], Scenario]):
        SCENARIOS[name] = factory
        return factory

    return deco
