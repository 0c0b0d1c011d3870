"""Drawing and encoding ``overlay.mp4`` in a helper process, beside the run.

The overlay's drawing is a few dozen small OpenCV and numpy calls a frame, each taking and
giving back the interpreter's lock. In the run's process they cut into the vision thread and
the loop, which wait for that lock between their compiled parts: measured on the default 60 s
run, the run with all outputs took 12.5 s with the drawing left out against 17.0 s with it,
far more than the drawing's own 1 ms a frame. A video process (``python -m
wmrlab.experiments.processes.video``) draws and encodes instead; the run's process only hands it
each frame (its image, the vision step's results and the time-series row of the frame) through a
pipe, and gets the encoded packets back for the Rerun recording. The frames are drawn and
encoded by the same code (:class:`wmrlab.experiments.outputs.video.OverlayVideo`) from the same
data, so the file is byte-identical to one written in the run's process.

:func:`start` has a process importing OpenCV and PyAV before the run needs it; :class:`VideoProcess`
is the observer the run uses, with :class:`~wmrlab.experiments.outputs.video.OverlayVideo`'s
``on_frame`` / ``close``. Where no process can be started (not POSIX, or it failed) the run
writes the video itself, as before. The process ignores Ctrl-C (the run's to handle:
:meth:`VideoProcess.abort` stops it before the run removes its staging folder) and ends when
its pipe closes, that is when the run's process exits.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import threading

from wmrlab.experiments.processes.base import (
    keep_started,
    picklable,
    serve_piped,
    spawn_piped,
    stop_piped,
)

_MODULE = "wmrlab.experiments.processes.video"
_LOCK = threading.Lock()
_IDLE: list[subprocess.Popen] = []  # at most one process started ahead of its run


def start() -> None:
    """Have a video process importing in the background (no-op if one is waiting)."""
    keep_started(_IDLE, _LOCK, _MODULE)


def _take() -> subprocess.Popen | None:
    """The waiting process (started by :func:`start`), else a new one; None if none starts."""
    with _LOCK:
        procs, _IDLE[:] = list(_IDLE), []
    for proc in procs:
        if proc.poll() is None:
            return proc
        stop_piped(proc)
    return spawn_piped(_MODULE)


def shutdown() -> None:
    """Stop a process started ahead of a run that will not use it."""
    with _LOCK:
        procs, _IDLE[:] = list(_IDLE), []
    for proc in procs:
        stop_piped(proc)


class VideoProcess:
    """``overlay.mp4`` written by a video process: the observer interface of
    :class:`~wmrlab.experiments.outputs.video.OverlayVideo` (``on_frame(record, series)``, then
    :meth:`close`), with the same arguments. ``packet_sink`` is called on this process's
    reader thread, in order, with each encoded frame; :meth:`close` returns once the file is
    complete and every packet has reached the sink, and raises an error of the video process.

    Construct with :func:`open_video`, which falls back to an in-process ``OverlayVideo``.
    """

    def __init__(self, proc: subprocess.Popen, kwargs: dict, packet_sink=None):
        self._proc = proc
        self._sink = packet_sink
        self._error: BaseException | None = None
        self._closed = threading.Event()
        self._reader = threading.Thread(target=self._read, name="wmrlab-video-read", daemon=True)
        self._reader.start()
        self._send(("open", kwargs))

    def _send(self, msg) -> None:
        try:
            pickle.dump(msg, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        except (OSError, ValueError) as exc:  # the process ended: its reason comes first
            self._closed.wait(timeout=10.0)  # the reader takes in its last answer
            stop_piped(self._proc)
            raise self._error or RuntimeError(f"the video process ended: {exc}") from None

    def _read(self) -> None:
        try:
            while True:
                msg = pickle.load(self._proc.stdout)
                if msg[0] == "packet":
                    if self._sink is not None:
                        self._sink(*msg[1:])
                elif msg[0] == "error":
                    self._error = msg[1]
                elif msg[0] == "closed":
                    return
        except (EOFError, OSError, ValueError, pickle.UnpicklingError) as exc:
            if self._error is None:
                self._error = RuntimeError(f"the video process ended before the video: {exc}")
        except BaseException as exc:  # noqa: BLE001  (the sink's; raised by close())
            self._error = exc
        finally:
            self._closed.set()

    def on_frame(self, fr, series) -> None:
        if self._error is not None:
            self.abort()  # the process has ended, or is ending
            raise self._error
        if fr.image is None:
            return  # dropped frame: nothing reached the host, nothing to show
        self._send(("frame", fr, series[-1] if len(series) else None))

    def close(self) -> None:
        """Finish the video (the process encodes what it was sent, writes the file, ends)."""
        try:
            if self._error is None:
                self._send(("close",))
                self._proc.stdin.flush()
        except BaseException:
            self.abort()
            raise
        self._closed.wait()
        self._reader.join()
        stop_piped(self._proc)
        if self._error is not None:
            raise self._error

    def abort(self) -> None:
        """Stop the process now (the run failed or was interrupted); nothing is finished."""
        stop_piped(self._proc)
        self._closed.wait()


def open_video(path, camera, reference_xy, marker_height, label, adaptive_gains, packet_sink):
    """``overlay.mp4``'s observer: a :class:`VideoProcess` where one can be started, else an
    in-process :class:`~wmrlab.experiments.outputs.video.OverlayVideo` (the same file)."""
    kwargs = dict(
        path=os.path.abspath(path),
        camera=camera,
        reference_xy=reference_xy,
        marker_height=marker_height,
        label=label,
        adaptive_gains=adaptive_gains,
    )
    proc = _take()
    if proc is not None:
        try:
            return VideoProcess(proc, kwargs, packet_sink)
        except (OSError, RuntimeError):
            stop_piped(proc)
    from wmrlab.experiments.outputs.video import OverlayVideo

    return OverlayVideo(packet_sink=packet_sink, **kwargs)


def _serve(inp, out) -> None:
    """The video process: one video, then end."""

    def answer(msg) -> None:
        pickle.dump(msg, out, protocol=pickle.HIGHEST_PROTOCOL)

    video = None
    while True:
        try:
            msg = pickle.load(inp)
        except (EOFError, OSError, pickle.UnpicklingError):
            return  # the run's process is gone: nothing more to write, and no one to tell
        try:
            if msg[0] == "open":
                from wmrlab.experiments.outputs.video import OverlayVideo

                video = OverlayVideo(
                    packet_sink=lambda t, sample, key: answer(("packet", t, sample, key)),
                    **msg[1],
                )
            elif msg[0] == "frame":
                _, fr, row = msg
                video.on_frame(fr, [] if row is None else [row])
            elif msg[0] == "close":
                video.close()
                answer(("closed",))
                out.flush()
                return
        except Exception as exc:  # noqa: BLE001  (sent to the run's process, which raises it)
            try:
                answer(("error", picklable(exc)))
                answer(("closed",))
                out.flush()
            except (OSError, pickle.PicklingError):
                pass
            return


if __name__ == "__main__":
    serve_piped(_serve, ("wmrlab.experiments.outputs.video",))  # what the first frame needs
