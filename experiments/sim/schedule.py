"""The loop's event schedule: at which controller periods something other than the robot acts.

Periods are k = 0 .. n_steps - 1 at t_k = k dt (s). Events:

- sensing: the earliest time its ``poll`` has anything to do (a camera frame complete, an
  observation reaching the host): ``SensingStage.next_due``;
- radio: the earliest arrival of a command in flight
  (:meth:`wmrlab.experiments.sim.radio.Radio.next_arrival`);
- the robot's watchdog: when it would stop the robot
  (:meth:`wmrlab.experiments.sim.radio.Watchdog.next_due`);
- bounds checks of a single run, every :data:`CHECK_PERIOD` s (or after each stretch when
  longer), and progress reports, every 1 % of the run.

An event at time ``due`` belongs to the first period k with ``k dt + 1e-12 >= due`` (the loop's
test for "due", which absorbs rounding in k dt); the periods in between run in one compiled call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Simulated seconds between two checks of the run's bounds (or each chunk, when longer).
CHECK_PERIOD = 0.01


def first_due_step(due: float, dt: float) -> int:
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
class Schedule:
    """Counters of the periodic events of a run of ``n_steps`` periods of ``dt`` s.

    ``check`` is False when no bounds are checked while the run goes (a batch of runs is
    checked at the end only).
    """

    dt: float
    n_steps: int
    check: bool
    check_every: int = 0
    report_every: int = 0
    next_check: int = 0
    next_report: int = 0

    def __post_init__(self) -> None:
        self.check_every = max(int(round(CHECK_PERIOD / self.dt)), 1)
        self.report_every = max(self.n_steps // 100, 1)
        self.next_check = self.check_every
        self.next_report = self.report_every

    def stretch_end(self, k: int, due: float) -> int:
        """Where the stretch of periods starting at k ends (exclusive): the period of the
        next event at ``due`` s, at least k + 1, at most the run's end."""
        return min(max(first_due_step(due, self.dt), k + 1), self.n_steps)

    def check_due(self, k: int) -> bool:
        """Whether the bounds are to be checked now, k periods done (and count it)."""
        if not self.check or not (k >= self.next_check or k == self.n_steps):
            return False
        self.next_check = k + self.check_every
        return True

    def report_due(self, k: int) -> bool:
        """Whether progress is to be reported now, k periods done (and count it)."""
        if k < self.next_report:
            return False
        self.next_report = (k // self.report_every + 1) * self.report_every
        return True
