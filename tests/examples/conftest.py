"""The examples are loaded as a user loads them: as plugins, by file."""

from __future__ import annotations

from pathlib import Path

import pytest

from wmrlab.experiments.plugins import load_plugin

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="session")
def example():
    """example(name) loads ``examples/<name>.py`` as a plugin (once) and returns its path."""

    def load(name: str) -> Path:
        path = EXAMPLES / f"{name}.py"
        load_plugin(str(path))
        return path

    return load
