"""Signals in a real ``wmrlab`` process: SIGTERM like Ctrl-C (exit 143 / 130, one line, no
output or staging folder left, the render process gone), Ctrl-C during the imports, a double
Ctrl-C, the clean-up of what a SIGKILL leaves, and no helper process outliving a command."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")


def _start(args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "wmrlab.experiments.cli.main", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_staging(folder: Path, proc, timeout=120.0) -> Path:
    """The staging folder of the run in ``folder`` once it exists (the run has started)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        found = [p for p in folder.iterdir() if p.name.startswith(".out-")]
        if found:
            return found[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("the run did not start")


def _descendants(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = (task / "children").read_text().split()
            except OSError:
                continue
            for k in map(int, kids):
                if k not in out:
                    out.add(k)
                    todo.append(k)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("signum,code,word", [(signal.SIGTERM, 143, "terminated")])
@pytest.mark.slow
def test_signal_during_a_camera_run(tmp_path, signum, code, word):
    proc = _start(
        ["run", "field-round-rectangle", "--duration", "60", "--out", "out", "--quiet"], tmp_path
    )
    _wait_for_staging(tmp_path, proc)
    time.sleep(1.0)  # into the loop
    children = _descendants(proc.pid)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines == [f"wmrlab run: {word}"], err
    assert os.listdir(tmp_path) == []  # no output, no staging folder
    t0 = time.monotonic()
    while any(_alive(c) for c in children) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not any(_alive(c) for c in children)  # the render process is gone too


@pytest.mark.slow
def test_double_ctrl_c_exits_130_with_one_line(tmp_path):
    proc = _start(
        ["run", "paper-straight", "--duration", "3000", "--out", "out", "--quiet"], tmp_path
    )
    _wait_for_staging(tmp_path, proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert [ln for ln in err.splitlines() if ln.strip()] == ["wmrlab run: interrupted"]
    assert os.listdir(tmp_path) == []


# ``wmrlab scenarios`` takes 0.7-0.9 s as a whole process here, 0.5 s of it importing: both
# delays land in the imports (a slower machine only moves them earlier in that phase).
@pytest.mark.parametrize("delay", [0.2, 0.45])
@pytest.mark.slow
def test_ctrl_c_during_imports_is_one_line(tmp_path, delay):
    proc = _start(["scenarios"], tmp_path)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the command finished before the signal")  # a very fast machine
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err


@pytest.mark.slow
def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path):
    proc = _start(
        ["run", "paper-straight", "--duration", "3000", "--out", "out", "--quiet"], tmp_path
    )
    staging = _wait_for_staging(tmp_path, proc)
    proc.kill()
    proc.communicate(timeout=60)
    assert staging.exists()  # SIGKILL cannot be handled: the hidden folder stays...
    proc = _start(
        ["run", "paper-straight", "--duration", "0.05", "--out", "out", "--quiet"], tmp_path
    )
    proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert os.listdir(tmp_path) == ["out"]  # ...until the next run into the same place


@pytest.mark.slow
def test_ctrl_c_as_the_command_ends_never_kills_it_by_signal(tmp_path):
    """From the moment the command has its result to the process's end a Ctrl-C is only noted:
    the exit is the command's (0, its listing complete) or, earlier, 130 with one line, never a
    death by SIGINT (exit -2, which Python's teardown used to allow once it had put the default
    handlers back)."""
    proc = _start(["scenarios"], tmp_path)
    proc.communicate(timeout=60)
    for delay in (0.6, 0.7, 0.8, 0.9, 1.0):  # around the end of a 0.7-0.9 s command
        proc = _start(["scenarios"], tmp_path)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode in (0, 130), (delay, proc.returncode, err)
        if proc.returncode == 0:
            assert "paper-straight" in out and err == ""
        else:
            assert [ln for ln in err.splitlines() if ln.strip()] == [
                "wmrlab scenarios: interrupted"
            ]


@pytest.mark.slow
def test_a_closed_stdout_ends_quietly(tmp_path):
    """``wmrlab scenarios | head -1``: no message, exit 141 (128 + SIGPIPE) as Unix tools."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    wmrlab = f"{sys.executable} -m wmrlab.experiments.cli.main"
    cmd = f"{wmrlab} scenarios | head -1; echo rc=${{PIPESTATUS[0]}}"
    done = subprocess.run(
        ["bash", "-c", cmd], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.stdout.splitlines()[-1] == "rc=141", done
    assert done.stderr == "", done.stderr


def _group(pgid: int) -> list[int]:
    """The live processes of process group ``pgid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


@pytest.mark.slow
def test_no_helper_process_outlives_the_command(tmp_path):
    """The render, video and figure processes of a camera run are gone when ``wmrlab`` has
    exited (they used to end a moment later, when their pipes closed)."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wmrlab.experiments.cli.main",
            "run",
            "--duration",
            "1",
            "--out",
            "o",
        ],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own group, which its helpers join
    )
    seen: set[int] = set()
    while proc.poll() is None:
        seen.update(_group(proc.pid))
        time.sleep(0.02)
    left = _group(proc.pid)  # at once: nothing may have had the time to end by itself
    assert proc.returncode == 0, proc.stderr.read()
    proc.stderr.close()
    assert len(seen - {proc.pid}) >= 3, seen  # the helpers ran (render, video, figure)
    assert left == []
