"""Content hashes of the outputs of a fixed set of commands, to show a change keeps results.

Runs ``wmrlab`` (as subprocesses, with this interpreter) on a fixed set of scenarios, seeds and
images, then prints one line per output file: a 16-hex-digit content hash and the file's path.
Run it before and after a change and ``diff`` the two listings: equal lines mean byte-identical
results for the same seed.

What is wall-clock by nature is left out of the hash, and only that:

- ``frames.csv``: the ``compute_ms`` column (measured vision time);
- ``metrics.json``: keys starting with ``wall_time``, ``real_time_factor`` and keys containing
  ``compute`` (measured times);
- ``recording.rrd``: the recording's ids and log times (Rerun stamps them at write time); the
  hash covers every chunk's entity path and data columns.

Usage::

    python benchmarks/output_hashes.py DIR > before.txt
    # ... change the code ...
    python benchmarks/output_hashes.py DIR > after.txt && diff before.txt after.txt

DIR is created (it must not exist, or be a folder this script made before: it holds a
``.output-hashes`` file then, and is replaced).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

#: The commands, each an argument list for ``wmrlab`` run inside DIR.
COMMANDS = (
    ["run", "--duration", "5", "--out", "run-default"],
    [
        "run",
        "paper-round-rectangle",
        "--controller",
        "asmdc",
        "--condition",
        "disturbed",
        "--out",
        "run-paper",
    ],
    [
        "run",
        "field-round-rectangle",
        "--controller",
        "smdc",
        "--condition",
        "disturbed",
        "--duration",
        "4",
        "--seed",
        "3",
        "--no-video",
        "--no-rerun",
        "--out",
        "run-smdc",
    ],
    ["render", "--pose", "1.2,0.8,30", "--degrees", "--speed", "0.5", "--out", "render"],
    [
        "compare",
        "field-round-rectangle",
        "--controllers",
        "smdc,asmdc",
        "--duration",
        "3",
        "--no-video",
        "--out",
        "compare",
    ],
)
#: ``wmrlab locate`` on the rendered frame; its JSON line is saved as ``locate.json``.
LOCATE = ["locate", "render/frame.png", "--camera", "render/camera.toml", "--json"]
STAMP = ".output-hashes"


def _strip(obj):
    """``obj`` without its measured-time keys (recursively)."""
    if isinstance(obj, dict):
        return {
            k: _strip(v)
            for k, v in obj.items()
            if not (k.startswith("wall_time") or k == "real_time_factor" or "compute" in k)
        }
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _rrd_content(path: Path) -> bytes:
    from rerun.chunk import RrdReader

    parts = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.startswith("/__properties"):
            continue  # recording properties: ids and start time
        batch = chunk.to_record_batch()
        cols = []
        for name in batch.schema.names:
            if "log_time" in name or "row_id" in name.lower() or "RowId" in name:
                continue
            col = batch.column(name)
            if "duration" in str(col.type):
                col = col.cast("int64")
            cols.append((name, hashlib.sha256(repr(col.to_pylist()).encode()).hexdigest()))
        parts.append(repr((chunk.entity_path, cols)))
    return "\n".join(sorted(parts)).encode()


def content_hash(path: Path) -> str:
    """Hash of one output file's content, wall-clock fields left out (see module doc)."""
    if path.name == "frames.csv":
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        i = rows[0].index("compute_ms")
        data = json.dumps([r[:i] + r[i + 1 :] for r in rows]).encode()
    elif path.suffix == ".json":
        data = json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode()
    elif path.suffix == ".rrd":
        data = _rrd_content(path)
    else:
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path, help="folder to run the commands in (created)")
    args = ap.parse_args()
    out: Path = args.dir
    if out.exists():
        if not (out / STAMP).is_file():
            sys.exit(f"{out}: exists and was not made by this script; pick a new folder")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / STAMP).write_text("made by benchmarks/output_hashes.py\n")
    wmrlab = [sys.executable, "-m", "wmrlab.experiments.cli.main"]
    for cmd in COMMANDS:
        subprocess.run(wmrlab + cmd, cwd=out, check=True, stdout=subprocess.DEVNULL)
    located = subprocess.run(
        wmrlab + LOCATE, cwd=out, check=True, capture_output=True, text=True
    ).stdout
    (out / "locate.json").write_text(located)
    for path in sorted(out.rglob("*")):
        if path.is_file() and path.name not in (".wmrlab-output.json", STAMP):
            print(content_hash(path)[:16], path.relative_to(out).as_posix())


if __name__ == "__main__":
    main()
