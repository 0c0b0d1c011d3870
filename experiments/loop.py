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
from dataclasses import dataclass

import numpy as np

from control import ParameterSchedule, kanayama_command
from control.encoders import wheel_counts
from experiments import step
from experiments.errors import ScenarioError
from experiments.links import IDEAL_RADIO
from experiments.radio import Command, HostLog, Radio, Watchdog
from experiments.scenario import Scenario
from experiments.schedule import CHECK_PERIOD, Schedule  # noqa: F401  (CHECK_PERIOD: re-exported)
from experiments.sensing import IdealSensing, SensingStage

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
class RunTables:
    """The compiled step's records of a run, set up from the scenario (pure: no I/O).

    ``history`` is ``outputs.history`` when the sensing stage needs the true states (else
    None); ``acc`` views the metric sums of ``outputs``.
    """

    robot: step.Robot
    inputs: step.Inputs
    state: step.State
    outputs: step.Outputs
    acc: Accumulator
    history: np.ndarray | None
    trajectory: object  # control.Trajectory: the reference at any t, for latency compensation


def check_memory(scenario: Scenario, n: int, record: bool) -> None:
    """Refuse a batch whose tables would not fit (ScenarioError)."""
    from experiments.scenario import MAX_RUN_MEMORY, run_memory

    need = run_memory(scenario, n, record)
    if need > MAX_RUN_MEMORY:
        raise ScenarioError(
            f"{n} runs of {scenario.duration!r} s need about {need / 2**30:.1f} GiB, more "
            f"than the limit of {MAX_RUN_MEMORY / 2**30:.0f} GiB"
        )


def _inputs(scenario: Scenario, seeds: list[int], t_grid: np.ndarray, trajectory) -> step.Inputs:
    """The per-period tables: reference, true mass and inertia, disturbance, window."""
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
        tables = np.zeros((len(seeds), 1, 2))
        d_index = np.full(len(t_grid), -1)
    edges = np.asarray(scenario.window_edges())
    window = np.clip(np.searchsorted(edges, t_grid, side="right") - 1, 0, len(edges) - 2)
    return step.Inputs(ref_table, np.ascontiguousarray(m_true, float),
                       np.ascontiguousarray(I_true, float), np.ascontiguousarray(tables, float),
                       d_index.astype(np.int64), window.astype(np.int64))


def _robot(scenario: Scenario, controller) -> step.Robot:
    nom, enc = scenario.robot, scenario.encoders
    return step.Robot(
        int(controller.kind), np.ascontiguousarray(controller.packed(nom), float),
        float(nom.m), float(nom.I), float(nom.R), float(nom.r),
        np.ascontiguousarray(nom.drive(), float), int(scenario.timing.plant_substeps),
        float(scenario.timing.control_dt), 0.0 if enc.ideal else float(enc.counts_per_rev),
        int(enc.window), step.RATE_CODES[scenario.command_rate],
        float(scenario.command_rate_time_constant),
    )


def _state(scenario: Scenario, controller, n: int) -> step.State:
    x = np.zeros((n, 5))
    x[:, :3] = scenario.start
    init = controller.initial_state(n)
    arc = np.zeros(n)  # travelled arc length, m (for the encoders)
    enc = scenario.encoders
    if enc.ideal:
        ring = np.zeros((1, n, 2))
    else:
        ring = np.repeat(wheel_counts(arc, x[:, 2], enc, scenario.robot)[None],
                         enc.window + 1, axis=0).astype(float)
    return step.State(x, np.array(init.integral, float), np.array(init.c, float), arc,
                      np.ascontiguousarray(ring), np.zeros((n, 2)), np.zeros((n, 2)),
                      np.zeros(1, np.int64))


def set_up(scenario: Scenario, seeds: list[int], record: bool,
           needs_history: bool) -> RunTables:
    """Every table and record of a run of the scenario for these seeds."""
    n = len(seeds)
    dt = scenario.timing.control_dt
    n_steps = int(round(scenario.duration / dt))
    t_grid = np.arange(n_steps) * dt
    trajectory = scenario.make_trajectory()
    inputs = _inputs(scenario, seeds, t_grid, trajectory)
    controller = scenario.make_controller()
    acc = Accumulator.zeros(n, scenario.window_edges())
    history = np.zeros((n_steps + 1, n, 5)) if needs_history else None
    outputs = step.Outputs(
        np.zeros((n, n_steps if record else 0, len(COLUMNS))),
        history if history is not None else np.zeros((0, n, 5)),
        acc.count, acc.pos_sq, acc.pos_max, acc.head_sq, acc.head_max, acc.tau_peak,
    )
    return RunTables(_robot(scenario, controller), inputs, _state(scenario, controller, n),
                     outputs, acc, history, trajectory)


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


@dataclass
class _Ending:
    """How the periods of a run ended: ``n_done`` periods, and the outcome if stopped."""

    n_done: int
    outcome: str = "ok"
    reason: str = ""
    t: float | None = None
    watchdog: Watchdog | None = None


class _HostLaw:
    """The host's kinematic law: a command's content from the observation it was made of."""

    def __init__(self, scenario: Scenario, tables: RunTables, sensing_name: str,
                 log: HostLog, stopped: Command):
        self.kg = scenario.kinematic
        self.analytic = scenario.command_rate == "analytic"
        compensate = scenario.latency_compensation and sensing_name != "ideal"
        self.t_lead = scenario.radio.latency if compensate else 0.0
        self.dt = scenario.timing.control_dt
        self.ref = tables.inputs.ref
        self.trajectory = tables.trajectory
        self.log = log
        self.stopped = stopped

    def reference_at(self, k: int, t: float) -> np.ndarray:
        """The reference row (7,) at time t (period k's row when t is its instant)."""
        if t == k * self.dt:
            return self.ref[k]
        r = self.trajectory.evaluate(np.array([t]))
        return np.array([r.x[0], r.y[0], r.theta[0], r.v[0], r.omega[0], r.dv[0], r.domega[0]])

    def resolve(self, cmd: Command) -> None:
        """The content of a command: stop if the robot is lost, else the kinematic law."""
        obs = cmd.source.result()
        cmd.source = None
        if obs.lost:
            cmd.nu_c, cmd.dnu_c, cmd.stop = self.stopped.nu_c, self.stopped.dnu_c, True
        else:
            # With compensation the pose is predicted to when the command will apply and
            # compared with the reference of that instant.
            t_apply = cmd.t_sent + self.t_lead
            _, cmd.nu_c, cmd.dnu_c = kanayama_command(
                obs.pose_at(t_apply), obs.nu, self.reference_at(cmd.k, t_apply),
                self.kg.k1, self.kg.k2, self.kg.k3, self.analytic,
            )
        self.log.stop[cmd.log_index] = cmd.stop


def _compiled_ideal(scenario: Scenario, sensing) -> bool:
    """Whether the whole run can go in :func:`experiments.step.ideal_run`: ideal sensing
    (the radio is then ideal too) and a watchdog that cannot trip between two commands."""
    if type(sensing) is not IdealSensing:
        return False
    wd, every = scenario.safety.watchdog, sensing.host_every
    return wd <= 0 or wd > every * scenario.timing.control_dt + 1e-9


def _run_ideal(scenario: Scenario, tables: RunTables, sensing: IdealSensing, log: HostLog,
               progress) -> _Ending:
    """An ideal-sensing run in compiled stretches (one per progress report)."""
    n = tables.state.x.shape[0]
    dt = scenario.timing.control_dt
    sched = Schedule(dt, tables.inputs.ref.shape[0], check=n == 1)
    kg = scenario.kinematic
    host = step.Host(int(sensing.host_every), float(kg.k1), float(kg.k2), float(kg.k3),
                     scenario.command_rate == "analytic")
    half, max_err, max_tau = _bounds(scenario, sensing.name)
    half = half if half is not None else (math.inf, math.inf)
    bounds = step.Bounds(sched.check_every if sched.check else 0, float(half[0]),
                         float(half[1]), float(max_err), float(max_tau))
    held_nu, held_dnu = np.zeros((n, 2)), np.zeros((n, 2))
    end = _Ending(0)
    k = 0
    while k < sched.n_steps:
        k_end = min(sched.next_report, sched.n_steps) if progress is not None else sched.n_steps
        k, crossed = step.ideal_run(k, k_end, host, tables.robot, tables.inputs, tables.state,
                                    tables.outputs, held_nu, held_dnu, bounds)
        if crossed:
            found = _violation(tables.state.x, tables.acc, *_bounds(scenario, sensing.name))
            if found[0][0]:
                end.outcome, end.reason = found[0]
                end.t = k * dt
                break
        if progress is not None and sched.report_due(k):
            progress(k, sched.n_steps)
    end.n_done = k
    # The host sent one command every `host_every` periods, each delivered at once.
    log.t_sent = [j * dt for j in range(0, k, sensing.host_every)]
    log.t_arrival = list(log.t_sent)
    log.stop = [False] * len(log.t_sent)
    return end


def _send(polled, k: int, t: float, radio: Radio, host: _HostLaw, held, unresolved: list):
    """The host: each observation that has reached it produces one command, sent at once.
    Returns the command the robot holds (a new one when the link is ideal)."""
    for obs in polled:
        cmd = Command(t, None, None, source=obs, k=k, log_index=len(host.log.stop))
        now = radio.send(cmd, host.log)
        if now is not None:
            held = now
            host.resolve(cmd)
        else:
            unresolved.append(cmd)
    if polled and unresolved:
        unresolved[:] = [c for c in unresolved if c.source is not None]
    return held


def _run_events(scenario: Scenario, tables: RunTables, sensing: SensingStage, radio: Radio,
                host: _HostLaw, observers, progress) -> _Ending:
    """The general loop: at each period where something is due (:mod:`experiments.schedule`)
    the sensing stage, the host and the radio act; then the robot runs until the next such
    period in one compiled call."""
    st, history = tables.state, tables.history
    dt = scenario.timing.control_dt
    sched = Schedule(dt, tables.inputs.ref.shape[0], check=st.x.shape[0] == 1)
    watchdog = Watchdog(scenario.safety.watchdog, host.stopped)
    end = _Ending(0, watchdog=watchdog)
    held: Command | None = None
    unresolved: list[Command] = []  # sent, content not computed yet
    k = 0
    while k < sched.n_steps:
        t = k * dt
        if history is not None:
            history[k] = st.x  # the camera renders from the truth up to now
        held = _send(sensing.poll(k, t, st.x, history), k, t, radio, host, held, unresolved)
        held = radio.deliver(t, held)
        # Robot: the held command until something is due again (or its watchdog's stop).
        cmd = watchdog.command(t, held)
        k_end = sched.stretch_end(k, min(sensing.next_due(), radio.next_arrival(),
                                         watchdog.next_due()))
        if cmd.source is not None:
            host.resolve(cmd)
        _hand_over(sensing, observers, tables.outputs.rec, k, dt)
        step.advance(k, k_end, tables.robot, tables.inputs, st, tables.outputs, cmd.nu_c,
                     cmd.dnu_c)
        k = k_end
        if sched.check_due(k):
            found = _violation(st.x, tables.acc, *_bounds(scenario, sensing.name))
            if found[0][0]:
                # A single run ends here, as a recorded failure.
                end.outcome, end.reason = found[0]
                end.t = k * dt
                break
        if progress is not None and sched.report_due(k):
            progress(k, sched.n_steps)
    end.n_done = k
    if history is not None:
        history[k] = st.x
    sensing.finish(history)
    for cmd in unresolved:  # those never delivered (lost, or sent at the end)
        if cmd.source is not None:
            host.resolve(cmd)
    return end


def make_sensing(scenario: Scenario, seeds, rng_for) -> SensingStage:
    """The sensing stage a scenario asks for (the scenario is validated already).

    ``rng_for(seed, stream)`` gives a run's generator of a named stream.
    """
    if scenario.sensing == "ideal":
        return IdealSensing(scenario.timing.host_every())
    if len(seeds) != 1:
        raise ScenarioError("camera sensing runs one seed at a time")
    from experiments.vision_setup import build

    return build(scenario, rng_for(seeds[0], "camera"), rng_for(seeds[0], "vision"))


def _trimmed(rec: np.ndarray, end: _Ending, n_steps: int) -> np.ndarray:
    """The time series of the periods done (up to its last finite row when diverged)."""
    if end.n_done < n_steps or end.outcome == "diverged":
        rec = rec[:, :end.n_done]
        if end.outcome == "diverged" and rec.shape[1]:
            bad = ~np.isfinite(rec).all(axis=(0, 2))
            if bad.any():
                rec = rec[:, :int(np.argmax(bad))]
    return rec


def _outcomes(scenario: Scenario, tables: RunTables, end: _Ending, sensing_name: str):
    """(outcome of run 0, its reason and time, every run's outcome, watchdog stops)."""
    outcome, reason, t = end.outcome, end.reason, end.t
    if tables.state.x.shape[0] == 1:
        outcomes = [outcome]
    else:
        found = _violation(tables.state.x, tables.acc, *_bounds(scenario, sensing_name))
        outcomes = [o or "ok" for o, _ in found]
        outcome = outcomes[0]
    stops = end.watchdog.stops if end.watchdog is not None else 0
    if outcomes[0] == "ok" and stops:
        outcome = outcomes[0] = "failsafe"
        reason = (f"no command reached the robot for safety.watchdog = "
                  f"{scenario.safety.watchdog:g} s ({stops} times); it stopped by itself")
        t = end.watchdog.first_stop
    return outcome, reason, t, outcomes, stops


def simulate(scenario: Scenario, seeds, record: bool = True, progress=None,
             sensing: SensingStage | None = None, observers=()) -> SimResult:
    """Run the scenario once per seed, all runs advancing together.

    Parameters
    ----------
    scenario : Scenario
    seeds : sequence of int
    record : bool
        Keep the full time series (memory N x T x len(COLUMNS) floats).
    progress : callable(k_done, k_total) or None
        Called now and then with the number of steps done (for a progress bar).
    sensing : SensingStage or None
        Default: built from the scenario (:func:`make_sensing`).
    observers : sequence
        Objects with ``on_frame(frame_record, series_so_far)``, called as each camera frame
        is processed (the outputs: video, recording); the computation never calls an output
        otherwise.
    """
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    check_memory(scenario, n, record)
    if sensing is None:
        sensing = make_sensing(scenario, seeds, run_generator)
    log = HostLog()
    try:
        tables = set_up(scenario, seeds, record, sensing.needs_history)
        radio = Radio(scenario.radio if sensing.name != "ideal" else IDEAL_RADIO,
                      run_generator(seeds[0], "radio") if n == 1 else None)
        if not radio.ideal and n != 1:
            raise ScenarioError("a lossy or delayed radio link is simulated one seed at a time")
        wall0 = time.perf_counter()
        if _compiled_ideal(scenario, sensing):
            end = _run_ideal(scenario, tables, sensing, log, progress)
            sensing.finish(None)
        else:
            stopped = Command(0.0, np.zeros((n, 2)), np.zeros((n, 2)), stop=True)
            host = _HostLaw(scenario, tables, sensing.name, log, stopped)
            end = _run_events(scenario, tables, sensing, radio, host, observers, progress)
    finally:
        sensing.close()
    dt = scenario.timing.control_dt
    rec = _trimmed(tables.outputs.rec, end, tables.inputs.ref.shape[0])
    _hand_over(sensing, observers, rec, rec.shape[1], dt)
    wall = time.perf_counter() - wall0
    outcome, reason, outcome_t, outcomes, stops = _outcomes(scenario, tables, end, sensing.name)
    return SimResult(scenario, seeds, rec if record else None, tables.acc, tables.state.c, wall,
                     log, sensing.report(), outcome=outcome, outcome_reason=reason,
                     outcome_t=outcome_t, outcomes=outcomes, watchdog_stops=stops,
                     t_end=end.n_done * dt)
