"""``wmrlab run``'s guess, before its imports, of whether a run needs a render process."""

from __future__ import annotations

import pytest

from wmrlab.experiments.cli.run import probably_camera
from wmrlab.experiments.config import builtin  # noqa: F401  (registers the built-in scenarios)
from wmrlab.experiments.config.load import SCENARIOS, get_scenario, load_scenario_file


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_the_guess_is_right_for_every_built_in_scenario(name):
    assert probably_camera(name) == (get_scenario(name).sensing == "camera")


@pytest.mark.parametrize(
    "text",
    [
        'base = "field-round-rectangle"\n',
        'base = "field-round-rectangle-ideal"\n',
        'base = "paper-straight"\n',
        'base = "paper-straight"\nsensing = "camera"\n',
        'base = "field-circle"\nsensing = "ideal"\n',
        'name = "own"\ntrajectory = "circle"\nsensing = "camera"\n',
        'name = "own"\ntrajectory = "circle"\n',
    ],
)
def test_the_guess_for_a_scenario_file_is_its_sensing(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert probably_camera(str(path)) == (load_scenario_file(path).sensing == "camera")


def test_an_unreadable_file_is_guessed_ideal(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("sensing = [unterminated\n")
    assert probably_camera(str(bad)) is False
    assert probably_camera(str(tmp_path / "missing.toml")) is False
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")  # too deep for the parser
    assert probably_camera(str(deep)) is False
