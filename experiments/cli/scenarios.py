"""``wmrlab scenarios``: list scenarios, conditions, controllers and trajectories, in plain words.

Controllers and trajectories are described by the short texts below (what a user chooses
between); one registered without a text here falls back to the first line of its docstring,
with reStructuredText markup removed. docs/cli.md shows the output.
"""

from __future__ import annotations

import inspect
import re
import shutil
import textwrap

from wmrlab.control import CONTROLLERS, TRAJECTORIES
from wmrlab.experiments.config.load import SCENARIOS, get_scenario

CONTROLLER_TEXT = {
    "ideal": "no dynamics: the robot's velocities are exactly the kinematic command "
    "(a reference for the others)",
    "kinematic-pi": "the kinematic command through a PI speed loop on each wheel",
    "computed-torque": "inverts the nominal model, no robust term (SMDC with zero switching gain)",
    "smdc": "sliding-mode dynamic controller with fixed switching gains (the paper's SMDC)",
    "asmdc": "sliding-mode dynamic controller whose switching gains adapt (the paper's ASMDC)",
}

TRAJECTORY_TEXT = {
    "paper-straight": "the paper's straight line at 0.5 m/s, heading 45 degrees",
    "paper-round-rectangle": "the paper's round rectangle: quarter-circle arcs and straights, "
    "period 10 s",
    "field-round-rectangle": "a rectangle with rounded corners inside the 3 m x 2.5 m field, "
    "constant speed",
    "circle": "a circle centred in the field, constant speed",
    "figure-eight": "a figure-eight centred in the field",
}

CONDITION_TEXT = {
    "nominal": "nominal mass and inertia, no disturbance",
    "disturbed": "mass 4 -> 6 kg and inertia 2.5 -> 5 kg m^2 at 15 s, then a bounded random "
    "disturbance from 25 s",
}


def register(sub) -> None:
    p = sub.add_parser("scenarios", help="list scenarios, conditions, controllers, trajectories")
    p.set_defaults(func=run)


def plain(doc: str | None) -> str:
    """First line of a docstring without reStructuredText roles and literals."""
    line = (doc or "").strip().splitlines()[0] if (doc or "").strip() else ""
    line = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", line)  # :class:`X` -> X
    return line.replace("``", "").replace("`", "")


def _params(factory) -> str:
    ps = [
        f"{p.name} = {p.default:g}" if isinstance(p.default, int | float) else p.name
        for p in inspect.signature(factory).parameters.values()
    ]
    return f" (parameters: {', '.join(ps)})" if ps else ""


def run(args) -> int:
    width = max(60, min(shutil.get_terminal_size((100, 24)).columns, 120))
    indent = " " * 4

    def item(name: str, text: str) -> None:
        print(f"  {name}")
        print(textwrap.fill(text, width, initial_indent=indent, subsequent_indent=indent))

    print("Scenarios (wmrlab run NAME):")
    for name in sorted(SCENARIOS):
        s = get_scenario(name)
        text = (
            f"{s.description} {s.duration:g} s; default controller {s.controller}; "
            f"conditions: {', '.join(sorted(s.conditions))}."
        )
        item(name, text.strip())
    print("\nConditions (--condition NAME), as the built-in scenarios define them:")
    for name, text in CONDITION_TEXT.items():
        item(name, text)
    print("\nDynamic controllers (--controller NAME):")
    for name in sorted(CONTROLLERS):
        item(name, CONTROLLER_TEXT.get(name) or plain(CONTROLLERS[name].__doc__))
    print("\nReference trajectories (trajectory = NAME in a scenario file):")
    for name in sorted(TRAJECTORIES):
        text = TRAJECTORY_TEXT.get(name) or plain(TRAJECTORIES[name].__doc__)
        item(name, text + _params(TRAJECTORIES[name]))
    print("\nDetails: docs/cli.md and docs/model.md.")
    return 0
