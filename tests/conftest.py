"""Shared fixtures: simulated paper runs are cached per session (each 40 s run is ~0.4 s)."""

from __future__ import annotations

import functools

import pytest

from wmrlab.experiments.config.load import get_scenario
from wmrlab.experiments.sim.loop import simulate


@functools.cache
def _paper_run(name: str, controller: str, condition: str):
    scenario = get_scenario(name).with_options(controller=controller, condition=condition)
    return simulate(scenario, [0])


@pytest.fixture(scope="session")
def paper_run():
    """paper_run(scenario, controller, condition) -> SimResult of seed 0 (cached)."""
    return _paper_run
