"""The local Dask cluster of the commands that run jobs in parallel (``sweep``, ``reproduce``).

- Bounded: at most :data:`MAX_WORKERS_PER_CORE` worker processes per core (:func:`check_workers`),
  so that a typo (``--workers 100000``) is refused before anything starts.
- Out of Ctrl-C's reach: the cluster is built from a thread that blocks SIGINT, so its event
  loop thread and every process it spawns (the worker processes, and theirs) inherit the
  blocked signal (the mask survives ``fork`` and ``exec``). A Ctrl-C at the terminal, which
  reaches the whole process group, is acted on by this process alone; its workers do not die
  with tracebacks of their own. The main thread never blocks it: a signal during the cluster's
  start is acted on at once.
- Stopped at once by an interrupt: on an exception (Ctrl-C, SIGTERM, an error) the cluster's
  processes are killed (SIGKILL: their work is being thrown away; nothing they write outlives
  the command's staging), Dask's logging is silenced (the scheduler would log every
  outstanding task as its client goes), and the cluster objects are closed in the background
  for at most :data:`CLOSE_TIMEOUT` s. On a normal exit the cluster is closed as Dask does,
  its workers' logging off first (their heartbeats can find the scheduler gone meanwhile).

Processes are found as descendants of this process (``/proc/PID/task/*/children``, Linux);
elsewhere only the cluster's own worker processes are known and stopped.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from wmrlab.experiments.errors import ScenarioError

#: Local worker processes per core at most (each is a Python process of its own with numba and
#: OpenCV loaded, a few hundred MB; more than a few per core only adds memory and start-up).
MAX_WORKERS_PER_CORE = 4
#: Seconds Dask is given for a remote cancel, and the local cluster's objects to close after
#: an interrupt (in the background: their processes are gone by then).
CLOSE_TIMEOUT = 3.0
#: Seconds the command waits for that close before it goes on ending.
CLOSE_WAIT = 0.5
#: Seconds a cluster interrupted while it starts is given to fail (its workers are killed as
#: they appear) before the command goes on ending.
START_GIVE_UP = 10.0


def max_workers() -> int:
    """The largest number of local workers accepted on this machine."""
    return MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)


def check_workers(n: int | None, flag: str = "--workers") -> int:
    """``n`` (default: one per core) if it is within :func:`max_workers`, else a
    ScenarioError naming the bound."""
    cores = os.cpu_count() or 1
    if n is None:
        return cores
    if n > max_workers():
        raise ScenarioError(
            f"{flag} {n} is out of range, expected at most {max_workers()} "
            f"({MAX_WORKERS_PER_CORE} per core, {cores} cores here)"
        )
    return n


def worker_env(workers: int) -> dict[str, str]:
    """Environment variables of the local cluster's workers: with as many workers as cores
    (none free), the camera runs they run render in their own process, without a render
    helper (``WMRLAB_SWITCH_OFF`` gains ``render``). The render process gains wall time only
    on a free core; where every core runs a worker it only adds its hand-over's CPU (a pair of
    concurrent 60 s field runs: about 12 % of their CPU and wall time,
    ``benchmarks/mechanisms.py --only busy-render-off``). Switched off (the helper kept) by
    ``WMRLAB_SWITCH_OFF=busy-render-off``."""
    from wmrlab.experiments.processes.helper import SWITCH_OFF, enabled

    if workers < (os.cpu_count() or 1) or not enabled("busy-render-off"):
        return {}
    off = [m for m in os.environ.get(SWITCH_OFF, "").split(",") if m.strip()]
    return {SWITCH_OFF: ",".join([*off, "render"])}


# -- processes -------------------------------------------------------------------------------


def descendants(pid: int | None = None) -> set[int]:
    """The process ids below ``pid`` (default: this process), found in /proc; empty where
    there is no /proc."""
    pid = os.getpid() if pid is None else pid
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = list(Path(f"/proc/{p}/task").glob("*"))
        except OSError:  # the process ended while we looked
            continue
        for task in tasks:
            try:
                kids = (task / "children").read_text().split()
            except OSError:
                continue
            for k in map(int, kids):
                if k not in out:
                    out.add(k)
                    todo.append(k)
    return out


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except OSError:
            return False
        return True
    return state not in ("Z", "X")


def kill_all(pids, wait: float = 5.0) -> None:
    """SIGKILL ``pids`` and wait up to ``wait`` s for them to be gone (or zombies: a loaded
    machine can take a while to tear a large process down)."""
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + wait
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.01)


def kill_new_processes(before: set[int], extra=(), rounds: int = 5) -> set[int]:
    """Kill every descendant of this process not in ``before`` (and the pids of ``extra``),
    scanning again until none appears (a process spawned meanwhile); returns those killed."""
    killed: set[int] = set()
    keep = set(before) | resource_tracker_pids()
    for _ in range(rounds):
        new = (descendants() | set(extra)) - keep - killed
        new = {p for p in new if alive(p)}
        if not new:
            break
        kill_all(new)
        killed |= new
        time.sleep(0.02)
    return killed


def resource_tracker_pids() -> set[int]:
    """The multiprocessing resource tracker of this process, if it runs: it is not killed
    with the cluster (it removes what the processes it tracked left behind); the CLI stops it
    last, as multiprocessing does."""
    tracker = sys.modules.get("multiprocessing.resource_tracker")
    pid = getattr(getattr(tracker, "_resource_tracker", None), "_pid", None)
    return set() if pid is None else {pid}


@contextlib.contextmanager
def dask_quiet():
    """Dask's (and its event loops') logging off for the duration: what it says while its
    cluster is torn down after an interrupt (comms closed, tasks outstanding) is not news."""
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    previous = [(lg, lg.level, lg.disabled) for lg in loggers]
    for lg in loggers:
        lg.disabled = True
    try:
        yield
    finally:
        for lg, level, disabled in previous:
            lg.setLevel(level)
            lg.disabled = disabled


# -- the cluster -----------------------------------------------------------------------------


def _start_blocked(build, holder: dict):
    """``build()`` in a thread that blocks SIGINT (see the module docstring); the main thread
    waits for it in short joins, so that a signal interrupts the wait at once. The thread is
    ``holder["thread"]``."""
    result: dict = {}

    def target():
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            result["value"] = build()
        except BaseException as exc:  # noqa: BLE001  (re-raised in the main thread)
            result["error"] = exc

    thread = holder["thread"] = threading.Thread(
        target=target, name="wmrlab-cluster-start", daemon=True
    )
    thread.start()
    while thread.is_alive():
        thread.join(0.05)
    if "error" in result:
        raise result["error"]
    return result["value"]


def _stop_quickly(holder: dict, before: set[int]) -> None:
    """After an exception: the cluster's processes killed now (while it is still starting,
    each one it starts, until its start has failed), its objects closed in the background for
    at most :data:`CLOSE_TIMEOUT` s."""
    from distributed.core import Status

    client, cluster = holder.get("client"), holder.get("cluster")
    starting = holder.get("thread")
    if starting is not None and starting.is_alive():
        # Its workers die as they appear, so its start fails soon; none outlives it.
        deadline = time.monotonic() + START_GIVE_UP
        while starting.is_alive() and time.monotonic() < deadline:
            kill_new_processes(before)
            starting.join(0.02)
        client, cluster = holder.get("client"), holder.get("cluster")
    workers = getattr(cluster, "workers", {}) if cluster is not None else {}
    pids = []
    for nanny in list(workers.values()):
        # A nanny restarts a worker that dies unless it is closing: it is, now.
        with contextlib.suppress(Exception):
            nanny.status = Status.closing
        with contextlib.suppress(Exception):
            if nanny.pid:
                pids.append(nanny.pid)
    kill_new_processes(before, pids)

    def close():
        with contextlib.suppress(BaseException):
            if client is not None:
                client.close(timeout=CLOSE_TIMEOUT)
        with contextlib.suppress(BaseException):
            if cluster is not None:
                cluster.close(timeout=CLOSE_TIMEOUT)

    thread = threading.Thread(target=close, name="wmrlab-cluster-close", daemon=True)
    thread.start()
    thread.join(CLOSE_WAIT)


def dask_setup(worker) -> None:
    """Dask's preload hook, run in each local worker process as it starts: the worker dies
    with the process that started it (Linux ``PR_SET_PDEATHSIG``), so that a SIGKILL of the
    command, which nothing can handle, leaves no worker behind."""
    die_with_parent()


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent ends (Linux; elsewhere
    nothing)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    PR_SET_PDEATHSIG = 1
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() == 1:  # the parent was gone already
            os._exit(1)


@contextlib.contextmanager
def local_cluster(workers: int, worker_config: dict | None = None, **cluster_options):
    """A :class:`distributed.Client` on a new local cluster of ``workers`` single-threaded
    worker processes on 127.0.0.1 (no dashboard), with the Dask settings ``worker_config`` set
    while it starts and the environment of :func:`worker_env`; stopped at once on an exception
    (module docstring).

    ``workers`` is checked with :func:`check_workers`."""
    check_workers(workers)
    import dask
    from distributed import Client, LocalCluster

    before = descendants()
    holder: dict = {}

    def build():
        with warnings.catch_warnings(), dask.config.set(worker_config or {}):
            # The scheduler's HTTP server (health checks; no dashboard) binds 127.0.0.1 and
            # takes another port if 8787 is taken, with a warning the user cannot act on.
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            holder["cluster"] = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
                scheduler_port=0,
                preload=[__name__],
                env=worker_env(workers),
                **cluster_options,
            )
            holder["client"] = Client(holder["cluster"])
        return holder["client"]

    try:
        client = _start_blocked(build, holder)
        yield client
    except BaseException:
        with dask_quiet():
            _stop_quickly(holder, before)
        raise
    # Closing, the workers' heartbeats can find the scheduler gone and log it with a traceback
    # (more often on a loaded machine): not news either.
    with contextlib.suppress(Exception):
        client.run(quiet_logging)
    with dask_quiet():
        client.close()
        holder["cluster"].close()


def quiet_logging() -> None:
    """Dask's (and its event loops') logging off in this process (run in each worker as its
    cluster closes)."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).disabled = True
