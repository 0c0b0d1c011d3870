"""Dynamic (velocity-tracking) controllers: ideal, kinematic-pi, computed-torque, SMDC, ASMDC.

Each controller is a frozen dataclass of gains, built once, registered by name in
:data:`CONTROLLERS`. Its per-step call :meth:`DynamicController.step` takes batched arrays
(leading axis N) and returns the wheel torques with the new controller state; the state
(:class:`DynamicState`) is explicit: the integral of the velocity error and the adaptive gains.

Laws (docs/model.md, "Dynamic laws"), with e_c = nu_c - nu and S = e_c + beta * integral(e_c):

- ``computed-torque``: tau = E^-1 (nu_c' + beta e_c)
- ``smdc``:  tau = E^-1 (nu_c' + beta e_c + K sat(S, eps))
- ``asmdc``: tau = E^-1 (nu_c' + beta e_c + C sat(S, eps)), with the adaptation law chosen by
  ``adaptation``: ``"paper"``, c_i' = rho_i s_i sat(s_i, eps) (the paper's law); ``"bounded"``,
  the same with a dead zone (c_i' = 0 while |s_i| <= eps), sigma-leakage towards the design
  value (- sigma (c_i - c0_i)), projection of c_i onto [0, c_max_i], c_max_i derived from
  the torque limit, no change of c while a wheel is at its torque limit, and a torque demand
  beyond the limit scaled as a whole (both wheels by one factor) instead of clipped wheel by
  wheel (the last two applied in :mod:`wmrlab.control.robot`; see :class:`ASMDC`). The first three
  can also be set on their own.
- ``kinematic-pi``: a PI loop per wheel on wheel speed, tau = kp e_w + ki integral(e_w).
- ``ideal``: the robot's velocity equals the command exactly (the plant's velocity is
  overwritten); the reported torque is the nominal E^-1 nu_c', for information.

E^-1 is always the NOMINAL one (the controller's model); the plant may differ. Integrals and
adaptive gains advance by explicit Euler at the controller rate, after the torque is computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from wmrlab.control.errors import ControlConfigError
from wmrlab.control.params import RobotParams

# Kind codes shared with the compiled kernel.
IDEAL, KINEMATIC_PI, COMPUTED_TORQUE, SMDC_KIND, ASMDC_KIND = 0, 1, 2, 3, 4

# Layout of the packed gain vector passed to the kernel.
_G_BETA, _G_EPS, _G_K1, _G_K2, _G_RHO1, _G_RHO2 = 0, 1, 2, 3, 4, 5
_G_SIGMA, _G_CMAX, _G_DEADZONE, _G_KP, _G_KI = 6, 7, 8, 9, 10
_G_CMAX2, _G_C01, _G_C02, _G_FREEZE, _G_SCALE = 11, 12, 13, 14, 15
_G_SIZE = 16

#: Adaptation laws of the ASMDC (``[controllers.asmdc] adaptation``).
ADAPTATION_LAWS = ("paper", "bounded")

#: Defaults of the bounded law: leakage rate sigma, 1/s (time constant 50 s: slow against the
#: 10-20 s over which a disturbance must be learnt, fast against a 10-minute run).
BOUNDED_SIGMA = 0.02


@dataclass
class DynamicState:
    """Controller state of N runs: ``integral`` (N, 2) and adaptive gains ``c`` (N, 2).

    For SMDC-type laws ``integral`` is the integral of e_c = nu_c - nu (m, rad); for
    ``kinematic-pi`` it is the integral of the wheel-speed error (rad). ``c`` is zero for
    controllers without adaptive gains.
    """

    integral: np.ndarray
    c: np.ndarray

    def copy(self) -> DynamicState:
        return DynamicState(self.integral.copy(), self.c.copy())


@njit(cache=True)
def _sat(s, eps):
    if s > eps:
        return 1.0
    if s < -eps:
        return -1.0
    return s / eps


@njit(cache=True)
def dynamic_step(kind, g, nu_c, dnu_c, nu, integral, c, dt, m, I, R, r):
    """One controller step for N runs (compiled kernel behind :meth:`DynamicController.step`).

    Returns
    -------
    tau : ndarray of shape (N, 2)
        Wheel torques (right, left), N m, before actuator limits.
    integral, c : ndarray of shape (N, 2)
        New controller state.
    S : ndarray of shape (N, 2)
        Sliding variable at this step (zero for ideal and kinematic-pi).
    """
    n = nu.shape[0]
    tau = np.zeros((n, 2))
    integ_new = integral.copy()
    c_new = c.copy()
    S = np.zeros((n, 2))
    beta, eps = g[_G_BETA], g[_G_EPS]
    # Nominal E^-1 = (r/2) [[m, I/R], [m, -I/R]].
    a11 = 0.5 * r * m
    a12 = 0.5 * r * I / R
    for i in range(n):
        e0 = nu_c[i, 0] - nu[i, 0]
        e1 = nu_c[i, 1] - nu[i, 1]
        if kind == KINEMATIC_PI:
            # Wheel-speed errors (right, left), rad/s.
            ewr = (e0 + R * e1) / r
            ewl = (e0 - R * e1) / r
            tau[i, 0] = g[_G_KP] * ewr + g[_G_KI] * integral[i, 0]
            tau[i, 1] = g[_G_KP] * ewl + g[_G_KI] * integral[i, 1]
            integ_new[i, 0] = integral[i, 0] + ewr * dt
            integ_new[i, 1] = integral[i, 1] + ewl * dt
            continue
        u0 = dnu_c[i, 0]
        u1 = dnu_c[i, 1]
        if kind != IDEAL:
            u0 += beta * e0
            u1 += beta * e1
            s0 = e0 + beta * integral[i, 0]
            s1 = e1 + beta * integral[i, 1]
            S[i, 0] = s0
            S[i, 1] = s1
            if kind == SMDC_KIND:
                u0 += g[_G_K1] * _sat(s0, eps)
                u1 += g[_G_K2] * _sat(s1, eps)
            elif kind == ASMDC_KIND:
                sat0 = _sat(s0, eps)
                sat1 = _sat(s1, eps)
                u0 += c[i, 0] * sat0
                u1 += c[i, 1] * sat1
                # The dead zone (width g[_G_DEADZONE], 0 for none) stops only the
                # rho-term: the leakage acts everywhere, so the gains relax to c0 when the
                # sliding variables stay inside the boundary layer.
                dc0 = -g[_G_SIGMA] * (c[i, 0] - g[_G_C01])
                dc1 = -g[_G_SIGMA] * (c[i, 1] - g[_G_C02])
                if not abs(s0) <= g[_G_DEADZONE]:
                    dc0 += g[_G_RHO1] * s0 * sat0
                if not abs(s1) <= g[_G_DEADZONE]:
                    dc1 += g[_G_RHO2] * s1 * sat1
                c_new[i, 0] = min(max(c[i, 0] + dc0 * dt, 0.0), g[_G_CMAX])
                c_new[i, 1] = min(max(c[i, 1] + dc1 * dt, 0.0), g[_G_CMAX2])
            integ_new[i, 0] = integral[i, 0] + e0 * dt
            integ_new[i, 1] = integral[i, 1] + e1 * dt
        tau[i, 0] = a11 * u0 + a12 * u1
        tau[i, 1] = a11 * u0 - a12 * u1
    return tau, integ_new, c_new, S


#: Largest gain accepted: far beyond any stable design; larger values only overflow.
MAX_GAIN = 1e6


def _positive(owner: str, name: str, value, allow_zero: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0) and value <= MAX_GAIN
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ControlConfigError(
            f"{owner} gain {name} = {value!r} is invalid, must be a finite number {bound} "
            f"and <= {MAX_GAIN:g}"
        )


def _pair(owner: str, name: str, value, allow_zero: bool = False) -> tuple[float, float]:
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = (value, value)
    if not (isinstance(value, tuple | list) and len(value) == 2):
        raise ControlConfigError(
            f"{owner} gain {name} = {value!r} is invalid, must be a number or a pair [v, omega]"
        )
    for v in value:
        _positive(owner, name, v, allow_zero)
    return (float(value[0]), float(value[1]))


@dataclass(frozen=True)
class DynamicController:
    """Base class: subclasses set ``name`` and ``kind`` and pack their gains."""

    name = ""
    kind = -1

    def packed(self, nominal: RobotParams | None = None) -> np.ndarray:
        """The gains packed for the compiled kernel, shape (_G_SIZE,). ``nominal`` (the
        controller's robot model) resolves gains derived from it (ASMDC's c_max)."""
        g = np.zeros(_G_SIZE)
        g[_G_CMAX] = g[_G_CMAX2] = np.inf
        return g

    def initial_state(self, n: int) -> DynamicState:
        """Zero integral and the initial adaptive gains, for N runs."""
        return DynamicState(np.zeros((n, 2)), np.zeros((n, 2)))

    def step(self, nu_c, dnu_c, nu, state: DynamicState, dt: float, nominal: RobotParams):
        """Torques for N runs: returns (tau (N, 2), new DynamicState, S (N, 2)).

        ``nu_c``, ``dnu_c``, ``nu``: (N, 2) command, its rate and the measured velocity;
        ``dt`` the controller period, s; ``nominal`` the controller's robot model.
        """
        tau, integral, c, S = dynamic_step(
            self.kind,
            self.packed(nominal),
            np.asarray(nu_c, float),
            np.asarray(dnu_c, float),
            np.asarray(nu, float),
            state.integral,
            state.c,
            dt,
            nominal.m,
            nominal.I,
            nominal.R,
            nominal.r,
        )
        return tau, DynamicState(integral, c), S

    def gains(self) -> dict:
        """The gains as a plain dict (for config files)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


@dataclass(frozen=True)
class Ideal(DynamicController):
    """The robot follows the kinematic command exactly (no dynamics)."""

    name = "ideal"
    kind = IDEAL


@dataclass(frozen=True)
class KinematicPI(DynamicController):
    """Kinematic command through a plain PI loop on each wheel's speed.

    kp in N m / (rad/s), ki in N m / rad. Defaults give each wheel's rotation channel a
    closed-loop bandwidth of a few rad/s on the nominal robot.
    """

    name = "kinematic-pi"
    kind = KINEMATIC_PI
    kp: float = 0.3
    ki: float = 3.0

    def __post_init__(self) -> None:
        _positive(self.name, "kp", self.kp)
        _positive(self.name, "ki", self.ki, allow_zero=True)

    def packed(self, nominal: RobotParams | None = None) -> np.ndarray:
        g = super().packed(nominal)
        g[_G_KP], g[_G_KI] = self.kp, self.ki
        return g


@dataclass(frozen=True)
class ComputedTorque(DynamicController):
    """tau = E^-1 (nu_c' + beta e_c): SMDC with K = 0 (Fierro-Lewis style)."""

    name = "computed-torque"
    kind = COMPUTED_TORQUE
    beta: float = 5.0

    def __post_init__(self) -> None:
        _positive(self.name, "beta", self.beta)

    def packed(self, nominal: RobotParams | None = None) -> np.ndarray:
        g = super().packed(nominal)
        g[_G_BETA] = self.beta
        g[_G_EPS] = 1.0
        return g


@dataclass(frozen=True)
class SMDC(DynamicController):
    """Sliding-mode dynamic controller with fixed switching gains K = (k_v, k_omega)."""

    name = "smdc"
    kind = SMDC_KIND
    beta: float = 5.0
    eps: float = 0.05
    K: tuple[float, float] = (2.0, 2.0)

    def __post_init__(self) -> None:
        _positive(self.name, "beta", self.beta)
        _positive(self.name, "eps", self.eps)
        object.__setattr__(self, "K", _pair(self.name, "K", self.K, allow_zero=True))

    def packed(self, nominal: RobotParams | None = None) -> np.ndarray:
        g = super().packed(nominal)
        g[_G_BETA], g[_G_EPS] = self.beta, self.eps
        g[_G_K1], g[_G_K2] = self.K
        return g


@dataclass(frozen=True)
class ASMDC(DynamicController):
    """Adaptive SMDC: switching gains c_i adapt as c_i' = rho_i s_i sat(s_i, eps) (the paper).

    ``adaptation`` picks the law: ``"paper"`` (default) is the paper's, which only ever
    increases the gains; ``"bounded"`` (the field scenarios' default) adds three
    robustifications, each of which can also be set on its own (None: the law's default):

    - ``dead_zone``: no rho-term while |s_i| <= eps (paper: off; bounded: on);
    - ``sigma``: leakage -sigma (c_i - c0_i), 1/s (paper: 0; bounded: 0.02);
    - ``c_max``: projection of c_i onto [0, c_max_i]; a number or a pair (paper: none;
      bounded: the gain whose switching term alone asks for the stall torque of one wheel,
      c_max = (tau_max / a11, tau_max / a12) with E^-1 = [[a11, a12], [a11, -a12]] of the
      nominal model, i.e. (2 tau_max / (r m), 2 tau_max R / (r I)); none if the robot has no
      torque limit).

    The bounded law also holds c while a wheel's torque is at its limit (the error then comes
    from the clipped torque, not from too small a gain), and scales a torque demand beyond the
    limits of the measured wheel speeds as a whole (:func:`wmrlab.control.robot.scale_to_limits`:
    a turning demand then turns at the limit instead of braking the robot). ``c0`` is c(0)
    (nu' units, m/s^2 and rad/s^2).
    """

    name = "asmdc"
    kind = ASMDC_KIND
    beta: float = 5.0
    eps: float = 0.05
    rho: tuple[float, float] = (50.0, 50.0)
    c0: tuple[float, float] = (2.0, 2.0)
    adaptation: str = "paper"
    dead_zone: bool | None = None
    sigma: float | None = None
    c_max: float | tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _positive(self.name, "beta", self.beta)
        _positive(self.name, "eps", self.eps)
        object.__setattr__(self, "rho", _pair(self.name, "rho", self.rho))
        object.__setattr__(self, "c0", _pair(self.name, "c0", self.c0, allow_zero=True))
        if self.adaptation not in ADAPTATION_LAWS:
            raise ControlConfigError(
                f"asmdc option adaptation = {self.adaptation!r} is invalid, expected one of "
                f"{list(ADAPTATION_LAWS)}"
            )
        if self.dead_zone is not None and not isinstance(self.dead_zone, bool):
            raise ControlConfigError(
                f"asmdc option dead_zone = {self.dead_zone!r} is invalid, must be true or false"
            )
        if self.sigma is not None:
            _positive(self.name, "sigma", self.sigma, allow_zero=True)
        if self.c_max is not None:
            cm = self.c_max
            if isinstance(cm, int | float) and not isinstance(cm, bool):
                cm = (cm, cm)
            ok = (
                isinstance(cm, tuple | list)
                and len(cm) == 2
                and all(
                    isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in cm
                )
            )
            if not ok:
                raise ControlConfigError(
                    f"asmdc option c_max = {self.c_max!r} is invalid, must be a number > 0 or "
                    "a pair [c1_max, c2_max] (inf for none)"
                )
            cm = (float(cm[0]), float(cm[1]))
            if self.c0[0] > cm[0] or self.c0[1] > cm[1]:
                raise ControlConfigError(
                    f"asmdc c0 = {list(self.c0)!r} exceeds c_max = {self.c_max!r}"
                )
            object.__setattr__(self, "c_max", cm)

    def law(self, nominal: RobotParams | None = None) -> dict:
        """The adaptation options in force: dead_zone, sigma (1/s) and c_max (pair, inf for
        none), resolved from ``adaptation`` and the nominal robot's torque limit."""
        bounded = self.adaptation == "bounded"
        dead_zone = bounded if self.dead_zone is None else self.dead_zone
        sigma = (BOUNDED_SIGMA if bounded else 0.0) if self.sigma is None else self.sigma
        if self.c_max is not None:
            c_max = self.c_max
        elif bounded and nominal is not None and nominal.tau_max is not None:
            a11 = 0.5 * nominal.r * nominal.m
            a12 = 0.5 * nominal.r * nominal.I / nominal.R
            c_max = (nominal.tau_max / a11, nominal.tau_max / a12)
            # The design value stays reachable even with a small torque limit.
            c_max = (max(c_max[0], self.c0[0]), max(c_max[1], self.c0[1]))
        else:
            c_max = (math.inf, math.inf)
        return {"dead_zone": dead_zone, "sigma": sigma, "c_max": c_max}

    def packed(self, nominal: RobotParams | None = None) -> np.ndarray:
        g = super().packed(nominal)
        law = self.law(nominal)
        g[_G_BETA], g[_G_EPS] = self.beta, self.eps
        g[_G_RHO1], g[_G_RHO2] = self.rho
        g[_G_C01], g[_G_C02] = self.c0
        g[_G_SIGMA] = law["sigma"]
        g[_G_CMAX], g[_G_CMAX2] = law["c_max"]
        g[_G_DEADZONE] = self.eps if law["dead_zone"] else 0.0
        # Adaptation hold while a wheel's torque is limited (applied in wmrlab.control.robot).
        g[_G_FREEZE] = 1.0 if self.adaptation == "bounded" else 0.0
        # Direction-preserving torque scaling at the limit (applied in wmrlab.control.robot).
        g[_G_SCALE] = 1.0 if self.adaptation == "bounded" else 0.0
        return g

    def initial_state(self, n: int) -> DynamicState:
        return DynamicState(np.zeros((n, 2)), np.tile(np.asarray(self.c0, float), (n, 1)))

    def gains(self) -> dict:
        out = super().gains()
        # Unset options are left out ("the law's default"; TOML has no null), and so is an
        # infinite c_max (no projection).
        for key in ("dead_zone", "sigma", "c_max"):
            if out[key] is None:
                del out[key]
        if "c_max" in out and all(math.isinf(v) for v in out["c_max"]):
            del out["c_max"]
        return out


#: Registered dynamic controllers: name -> class (construct with keyword gains).
CONTROLLERS: dict[str, type[DynamicController]] = {
    cls.name: cls for cls in (Ideal, KinematicPI, ComputedTorque, SMDC, ASMDC)
}


def make_controller(name: str, **gains) -> DynamicController:
    """Build a registered controller from its name and gains, checking both."""
    if name not in CONTROLLERS:
        raise ControlConfigError(
            f"unknown controller {name!r}, expected one of {sorted(CONTROLLERS)}"
        )
    cls = CONTROLLERS[name]
    allowed = {f.name for f in fields(cls)}
    for key in gains:
        if key not in allowed:
            raise ControlConfigError(
                f"controller {name!r} has no gain {key!r}, expected one of {sorted(allowed)}"
            )
    try:
        return cls(**gains)
    except TypeError as exc:  # e.g. a list where a number is expected
        raise ControlConfigError(f"controller {name!r}: {exc}") from None
