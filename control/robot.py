"""One controller period of the robot: dynamic controller, actuator limits, friction, plant.

This is what the DSP on the robot does at its rate (about 1 kHz) plus the physics over the
same period, fused into one compiled call so a 40 s run at 1 kHz costs a fraction of a second.

Drive model (parameters in :class:`wmrlab.control.params.RobotParams`, packed by its ``drive()``):

- actuator: the torque the controller asks of wheel j is clipped to [lo_j, hi_j] with
  hi_j = min(tau_max, tau_max (1 - w_j / w_0)), lo_j = max(-tau_max, -tau_max (1 + w_j / w_0)),
  w_j the wheel's speed at the start of the period and w_0 the motor's no-load speed (inf: a
  constant +-tau_max): a current-controlled DC drive, its current limit at the stall current
  and its supply voltage limiting the torque at speed (back-EMF);
- friction on wheel j: tau_f,j = -tau_c sat(w_j / w_s) - b w_j, with the dry part
  tau_c = friction_coulomb + rolling_resistance m g r / 2 (m the TRUE mass) and w_s the
  smoothing speed, widened to at least 2 dt tau_c lambda_max (lambda_max the largest
  eigenvalue of the wheels' inverse inertia matrix) so one period cannot reverse a wheel.

Torque and friction are held over the period (zero-order hold), like the controller's output.

With the ASMDC's bounded law the controller also knows the drive's limits: before the plant's
clip, a demand outside the range of the wheel speeds it measures is scaled as a whole
(:func:`scale_to_limits`), so the plant's clip then has (almost) nothing left to cut.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from wmrlab.control.dynamic import _G_FREEZE, _G_SCALE, IDEAL, dynamic_step
from wmrlab.control.model import plant_step
from wmrlab.control.params import GRAVITY

# Layout of the packed drive vector (wmrlab.control.params.RobotParams.drive).
_D_TAU_MAX, _D_W0, _D_W_MAX, _D_COULOMB, _D_ROLLING, _D_VISCOUS, _D_SMOOTH = range(7)


@njit(cache=True)
def wheel_friction(x, m, I, R, r, drive, dt):
    """Friction torque on each wheel of N robots, N m, shape (N, 2) (right, left).

    ``x`` (N, 5) true states; ``m``, ``I`` true mass and inertia; ``drive`` the packed drive
    parameters; ``dt`` the period over which the torque is held, s. The torque opposes each
    wheel's rotation (see the module docstring for the law).
    """
    n = x.shape[0]
    out = np.zeros((n, 2))
    tc = drive[_D_COULOMB] + drive[_D_ROLLING] * m * GRAVITY * r / 2.0
    b = drive[_D_VISCOUS]
    # Wheel speeds w = T nu, nu' = E tau: w' = T E tau, whose eigenvalues are 2 / (m r^2)
    # (both wheels together) and 2 R^2 / (I r^2) (turning).
    lam = max(2.0 / m, 2.0 * R * R / I) / (r * r)
    ws = max(drive[_D_SMOOTH], 2.0 * dt * tc * lam)
    for i in range(n):
        v, w = x[i, 3], x[i, 4]
        for j in range(2):
            wj = (v + R * w) / r if j == 0 else (v - R * w) / r
            if wj > ws:
                dry = tc
            elif wj < -ws:
                dry = -tc
            else:
                dry = tc * wj / ws
            out[i, j] = -dry - b * wj
    return out


@njit(cache=True)
def scale_to_limits(tau, nu_meas, tau_max, w0, R, r, sat):
    """Scale each robot's torque pair, in place, so both wheels stay within their limits.

    The controller's side of the actuator limit: with the wheel speeds it measures
    (``nu_meas`` (N, 2), m/s and rad/s, from the encoders) it computes each wheel's available
    range [lo_j, hi_j] (the drive's torque limit and back-EMF, see the module docstring) and,
    when ``tau`` (N, 2), N m, leaves it, multiplies both wheels' torques by the largest
    k in (0, 1] that brings them inside. Both torques scaled by one factor keep the ratio of the
    forward and turning parts of E^-1 u: a turning demand beyond the limit turns at the
    limit instead of braking (clipped alone, the outer wheel would lose its forward share at
    a corner entry while the inner wheel keeps its braking torque). Where the demand left its
    range, ``sat`` (N, 2) is set to 1. A wheel beyond its no-load speed (no range holds zero)
    is left to the plant's clip.
    """
    if not tau_max < np.inf:
        return
    n = tau.shape[0]
    for i in range(n):
        k = 1.0
        for j in range(2):
            hi, lo = tau_max, -tau_max
            if w0 < np.inf:
                wj = (
                    (nu_meas[i, 0] + R * nu_meas[i, 1]) / r
                    if j == 0
                    else (nu_meas[i, 0] - R * nu_meas[i, 1]) / r
                )
                hi = min(tau_max, tau_max * (1.0 - wj / w0))
                lo = max(-tau_max, -tau_max * (1.0 + wj / w0))
            if hi <= 0.0 or lo >= 0.0:
                k = -1.0
                break
            if tau[i, j] > hi:
                k = min(k, hi / tau[i, j])
                sat[i, j] = 1.0
            elif tau[i, j] < lo:
                k = min(k, lo / tau[i, j])
                sat[i, j] = 1.0
        if k > 0.0:
            tau[i, 0] *= k
            tau[i, 1] *= k


@njit(cache=True)
def robot_step(
    kind,
    g,
    nu_c,
    dnu_c,
    nu_meas,
    x,
    integral,
    c,
    d,
    dt,
    nom_m,
    nom_I,
    R,
    r,
    true_m,
    true_I,
    drive,
    n_sub,
):
    """Advance N robots by one controller period ``dt`` (s).

    Parameters
    ----------
    kind, g : int, ndarray
        Controller kind code and packed gains (see :mod:`wmrlab.control.dynamic`).
    nu_c, dnu_c : ndarray of shape (N, 2)
        Command (v_c, omega_c) held by the robot and its rate.
    nu_meas : ndarray of shape (N, 2)
        Measured velocity (from the encoders), m/s and rad/s.
    x : ndarray of shape (N, 5)
        True plant state at the start of the period.
    integral, c : ndarray of shape (N, 2)
        Controller state.
    d : ndarray of shape (N, 2)
        External disturbance over the period, nu' units.
    nom_m, nom_I : float
        The controller's model; ``true_m``, ``true_I`` the plant's.
    drive : ndarray of shape (7,)
        Actuator limits and friction, :meth:`wmrlab.control.params.RobotParams.drive`.
    n_sub : int
        Plant sub-steps per period.

    Returns
    -------
    x_new : (N, 5)
    tau : (N, 2)
        Motor torques applied (after the actuator limit), N m.
    integral, c : (N, 2)
    S : (N, 2)
    sat : (N, 2)
        1.0 where the wheel's torque was limited in this period, else 0.0.
    tau_f : (N, 2)
        Friction torque on each wheel over the period, N m (zero for ``ideal``).
    """
    c_old = c
    tau, integral, c, S = dynamic_step(
        kind, g, nu_c, dnu_c, nu_meas, integral, c, dt, nom_m, nom_I, R, r
    )
    n = x.shape[0]
    tau_max, w0 = drive[_D_TAU_MAX], drive[_D_W0]
    sat = np.zeros((n, 2))
    if g[_G_SCALE] > 0.0:
        scale_to_limits(tau, nu_meas, tau_max, w0, R, r, sat)
    for i in range(n):
        for j in range(2):
            hi, lo = tau_max, -tau_max
            if w0 < np.inf:
                wj = (x[i, 3] + R * x[i, 4]) / r if j == 0 else (x[i, 3] - R * x[i, 4]) / r
                hi = min(tau_max, tau_max * (1.0 - wj / w0))
                lo = max(-tau_max, -tau_max * (1.0 + wj / w0))
            if tau[i, j] > hi:
                tau[i, j] = hi
                sat[i, j] = 1.0
            elif tau[i, j] < lo:
                tau[i, j] = lo
                sat[i, j] = 1.0
    if g[_G_FREEZE] > 0.0:
        # Adaptation hold: while a wheel is at its limit the tracking error grows because the
        # torque is clipped, not because the switching gain is too small; learning from it
        # would only wind the gains up.
        for i in range(n):
            if sat[i, 0] > 0.0 or sat[i, 1] > 0.0:
                c[i, 0] = c_old[i, 0]
                c[i, 1] = c_old[i, 1]
    tau_f = np.zeros((n, 2))
    if kind == IDEAL:
        # The velocity equals the command over the whole period: no torque acts on the plant.
        x_in = x.copy()
        for i in range(n):
            x_in[i, 3] = nu_c[i, 0]
            x_in[i, 4] = nu_c[i, 1]
        x_new = plant_step(
            x_in, np.zeros((n, 2)), np.zeros((n, 2)), true_m, true_I, R, r, np.inf, dt, n_sub
        )
    elif drive[_D_COULOMB] > 0.0 or drive[_D_ROLLING] > 0.0 or drive[_D_VISCOUS] > 0.0:
        tau_f = wheel_friction(x, true_m, true_I, R, r, drive, dt)
        total = np.empty((n, 2))  # tau + tau_f, element by element (quicker to compile)
        for i in range(n):
            total[i, 0] = tau[i, 0] + tau_f[i, 0]
            total[i, 1] = tau[i, 1] + tau_f[i, 1]
        x_new = plant_step(x, total, d, true_m, true_I, R, r, drive[_D_W_MAX], dt, n_sub)
    else:
        x_new = plant_step(x, tau, d, true_m, true_I, R, r, drive[_D_W_MAX], dt, n_sub)
    return x_new, tau, integral, c, S, sat, tau_f
