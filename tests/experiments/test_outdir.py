"""Output folders: nothing the program did not write is ever deleted or overwritten."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from wmrlab.experiments.outputs.folder import (
    MARKER,
    STAGING_MARKER,
    OutputError,
    OutputFolder,
    remove_stale_staging,
    safe_name,
)


def _user_folder(path):
    path.mkdir()
    (path / "thesis.tex").write_text("years of work")
    (path / "data").mkdir()
    (path / "data" / "log.csv").write_text("1,2,3")
    return path


def _intact(path):
    return (path / "thesis.tex").read_text() == "years of work" and (
        path / "data" / "log.csv"
    ).read_text() == "1,2,3"


def test_new_folder_is_written_whole_with_marker(tmp_path):
    out = tmp_path / "a" / "b"
    with OutputFolder(out, "run").staging() as tmp:
        (tmp / "x.txt").write_text("x")
        assert not out.exists()  # nothing in place until the command succeeds
    assert (out / "x.txt").read_text() == "x"
    assert json.loads((out / MARKER).read_text())["command"] == "run"
    assert not (out / STAGING_MARKER).exists()
    assert [p.name for p in tmp_path.joinpath("a").iterdir()] == ["b"]


def test_failure_leaves_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), OutputFolder(out, "run").staging() as tmp:
        (tmp / "half.csv").write_text("1")
        raise RuntimeError("boom")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_existing_nonempty_refused_without_force(tmp_path):
    out = _user_folder(tmp_path / "mine")
    with pytest.raises(OutputError, match="not empty; use --force"):
        OutputFolder(out, "run").check()
    assert _intact(out)


@pytest.mark.parametrize("command", ["run", "render", "tune-vision"])
def test_force_never_replaces_unmarked_folder(tmp_path, command):
    out = _user_folder(tmp_path / "mine")
    with pytest.raises(OutputError, match="refusing to replace"):
        with OutputFolder(out, command, force=True).staging() as tmp:
            (tmp / "x").write_text("x")
    assert _intact(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_force_replaces_previous_output_of_same_command_only(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, "run").staging() as tmp:
        (tmp / "old.txt").write_text("old")
    with pytest.raises(OutputError, match="not a previous `wmrlab render` output"):
        OutputFolder(out, "render", force=True).check()
    with OutputFolder(out, "run", force=True).staging() as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "new.txt"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_empty_existing_folder_is_used(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    with OutputFolder(out, "run").staging() as tmp:
        (tmp / "x").write_text("x")
    assert (out / "x").exists()


@pytest.mark.parametrize("raw", ["", " ", ".", "./", ".."])
def test_empty_or_current_or_parent_folder_refused(tmp_path, monkeypatch, raw):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    with pytest.raises(OutputError):
        OutputFolder(raw, "run", force=True).check()


def test_file_as_out_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("keep")
    with pytest.raises(OutputError, match="not a folder"):
        OutputFolder(f, "run", force=True).check()
    assert f.read_text() == "keep"


@pytest.mark.parametrize("name", ["/../../../../tmp/x", "../x", "a/b", "..", "", ".hidden"])
def test_safe_name_is_one_visible_component(name):
    s = safe_name("20260101", name, "asmdc")
    assert "/" not in s and ".." not in s and not s.startswith(".") and s


def test_stale_staging_of_dead_process_is_removed_live_and_unmarked_kept(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead_pid = int(dead.stdout)
    stale = tmp_path / ".out-abc"
    stale.mkdir()
    (stale / STAGING_MARKER).write_text(json.dumps({"pid": dead_pid}))
    live = tmp_path / ".out-def"
    live.mkdir()
    (live / STAGING_MARKER).write_text(json.dumps({"pid": os.getppid()}))
    unmarked = tmp_path / ".out-ghi"
    unmarked.mkdir()
    (unmarked / "user.txt").write_text("mine")
    removed = remove_stale_staging(tmp_path, "out")
    assert removed == [stale]
    assert live.exists() and (unmarked / "user.txt").exists()
