"""What each speed mechanism that can be switched off saves, measured on the whole command.

Each mechanism of ``wmrlab.experiments.processes.helper.MECHANISMS`` is switched off through
``WMRLAB_SWITCH_OFF`` for a command that uses it, and the command is run with it on (A) and off
(B) in turn, A B A B ..., ``--pairs`` times, each a fresh ``wmrlab`` process. Per mechanism the
script prints the median wall time and CPU time (user + sys of the process and every process it
waited for: its helpers) of A and of B, and the ratios B / A pair by pair as median (min - max):
a wall ratio above 1 is time the mechanism saves, a CPU ratio below 1 is CPU it costs. Paired
and alternated because the machine's speed drifts; the load average is printed before and
after. A mechanism whose wall ratio's range straddles 1 has no effect beyond the noise here.

- ``render``, ``video``, ``figure``: the helper processes (off: the work is done in the
  command's own process);
- ``split-compile``: the first run's compilation shared with the render process (measured
  cold: each run with a new empty ``NUMBA_CACHE_DIR``; with ``--cold`` only, it takes minutes);
- ``fast-exit``: the command ends without the interpreter's teardown;
- ``shared-encode``: one H.264 encode for ``overlay.mp4`` and ``recording.rrd``;
- ``spill``, ``steady-heap``: memory, not speed (a run's long tables in scratch files, glibc's
  fixed mapping threshold): measured on a 120 s run, with the peak RSS of the run's process;
- ``batched-reproduce``: ``wmrlab reproduce --quick`` on one worker simulating its gain sweeps'
  runs as one batch per sweep (off: one simulation per configuration, batched over the seeds);
- ``local-blur``: the optics blur applied only around the robots, over the background blurred
  once (off: the whole image blurred every frame), on a field run (camcorder sensor);
- ``busy-render-off``: a local cluster with as many workers as cores runs its camera runs
  without render helpers (off: each camera run starts one), on ``wmrlab sweep`` of
  ``benchmarks/camera_sweep.toml`` (4 camera runs of 60 s on a worker per core). The
  CPU figure of a cluster command counts only the processes waited for (not a worker's
  helpers), so its wall time is the figure.

    python benchmarks/mechanisms.py [--pairs N >= 3] [--cold] [--only NAME,...]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]

from wmrlab.experiments.processes.helper import MECHANISMS, SWITCH_OFF  # noqa: E402

WMRLAB = [sys.executable, "-m", "wmrlab.experiments.cli.main"]
PAPER = ["run", "paper-round-rectangle", "--controller", "asmdc", "--condition", "disturbed"]
CAMERA = ["run", "--duration", "20"]
#: The command each mechanism is measured on, and whether it runs on an empty cache.
COMMANDS = {
    "render": ([*CAMERA, "--no-video", "--no-rerun"], False),
    "video": (CAMERA, False),
    "figure": (PAPER, False),
    "split-compile": (["run", "--duration", "2", "--no-video", "--no-rerun"], True),
    "fast-exit": (PAPER, False),
    "shared-encode": (CAMERA, False),
    "spill": (["run", "--duration", "120", "--no-video", "--no-rerun"], False),
    "steady-heap": (["run", "--duration", "120"], False),
    "batched-reproduce": (["reproduce", "--quick", "--workers", "1"], False),
    "local-blur": (
        ["run", "field-round-rectangle", "--duration", "20", "--no-video", "--no-rerun"],
        False,
    ),
    "busy-render-off": (["sweep", str(HERE / "camera_sweep.toml")], False),
}


def load() -> str:
    text = "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    if sys.dont_write_bytecode:  # every process then compiles every module it imports
        text += "; no bytecode cache (PYTHONDONTWRITEBYTECODE)"
    return text


def once(cmd: list[str], env: dict) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MiB) of one whole process and what it waited for (CPU: theirs
    too; RSS: the largest one's); raises if it fails."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [*cmd, "--quiet", "--out", str(Path(tmp) / "o")],
            env=env,
            cwd=tmp,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        err = proc.stderr.read().decode(errors="replace")
        proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {err.strip()[-400:]}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0


def measure(name: str, pairs: int, cache: Path) -> None:
    args, cold = COMMANDS[name]
    base = {k: v for k, v in os.environ.items() if k != SWITCH_OFF}
    walls: dict[str, list[float]] = {"on": [], "off": []}
    cpus: dict[str, list[float]] = {"on": [], "off": []}
    rss: dict[str, list[float]] = {"on": [], "off": []}
    for i in range(pairs):
        for mode in ("on", "off"):
            env = dict(base)
            if mode == "off":
                env[SWITCH_OFF] = name
            if cold:
                empty = cache.with_name(f"{cache.name}-cold-{i}-{mode}")
                shutil.rmtree(empty, ignore_errors=True)
                env["NUMBA_CACHE_DIR"] = str(empty)
            else:
                env["NUMBA_CACHE_DIR"] = str(cache)
            wall, cpu, mem = once([*WMRLAB, *args], env)
            walls[mode].append(wall)
            cpus[mode].append(cpu)
            rss[mode].append(mem)
            if cold:
                shutil.rmtree(empty, ignore_errors=True)
    wall_r = [b / a for a, b in zip(walls["on"], walls["off"], strict=True)]
    cpu_r = [b / a for a, b in zip(cpus["on"], cpus["off"], strict=True)]
    print(
        f"{name:14s} wall on {statistics.median(walls['on']):6.2f} s  off "
        f"{statistics.median(walls['off']):6.2f} s  off/on {statistics.median(wall_r):.2f} "
        f"({min(wall_r):.2f}-{max(wall_r):.2f});  CPU on {statistics.median(cpus['on']):6.2f} s  "
        f"off {statistics.median(cpus['off']):6.2f} s  off/on {statistics.median(cpu_r):.2f} "
        f"({min(cpu_r):.2f}-{max(cpu_r):.2f});  peak RSS on {statistics.median(rss['on']):.0f} "
        f"off {statistics.median(rss['off']):.0f} MiB;  {'cold' if cold else 'warm'}: "
        f"wmrlab {' '.join(args)}",
        flush=True,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--cold", action="store_true", help="also split-compile (empty caches)")
    p.add_argument("--only", help="comma-separated mechanisms (default: all)")
    args = p.parse_args()
    if args.pairs < 3:
        p.error(f"--pairs {args.pairs}: expected at least 3")
    names = list(MECHANISMS) if args.only is None else args.only.split(",")
    unknown = set(names) - set(MECHANISMS)
    if unknown:
        p.error(f"--only: unknown {sorted(unknown)}; expected some of {', '.join(MECHANISMS)}")
    if not args.cold and args.only is None:
        names.remove("split-compile")
    cache = Path(tempfile.mkdtemp(prefix="wmrlab-numba-mech-"))
    print(
        f"python {sys.version.split()[0]}, {os.cpu_count()} cores, {args.pairs} pairs "
        f"(on, off) per mechanism, whole processes; {load()}"
    )
    try:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
        for warm in (["run"], ["run", "paper-round-rectangle"]):
            once([*WMRLAB, *warm, "--duration", "1"], env)  # fill the cache for every path
        for name in names:
            measure(name, args.pairs, cache)
    finally:
        for d in cache.parent.glob(f"{cache.name}*"):
            shutil.rmtree(d, ignore_errors=True)
    print(load())


if __name__ == "__main__":
    main()
