"""The loop's compiled step: one controller period of N robots, and runs of such periods.

The loop hands the compiled code four records (named tuples of arrays and numbers, which
numba compiles like structs) instead of dozens of positional arguments:

- :class:`Robot`: what the robot is for the whole run (controller, nominal model, drive,
  encoders, the period ``dt``, how it gets the command's rate);
- :class:`Inputs`: the run's tables indexed by period k (reference, true mass and inertia,
  disturbance, metric window);
- :class:`State`: what one period carries to the next (plant state, controller state,
  encoder ring, command-rate filter), updated in place;
- :class:`Outputs`: what the periods write (time series rows, true-state history, metric
  sums), updated in place.

:func:`advance` runs periods in which the robot holds its command (between two events of the
loop's schedule); :func:`ideal_run` runs a whole stretch of an ideal-sensing run, the host's
kinematic law included, so a pure simulation never returns to Python between its progress
reports. Both call the same :func:`robot_period`, so they compute the same numbers.

Times are ``t_k = k dt`` (s); arrays have N rows (one per run); units are SI.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from wmrlab.control import kanayama_command, robot_step
from wmrlab.control.dynamic import IDEAL
from wmrlab.control.encoders import encoder_velocity
from wmrlab.control.kinematic import filtered_difference, posture_error
from wmrlab.experiments.sim.columns import COLUMNS  # noqa: F401  (re-exported)

#: Codes of ``Robot.rate_mode``: how the dynamic controller gets the command's rate nu_c'.
RATE_CODES = {"analytic": 0, "filtered-difference": 1, "zero": 2}


class Robot(NamedTuple):
    """The robot for the whole run (fixed)."""

    kind: int  # dynamic controller kind code (wmrlab.control.dynamic)
    gains: np.ndarray  # (G,) packed controller gains
    nom_m: float  # the controller's model: mass, kg
    nom_I: float  # inertia, kg m^2
    R: float  # half the wheel base, m
    r: float  # wheel radius, m
    drive: np.ndarray  # (7,) actuator limits and friction (RobotParams.drive)
    n_sub: int  # plant sub-steps per period
    dt: float  # controller period, s
    counts_per_rev: float  # encoder counts per wheel revolution; 0: ideal (true) velocity
    enc_window: int  # periods the encoder speed is differenced over
    rate_mode: int  # RATE_CODES
    rate_tc: float  # time constant of the filtered difference, s


class Inputs(NamedTuple):
    """The run's tables, row k for period k (read only)."""

    ref: np.ndarray  # (T, 7) x_r, y_r, theta_r, v_r, omega_r, dv_r, domega_r at t_k
    m_true: np.ndarray  # (T,) the plant's mass, kg
    I_true: np.ndarray  # (T,) the plant's inertia, kg m^2
    dist: np.ndarray  # (N, K, 2) disturbance values of each run, nu' units
    d_index: np.ndarray  # (T,) int: column of ``dist`` acting in period k, -1 none
    window: np.ndarray  # (T,) int: metric window of period k


class State(NamedTuple):
    """What a period carries to the next (updated in place)."""

    x: np.ndarray  # (N, 5) true plant state x, y, theta, v, omega
    integral: np.ndarray  # (N, 2) controller integral state
    c: np.ndarray  # (N, 2) adaptive switching gains
    arc: np.ndarray  # (N,) travelled arc length, m (encoders)
    ring: np.ndarray  # (W + 1, N, 2) encoder counts of the last periods ((1, N, 2): ideal)
    rate: np.ndarray  # (N, 2) filtered command rate
    prev_nu_c: np.ndarray  # (N, 2) command of the previous period (filtered difference)
    has_prev: np.ndarray  # (1,) int: 1 once prev_nu_c holds a command


class Outputs(NamedTuple):
    """What the periods write (updated in place)."""

    rec: np.ndarray  # (N, T, C) time series rows (T = 0: not recorded)
    history: np.ndarray  # (T + 1, N, 5) true states for the camera ((0, N, 5): not kept)
    count: np.ndarray  # (W + 1,) samples per window
    pos_sq: np.ndarray  # (N, W + 1) sum of squared position error, m^2
    pos_max: np.ndarray  # (N, W + 1) m
    head_sq: np.ndarray  # (N, W + 1) rad^2
    head_max: np.ndarray  # (N, W + 1) rad
    tau_peak: np.ndarray  # (N, W + 1, 2) N m


class Bounds(NamedTuple):
    """The failure bounds of a single run (see ``wmrlab.experiments.sim.loop``), checked in
    :func:`ideal_run` every ``every`` periods (0: not checked)."""

    every: int
    half_x: float  # field half extents incl. margin, m (inf: not checked)
    half_y: float
    max_err: float  # m
    max_tau: float  # N m


@njit(cache=True, inline="always")
def _accumulate(out, e, tau, window):
    """Add one period's errors and torques to the metric sums of its window and "overall"."""
    n = e.shape[0]
    overall = out.pos_sq.shape[1] - 1
    out.count[window] += 1
    out.count[overall] += 1
    for i in range(n):
        p2 = e[i, 0] ** 2 + e[i, 1] ** 2
        h = abs(e[i, 2])
        p = np.sqrt(p2)
        for w in (window, overall):
            out.pos_sq[i, w] += p2
            out.head_sq[i, w] += h * h
            out.pos_max[i, w] = max(out.pos_max[i, w], p)
            out.head_max[i, w] = max(out.head_max[i, w], h)
            out.tau_peak[i, w, 0] = max(out.tau_peak[i, w, 0], abs(tau[i, 0]))
            out.tau_peak[i, w, 1] = max(out.tau_peak[i, w, 1], abs(tau[i, 1]))


@njit(cache=True)
def _copy2(dst, src):
    """``dst[:] = src`` for two (N, M) arrays of one shape, element by element: numba's
    slice assignment compiles a shape-mismatch message (string formatting, about 3 s of the
    first run's compilation) that a copy between arrays of one shape never needs. Called, not
    inlined by numba, which copies a function's whole IR into each of its six call sites
    (0.5-0.7 s more of the first compile, for no speed measurable out of the noise)."""
    if dst.shape[0] != src.shape[0] or dst.shape[1] != src.shape[1]:
        raise ValueError("_copy2: arrays of different shapes")
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, inline="always")
def record_step(out, k, x, ref, nu_c, dnu_c, step, d, m, I, dt, window):
    """Write row k of the time series (if ``out.rec`` has rows) and accumulate metrics.

    ``step`` is what :func:`wmrlab.control.robot_step` returned for the period (its ``x_new`` is
    not used: row k holds the state at t_k = k dt, ``x``). Errors are the TRUE posture errors
    of the plant state against the reference at t_k.
    """
    _, tau, _, c, S, sat, tau_f = step
    n = x.shape[0]
    q_r = np.empty((n, 3))
    for i in range(n):
        q_r[i, 0], q_r[i, 1], q_r[i, 2] = ref[0], ref[1], ref[2]
    e = posture_error(x[:, :3].copy(), q_r)
    _accumulate(out, e, tau, window)
    if out.rec.shape[1] == 0:
        return
    for i in range(n):
        r = out.rec[i, k]
        r[0] = k * dt
        r[1], r[2], r[3] = x[i, 0], x[i, 1], x[i, 2]
        r[4], r[5], r[6] = ref[0], ref[1], ref[2]
        r[7], r[8], r[9] = e[i, 0], e[i, 1], e[i, 2]
        r[10], r[11] = x[i, 3], x[i, 4]
        r[12], r[13] = nu_c[i, 0], nu_c[i, 1]
        r[14], r[15] = tau[i, 0], tau[i, 1]
        r[16], r[17] = c[i, 0], c[i, 1]
        r[18], r[19] = S[i, 0], S[i, 1]
        r[20], r[21] = dnu_c[i, 0], dnu_c[i, 1]
        r[22], r[23] = d[i, 0], d[i, 1]
        r[24], r[25] = m, I
        r[26], r[27] = sat[i, 0], sat[i, 1]
        r[28], r[29] = tau_f[i, 0], tau_f[i, 1]


@njit(cache=True, inline="always")
def _command_rate(robot, st, nu_c, dnu_held):
    """The rate nu_c' the dynamic controller uses in this period (``Robot.rate_mode``)."""
    if robot.rate_mode == 0:
        return dnu_held
    if robot.rate_mode == 1:
        if st.has_prev[0]:
            _copy2(
                st.rate,
                filtered_difference(nu_c, st.prev_nu_c, st.rate, robot.dt, robot.rate_tc),
            )
        _copy2(st.prev_nu_c, nu_c)
        st.has_prev[0] = 1
        return st.rate.copy()
    return np.zeros(nu_c.shape)


@njit(cache=True, inline="always")
def robot_period(k, robot, inp, st, out, nu_c, dnu_held):
    """Period k (t_k = k dt) with the command ``nu_c`` (N, 2) and its rate ``dnu_held``
    held: encoders, dynamic controller, actuators and plant (:func:`wmrlab.control.robot_step`),
    then the record of the period; ``st`` then holds the state at t_(k+1)."""
    x = st.x.copy()
    dt = robot.dt
    if out.history.shape[0] > 0:
        _copy2(out.history[k], x)
    if robot.counts_per_rev > 0:
        nu_meas = encoder_velocity(
            st.ring,
            k % (robot.enc_window + 1),
            st.arc,
            x[:, 2],
            robot.counts_per_rev,
            robot.R,
            robot.r,
            robot.enc_window * dt,
        )
    else:
        nu_meas = x[:, 3:5].copy()
    dnu_c = _command_rate(robot, st, nu_c, dnu_held)
    j = inp.d_index[k]
    d = inp.dist[:, j].copy() if j >= 0 else np.zeros(nu_c.shape)
    step = robot_step(
        robot.kind,
        robot.gains,
        nu_c,
        dnu_c,
        nu_meas,
        x,
        st.integral,
        st.c,
        d,
        dt,
        robot.nom_m,
        robot.nom_I,
        robot.R,
        robot.r,
        inp.m_true[k],
        inp.I_true[k],
        robot.drive,
        robot.n_sub,
    )
    record_step(
        out, k, x, inp.ref[k], nu_c, dnu_c, step, d, inp.m_true[k], inp.I_true[k], dt, inp.window[k]
    )
    x_new, _, integral, c, _, _, _ = step
    if robot.counts_per_rev > 0:
        for i in range(x.shape[0]):
            v_step = nu_c[i, 0] if robot.kind == IDEAL else 0.5 * (x[i, 3] + x_new[i, 3])
            st.arc[i] = st.arc[i] + v_step * dt
    _copy2(st.x, x_new)
    _copy2(st.integral, integral)
    _copy2(st.c, c)


@njit(cache=True, nogil=True)
def advance(k0, k1, robot, inp, st, out, nu_c, dnu_c):
    """Periods k0..k1-1 in which neither the host nor the radio acts: the robot holds its
    command. Compiled in one call, and without the GIL, so the camera worker runs meanwhile.
    """
    for k in range(k0, k1):
        robot_period(k, robot, inp, st, out, nu_c, dnu_c)


class Host(NamedTuple):
    """The host's kinematic law with ideal sensing (the true posture every ``every``
    periods, no delay)."""

    every: int  # periods between two commands
    k1: float  # Kanayama gains
    k2: float
    k3: float
    analytic: bool  # compute the command's rate analytically (else zero)


@njit(cache=True, inline="always")
def out_of_bounds(x, out, bounds):
    """Whether the single run (row 0) is beyond its failure bounds now: the same tests, in
    the same order, as ``wmrlab.experiments.sim.loop._violation``, which then words the reason."""
    xi = x[0]
    pos = out.pos_max[0, -1]
    tp0, tp1 = out.tau_peak[0, -1, 0], out.tau_peak[0, -1, 1]
    tau = tp1 if tp1 > tp0 else tp0  # Python's max(tp0, tp1), NaN included
    if not (np.isfinite(xi[0] + xi[1] + xi[2] + xi[3] + xi[4]) and np.isfinite(tau)):
        return True
    if pos > bounds.max_err or tau > bounds.max_tau:
        return True
    return abs(xi[0]) > bounds.half_x or abs(xi[1]) > bounds.half_y


@njit(cache=True, nogil=True)
def ideal_run(k0, k1, host, robot, inp, st, out, held_nu, held_dnu, bounds):
    """Periods k0..k1-1 of an ideal-sensing run, the host included: every ``host.every``
    periods the Kanayama law on the true posture and velocity gives a new command (written
    to ``held_nu``, ``held_dnu``, (N, 2)), which reaches the robot at once.

    Returns (periods done, crossed): (k1, False), or where the bounds were found crossed
    (checked after every ``bounds.every`` periods and after the last period of the run).
    """
    n_steps = inp.ref.shape[0]
    for k in range(k0, k1):
        if k % host.every == 0:
            _, nu_c, dnu_c = kanayama_command(
                st.x[:, :3].copy(),
                st.x[:, 3:5].copy(),
                inp.ref[k],
                host.k1,
                host.k2,
                host.k3,
                host.analytic,
            )
            _copy2(held_nu, nu_c)
            _copy2(held_dnu, dnu_c)
        robot_period(k, robot, inp, st, out, held_nu, held_dnu)
        done = k + 1
        if bounds.every > 0 and (done % bounds.every == 0 or done == n_steps):
            if out_of_bounds(st.x, out, bounds):
                return done, True
    return k1, False
