"""The fixed-step simulation clock: plant, robot controller, host controller, sensing.

One call of :func:`simulate` advances N runs (one per seed) of a scenario together. Per
controller period ``dt`` (default 1 ms):

1. every ``host_every`` periods the host reads the posture from the sensing stage and computes
   the kinematic command nu_c (and its analytic rate);
2. the robot's dynamic controller turns the held command and the measured (encoder) velocity
   into wheel torques, and the plant advances by ``dt`` (:func:`control.robot_step`);
3. the step is recorded: row k of the time series holds the state at t_k = k dt, the reference
   at t_k, the command in force and the torque applied over [t_k, t_k + dt).

Metrics are accumulated while the loop runs, so a large batch needs no full time series.

Safety (the scenario's ``[safety]`` table, :class:`experiments.scenario.Safety`): the robot
stops by itself (zero command) when no new command has reached it for ``watchdog`` s; a single
run ends early, as a recorded failure, when the robot leaves the field (``"left_field"``) or
its true position error, a wheel torque or the state go beyond the bounds or stop being finite
(``"diverged"``). :attr:`SimResult.outcome` says which (``"ok"``, ``"failsafe"`` when the
watchdog stopped the robot, ``"left_field"``, ``"diverged"``); the time series then ends at
the last period before the run was stopped.
Random streams: each run's generator comes from ``SeedSequence(seed)`` with a fixed child per
consumer (:func:`run_generator`), so a run's numbers do not depend on the batch it is in.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from control import ParameterSchedule, kanayama_command, robot_step
from control.dynamic import IDEAL
from control.encoders import encoder_velocity, wheel_counts
from control.kinematic import filtered_difference, posture_error
from experiments.errors import ScenarioError
from experiments.links import IDEAL_RADIO, RadioLink
from experiments.scenario import Scenario
from experiments.sensing import make_sensing

#: Columns of ``timeseries.csv`` (SI units: m, rad, m/s, rad/s, N m, nu' units for d).
#: ``tau_r, tau_l`` are the motor torques applied (after the actuator limit); ``sat_r, sat_l``
#: are 1 where that wheel's torque was limited in the period, else 0; ``tau_f_r, tau_f_l`` the
#: friction torque on each wheel, N m (negative when it brakes forward rotation).
COLUMNS = (
    "t", "x", "y", "theta", "x_r", "y_r", "theta_r", "e1", "e2", "e3",
    "v", "omega", "v_c", "omega_c", "tau_r", "tau_l", "c1", "c2",
    "s1", "s2", "dv_c", "domega_c", "d_v", "d_omega", "m_true", "I_true",
    "sat_r", "sat_l", "tau_f_r", "tau_f_l",
)

#: Outcomes of a run, in increasing severity.
OUTCOMES = ("ok", "failsafe", "left_field", "diverged")
#: Simulated seconds between two checks of the run's bounds (or each chunk, when longer).
CHECK_PERIOD = 0.01
#: The field the ``left_field`` bound refers to: 3 m x 2.5 m centred on the origin.
FIELD_HALF = (1.5, 1.25)

#: Child index of each consumer's random stream in ``SeedSequence(seed).spawn``.
STREAMS = {"disturbance": 0, "camera": 1, "vision": 2, "radio": 3}


def run_generator(seed: int, stream: str) -> np.random.Generator:
    """The generator of one consumer (``STREAMS``) of the run with this seed."""
    child = np.random.SeedSequence(seed).spawn(len(STREAMS))[STREAMS[stream]]
    return np.random.default_rng(child)


@dataclass
class Accumulator:
    """Running error and torque statistics of N runs over W windows (plus one "overall").

    Index W (the last) of each window axis is the whole run.
    """

    edges: np.ndarray  # (W + 1,) window edges, s
    count: np.ndarray  # (W + 1,) samples per window
    pos_sq: np.ndarray  # (N, W + 1) sum of squared position error, m^2
    pos_max: np.ndarray  # (N, W + 1) m
    head_sq: np.ndarray  # (N, W + 1) rad^2
    head_max: np.ndarray  # (N, W + 1) rad
    tau_peak: np.ndarray  # (N, W + 1, 2) peak |tau| per wheel, N m

    @classmethod
    def zeros(cls, n: int, edges) -> Accumulator:
        w = len(edges)  # W windows + overall
        return cls(np.asarray(edges, float), np.zeros(w), np.zeros((n, w)), np.zeros((n, w)),
                   np.zeros((n, w)), np.zeros((n, w)), np.zeros((n, w, 2)))


@njit(cache=True)
def _record_step(rec, k, t, x, ref, nu_c, dnu_c, tau, c, S, d, m, I, sat, tau_f, acc_count,
                 pos_sq, pos_max, head_sq, head_max, tau_peak, window):
    """Write row k of the time series (if ``rec`` has rows) and accumulate metrics.

    Errors are the TRUE posture errors of the plant state against the reference at t_k.
    """
    n = x.shape[0]
    q_r = np.empty((n, 3))
    for i in range(n):
        q_r[i, 0], q_r[i, 1], q_r[i, 2] = ref[0], ref[1], ref[2]
    e = posture_error(x[:, :3].copy(), q_r)
    overall = pos_sq.shape[1] - 1
    acc_count[window] += 1
    acc_count[overall] += 1
    for i in range(n):
        p2 = e[i, 0] ** 2 + e[i, 1] ** 2
        h = abs(e[i, 2])
        p = np.sqrt(p2)
        for w in (window, overall):
            pos_sq[i, w] += p2
            head_sq[i, w] += h * h
            pos_max[i, w] = max(pos_max[i, w], p)
            head_max[i, w] = max(head_max[i, w], h)
            tau_peak[i, w, 0] = max(tau_peak[i, w, 0], abs(tau[i, 0]))
            tau_peak[i, w, 1] = max(tau_peak[i, w, 1], abs(tau[i, 1]))
        if rec.shape[1] > 0:
            r = rec[i, k]
            r[0] = t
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


@njit(cache=True, nogil=True)
def _advance(k0, k1, dt, kind, g, nu_c, dnu_held, rate_mode, rate, prev_nu_c, has_prev,
             rate_tc, x, integral, c, arc, counts_ring, counts_per_rev, enc_window, nom_m,
             nom_I, R, r, m_true, I_true, drive, n_sub, tables, d_index, ref_table,
             rec, acc_count, pos_sq, pos_max, head_sq, head_max, tau_peak, window, history):
    """Periods k0..k1-1 in which neither the host nor the radio acts: the robot holds its
    command; encoders, dynamic controller, plant and recording as in the loop's own step,
    compiled in one call (and without the GIL, so the camera worker runs meanwhile).

    ``rate_mode``: 0 the command's own rate (analytic), 1 filtered difference, 2 zero.
    Returns the state carried to the next period.
    """
    n = x.shape[0]
    zeros = np.zeros((n, 2))
    dnu_c = dnu_held if rate_mode == 0 else zeros
    for k in range(k0, k1):
        t = k * dt
        if history.shape[0] > 0:
            history[k] = x
        if counts_per_rev > 0:
            nu_meas = encoder_velocity(counts_ring, k % (enc_window + 1), arc, x[:, 2],
                                       counts_per_rev, R, r, enc_window * dt)
        else:
            nu_meas = x[:, 3:5].copy()
        if rate_mode == 1:
            if has_prev:
                rate = filtered_difference(nu_c, prev_nu_c, rate, dt, rate_tc)
            prev_nu_c = nu_c
            has_prev = True
            dnu_c = rate
        d = tables[:, d_index[k]].copy() if d_index[k] >= 0 else zeros
        x_new, tau, integral, c, S, sat, tau_f = robot_step(
            kind, g, nu_c, dnu_c, nu_meas, x, integral, c, d, dt,
            nom_m, nom_I, R, r, m_true[k], I_true[k], drive, n_sub,
        )
        _record_step(rec, k, t, x, ref_table[k], nu_c, dnu_c, tau, c, S, d, m_true[k],
                     I_true[k], sat, tau_f, acc_count, pos_sq, pos_max, head_sq, head_max,
                     tau_peak, window[k])
        if counts_per_rev > 0:
            for i in range(n):
                v_step = nu_c[i, 0] if kind == IDEAL else 0.5 * (x[i, 3] + x_new[i, 3])
                arc[i] = arc[i] + v_step * dt
        x = x_new
    return x, integral, c, arc, rate, prev_nu_c, has_prev


def _first_due_step(due: float, dt: float) -> int:
    """The first period k with k dt + 1e-12 >= due (the loop's test for "due")."""
    if due == float("inf"):
        return 1 << 62
    k = max(int(math.ceil((due - 1e-12) / dt)), 0)
    while k > 0 and (k - 1) * dt + 1e-12 >= due:
        k -= 1
    while k * dt + 1e-12 < due:
        k += 1
    return k


@dataclass
class SimResult:
    """Output of :func:`simulate` for N runs.

    ``records`` has shape (N, T, len(COLUMNS)) (None when not recorded); ``final_c`` (N, 2)
    the adaptive gains at the end; ``wall_time`` s spent in the loop.
    """

    scenario: Scenario
    seeds: list[int]
    records: np.ndarray | None
    acc: Accumulator
    final_c: np.ndarray
    wall_time: float
    host: HostLog | None = None
    sensing: dict | None = None  # the sensing stage's report (frames, detections, latency)
    #: One of :data:`OUTCOMES` (of run 0; ``outcomes`` has every run's).
    outcome: str = "ok"
    #: Why and when (s) the run ended early or the watchdog first stopped the robot.
    outcome_reason: str = ""
    outcome_t: float | None = None
    outcomes: list | None = None
    watchdog_stops: int = 0
    #: Simulated time actually covered, s (the duration unless the run was stopped).
    t_end: float | None = None

    def column(self, name: str) -> np.ndarray:
        """One column of every run, shape (N, T)."""
        return self.records[:, :, COLUMNS.index(name)]


@dataclass
class Command:
    """A kinematic command as sent by the host at ``t_sent`` (s): nu_c, its rate, (N, 2).

    A command made from a pending observation is sent at once (its radio draws happen in
    send order) and gets its content when the loop first needs it (``source`` is then the
    observation, ``k`` the period it was sent in, ``log_index`` its entry in the host log):
    the content is a pure function of the observation, so when it is computed changes
    nothing, and meanwhile the next frame is rendered.
    """

    t_sent: float
    nu_c: np.ndarray | None
    dnu_c: np.ndarray | None
    stop: bool = False
    source: object = None
    k: int = 0
    log_index: int = -1


@dataclass
class HostLog:
    """What the host did, one entry per command sent (times in s)."""

    t_sent: list = field(default_factory=list)
    t_arrival: list = field(default_factory=list)  # nan when the packet was lost
    stop: list = field(default_factory=list)


class Radio:
    """Commands in flight from host to robot; the robot keeps the newest one received."""

    def __init__(self, link: RadioLink, rng: np.random.Generator | None):
        self.link = link
        self.rng = rng
        self.ideal = link == IDEAL_RADIO
        self._in_flight: list[tuple[float, Command]] = []
        self._next_arrival = float("inf")

    def send(self, cmd: Command, log: HostLog) -> Command | None:
        """Send; with an ideal link the command is returned for immediate delivery."""
        log.t_sent.append(cmd.t_sent)
        log.stop.append(cmd.stop)
        if self.ideal:
            log.t_arrival.append(cmd.t_sent)
            return cmd
        arrival = self.link.arrival(self.rng, cmd.t_sent)
        log.t_arrival.append(float("nan") if arrival is None else arrival)
        if arrival is not None:
            self._in_flight.append((arrival, cmd))
            self._next_arrival = min(self._next_arrival, arrival)
        return None

    def next_arrival(self) -> float:
        """Earliest arrival time of a command in flight (inf when none), s."""
        return self._next_arrival

    def deliver(self, t: float, held: Command | None) -> Command | None:
        """The command the robot holds at time t (newest by send time among those arrived)."""
        if not self._in_flight or t + 1e-12 < self._next_arrival:
            return held
        arrived = [c for a, c in self._in_flight if a <= t + 1e-12]
        if not arrived:
            return held
        self._in_flight = [(a, c) for a, c in self._in_flight if a > t + 1e-12]
        self._next_arrival = min((a for a, _ in self._in_flight), default=float("inf"))
        newest = max(arrived, key=lambda c: c.t_sent)
        if held is None or newest.t_sent > held.t_sent:
            return newest
        return held


def _hand_over(sensing, observers, rec, k: int, dt: float) -> None:
    """Give the frames the sensing stage produced to the outputs, with the time series up to
    each frame's exposure time, then drop their images."""
    for frame in sensing.take_new_frames():
        k_frame = min(k, int(frame.t / dt) + 1)
        for observer in observers:
            observer.on_frame(frame, rec[0, :k_frame])
        frame.image = None


def _bounds(scenario: Scenario, sensing_name: str):
    """The run's failure bounds: (field half extents incl. margin or None, max position
    error, max torque)."""
    sf = scenario.safety
    field_on = sf.field == "on" or (sf.field == "auto" and sensing_name != "ideal")
    half = (FIELD_HALF[0] + sf.field_margin, FIELD_HALF[1] + sf.field_margin) if field_on \
        else None
    return half, sf.max_position_error, sf.max_torque


def _violation(x, acc, half, max_err, max_tau) -> list[tuple[str, str]]:
    """(outcome, reason) of every run that is beyond its bounds now ("" when within)."""
    out = []
    for i in range(x.shape[0]):
        xi = x[i]
        pos, tau = acc.pos_max[i, -1], max(acc.tau_peak[i, -1, 0], acc.tau_peak[i, -1, 1])
        if not (math.isfinite(xi[0] + xi[1] + xi[2] + xi[3] + xi[4]) and math.isfinite(tau)):
            out.append(("diverged", "the robot's state or torque is not finite"))
        elif pos > max_err:
            out.append(("diverged", f"position error {pos:.3f} m > safety.max_position_error "
                                    f"= {max_err:g} m"))
        elif tau > max_tau:
            out.append(("diverged", f"wheel torque {tau:.2f} N m > safety.max_torque = "
                                    f"{max_tau:g} N m"))
        elif half is not None and (abs(xi[0]) > half[0] or abs(xi[1]) > half[1]):
            out.append(("left_field", f"robot at ({xi[0]:.3f}, {xi[1]:.3f}) m is more than "
                                      "safety.field_margin outside the field"))
        else:
            out.append(("", ""))
    return out


def simulate(scenario: Scenario, seeds, record: bool = True, progress=None,
             sensing=None, observers=()) -> SimResult:
    """Run the scenario once per seed, all runs advancing together.

    Parameters
    ----------
    scenario : Scenario
    seeds : sequence of int
    record : bool
        Keep the full time series (memory N x T x len(COLUMNS) floats).
    progress : callable(k_done, k_total) or None
        Called now and then with the number of steps done (for a progress bar).
    sensing : sensing stage or None
        Default: built from the scenario (:func:`experiments.sensing.make_sensing`).
    observers : sequence
        Objects with ``on_frame(frame_record, series_so_far)``, called as each camera frame
        is processed (the outputs: video, recording); the computation never calls an output
        otherwise.
    """
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    dt = scenario.timing.control_dt
    n_steps = int(round(scenario.duration / dt))
    from experiments.scenario import MAX_RUN_MEMORY, run_memory

    if run_memory(scenario, n, record) > MAX_RUN_MEMORY:
        raise ScenarioError(
            f"{n} runs of {scenario.duration!r} s need about "
            f"{run_memory(scenario, n, record) / 2**30:.1f} GiB, more than the limit of "
            f"{MAX_RUN_MEMORY / 2**30:.0f} GiB"
        )
    n_sub = scenario.timing.plant_substeps
    t_grid = np.arange(n_steps) * dt

    trajectory = scenario.make_trajectory()
    ref = trajectory.evaluate(t_grid)
    ref_table = np.ascontiguousarray(
        np.column_stack([ref.x, ref.y, ref.theta, ref.v, ref.omega, ref.dv, ref.domega])
    )
    condition = scenario.selected_condition()
    m_true, I_true = ParameterSchedule(scenario.robot, condition.parameter_changes).sample(t_grid)

    dist = condition.disturbance
    if dist is not None:
        tables = np.stack([dist.sample(run_generator(s, "disturbance"), scenario.duration)
                           for s in seeds])
        d_index = np.array([dist.index(t) for t in t_grid])
    else:
        tables = np.zeros((n, 1, 2))
        d_index = np.full(n_steps, -1)

    edges = np.asarray(scenario.window_edges())
    window = np.clip(np.searchsorted(edges, t_grid, side="right") - 1, 0, len(edges) - 2)
    acc = Accumulator.zeros(n, edges)

    controller = scenario.make_controller()
    gains = controller.packed(scenario.robot)
    kg = scenario.kinematic
    nom = scenario.robot
    drive = nom.drive()
    if sensing is None:
        sensing = make_sensing(scenario, seeds, run_generator)
    radio = Radio(scenario.radio if sensing.name != "ideal" else IDEAL_RADIO,
                  run_generator(seeds[0], "radio") if n == 1 else None)
    if not radio.ideal and n != 1:
        raise ScenarioError("a lossy or delayed radio link is simulated one seed at a time")
    enc = scenario.encoders
    rate_mode = scenario.command_rate
    rate_tc = scenario.command_rate_time_constant
    analytic = rate_mode == "analytic"
    compensate = scenario.latency_compensation and sensing.name != "ideal"
    t_lead = scenario.radio.latency if compensate else 0.0

    x = np.zeros((n, 5))
    x[:, :3] = scenario.start
    history = np.zeros((n_steps + 1, n, 5)) if sensing.needs_history else None
    state = controller.initial_state(n)
    integral, c = state.integral, state.c
    rec = np.zeros((n, n_steps if record else 0, len(COLUMNS)))
    held: Command | None = None
    stopped = Command(0.0, np.zeros((n, 2)), np.zeros((n, 2)), stop=True)
    prev_nu_c = None
    rate = np.zeros((n, 2))
    host_log = HostLog()
    arc = np.zeros(n)  # travelled arc length, m (for the encoders)
    counts_ring = None
    if not enc.ideal:
        counts_ring = np.repeat(wheel_counts(arc, x[:, 2], enc, nom)[None], enc.window + 1,
                                axis=0)

    def reference_at(k: int, t: float) -> np.ndarray:
        if t == k * dt:
            return ref_table[k]
        r = trajectory.evaluate(np.array([t]))
        return np.array([r.x[0], r.y[0], r.theta[0], r.v[0], r.omega[0], r.dv[0], r.domega[0]])

    unresolved: list[Command] = []  # sent, content not computed yet

    def resolve(cmd: Command) -> None:
        """The content of a command: stop if the robot is lost, else the kinematic law."""
        obs = cmd.source.result()
        cmd.source = None
        if obs.lost:
            cmd.nu_c, cmd.dnu_c, cmd.stop = stopped.nu_c, stopped.dnu_c, True
        else:
            # With compensation the pose is predicted to when the command will apply and
            # compared with the reference of that instant.
            t_apply = cmd.t_sent + t_lead
            _, cmd.nu_c, cmd.dnu_c = kanayama_command(
                obs.pose_at(t_apply), obs.nu, reference_at(cmd.k, t_apply),
                kg.k1, kg.k2, kg.k3, analytic,
            )
        host_log.stop[cmd.log_index] = cmd.stop

    # At each period where something is due, the host and the radio act; then the robot runs
    # until the next such period in one compiled call (every period with ideal sensing).
    chunked = hasattr(sensing, "next_due")
    rate_code = {"analytic": 0, "filtered-difference": 1, "zero": 2}[rate_mode]
    history_arg = history if history is not None else np.zeros((0, n, 5))
    ring, cpr = ((np.zeros((1, n, 2)), 0.0) if counts_ring is None
                 else (counts_ring, float(enc.counts_per_rev)))
    watchdog = scenario.safety.watchdog
    t_rx = 0.0  # when the command the robot holds reached it, s
    last_held = None
    tripped = False
    watchdog_stops, first_stop = 0, None
    half, max_err, max_tau = _bounds(scenario, sensing.name)
    check_every = max(int(round(CHECK_PERIOD / dt)), 1)
    next_check = check_every
    outcome, reason, outcome_t = "ok", "", None
    wall0 = time.perf_counter()
    try:
        report_every = max(n_steps // 100, 1)
        next_report = report_every
        k = 0
        while k < n_steps:
            t = k * dt
            if history is not None:
                history[k] = x  # the camera renders from the truth up to now
            # Host: each observation that has reached it produces one command.
            polled = sensing.poll(k, t, x, history)
            for obs in polled:
                cmd = Command(t, None, None, source=obs, k=k, log_index=len(host_log.stop))
                now = radio.send(cmd, host_log)
                if now is not None:
                    held = now
                    resolve(cmd)
                else:
                    unresolved.append(cmd)
            if polled and unresolved:
                unresolved = [c for c in unresolved if c.source is not None]
            held = radio.deliver(t, held)
            if held is not last_held:
                last_held, t_rx, tripped = held, t, False
            # Robot: the held command until something is due again; its watchdog stops it
            # when no new command has arrived for `watchdog` s.
            if watchdog > 0 and held is not None and t + 1e-12 >= t_rx + watchdog:
                if not tripped:
                    tripped = True
                    watchdog_stops += 1
                    first_stop = t if first_stop is None else first_stop
                cmd = stopped
            else:
                cmd = held if held is not None else stopped
            k_end = k + 1
            if chunked:
                due = min(sensing.next_due(), radio.next_arrival())
                if watchdog > 0 and held is not None and not tripped:
                    due = min(due, t_rx + watchdog)
                k_end = min(max(_first_due_step(due, dt), k + 1), n_steps)
            if cmd.source is not None:
                resolve(cmd)
            _hand_over(sensing, observers, rec, k, dt)
            x, integral, c, arc, rate, prev, has_prev = _advance(
                k, k_end, dt, controller.kind, gains, cmd.nu_c, cmd.dnu_c, rate_code, rate,
                prev_nu_c if prev_nu_c is not None else cmd.nu_c, prev_nu_c is not None,
                rate_tc, x, integral, c, arc, ring, cpr, enc.window, nom.m, nom.I, nom.R,
                nom.r, m_true, I_true, drive, n_sub, tables, d_index, ref_table,
                rec, acc.count, acc.pos_sq, acc.pos_max, acc.head_sq, acc.head_max,
                acc.tau_peak, window, history_arg,
            )
            if has_prev:
                prev_nu_c = prev
            k = k_end
            if n == 1 and (k >= next_check or k == n_steps):
                next_check = k + check_every
                found = _violation(x, acc, half, max_err, max_tau)
                if n == 1 and found[0][0]:
                    # A single run ends here, as a recorded failure.
                    outcome, reason = found[0]
                    outcome_t = k * dt
                    break
            if progress is not None and k >= next_report:
                progress(k, n_steps)
                next_report = (k // report_every + 1) * report_every
        n_done = k
        if history is not None:
            history[n_done] = x
        sensing.finish(history)
        for cmd in unresolved:  # those never delivered (lost, or sent at the end)
            if cmd.source is not None:
                resolve(cmd)
    finally:
        if hasattr(sensing, "close"):
            sensing.close()
    if n_done < n_steps or outcome == "diverged":
        rec = rec[:, :n_done]
        if outcome == "diverged" and rec.shape[1]:
            # Keep the series up to its last finite row.
            bad = ~np.isfinite(rec).all(axis=(0, 2))
            if bad.any():
                rec = rec[:, :int(np.argmax(bad))]
    _hand_over(sensing, observers, rec, rec.shape[1], dt)
    wall = time.perf_counter() - wall0
    if n == 1:
        outcomes = [outcome]
    else:
        outcomes = [o or "ok" for o, _ in _violation(x, acc, half, max_err, max_tau)]
        outcome = outcomes[0]
    if outcomes[0] == "ok" and watchdog_stops:
        outcome = outcomes[0] = "failsafe"
        reason = (f"no command reached the robot for safety.watchdog = {watchdog:g} s "
                  f"({watchdog_stops} times); it stopped by itself")
        outcome_t = first_stop
    return SimResult(scenario, seeds, rec if record else None, acc, c, wall, host_log,
                     sensing.report(), outcome=outcome, outcome_reason=reason,
                     outcome_t=outcome_t, outcomes=outcomes, watchdog_stops=watchdog_stops,
                     t_end=n_done * dt)
