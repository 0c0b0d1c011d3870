"""Built-in scenarios: the paper's two simulations and the field round rectangle.

Start postures: the paper prints the straight-line start as "(3, 1, 180 deg)" and the round
rectangle's as "(2, 1, 180 deg)" with signs lost in our copy (SPEC section 5). We use
(-3, -1, pi) for the straight line (the likely reading) and (2, 1, pi) for the rectangle, as
printed; both are plain scenario values and can be changed in a file.
"""

from __future__ import annotations

import math

from control import ParameterChange, RandomDisturbance
from experiments.scenario import Condition, Scenario, register


def paper_conditions(bound: float) -> dict[str, Condition]:
    """(a) nominal; (b) m 4 -> 6 kg and I 2.5 -> 5 kg m^2 at 15 s, random disturbance from 25 s.

    The disturbance is drawn uniformly in [-bound, bound] per component and held for 50 ms
    (our choice: the paper does not say how it was sampled).
    """
    return {
        "nominal": Condition(),
        "disturbed": Condition(
            parameter_changes=(ParameterChange(t=15.0, m=6.0, I=5.0),),
            disturbance=RandomDisturbance(bound=(bound, bound), t_start=25.0, hold=0.05),
        ),
    }


@register("paper-straight")
def paper_straight() -> Scenario:
    return Scenario(
        name="paper-straight",
        description="The paper's straight line at 0.5 m/s from (0, 0, 45 deg); "
        "robot starts at (-3, -1, 180 deg); ideal pose and velocity sensing.",
        trajectory="paper-straight",
        start=(-3.0, -1.0, math.pi),
        duration=40.0,
        windows=(15.0, 25.0),
        conditions=paper_conditions(6.0),
    )


@register("paper-round-rectangle")
def paper_round_rectangle() -> Scenario:
    return Scenario(
        name="paper-round-rectangle",
        description="The paper's round rectangle (arcs at 0.785 m/s, 0.5 rad/s; straights at "
        "1 m/s; period 10 s); robot starts at (2, 1, 180 deg); ideal sensing.",
        trajectory="paper-round-rectangle",
        start=(2.0, 1.0, math.pi),
        duration=40.0,
        windows=(15.0, 25.0),
        conditions=paper_conditions(8.0),
    )


@register("field-round-rectangle-ideal")
def field_round_rectangle_ideal() -> Scenario:
    return Scenario(
        name="field-round-rectangle-ideal",
        description="Round rectangle 2.4 m x 1.9 m (corner radius 0.4 m, 0.3 m/s) inside the "
        "3 m x 2.5 m field; robot starts 10 cm off the path; ideal sensing.",
        trajectory="field-round-rectangle",
        start=(-0.3, -1.05, 0.1),
        duration=60.0,
        conditions=paper_conditions(6.0),
    )
