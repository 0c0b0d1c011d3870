"""Output folders that never cost the user data.

Every command that writes a folder (``run``, ``render``, ``tune-vision``, and the commands built on
them) goes through :class:`OutputFolder`:

- The files are written into a hidden staging folder beside the target (``.NAME-XXXXXXXX``) and
  moved into place only when the command has succeeded, so a failure or an interrupt leaves
  nothing half-written.
- An existing, non-empty target is refused unless ``--force``; with ``--force`` it is replaced only
  when it holds the marker file :data:`MARKER` written by the same command (a previous output of
  it), and the swap is two renames (old out of the way, new into place) before the old one is
  deleted. Anything else (a folder of the user's, the current directory or one of its parents, an
  empty path) is refused with a :class:`OutputError`.
- Staging folders left by killed runs (their owner process is gone) are removed by the next
  command that writes into the same parent folder: they are recognised by the staging marker
  :data:`STAGING_MARKER` holding the owner's process id, never by their name alone.

Default folder names are built with :func:`safe_name`, which keeps them a single path component
(no separators, no ``..``), so a scenario name cannot steer them outside ``runs/``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path

from wmrlab.experiments.errors import Interrupted, ScenarioError

#: Written into every finished output folder: ``{"command": ..., "created": ..., "files": [...]}``
#: (``files``: every path the command wrote, relative, folders ending in ``/``).
MARKER = ".wmrlab-output.json"
#: Written into a staging folder when it is made: ``{"pid": ..., "created": ...}``.
STAGING_MARKER = ".wmrlab-staging.json"


class OutputError(ScenarioError):
    """An output path that the command may not write (exit code 2)."""


def safe_name(*parts: str, max_len: int = 120) -> str:
    """One path component made of ``parts`` joined with ``-``: characters other than letters,
    digits, ``.``, ``_`` and ``-`` become ``-``; leading dots and dashes are dropped (no hidden
    names, no ``..``); never empty."""
    name = "-".join(str(p) for p in parts)
    name = re.sub(r"[^A-Za-z0-9._-]+", "-", name)
    name = re.sub(r"\.{2,}", ".", name).lstrip(".-")[:max_len].rstrip(".-")
    return name or "output"


def unique_default(parent: Path, name: str) -> Path:
    """``parent / name``, or ``parent / name-2``, ``-3``, ... the first that does not exist."""
    base = parent / safe_name(name)
    out, k = base, 1
    while out.exists() or out.is_symlink():
        k += 1
        out = base.with_name(f"{base.name}-{k}")
    return out


def _marker(folder: Path) -> dict | None:
    try:
        data = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def check_path(out: Path, raw: str, flag: str, expected: str) -> None:
    """The checks every command's output path passes, whatever may be in it: not empty, not the
    current folder or one of its parents, not a symbolic link, not a file. ``expected`` ends the
    message of the current-folder case ("a new folder", "a sweep folder")."""
    if raw.strip() == "":
        raise OutputError(f"{flag} '' is invalid, expected a folder path")
    try:
        resolved = out.resolve()
        cwd = Path.cwd().resolve()
    except (OSError, RuntimeError) as exc:
        raise OutputError(f"{flag} {raw!r} cannot be resolved ({exc})") from None
    if resolved == cwd or resolved in cwd.parents:
        raise OutputError(
            f"{flag} {raw!r} is the current folder or one of its parents, expected {expected}"
        )
    if out.is_symlink():
        raise OutputError(f"{flag} {raw!r} is a symbolic link, expected a folder")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{flag} {raw!r} exists and is not a folder")


def is_marked(folder: Path, command: str) -> bool:
    """Whether ``folder`` carries :data:`MARKER` naming ``command``."""
    data = _marker(folder)
    return data is not None and data.get("command") == command


def _listing(folder: Path) -> list[str]:
    """Every path under ``folder``, relative, folders ending in ``/``, sorted; symbolic links
    are listed, not followed."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        for d in dirs:
            out.append(f"{(rel / d).as_posix()}/")
        for f in files:
            out.append((rel / f).as_posix())
    return sorted(out)


def foreign_entries(folder: Path) -> list[str]:
    """Paths in a marked output folder that its command did not write (added since)."""
    data = _marker(folder) or {}
    written = set(data.get("files") or []) | {MARKER}
    return [p for p in _listing(folder) if p not in written]


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT / SIGTERM for the duration (a few renames): a signal that arrives
    meanwhile raises :class:`~wmrlab.experiments.errors.Interrupted` when the block is done, so
    the swap of an old output for the new one is never cut in half."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: got.append(signum)) for s in sigs}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    if got:
        raise Interrupted(got[0])


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):
        return False
    return True


def remove_stale_staging(parent: Path, name: str) -> list[Path]:
    """Remove the staging folders ``parent/.name-*`` of earlier runs whose process is gone.

    Only folders that carry :data:`STAGING_MARKER` with a dead process id are removed; returns
    them."""
    removed = []
    try:
        candidates = list(parent.glob(f".{glob_escape(name)}-*"))
    except OSError:
        return removed
    for folder in candidates:
        if folder.is_symlink() or not folder.is_dir():
            continue
        try:
            data = json.loads((folder / STAGING_MARKER).read_text(encoding="utf-8"))
            pid = int(data["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if pid == os.getpid() or _pid_alive(pid):
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


def glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


class OutputFolder:
    """The folder a command writes, staged and committed whole.

    Parameters
    ----------
    out : Path
        The folder the user asked for (``--out``) or the default one.
    command : str
        The command's name (``"run"``, ``"render"``, ...), recorded in :data:`MARKER`; ``--force``
        replaces only a folder marked by the same command.
    force : bool
        Replace a previous output of the same command.
    flag : str
        How the path was given, for the error messages.

    Use :meth:`check` as early as possible (before the expensive work), then::

        with OutputFolder(out, "run", force).staging() as tmp:
            ... write files into tmp ...
        # here the files are in ``out``
    """

    def __init__(self, out: Path | str, command: str, force: bool = False, flag: str = "--out"):
        self.out = Path(out)
        self.raw = str(out)
        self.command = command
        self.force = force
        self.flag = flag

    def check(self) -> None:
        """Raise :class:`OutputError` if the command may not write ``out``."""
        check_path(self.out, self.raw, self.flag, "a new folder")
        out = self.out
        if out.name in ("", ".", ".."):
            raise OutputError(
                f"{self.flag} {self.raw!r} does not name a new folder, expected e.g. runs/NAME"
            )
        if out.is_dir() and _nonempty(out):
            if not self.force:
                raise OutputError(
                    f"{self.flag} {self.raw!r} exists and is not empty; use --force to replace a "
                    f"previous `wmrlab {self.command}` output"
                )
            if not is_marked(out, self.command):
                raise OutputError(
                    f"{self.flag} {self.raw!r} is not a previous `wmrlab {self.command}` output "
                    f"(no {MARKER} of that command in it); refusing to replace it, --force or not"
                )
            if not isinstance((_marker(out) or {}).get("files"), list):
                raise OutputError(
                    f"{self.flag} {self.raw!r}: its {MARKER} does not list the files written "
                    "(an older wmrlab wrote it), so what else is in it is unknown; refusing to "
                    "replace it, --force or not (remove it yourself if it is yours to lose)"
                )
            extra = foreign_entries(out)
            if extra:
                raise OutputError(
                    f"{self.flag} {self.raw!r} holds {extra[0]!r}, which `wmrlab {self.command}` "
                    f"did not write ({len(extra)} such entries); refusing to replace it, "
                    "--force or not"
                )

    @contextlib.contextmanager
    def staging(self):
        """Yield a fresh staging folder; on normal exit move it into place, else remove it."""
        self.check()
        out = self.out
        parent = out.parent
        parent.mkdir(parents=True, exist_ok=True)
        remove_stale_staging(parent, out.name)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=parent))
        try:
            _write_json(tmp / STAGING_MARKER, {"pid": os.getpid(), "created": time.time()})
            yield tmp
            self._commit(tmp)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def _commit(self, tmp: Path) -> None:
        self.check()  # the target may have changed while the command ran
        out = self.out
        (tmp / STAGING_MARKER).unlink()
        mark_output(tmp, self.command)
        old = None
        with signals_deferred():
            if out.is_dir():
                # Empty, or a marked previous output of this command (check() said so).
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}-old-", dir=out.parent))
                _write_json(old / STAGING_MARKER, {"pid": os.getpid(), "created": time.time()})
                victim = old / "previous"
                out.rename(victim)
            try:
                tmp.rename(out)
            except OSError:
                if old is not None:  # put the previous output back
                    (old / "previous").rename(out)
                raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def mark_output(folder: Path, command: str) -> None:
    """Write :data:`MARKER` into ``folder``: it is an output of ``wmrlab COMMAND``, so that
    command's ``--force`` may replace it. For folders written inside another command's output
    (``wmrlab compare`` writes a ``run`` folder per controller). Call it when the folder is
    complete: the marker lists every path in it, and ``--force`` refuses a folder holding
    anything not listed."""
    files = _listing(Path(folder))
    _write_json(Path(folder) / MARKER, {"command": command, "created": time.time(), "files": files})


def _nonempty(folder: Path) -> bool:
    with os.scandir(folder) as it:
        return any(True for _ in it)


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data) + "\n", encoding="utf-8")
