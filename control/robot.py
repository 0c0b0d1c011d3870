"""One controller period of the robot: dynamic controller, actuator limits, plant.

This is what the DSP on the robot does at its rate (about 1 kHz) plus the physics over the
same period, fused into one compiled call so a 40 s run at 1 kHz costs a fraction of a second.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from control.dynamic import IDEAL, dynamic_step
from control.model import plant_step


@njit(cache=True)
def robot_step(kind, g, nu_c, dnu_c, nu_meas, x, integral, c, d, dt,
               nom_m, nom_I, R, r, true_m, true_I, tau_max, wheel_speed_max, n_sub):
    """Advance N robots by one controller period ``dt`` (s).

    Parameters
    ----------
    kind, g : int, ndarray
        Controller kind code and packed gains (see :mod:`control.dynamic`).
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
    tau_max, wheel_speed_max : float
        Actuator limits (inf for none).
    n_sub : int
        Plant sub-steps per period.

    Returns
    -------
    x_new : (N, 5); tau : (N, 2) applied torques; integral, c : (N, 2); S : (N, 2)
    """
    tau, integral, c, S = dynamic_step(kind, g, nu_c, dnu_c, nu_meas, integral, c, dt,
                                       nom_m, nom_I, R, r)
    n = x.shape[0]
    for i in range(n):
        for j in range(2):
            tau[i, j] = min(max(tau[i, j], -tau_max), tau_max)
    if kind == IDEAL:
        # The velocity equals the command over the whole period: no torque acts on the plant.
        x_in = x.copy()
        for i in range(n):
            x_in[i, 3] = nu_c[i, 0]
            x_in[i, 4] = nu_c[i, 1]
        x_new = plant_step(x_in, np.zeros((n, 2)), np.zeros((n, 2)), true_m, true_I, R, r,
                           np.inf, dt, n_sub)
    else:
        x_new = plant_step(x, tau, d, true_m, true_I, R, r, wheel_speed_max, dt, n_sub)
    return x_new, tau, integral, c, S
