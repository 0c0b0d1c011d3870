"""``wmrlab scenarios``: list scenarios, conditions, controllers and trajectories."""

from __future__ import annotations

from control import CONTROLLERS, TRAJECTORIES
from experiments import builtin  # noqa: F401  (registers the built-in scenarios)
from experiments.scenario import SCENARIOS, get_scenario


def register(sub) -> None:
    p = sub.add_parser("scenarios", help="list scenarios, conditions, controllers, trajectories")
    p.set_defaults(func=run)


def run(args) -> int:
    print("scenarios:")
    for name in sorted(SCENARIOS):
        s = get_scenario(name)
        print(f"  {name:30s} conditions: {', '.join(sorted(s.conditions))}; "
              f"default controller {s.controller}, {s.duration:g} s")
        if s.description:
            print(f"  {'':30s} {s.description}")
    print("controllers:")
    for name in sorted(CONTROLLERS):
        doc = (CONTROLLERS[name].__doc__ or "").strip().splitlines()[0]
        print(f"  {name:30s} {doc}")
    print("trajectories:")
    for name in sorted(TRAJECTORIES):
        doc = (TRAJECTORIES[name].__doc__ or "").strip().splitlines()[0]
        print(f"  {name:30s} {doc}")
    return 0
