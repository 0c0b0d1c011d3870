"""Shared fixtures: simulated paper runs are cached per session (each 40 s run is ~0.4 s)."""

from __future__ import annotations

import functools

import pytest

from experiments.loop import simulate
from experiments.scenario import get_scenario


@functools.cache
def _paper_run(name: str, controller: str, condition: str):
    scenario = get_scenario(name).with_options(controller=controller, condition=condition)
    return simulate(scenario, [0])


@pytest.fixture(scope="session")
def paper_run():
    """paper_run(scenario, controller, condition) -> SimResult of seed 0 (cached)."""
    return _paper_run
