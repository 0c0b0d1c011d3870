"""Drawing ``figure.png`` in a helper process, beside the run.

matplotlib costs a run about 0.5 s to import and 0.4-0.9 s to draw the eight panels, all of it
holding the interpreter's lock, at the end of the run, when nothing else is left to overlap
with. A figure process is a plain interpreter (``python -m wmrlab.experiments.processes.figure``)
started when the run starts: it imports matplotlib on the other core while the run sets up and
simulates, then draws the panels it is sent while the run writes its other outputs. The figure
is drawn by the same code (:func:`wmrlab.experiments.outputs.figures.plot_panels`) from the same
data, so the PNG is byte-identical to one drawn in the run's own process.

The process is kept for the next figure of the same command (``wmrlab compare`` draws many)
and ends when its pipe closes, that is when the command's process exits. Wherever it cannot
be used (it failed to start, died, or this is not a POSIX system) the figure is drawn in the
run's process, as before. Ctrl-C is the run's to handle: the figure process ignores it, and
:func:`abort` stops it before the run removes its staging folder.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import threading
from pathlib import Path

from wmrlab.experiments.processes.base import keep_started, picklable, serve_piped, stop_piped
from wmrlab.experiments.sim import spill

_LOCK = threading.Lock()
_PROCESS: list[subprocess.Popen] = []  # at most one


def start() -> None:
    """Have a figure process importing matplotlib in the background (no-op if one runs)."""
    keep_started(_PROCESS, _LOCK, "wmrlab.experiments.processes.figure")


class Pending:
    """A figure being drawn: :meth:`wait` returns once ``path`` is written."""

    def __init__(self, args: tuple, proc: subprocess.Popen | None):
        self._args = args
        self._proc = proc

    def wait(self) -> None:
        """Wait for the figure process's answer; draw here if it failed or is gone. An error
        of the drawing itself is raised here either way."""
        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                answer = pickle.load(proc.stdout)
            except (EOFError, OSError, pickle.UnpicklingError):
                answer = None
            if answer == "ok":
                return
            if isinstance(answer, BaseException):
                raise answer
            _forget(proc)
        _plot_here(*self._args)


def plot_panels_async(path: Path, curves, events, title: str, zoom_after) -> Pending:
    """Send the panels of ``plot_panels`` to the figure process (started by :func:`start`);
    without one, nothing is sent and :meth:`Pending.wait` draws them in this process."""
    # Absolute: the figure process keeps the working directory it was started in.
    args = (Path(os.path.abspath(path)), curves, events, title, zoom_after)
    with _LOCK:
        proc = _PROCESS[0] if _PROCESS and _PROCESS[0].poll() is None else None
    if proc is not None:
        try:
            # A spilled series goes by its file (wmrlab.experiments.sim.spill), not through the
            # pipe.
            spill.Pickler(proc.stdin, protocol=pickle.HIGHEST_PROTOCOL).dump(args)
            proc.stdin.flush()
        except (OSError, pickle.PicklingError):
            _forget(proc)
            proc = None
    return Pending(args, proc)


def plot_run_async(path: Path, result, run: int = 0) -> Pending:
    """:func:`wmrlab.experiments.outputs.figures.plot_run`, drawn by the figure process when one
    runs; call ``.wait()`` on the returned object."""
    from wmrlab.experiments.outputs.figures import run_panels

    return plot_panels_async(path, *run_panels(result, run))


def abort() -> None:
    """Stop the figure process now (a run interrupted or failed: it may be drawing into the
    staging folder that is about to be removed). The next :func:`start` starts a fresh one."""
    with _LOCK:
        procs, _PROCESS[:] = list(_PROCESS), []
    for proc in procs:
        stop_piped(proc)


def _forget(proc: subprocess.Popen) -> None:
    with _LOCK:
        if proc in _PROCESS:
            _PROCESS.remove(proc)
    stop_piped(proc)


def _plot_here(path, curves, events, title, zoom_after) -> None:
    from wmrlab.experiments.outputs.figures import plot_panels

    plot_panels(path, curves, events, title, zoom_after)


def _serve(inp, out) -> None:
    """The figure process: draw each request, answer "ok" or the exception, until EOF."""
    while True:
        try:
            args = pickle.load(inp)
        except (EOFError, OSError, pickle.UnpicklingError):
            return  # the run's process is gone (or closed the pipe): nothing more to draw
        try:
            _plot_here(*args)
            answer = "ok"
        except Exception as exc:  # noqa: BLE001  (sent back and raised in the run's process)
            answer = picklable(exc)
        try:
            pickle.dump(answer, out, protocol=pickle.HIGHEST_PROTOCOL)
            out.flush()
        except (OSError, pickle.PicklingError):
            return


if __name__ == "__main__":
    serve_piped(
        _serve,
        (  # what the first figure imports (no numba: control imports it only when used)
            "matplotlib.backends.backend_agg",
            "matplotlib.figure",
            "matplotlib.transforms",
            "wmrlab.control.trajectories",
            "wmrlab.experiments.outputs.figures",
        ),
    )
