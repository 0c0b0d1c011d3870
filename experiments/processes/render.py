"""Rendering camera frames in a separate process, beside the loop.

The closed loop's two heavy per-frame stages are rendering a frame (:mod:`sim_camera`) and
the vision step on it (:mod:`vision`). Both are partly Python, so in two threads of one
process they contend for the GIL; in a render process, rendering runs on the second core
while the loop's process runs vision and the control loop. The render process owns the
camera's random generator and renders frames strictly in request order, so its images are
byte-identical to rendering in the loop's process with the same generator
(``tests/experiments/test_render_worker.py``).

Render processes are plain interpreters (``python -m wmrlab.experiments.processes.render``) that
import the rendering code, load its compiled kernels and then serve one run after another
over a socket. They are kept in a small pool, so only a process's first run pays for the
interpreter's start; ``wmrlab`` starts one as it starts (:func:`start_server`), while it is
still importing and setting up. Nothing of the loop's process is forked (its threads and
its ``__main__`` play no part) and a render process ends when its socket closes, that is
when the loop's process exits. Where this is not available (no POSIX sockets) the loop
renders in its own worker thread instead (:func:`available`).

:class:`TrueTrajectory` is the picklable ``pose_at`` sent with each request: the true plant
states of the periods around the frame's exposure, linearly interpolated.
"""

from __future__ import annotations

import dataclasses
import math
import mmap
import os
import socket
import subprocess
import sys
import tempfile
import threading
from multiprocessing.connection import Connection
from multiprocessing.reduction import send_handle

import numpy as np

from wmrlab.experiments.processes.base import helper_env

_POOL: list[_Server] = []  # idle render processes
_POOL_LOCK = threading.Lock()


#: Set in a render process's environment: a render process never starts render processes
#: of its own (its warm-up builds a renderer and a tracker, and anything that would start
#: one there renders in its own thread instead).
IN_RENDER_PROCESS = "WMRLAB_IN_RENDER_PROCESS"
#: The render process's module (run with ``python -m``).
SERVER_MODULE = "wmrlab.experiments.processes.render_server"


def available() -> bool:
    """Whether frames can be rendered in a render process here: on this platform, and not
    from inside a render process."""
    return (
        os.name == "posix"
        and hasattr(socket, "socketpair")
        and os.environ.get(IN_RENDER_PROCESS) != "1"
    )


class TrueTrajectory:
    """``pose_at(times) -> (T, 1, 3)``: the true posture between recorded controller periods.

    The same interpolation as over the whole history: period ``floor(t / dt)`` to the next,
    times clipped to [0, k dt].

    Parameters
    ----------
    rows : ndarray of shape (k - j0 + 1, 3)
        True (x, y, theta) of periods j0..k.
    j0, k : int
        First and last period held.
    dt : float
        Controller period, s.
    """

    def __init__(self, rows: np.ndarray, j0: int, k: int, dt: float):
        self.rows = rows
        self.j0 = j0
        self.k = k
        self.dt = dt

    @classmethod
    def from_history(cls, history: np.ndarray, t_first: float, k: int, dt: float):
        """Periods of ``history`` (T + 1, N, 5; first run) from before ``t_first`` (s) to k."""
        j0 = min(max(int(math.floor(t_first / dt)) - 1, 0), max(k - 1, 0))
        return cls(history[j0 : k + 1, 0, :3].copy(), j0, k, dt)

    def __call__(self, times) -> np.ndarray:
        k = self.k
        s = np.clip(np.asarray(times, dtype=float) / self.dt, 0.0, k)
        i0 = np.minimum(np.floor(s).astype(int), max(k - 1, 0))
        if i0.size and int(i0.min()) < self.j0:
            raise ValueError(
                f"pose asked for t = {float(np.min(times))} s, before the "
                f"periods held (from {self.j0 * self.dt} s)"
            )
        w = (s - i0)[:, None]
        q0 = self.rows[i0 - self.j0]
        q1 = self.rows[np.minimum(i0 + 1, k) - self.j0]
        return (q0 + w * (q1 - q0))[:, None, :]


class _Server:
    """One render process and the loop's end of its socket."""

    def __init__(self):
        ours, theirs = socket.socketpair()
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "wmrlab.experiments.processes.render_server",
                str(theirs.fileno()),
            ],
            pass_fds=(theirs.fileno(),),
            env={**helper_env(), IN_RENDER_PROCESS: "1"},
            stdin=subprocess.DEVNULL,
            close_fds=True,
        )
        theirs.close()
        self.conn = Connection(ours.detach())

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        self.conn.close()
        if self.alive():
            self.proc.kill()
        self.proc.wait()


def _acquire() -> _Server:
    with _POOL_LOCK:
        while _POOL:
            server = _POOL.pop()
            if server.alive():
                return server
            server.kill()
    return _Server()


def start_server() -> None:
    """Have an idle render process starting in the background (no-op if one exists)."""
    if not available():
        return
    with _POOL_LOCK:
        if any(s.alive() for s in _POOL):
            return
    server = _Server()
    with _POOL_LOCK:
        _POOL.append(server)


def shutdown_pool() -> None:
    """Stop the idle render processes (the next run starts a fresh one)."""
    with _POOL_LOCK:
        servers, _POOL[:] = list(_POOL), []
    for server in servers:
        server.kill()


#: Frames a render process may have in flight (rendered or being rendered, not yet taken).
SLOTS = 4


def _frame_buffer(nbytes: int) -> int:
    """A file descriptor of ``nbytes`` of memory both processes can map."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("wmrlab-frames")
    else:
        with tempfile.TemporaryFile() as fh:  # unlinked: gone when both sides close it
            fd = os.dup(fh.fileno())
    os.ftruncate(fd, nbytes)
    return fd


class _Slots:
    """``SLOTS`` images of one shape in shared memory (the pixels do not go through the
    socket: the render process writes a slot, the loop copies it out)."""

    def __init__(self, fd: int, shape: tuple, count: int):
        self.shape = shape
        self.size = int(np.prod(shape))
        self.map = mmap.mmap(fd, self.size * count)
        self.count = count

    def view(self, i: int) -> np.ndarray:
        a = np.frombuffer(self.map, dtype=np.uint8, count=self.size, offset=i * self.size)
        return a.reshape(self.shape)

    def close(self) -> None:
        try:
            self.map.close()
        except BufferError:  # a view is still referenced (an error's traceback): the
            pass  # mapping goes when it does


class RenderProcess:
    """A renderer and its random generator, serving one run in a render process.

    :meth:`submit` queues a frame (it waits only when ``SLOTS`` frames are in flight);
    :meth:`receive` returns the frames in the order submitted. The generator belongs to the
    render process from then on: do not draw from it here. :meth:`close` hands the process
    back to the pool.

    The renderer (about 14 MB pickled for a 720 x 480 camera: its ray tables) is handed over
    on a background thread: the render process reads it only once it has imported the
    rendering code and loaded its kernels, and meanwhile the loop's process goes on setting
    up the run (and loading its own compiled kernels). The first :meth:`submit` waits for the
    hand-over.
    """

    def __init__(self, renderer, rng: np.random.Generator):
        cam = renderer.camera
        shape = (cam.height, cam.width) + ((3,) if renderer.sensor.channels == 3 else ())
        fd = _frame_buffer(int(np.prod(shape)) * SLOTS)
        try:
            self._slots = _Slots(fd, shape, SLOTS)
            self._server = _acquire()
        except BaseException:
            os.close(fd)
            raise
        self._free = threading.Semaphore(SLOTS)
        self._submitted = 0
        self._received = 0
        self._start_error: BaseException | None = None
        self._starter = threading.Thread(
            target=self._start,
            args=(renderer, rng, fd, shape),
            name="wmrlab-render-start",
            daemon=True,
        )
        self._starter.start()

    def _start(self, renderer, rng, fd, shape) -> None:
        """Send the run to the render process (on the starter thread); an idle process that
        died meanwhile is replaced by a fresh one."""
        try:
            try:
                self._send_run(renderer, rng, fd, shape)
            except OSError:
                self._server.kill()
                self._server = _Server()
                self._send_run(renderer, rng, fd, shape)
        except BaseException as exc:  # noqa: BLE001  (re-raised by submit on the loop's thread)
            self._start_error = exc
        finally:
            os.close(fd)

    def _send_run(self, renderer, rng, fd, shape) -> None:
        conn = self._server.conn
        conn.send(("run", renderer, rng, shape, SLOTS))
        send_handle(conn, fd, self._server.proc.pid)

    def _started(self) -> None:
        """Wait for the hand-over of the run; re-raise its error."""
        if self._starter is not None:
            self._starter.join()
            self._starter = None
        if self._start_error is not None:
            raise self._start_error

    def submit(self, t_mid: float, pose_at: TrueTrajectory) -> None:
        self._started()
        self._free.acquire()
        self._submitted += 1  # first: a send broken off leaves the counts unequal (see close)
        self._server.conn.send(("frame", t_mid, pose_at))

    def receive(self):
        """The next frame (a :class:`wmrlab.sim_camera.Frame`); re-raises the render errors."""
        try:
            kind, payload = self._server.conn.recv()
        except (EOFError, OSError):
            raise RuntimeError("the render process ended unexpectedly") from None
        slot = self._received % SLOTS
        self._received += 1
        try:
            if kind == "error":
                raise payload
            if payload.dropped:
                return payload
            return dataclasses.replace(payload, image=self._slots.view(slot).copy())
        finally:
            self._free.release()

    def close(self) -> None:
        """End the run: the process goes back to the pool (or is stopped if the run broke
        off with frames in flight). Idempotent."""
        if self._server is None:
            return
        if self._starter is not None:
            self._starter.join()
            self._starter = None
        server, self._server = self._server, None
        self._slots.close()
        if self._received != self._submitted or self._start_error is not None or not server.alive():
            server.kill()
            return
        try:
            server.conn.send(("end",))
        except OSError:
            server.kill()
            return
        with _POOL_LOCK:
            _POOL.append(server)
