"""The fixed-step simulation clock: plant, robot controller, host controller, sensing.

One call of :func:`simulate` advances N runs (one per seed) of a scenario together. Per
controller period ``dt`` (default 1 ms):

1. every ``host_every`` periods the host reads the posture from the sensing stage and computes
   the kinematic command nu_c (and its analytic rate);
2. the robot's dynamic controller turns the held command and the measured (encoder) velocity
   into wheel torques, and the plant advances by ``dt`` (:func:`wmrlab.control.robot_step`);
3. the step is recorded: row k of the time series holds the state at t_k = k dt, the reference
   at t_k, the command in force and the torque applied over [t_k, t_k + dt).

Metrics are accumulated while the loop runs, so a large batch needs no full time series.

The parts: the run's tables are set up first (:mod:`wmrlab.experiments.sim.tables`); the periods run
in compiled stretches (:mod:`wmrlab.experiments.sim.step`) between the events of the schedule
(:mod:`wmrlab.experiments.sim.schedule`: sensing, radio, watchdog, checks, progress), where the host
turns observations into commands sent over the radio (:mod:`wmrlab.experiments.sim.radio`). An
ideal-sensing run has the host in compiled code too. :class:`Experiment` offers the same loop one
stretch at a time (``reset(seed)``, ``step(periods)``, ``result()``); :func:`simulate` runs it to
the end.

Safety (the scenario's ``[safety]`` table, :class:`wmrlab.experiments.config.scenario.Safety`): the
robot stops by itself (zero command) when no new command has reached it for ``watchdog`` s; a single
run ends early, as a recorded failure, when the robot leaves the field (``"left_field"``) or
its true position error, a wheel torque or the state go beyond the bounds or stop being finite
(``"diverged"``). :attr:`SimResult.outcome` says which (``"ok"``, ``"failsafe"`` when the
watchdog stopped the robot, ``"left_field"``, ``"diverged"``); the time series then ends at
the last period before the run was stopped.
Random streams: each run's generator comes from ``SeedSequence(seed)`` with a fixed child per
consumer (:func:`wmrlab.experiments.sim.tables.run_generator`), so a run's numbers do not depend on
the batch it is in.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from wmrlab.control import kanayama_command
from wmrlab.experiments.config.links import IDEAL_RADIO
from wmrlab.experiments.config.scenario import Scenario
from wmrlab.experiments.errors import ScenarioError
from wmrlab.experiments.sim import precompile, step
from wmrlab.experiments.sim.radio import Command, HostLog, Radio, Watchdog
from wmrlab.experiments.sim.schedule import CHECK_PERIOD, Schedule  # noqa: F401  (CHECK_PERIOD: re-exported)
from wmrlab.experiments.sim.sensing import IdealSensing, SensingStage
from wmrlab.experiments.sim.spill import FORGET_EVERY, Spill
from wmrlab.experiments.sim.step import COLUMNS  # noqa: F401  (re-exported)
from wmrlab.experiments.sim.tables import (  # noqa: F401  (re-exported: the loop's public names)
    STREAMS,
    Accumulator,
    RunTables,
    check_memory,
    run_generator,
    set_up,
)

#: Outcomes of a run, in increasing severity.
OUTCOMES = ("ok", "failsafe", "no_command", "left_field", "diverged")
#: The field the ``left_field`` bound refers to: 3 m x 2.5 m centred on the origin.
FIELD_HALF = (1.5, 1.25)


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
    half = (FIELD_HALF[0] + sf.field_margin, FIELD_HALF[1] + sf.field_margin) if field_on else None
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
            out.append(
                (
                    "diverged",
                    f"position error {pos:.3f} m > safety.max_position_error = {max_err:g} m",
                )
            )
        elif tau > max_tau:
            out.append(
                ("diverged", f"wheel torque {tau:.2f} N m > safety.max_torque = {max_tau:g} N m")
            )
        elif half is not None and (abs(xi[0]) > half[0] or abs(xi[1]) > half[1]):
            out.append(
                (
                    "left_field",
                    f"robot at ({xi[0]:.3f}, {xi[1]:.3f}) m is more than "
                    "safety.field_margin outside the field",
                )
            )
        else:
            out.append(("", ""))
    return out


@dataclass
class _Ending:
    """How the periods of a run ended: ``n_done`` periods, and the outcome if stopped."""

    n_done: int = 0
    outcome: str = "ok"
    reason: str = ""
    t: float | None = None
    stopped: bool = False  # ended early by the bounds


class _HostLaw:
    """The host's kinematic law: a command's content from the observation it was made of."""

    def __init__(
        self,
        scenario: Scenario,
        tables: RunTables,
        sensing_name: str,
        log: HostLog,
        stopped: Command,
    ):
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
        """The reference row (7,) at time t (period k's row when t is its instant). With a
        feedforward preview the velocity columns between two rows are interpolated linearly
        in the averaged table (the averages are piecewise linear where the reference's
        velocities are piecewise constant); the posture is the reference's own."""
        if t == k * self.dt:
            return self.ref[k]
        row = self.trajectory.row_at(t)
        if self.kg.preview > 0:
            last = len(self.ref) - 1
            s = min(max(t / self.dt, 0.0), float(last))
            i = min(int(s), max(last - 1, 0))
            w = s - i
            j = min(i + 1, last)
            row[3:] = (1.0 - w) * self.ref[i, 3:] + w * self.ref[j, 3:]
        return row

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
                obs.pose_at(t_apply),
                obs.nu,
                self.reference_at(cmd.k, t_apply),
                self.kg.k1,
                self.kg.k2,
                self.kg.k3,
                self.analytic,
            )
        self.log.stop[cmd.log_index] = cmd.stop


class _Driver:
    """Runs the periods of one run up to a period asked for (the part the two drivers
    share: the schedule, the bounds and the ending)."""

    def __init__(self, scenario: Scenario, tables: RunTables, sensing, log: HostLog, spill=None):
        self.scenario, self.tables, self.sensing, self.log = scenario, tables, sensing, log
        self.spill: Spill | None = spill  # forgets the rows behind the run (see _report)
        self._forget_at = FORGET_EVERY
        self.dt = scenario.timing.control_dt
        self.sched = Schedule(
            self.dt, tables.inputs.ref.shape[0], check=tables.state.x.shape[0] == 1
        )
        self.end = _Ending()
        self.watchdog: Watchdog | None = None

    def _crossed(self, k: int) -> bool:
        """Check the bounds of a single run k periods in; record the ending if crossed."""
        found = _violation(
            self.tables.state.x, self.tables.acc, *_bounds(self.scenario, self.sensing.name)
        )
        if found[0][0]:
            self.end.outcome, self.end.reason = found[0]
            self.end.t = k * self.dt
            self.end.stopped = True
        return self.end.stopped

    def _report(self, k: int, progress) -> None:
        if self.spill is not None and k >= self._forget_at:
            self.spill.forget_behind(k)
            self._forget_at = k + FORGET_EVERY
        if progress is not None and self.sched.report_due(k):
            progress(k, self.sched.n_steps)


class _IdealDriver(_Driver):
    """An ideal-sensing run in compiled stretches (:func:`wmrlab.experiments.sim.step.ideal_run`;
    one stretch per progress report)."""

    def __init__(self, scenario, tables, sensing: IdealSensing, log, spill=None):
        super().__init__(scenario, tables, sensing, log, spill)
        n = tables.state.x.shape[0]
        kg = scenario.kinematic
        self.host = step.Host(
            int(sensing.host_every),
            float(kg.k1),
            float(kg.k2),
            float(kg.k3),
            scenario.command_rate == "analytic",
        )
        half, max_err, max_tau = _bounds(scenario, sensing.name)
        half = half if half is not None else (math.inf, math.inf)
        self.bounds = step.Bounds(
            self.sched.check_every if self.sched.check else 0,
            float(half[0]),
            float(half[1]),
            float(max_err),
            float(max_tau),
        )
        self.held = (np.zeros((n, 2)), np.zeros((n, 2)))

    def run_to(self, k_stop: int, progress=None) -> None:
        t, k = self.tables, self.end.n_done
        while k < k_stop and not self.end.stopped:
            k_end = k_stop
            if progress is not None:  # back to Python at each progress report
                k_end = min(max(self.sched.next_report, k + 1), k_stop)
            if self.spill is not None:  # and to forget the rows behind
                k_end = min(k_end, max(self._forget_at, k + 1))
            k, crossed = step.ideal_run(
                k, k_end, self.host, t.robot, t.inputs, t.state, t.outputs, *self.held, self.bounds
            )
            self.end.n_done = k
            if crossed and self._crossed(k):
                break
            self._report(k, progress)

    def finish(self) -> None:
        # The host sent one command every `host_every` periods, each delivered at once.
        every = self.sensing.host_every
        self.log.t_sent = [j * self.dt for j in range(0, self.end.n_done, every)]
        self.log.t_arrival = list(self.log.t_sent)
        self.log.stop = [False] * len(self.log.t_sent)
        self.sensing.finish(None)


class _EventDriver(_Driver):
    """The general loop: at each period where something is due
    (:mod:`wmrlab.experiments.sim.schedule`) the sensing stage, the host and the radio act; then the
    robot runs until the next such period in one compiled call
    (:func:`wmrlab.experiments.sim.step.advance`)."""

    def __init__(
        self, scenario, tables, sensing: SensingStage, log, radio: Radio, observers, spill=None
    ):
        super().__init__(scenario, tables, sensing, log, spill)
        n = tables.state.x.shape[0]
        stopped = Command(0.0, np.zeros((n, 2)), np.zeros((n, 2)), stop=True)
        self.host = _HostLaw(scenario, tables, sensing.name, log, stopped)
        self.radio, self.observers = radio, observers
        self.watchdog = Watchdog(scenario.safety.watchdog, stopped)
        self.held: Command | None = None
        self.unresolved: list[Command] = []  # sent, content not computed yet
        if sensing.name == "camera" and precompile.compiled_here():
            try:  # this process's share of the compiling, while the render process does its
                precompile.warm_host()
            except Exception:  # noqa: BLE001  (a warm-up only: the run compiles as it needs)
                pass

    def _send(self, polled, k: int, t: float) -> None:
        """The host: each observation that has reached it produces one command, sent at
        once (held at once when the link is ideal)."""
        for obs in polled:
            cmd = Command(t, None, None, source=obs, k=k, log_index=len(self.log.stop))
            now = self.radio.send(cmd, self.log)
            if now is not None:
                self.held = now
                self.host.resolve(cmd)
            else:
                self.unresolved.append(cmd)
        if polled and self.unresolved:
            self.unresolved = [c for c in self.unresolved if c.source is not None]

    def run_to(self, k_stop: int, progress=None) -> None:
        st, history, t = self.tables.state, self.tables.history, self.tables
        k = self.end.n_done
        while k < k_stop and not self.end.stopped:
            tk = k * self.dt
            if history is not None:
                history[k] = st.x  # the camera renders from the truth up to now
            self._send(self.sensing.poll(k, tk, st.x, history), k, tk)
            self.held = self.radio.deliver(tk, self.held)
            # Robot: the held command until something is due again (or its watchdog's stop).
            cmd = self.watchdog.command(tk, self.held)
            due = min(self.sensing.next_due(), self.radio.next_arrival(), self.watchdog.next_due())
            k_end = min(self.sched.stretch_end(k, due), k_stop)
            if cmd.source is not None:
                self.host.resolve(cmd)
            _hand_over(self.sensing, self.observers, t.outputs.rec, k, self.dt)
            step.advance(k, k_end, t.robot, t.inputs, st, t.outputs, cmd.nu_c, cmd.dnu_c)
            k = self.end.n_done = k_end
            if self.sched.check_due(k) and self._crossed(k):
                break  # a single run ends here, as a recorded failure
            self._report(k, progress)

    def finish(self) -> None:
        if self.tables.history is not None:
            self.tables.history[self.end.n_done] = self.tables.state.x
        self.sensing.finish(self.tables.history)
        for cmd in self.unresolved:  # those never delivered (lost, or sent at the end)
            if cmd.source is not None:
                self.host.resolve(cmd)


def make_sensing(scenario: Scenario, seeds, rng_for) -> SensingStage:
    """The sensing stage a scenario asks for (the scenario is validated already).

    ``rng_for(seed, stream)`` gives a run's generator of a named stream.
    """
    if scenario.sensing == "ideal":
        return IdealSensing(scenario.timing.host_every())
    if len(seeds) != 1:
        raise ScenarioError("camera sensing runs one seed at a time")
    from wmrlab.experiments.sim.sensing.setup import build

    return build(scenario, rng_for(seeds[0], "camera"), rng_for(seeds[0], "vision"))


def _compiled_ideal(scenario: Scenario, sensing) -> bool:
    """Whether the whole run can go in :func:`wmrlab.experiments.sim.step.ideal_run`: ideal sensing
    (the radio is then ideal too) and a watchdog that cannot trip between two commands."""
    if type(sensing) is not IdealSensing:
        return False
    wd, every = scenario.safety.watchdog, sensing.host_every
    return wd <= 0 or wd > every * scenario.timing.control_dt + 1e-9


@dataclass
class StepInfo:
    """Where an :class:`Experiment` is after :meth:`~Experiment.reset` or
    :meth:`~Experiment.step`.

    Attributes
    ----------
    k : int
        Controller periods done.
    t : float
        Simulated time, s (k dt).
    x : ndarray of shape (N, 5)
        True plant states at t (x, y, theta in the field frame, m and rad; v, omega in m/s,
        rad/s), a copy.
    done : bool
        The run has reached its duration or was stopped by its bounds.
    outcome : str
        "ok", or the outcome that stopped it ("left_field", "diverged").
    """

    k: int
    t: float
    x: np.ndarray
    done: bool
    outcome: str = "ok"


class Experiment:
    """One run (or a batch of runs) of a scenario, driven period by period from your code.

    ``reset(seed)`` sets the run up, ``step(periods)`` advances it, ``result()`` ends it and
    gives the same :class:`SimResult` as :func:`simulate` (stepping in any stretches gives
    the same numbers as one call, unless a bound stops the run: the bounds are checked at
    the end of every stretch that passes a 10 ms check point, so that is when it stops).

    Parameters
    ----------
    scenario : Scenario
    record : bool
        Keep the full time series.
    observers : sequence
        Outputs fed with the camera frames (see :func:`simulate`).
    spill : Spill or None
        Where the per-period tables are made (:mod:`wmrlab.experiments.sim.spill`); None: in memory.
    """

    def __init__(
        self, scenario: Scenario, record: bool = True, observers=(), spill: Spill | None = None
    ):
        self.scenario, self.record, self.observers = scenario, record, observers
        self.spill = spill
        self._driver: _Driver | None = None

    def reset(self, seed=None, sensing: SensingStage | None = None) -> StepInfo:
        """Set up a run with this seed (an int, or a sequence for a batch; default the
        scenario's), with ``sensing`` or the scenario's own stage. Ends a run in progress."""
        self.close()
        seed = self.scenario.seed if seed is None else seed
        seeds = [int(s) for s in (seed if np.ndim(seed) else [seed])]
        n = len(seeds)
        check_memory(self.scenario, n, self.record)
        sensing = make_sensing(self.scenario, seeds, run_generator) if sensing is None else sensing
        try:
            tables = set_up(self.scenario, seeds, self.record, sensing.needs_history, self.spill)
            link = self.scenario.radio if sensing.name != "ideal" else IDEAL_RADIO
            radio = Radio(link, run_generator(seeds[0], "radio") if n == 1 else None)
            if not radio.ideal and n != 1:
                raise ScenarioError("a lossy or delayed radio link is simulated one seed at a time")
            log = HostLog()
            if _compiled_ideal(self.scenario, sensing):
                self._driver = _IdealDriver(self.scenario, tables, sensing, log, self.spill)
            else:
                self._driver = _EventDriver(
                    self.scenario, tables, sensing, log, radio, self.observers, self.spill
                )
        except BaseException:
            sensing.close()
            raise
        self.seeds, self.wall_time = seeds, 0.0
        return self._info()

    def _info(self) -> StepInfo:
        d = self._driver
        k = d.end.n_done
        return StepInfo(
            k,
            k * d.dt,
            d.tables.state.x.copy(),
            d.end.stopped or k >= d.sched.n_steps,
            d.end.outcome,
        )

    def step(self, periods: int = 1, progress=None) -> StepInfo:
        """Advance ``periods`` controller periods (fewer at the end or when stopped).

        ``progress(k_done, k_total)`` is called every 1 % of the run, as in :func:`simulate`.
        """
        d = self._driver
        if d is None:
            raise RuntimeError("Experiment.step before reset")
        wall0 = time.perf_counter()
        try:
            d.run_to(min(d.end.n_done + int(periods), d.sched.n_steps), progress)
        except BaseException:
            self.close()
            raise
        self.wall_time += time.perf_counter() - wall0
        return self._info()

    def result(self) -> SimResult:
        """End the run (collect what is in flight, release the workers): its result."""
        d = self._driver
        if d is None:
            raise RuntimeError("Experiment.result before reset")
        wall0 = time.perf_counter()
        try:
            d.finish()
        finally:
            self.close()
        end, tables = d.end, d.tables
        rec = _trimmed(tables.outputs.rec, end, d.sched.n_steps)
        _hand_over(d.sensing, self.observers, rec, rec.shape[1], d.dt)
        self.wall_time += time.perf_counter() - wall0
        outcome, reason, outcome_t, outcomes, stops = _outcomes(self.scenario, d)
        return SimResult(
            self.scenario,
            self.seeds,
            rec if self.record else None,
            tables.acc,
            tables.state.c,
            self.wall_time,
            d.log,
            d.sensing.report(),
            outcome=outcome,
            outcome_reason=reason,
            outcome_t=outcome_t,
            outcomes=outcomes,
            watchdog_stops=stops,
            t_end=end.n_done * d.dt,
        )

    def close(self) -> None:
        """Release the sensing stage's workers (idempotent; :meth:`result` does it)."""
        if self._driver is not None:
            self._driver.sensing.close()


def _trimmed(rec: np.ndarray, end: _Ending, n_steps: int) -> np.ndarray:
    """The time series of the periods done (up to its last finite row when diverged)."""
    if end.n_done < n_steps or end.outcome == "diverged":
        rec = rec[:, : end.n_done]
        if end.outcome == "diverged" and rec.shape[1]:
            bad = ~np.isfinite(rec).all(axis=(0, 2))
            if bad.any():
                rec = rec[:, : int(np.argmax(bad))]
    return rec


def _outcomes(scenario: Scenario, d: _Driver):
    """(outcome of run 0, its reason and time, every run's outcome, watchdog stops)."""
    end, tables = d.end, d.tables
    outcome, reason, t = end.outcome, end.reason, end.t
    if tables.state.x.shape[0] == 1:
        outcomes = [outcome]
    else:
        found = _violation(tables.state.x, tables.acc, *_bounds(scenario, d.sensing.name))
        outcomes = [o or "ok" for o, _ in found]
        outcome = outcomes[0]
    stops = d.watchdog.stops if d.watchdog is not None else 0
    never = getattr(d, "held", ()) is None  # the event loop's robot: nothing ever arrived
    if never and outcomes[0] in ("ok", "failsafe"):
        log = d.log
        lost = sum(1 for a in log.t_arrival if a != a)
        outcome = outcomes[0] = "no_command"
        reason = (
            f"no command reached the robot in the {end.n_done * d.dt:g} s run ({len(log.t_sent)} "
            f"sent, {lost} lost on the radio, the others not arrived by the end): it was never "
            "commanded"
        )
        t = d.watchdog.first_stop if d.watchdog.first_stop is not None else 0.0
        return outcome, reason, t, outcomes, stops
    if outcomes[0] == "ok" and stops:
        outcome = outcomes[0] = "failsafe"
        reason = (
            f"no command reached the robot for safety.watchdog = "
            f"{scenario.safety.watchdog:g} s ({stops} times); it stopped by itself"
        )
        t = d.watchdog.first_stop
    return outcome, reason, t, outcomes, stops


def simulate(
    scenario: Scenario,
    seeds,
    record: bool = True,
    progress=None,
    sensing: SensingStage | None = None,
    observers=(),
    spill: Spill | None = None,
) -> SimResult:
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
    spill : Spill or None
        Make the per-period tables in a scratch file (:mod:`wmrlab.experiments.sim.spill`), so that
        the run's memory does not grow with its length; None: in memory.
    """
    experiment = Experiment(scenario, record, observers, spill)
    experiment.reset([int(s) for s in seeds], sensing)
    experiment.step(1 << 62, progress)
    return experiment.result()
