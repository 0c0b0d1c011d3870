"""Helper processes: one protocol, one pool, one stop, for every kind (render, video, figure).

A helper is a plain interpreter of this same installation, ``python -m
wmrlab.experiments.processes.helper KIND MODULE:CLASS FD``, started beside the command; nothing
of the command's process is forked (its threads and its ``__main__`` play no part). It serves
the service of its kind (:data:`SERVICES`): a class whose ``op_NAME`` methods are the requests
it takes. Its module is imported and its ``warm_up`` run as the helper starts, while the
command goes on importing and setting up.

The protocol, over a socket pair (:class:`multiprocessing.connection.Connection` framing):

- a request is ``(op, args, with_fd)``, pickled with :func:`dumps` (a spilled array goes by
  reference to its file: :mod:`wmrlab.experiments.sim.spill`); with ``with_fd`` a file
  descriptor follows it (the shared memory of :class:`FrameSlots`);
- every request gets exactly one answer, in order: ``("ok", value)`` or ``("error",
  exception)``, before which the service may send any number of ``("event", value)`` (the
  video's encoded packets). Requests can be sent ahead of their answers.

Images do not go through the socket: :class:`FrameSlots` is a ring of images in memory both
processes map, written by one side and read by the other between a request and its answer.

The lifecycle: :func:`start` has a helper of a kind importing in the background; :func:`take`
gives a session one (the one started, else a new one); :func:`give_back` keeps it for the
command's next session of the same kind; :func:`stop` kills every helper of a kind (a run that
failed, so that none writes into a folder about to be removed) or, without a kind, all of
them: ``wmrlab`` does so as each command ends, so no helper outlives it. A helper ignores
Ctrl-C (the command's to handle) and ends when its socket closes, that is when the command's
process exits, however it exits.

Where no helper can be started (not POSIX, a failure to start, inside a helper, or the kind
switched off: :func:`enabled`) the callers do the work in the command's own process, with the
same results.
"""

from __future__ import annotations

import importlib
import io
import mmap
import os
import pickle
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from multiprocessing.connection import Connection
from multiprocessing.reduction import recv_handle, send_handle

#: Each kind's service, as ``module:class``.
SERVICES = {
    "render": "wmrlab.experiments.processes.render_service:RenderService",
    "video": "wmrlab.experiments.processes.video:VideoService",
    "figure": "wmrlab.experiments.processes.figure:FigureService",
}
#: The speed and memory mechanisms that can be switched off, for measuring each one's effect
#: (``benchmarks/mechanisms.py``): the three helper kinds, the split of the first run's
#: compilation between the command and its render process, ending a command without the
#: interpreter's teardown, one H.264 encode for both overlay.mp4 and recording.rrd, a run's
#: long tables in scratch files (:mod:`wmrlab.experiments.sim.spill`) and glibc's fixed
#: mapping threshold (:func:`wmrlab.experiments.sim.spill.steady_heap`), and ``reproduce``'s
#: simulation of the runs that differ only in gains in one batch
#: (:func:`wmrlab.experiments.studies.reproduce.job_batches`).
MECHANISMS = (
    "render",
    "video",
    "figure",
    "split-compile",
    "fast-exit",
    "shared-encode",
    "spill",
    "steady-heap",
    "batched-reproduce",
    "local-blur",
    "busy-render-off",
)
#: Comma-separated names of :data:`MECHANISMS` to switch off, e.g. ``render,fast-exit``.
SWITCH_OFF = "WMRLAB_SWITCH_OFF"
#: Set in a helper's environment (to its kind): a helper starts no helpers of its own.
IN_HELPER = "WMRLAB_IN_HELPER"

_LOCK = threading.Lock()
_IDLE: dict[str, list[Helper]] = {}  # started ahead, or given back, per kind
_LIVE: list[Helper] = []  # every helper started and not yet stopped


def enabled(mechanism: str) -> bool:
    """Whether ``mechanism`` (one of :data:`MECHANISMS`) is on: not named in
    ``$WMRLAB_SWITCH_OFF``; a helper kind also needs POSIX and not to be inside a helper."""
    off = {m.strip() for m in os.environ.get(SWITCH_OFF, "").split(",")}
    if mechanism in off:
        return False
    if mechanism in SERVICES:
        posix = os.name == "posix" and hasattr(socket, "socketpair")
        return posix and not os.environ.get(IN_HELPER)
    return True


# -- the wire --------------------------------------------------------------------------------


def dumps(obj) -> bytes:
    """``obj`` pickled for a helper: spilled arrays by reference to their file."""
    from wmrlab.experiments.sim import spill

    buf = io.BytesIO()
    spill.Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()


def picklable(exc: BaseException) -> BaseException:
    """``exc``, or a RuntimeError with its type and text where it does not survive pickling
    (PyAV's errors, for one): what a helper sends back to be raised in the command."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001  (any failure to pickle or to rebuild it)
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


class HelperGone(RuntimeError):
    """The helper process ended (or its socket broke) before its answer."""


class Helper:
    """One helper process of ``kind`` and the command's end of its socket.

    :meth:`request` sends a request, :meth:`answer` returns the next answer's value (raising
    the service's exception for an error answer), handing each event before it to
    ``on_event``. One thread sends and one thread reads at a time (they may be two)."""

    def __init__(self, kind: str):
        ours, theirs = socket.socketpair()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", __name__, kind, SERVICES[kind], str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                env={**os.environ, IN_HELPER: kind},
                stdin=subprocess.DEVNULL,
                close_fds=True,
            )
        except BaseException:
            ours.close()
            raise
        finally:
            theirs.close()
        self.kind = kind
        self.conn = Connection(ours.detach())
        self.on_event = None
        self.clean = True  # every request answered: fit for another session

    def alive(self) -> bool:
        return self.proc.poll() is None

    def request(self, op: str, *args, fd: int | None = None) -> None:
        """Send request ``op(*args)`` (and the file descriptor ``fd``). Raises
        :class:`HelperGone` if the helper has ended."""
        self.clean = False
        try:
            self.conn.send_bytes(dumps((op, args, fd is not None)))
            if fd is not None:
                send_handle(self.conn, fd, self.proc.pid)
        except (OSError, ValueError) as exc:
            raise HelperGone(f"the {self.kind} process ended: {exc}") from None

    def answer(self):
        """The value of the next answer, the events before it handed to ``on_event``."""
        while True:
            try:
                kind, value = pickle.loads(self.conn.recv_bytes())
            except (EOFError, OSError, ValueError, pickle.UnpicklingError):
                raise HelperGone(f"the {self.kind} process ended unexpectedly") from None
            if kind == "event":
                if self.on_event is not None:
                    self.on_event(value)
                continue
            self.clean = True
            if kind == "error":
                raise value
            return value

    def kill(self) -> None:
        """Stop the process now, then close the socket. Killed first: a thread blocked on
        the socket fails at once instead of holding the close."""
        if self.alive():
            self.proc.kill()
        self.proc.wait()
        try:
            self.conn.close()
        except OSError:
            pass
        with _LOCK:
            if self in _LIVE:
                _LIVE.remove(self)


# -- the pool --------------------------------------------------------------------------------


def _spawn(kind: str) -> Helper | None:
    try:
        helper = Helper(kind)
    except OSError:
        return None
    with _LOCK:
        _LIVE.append(helper)
    return helper


def start(kind: str) -> None:
    """Have a helper of ``kind`` starting in the background (a no-op if one is idle, or if
    the kind is off)."""
    if not enabled(kind):
        return
    with _LOCK:
        idle = _IDLE.setdefault(kind, [])
        if any(h.alive() for h in idle):
            return
    helper = _spawn(kind)
    if helper is not None:
        with _LOCK:
            _IDLE[kind].append(helper)


def take(kind: str) -> Helper | None:
    """A helper of ``kind`` for one session: an idle one, else a new one; None where none
    can be started (the caller then does the work itself)."""
    if not enabled(kind):
        return None
    with _LOCK:
        idle = _IDLE.setdefault(kind, [])
        while idle:
            helper = idle.pop()
            if helper.alive():
                helper.on_event = None
                return helper
            dead = helper
            threading.Thread(target=dead.kill, daemon=True).start()
    return _spawn(kind)


def idle(kind: str) -> Helper | None:
    """The idle helper of ``kind`` started ahead, if any, without taking it."""
    with _LOCK:
        return next((h for h in _IDLE.get(kind, ()) if h.alive()), None)


def give_back(helper: Helper) -> None:
    """Keep ``helper`` for the command's next session of its kind, or stop it if its session
    broke off (a request left unanswered) or it has ended."""
    if not helper.clean or not helper.alive():
        helper.kill()
        return
    helper.on_event = None
    with _LOCK:
        _IDLE.setdefault(helper.kind, []).append(helper)


def stop(kind: str | None = None) -> None:
    """Kill every helper of ``kind`` (all kinds if None), idle or in a session."""
    with _LOCK:
        helpers = [h for h in _LIVE if kind is None or h.kind == kind]
        for k in [kind] if kind is not None else list(_IDLE):
            _IDLE[k] = [h for h in _IDLE.get(k, []) if h not in helpers]
    for helper in helpers:
        helper.kill()


# -- images in shared memory -----------------------------------------------------------------


def shared_memory(nbytes: int) -> int:
    """A file descriptor of ``nbytes`` of memory both processes can map."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("wmrlab-frames")
    else:
        with tempfile.TemporaryFile() as fh:  # unlinked: gone when both sides close it
            fd = os.dup(fh.fileno())
    os.ftruncate(fd, nbytes)
    return fd


class FrameSlots:
    """``count`` images of one shape (uint8) in shared memory: one side writes slot ``i``,
    sends a request or an answer naming it, the other reads it.

    Parameters
    ----------
    fd : int
        From :func:`shared_memory` (``count * prod(shape)`` bytes); it may be closed after.
    shape : tuple of int
        (H, W) or (H, W, 3).
    count : int
    """

    def __init__(self, fd: int, shape: tuple, count: int):
        import numpy as np  # here: the command's end imports this module, numpy or not

        self.shape = tuple(shape)
        self.count = count
        self.size = int(np.prod(shape))
        self._map = mmap.mmap(fd, self.size * count)

    @classmethod
    def create(cls, shape: tuple, count: int) -> tuple[FrameSlots, int]:
        """New slots and their file descriptor (for the other side; close it once sent)."""
        import numpy as np

        fd = shared_memory(int(np.prod(shape)) * count)
        try:
            return cls(fd, shape, count), fd
        except BaseException:
            os.close(fd)
            raise

    def view(self, i: int):
        """Slot ``i`` (modulo the count) as an array of ``shape`` over the shared memory."""
        import numpy as np

        a = np.frombuffer(self._map, np.uint8, count=self.size, offset=(i % self.count) * self.size)
        return a.reshape(self.shape)

    def close(self) -> None:
        try:
            self._map.close()
        except BufferError:  # a view is still referenced (an error's traceback): the
            pass  # mapping goes when it does


# -- the helper's side -----------------------------------------------------------------------


def serve(kind: str, service_path: str, conn: Connection) -> None:
    """A helper's life: its service (``module:class``) made and warmed up, then its requests
    answered in order until the socket closes."""

    def send(kind_, value) -> None:
        conn.send_bytes(dumps((kind_, value)))

    module, name = service_path.split(":")
    service = getattr(importlib.import_module(module), name)(lambda value: send("event", value))
    try:
        service.warm_up()
    except Exception:  # noqa: BLE001  (a warm-up only: the first request does the work)
        pass
    while True:
        try:
            op, args, with_fd = pickle.loads(conn.recv_bytes())
            if with_fd:
                args = (*args, recv_handle(conn))
        except (EOFError, OSError, ValueError, pickle.UnpicklingError):
            # The command's process is gone (a request it was sending when it ended, e.g. at
            # Ctrl-C, arrives cut off): nothing more to serve, and no one to tell.
            return
        try:
            value = getattr(service, f"op_{op}")(*args)
            answer = ("ok", value)
        except Exception as exc:  # noqa: BLE001  (answered: raised in the command's process)
            answer = ("error", picklable(exc))
        try:
            send(*answer)
        except (OSError, ValueError):
            return  # the socket is gone
        except Exception as exc:  # noqa: BLE001  (an answer that does not pickle)
            send("error", RuntimeError(f"the {kind} process could not send its answer: {exc}"))


if __name__ == "__main__":
    # Ctrl-C is the command's to handle: it stops its helpers, or its exit closes the socket.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _kind, _service, _fd = sys.argv[1], sys.argv[2], int(sys.argv[3])
    _conn = Connection(_fd)
    sys.stdout = sys.stderr  # nothing of ours is printed on the command's standard output
    serve(_kind, _service, _conn)
