"""Run the frame consumers (video, recording) on a worker thread while the loop goes on.

Encoding (libx264, SVT-AV1) and drawing release the GIL, so on a multi-core machine the
outputs cost little wall time on top of the simulation. Frames are handed over in order through
a bounded queue (the loop waits when the worker falls behind); the first exception raised by an
output is re-raised in the caller by :meth:`close`.
"""

from __future__ import annotations

import dataclasses
import queue
import threading

_STOP = object()


class BackgroundObservers:
    """Wraps observers with ``on_frame(record, series)``; call :meth:`close` at the end."""

    def __init__(self, observers, maxsize: int = 16):
        self.observers = list(observers)
        self._queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="wmrlab-outputs", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._error is not None:
                continue  # drain after a failure
            record, series = item
            try:
                for ob in self.observers:
                    ob.on_frame(record, series)
            except BaseException as exc:  # re-raised in close()
                self._error = exc

    def on_frame(self, record, series) -> None:
        # A shallow copy: the sensing stage may drop the image from its own record later.
        # Rows of the time series before this frame are final, so a view of them is stable.
        self._queue.put((dataclasses.replace(record), series))

    def close(self) -> None:
        self._queue.put(_STOP)
        self._thread.join()
        if self._error is not None:
            raise self._error
