"""Plant uncertainty and disturbances (docs/model.md, "Plant conditions").

- :class:`ParameterSchedule`: the TRUE mass and inertia change at given times (the controller
  keeps using the nominal model, so this is the dE tau part of d).
- :class:`RandomDisturbance`: a bounded random external disturbance d_s in nu' units
  (m/s^2, rad/s^2), drawn from a seeded ``numpy.random.Generator``, held constant over each
  sample period ``hold`` starting at ``t_start``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from wmrlab.control.errors import ControlConfigError
from wmrlab.control.params import PARAM_RANGES, RobotParams


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


#: Sampling rules of the random disturbance: ``uniform`` draws each component uniformly in
#: [-bound, bound]; ``sign`` draws +bound or -bound with equal probability (the worst case
#: of the bound, a random telegraph signal).
DISTRIBUTIONS = ("uniform", "sign")


@dataclass(frozen=True)
class ParameterChange:
    """From time ``t`` (s) on, the true mass is ``m`` (kg) and inertia ``I`` (kg m^2)."""

    t: float
    m: float
    I: float

    def __post_init__(self) -> None:
        if not (_is_number(self.t) and math.isfinite(self.t) and self.t >= 0):
            raise ControlConfigError(f"parameter change time t = {self.t!r} must be >= 0")
        for name in ("m", "I"):
            value = getattr(self, name)
            low, high = PARAM_RANGES[name]
            if not (_is_number(value) and math.isfinite(value) and low <= value <= high):
                raise ControlConfigError(
                    f"parameter change at t = {self.t!r}: {name} = {value!r} is invalid, "
                    f"expected a finite number from {low:g} to {high:g}"
                )


@dataclass(frozen=True)
class ParameterSchedule:
    """Piecewise-constant true parameters: ``initial`` until the first change, and so on."""

    initial: RobotParams
    changes: tuple[ParameterChange, ...] = ()

    def at(self, t: float) -> RobotParams:
        """True parameters in force at time t (a change at t_k applies for t >= t_k)."""
        p = self.initial
        for ch in sorted(self.changes, key=lambda c: c.t):
            if t >= ch.t:
                p = replace(p, m=ch.m, I=ch.I)
        return p

    def times(self) -> list[float]:
        return sorted(ch.t for ch in self.changes)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """True mass (kg) and inertia (kg m^2) at the times ``t`` (array, s), as :meth:`at`."""
        t = np.asarray(t, dtype=float)
        m = np.full(t.shape, float(self.initial.m))
        inertia = np.full(t.shape, float(self.initial.I))
        for ch in sorted(self.changes, key=lambda c: c.t):
            m[t >= ch.t] = ch.m
            inertia[t >= ch.t] = ch.I
        return m, inertia


@dataclass(frozen=True)
class RandomDisturbance:
    """Bounded random external disturbance |d_s,i| <= bound_i, for t in [t_start, t_end).

    Attributes
    ----------
    bound : (float, float)
        Bounds on the v and omega components, m/s^2 and rad/s^2.
    t_start, t_end : float
        Active interval, s (``t_end`` inf for "until the end").
    hold : float
        Sample period, s: each component is drawn once per period and held.
    distribution : str
        One of :data:`DISTRIBUTIONS`.
    """

    bound: tuple[float, float] = (6.0, 6.0)
    t_start: float = 25.0
    t_end: float = field(default=math.inf)
    hold: float = 0.05
    distribution: str = "uniform"

    def __post_init__(self) -> None:
        b = self.bound
        if isinstance(b, int | float):
            b = (b, b)
        if not (
            isinstance(b, tuple | list)
            and len(b) == 2
            and all(_is_number(x) and math.isfinite(x) and x >= 0 for x in b)
        ):
            raise ControlConfigError(
                f"disturbance bound = {self.bound!r} is invalid, must be a finite number >= 0 "
                "or a pair of them"
            )
        object.__setattr__(self, "bound", (float(b[0]), float(b[1])))
        for name in ("t_start", "t_end", "hold"):
            if not _is_number(getattr(self, name)):
                raise ControlConfigError(
                    f"disturbance {name} = {getattr(self, name)!r} is invalid, expected seconds"
                )
        if not (math.isfinite(self.t_start) and self.t_start >= 0):
            raise ControlConfigError(f"disturbance t_start = {self.t_start!r} must be >= 0")
        if not self.t_end > self.t_start:
            raise ControlConfigError(
                f"disturbance t_end = {self.t_end!r} must be greater than t_start"
            )
        if not (math.isfinite(self.hold) and self.hold > 0):
            raise ControlConfigError(f"disturbance hold = {self.hold!r} must be > 0 seconds")
        if not isinstance(self.distribution, str) or self.distribution not in DISTRIBUTIONS:
            raise ControlConfigError(
                f"disturbance distribution = {self.distribution!r}, expected one of "
                f"{list(DISTRIBUTIONS)}"
            )

    def sample(self, rng: np.random.Generator, duration: float) -> np.ndarray:
        """Draw the held samples for one run of ``duration`` s: shape (P, 2), P periods."""
        end = min(self.t_end, duration)
        n = max(int(math.ceil((end - self.t_start) / self.hold)), 0) + 1
        bound = np.asarray(self.bound)
        if self.distribution == "uniform":
            return rng.uniform(-1.0, 1.0, size=(n, 2)) * bound
        return np.where(rng.random((n, 2)) < 0.5, -1.0, 1.0) * bound

    def index(self, t: float) -> int:
        """Sample period holding at time t, or -1 when inactive."""
        if t < self.t_start or t >= self.t_end:
            return -1
        return int((t - self.t_start) // self.hold)
