"""The compiled kernels' first run: said once, and shared between the two processes of a run.

numba compiles each kernel the first time it is called and keeps the machine code in its cache
(``__pycache__/*.nbi, *.nbc`` beside the sources, or under ``NUMBA_CACHE_DIR``); every later
process loads it from there in a fraction of a second. The first run after an install (or after
editing a kernel) pays the compilation:

- :func:`announce_compiling` prints one line the moment the first kernel starts compiling
  (numba's ``numba:compile`` event, which fires on a cache miss only: a run whose kernels are
  all cached prints nothing and pays nothing for the check);
- :func:`warm_vision` compiles the vision step's kernels in the render process while the loop's
  process compiles the loop's, so the two halves are compiled on the two cores at once; the
  loop's process then finds them in the cache when its first frame arrives (if it gets there
  first, it compiles them itself, as before).
"""

from __future__ import annotations

import sys
import threading

#: What the first run prints before it compiles. The time is that of a quiet 2-core machine.
COMPILING_LINE = (
    "wmrlab: compiling the simulation kernels once (about 10-30 s); later runs "
    "load them from the cache in a fraction of a second"
)

_announced = threading.Event()
_installed: list = []


def announce_compiling(line: str = COMPILING_LINE) -> None:
    """Print ``line`` on stderr when numba first compiles a kernel in this process, once.

    Idempotent; the listener stays registered for the life of the process (it costs nothing
    while nothing compiles)."""
    if _installed:
        return
    from numba.core import event

    class _FirstCompile(event.Listener):
        def on_start(self, ev):
            if not _announced.is_set():
                _announced.set()
                _write_line(line)

        def on_end(self, ev):
            pass

    listener = _FirstCompile()
    event.register("numba:compile", listener)
    _installed.append(listener)


def _write_line(line: str) -> None:
    tqdm = sys.modules.get("tqdm")
    try:
        if tqdm is not None:
            tqdm.tqdm.write(line, file=sys.stderr)  # clears a progress bar first
        else:
            print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):  # stderr closed: the line is a courtesy
        pass


class compiles:
    """``with compiles() as c: ...`` then ``c.count``: kernels numba compiled (cache misses)
    in this thread's block."""

    def __enter__(self):
        from numba.core import event

        self.count = 0
        outer = self

        class _Count(event.Listener):
            def on_start(self, ev):
                outer.count += 1

            def on_end(self, ev):
                pass

        self._listener = _Count()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc):
        from numba.core import event

        event.unregister("numba:compile", self._listener)
        return False


def warm_vision(frames: int = 4) -> None:
    """Run the default experiment's vision step on a few rendered frames: compiles (or loads)
    every kernel the loop's process calls per frame (detection, pose, tracker, projection).

    The first frame is a full-image search, the next ones the tracker's region of interest, as
    in a run. Computation only; nothing is written but numba's cache.
    """
    import numpy as np

    from experiments import vision_setup
    from experiments.scenario import get_scenario
    from sim_camera import constant_twist

    scenario = get_scenario("field-round-rectangle")
    # The renderer and tracker only: the whole sensing stage would start a render process,
    # and this runs in one (a render process starting render processes, each compiling
    # again where numba cannot cache, would never end).
    renderer, tracker = vision_setup.parts(scenario)
    x, y, theta = scenario.start
    motion = constant_twist(np.array([[x, y, theta]]), 0.5, 0.2)
    rng = np.random.default_rng(0)
    dt = 1.0 / renderer.camera.fps
    for i in range(frames):
        frame = renderer.render(i * dt, motion, rng)
        tracker.process(frame.image, i * dt)
    # Kernels the loop's process meets only once the first frames are in, so here rather than
    # there (the loop's process is compiling its step meanwhile): the edge refinement's line
    # consensus (frames with motion blur) and the host's kinematic law, for a run's argument
    # types.
    from control import kanayama_command
    from vision.robust import _consensus_lines

    _consensus_lines(np.full((4, 8, 2), np.nan), 1.0, 4)
    kanayama_command(np.zeros((1, 3)), np.zeros((1, 2)), np.zeros(7), 1.0, 1.0, 1.0, True)
