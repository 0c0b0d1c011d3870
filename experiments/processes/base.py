"""What every helper process of a run shares: its environment, the pipes, start and stop.

A helper process is a plain interpreter (``python -m MODULE``) of this same installation,
started beside the run; nothing of the run's process is forked.
"""

from __future__ import annotations

import importlib
import os
import pickle
import signal
import subprocess
import sys
import threading


def helper_env() -> dict:
    """The environment of a helper interpreter (render, figure or video process): this one's. The
    helper runs this same interpreter, so it imports this same installation of wmrlab."""
    return dict(os.environ)


def picklable(exc: BaseException) -> BaseException:
    """``exc``, or a RuntimeError with its type and text where it does not survive pickling
    (PyAV's errors, for one): what a helper process sends back to be raised in the run."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001  (any failure to pickle or to rebuild it)
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


def spawn_piped(module: str) -> subprocess.Popen | None:
    """A helper interpreter ``python -m module`` (figure or video process) with pipes on its
    standard input and output, in :func:`helper_env`; None if it cannot be started, or off
    POSIX (the helpers' pipes and signal handling are written for it)."""
    if os.name != "posix":
        return None
    try:
        return subprocess.Popen(
            [sys.executable, "-m", module],
            env=helper_env(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            close_fds=True,
        )
    except OSError:
        return None


def serve_piped(serve, preload: tuple[str, ...]) -> None:
    """The ``__main__`` of a helper of :func:`spawn_piped`: Ctrl-C ignored (it is the run's to
    handle, and the run stops its helpers), standard output kept for the answers alone, the
    modules in ``preload`` imported (what the first request needs, loaded while the run goes
    on), then ``serve(requests, answers)`` on the two pipes. A failed import is left to the
    first request, which raises it and answers it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but answers on the pipe
    try:
        for module in preload:
            importlib.import_module(module)
    except Exception:  # noqa: BLE001  (raised again, and answered, by the first request)
        pass
    serve(inp, out)


def keep_started(slot: list, lock: threading.Lock, module: str) -> None:
    """Have ``slot`` (a list of at most one process) hold a running helper of
    :func:`spawn_piped` for ``module``, importing in the background; a no-op while it does."""
    with lock:
        if slot and slot[0].poll() is None:
            return
        slot.clear()
        proc = spawn_piped(module)
        if proc is not None:
            slot.append(proc)


def stop_piped(proc: subprocess.Popen) -> None:
    """Stop a helper of :func:`spawn_piped` now, then close its pipes. Killed first: a thread
    blocked writing to its pipe holds the stream's lock, and closing the stream would wait for
    it; the kill makes that write fail at once."""
    if proc.poll() is None:
        proc.kill()
    proc.wait()
    for stream in (proc.stdin, proc.stdout):
        try:
            stream.close()
        except (OSError, ValueError):
            pass
