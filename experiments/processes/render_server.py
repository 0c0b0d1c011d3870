"""The render process itself: ``python -m wmrlab.experiments.processes.render_server FD``.

It loads the rendering kernels, then serves one run after another over the socket ``FD``
(:class:`wmrlab.experiments.processes.render.RenderProcess` is the run's side) until the socket
closes.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import signal
import sys
from multiprocessing.connection import Connection
from multiprocessing.reduction import recv_handle

import numpy as np

from wmrlab.experiments.processes.base import picklable
from wmrlab.experiments.processes.render import _Slots


def _warm_up() -> None:
    """Load the compiled rendering kernels (numba's cache) before the first run arrives."""
    from wmrlab.sim_camera import Renderer, RobotSpec, Scene, constant_twist
    from wmrlab.vision.camera import default_camera

    renderer = Renderer(default_camera(160, 120), Scene(robots=(RobotSpec(),)))
    moving = constant_twist(np.array([[1.5, 1.25, 0.0]]), 0.5, 0.5)
    renderer.render(0.0, moving, np.random.default_rng(0))


def _serve(conn: Connection) -> None:
    """The render process: runs one after another, until the socket closes."""
    renderer = rng = slots = None
    n = 0
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError, pickle.UnpicklingError):
            # The loop's process is gone (a message it was sending when it ended, e.g. at
            # Ctrl-C, arrives cut off): nothing more to serve, and nothing to say.
            return
        if msg[0] == "run":
            _, renderer, rng, shape, count = msg
            fd = recv_handle(conn)
            slots = _Slots(fd, shape, count)
            os.close(fd)
            n = 0
        elif msg[0] == "end":
            slots.close()
            renderer = rng = slots = None
        else:
            _, t_mid, pose_at = msg
            slot = n % slots.count
            n += 1
            try:
                frame = renderer.render(t_mid, pose_at, rng)
            except Exception as exc:  # noqa: BLE001  (handed to the loop, which raises it)
                conn.send(("error", picklable(exc)))
                continue
            if frame.image is not None:
                slots.view(slot)[...] = frame.image
                frame = dataclasses.replace(frame, image=None)
            conn.send(("frame", frame))


if __name__ == "__main__":
    # Ctrl-C is the loop's to handle: it closes the socket, which ends this process.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _fd = int(sys.argv[1])
    _conn = Connection(_fd)
    try:
        from wmrlab.experiments.sim.precompile import compiles, warm_vision

        with compiles() as _c:
            _warm_up()
        if _c.count:  # an empty cache: compile the vision kernels here, beside the loop's
            warm_vision()
    except Exception:  # noqa: BLE001  (a warm-up only; the first run compiles instead)
        pass
    _serve(_conn)
