"""Self-contained run folders: the files a run reads are copied into its ``inputs/`` and
``config.toml`` refers to them relatively, so a run folder moved elsewhere (its original files
gone) reruns from its own ``config.toml`` to the same bytes (wall-clock fields left out, as
benchmarks/output_hashes.py does)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import shutil
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from wmrlab.experiments.cli.main import main
from wmrlab.experiments.config.load import load_scenario_file
from wmrlab.experiments.errors import ScenarioError
from wmrlab.experiments.outputs.inputs import copy_inputs
from wmrlab.vision import default_camera
from wmrlab.vision.camera_file import camera_to_toml
from wmrlab.vision.params import DetectorParams, params_to_toml

ROOT = Path(__file__).resolve().parents[2]
WHEEL_PID = ROOT / "examples" / "wheel_pid.py"


def _load_output_hashes():
    """benchmarks/output_hashes.py, whose ``content_hash`` leaves out what is wall-clock by
    nature (one list of those fields for the benchmark and these tests)."""
    spec = importlib.util.spec_from_file_location(
        "output_hashes", ROOT / "benchmarks" / "output_hashes.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


content_hash = _load_output_hashes().content_hash


def _inputs(src: Path) -> Path:
    """A scenario file naming a params file (not the defaults), a camera file and another
    vision camera file, all relative to the scenario file."""
    src.mkdir(parents=True)
    params = replace(DetectorParams(), adaptive_window_max=31)
    (src / "tuned.toml").write_text(params_to_toml(params))
    (src / "cam.toml").write_text(camera_to_toml(default_camera(640, 480, 30.0)))
    (src / "calibrated.toml").write_text(camera_to_toml(default_camera(640, 480, 30.0)))
    scenario = src / "scn.toml"
    scenario.write_text(
        'base = "field-round-rectangle"\nduration = 1.0\nvision_params = "tuned.toml"\n'
        '[camera]\nfile = "cam.toml"\nvision_file = "calibrated.toml"\n'
    )
    return scenario


def _same_outputs(a: Path, b: Path) -> list[str]:
    names = sorted(
        p.relative_to(a).as_posix()
        for p in a.rglob("*")
        if p.is_file() and p.name != ".wmrlab-output.json"
    )
    assert names == sorted(
        p.relative_to(b).as_posix()
        for p in b.rglob("*")
        if p.is_file() and p.name != ".wmrlab-output.json"
    )
    for name in names:
        assert content_hash(a / name) == content_hash(b / name), name
    return names


def test_copy_inputs_copies_and_refers_relatively(tmp_path):
    scenario = load_scenario_file(_inputs(tmp_path / "src"))
    folder = tmp_path / "run"
    folder.mkdir()
    config = copy_inputs(scenario, folder)
    assert config["vision_params"] == "inputs/vision_params.toml"
    assert config["camera"] == {
        "file": "inputs/camera.toml",
        "vision_file": "inputs/vision_camera.toml",
    }
    src = tmp_path / "src"
    for copy, original in (
        ("inputs/vision_params.toml", "tuned.toml"),
        ("inputs/camera.toml", "cam.toml"),
        ("inputs/vision_camera.toml", "calibrated.toml"),
        ("inputs/scenario.toml", "scn.toml"),
    ):
        assert (folder / copy).read_bytes() == (src / original).read_bytes()
    # Only what the scenario's to_dict names changed: every other key as before.
    whole = scenario.to_dict()
    assert {k: v for k, v in config.items() if k not in ("vision_params", "camera")} == {
        k: v for k, v in whole.items() if k not in ("vision_params", "camera")
    }


def test_a_file_changed_since_it_was_read_is_refused(tmp_path):
    scenario = load_scenario_file(_inputs(tmp_path / "src"))
    (tmp_path / "src" / "tuned.toml").write_text(params_to_toml(DetectorParams()))
    folder = tmp_path / "run"
    folder.mkdir()
    with pytest.raises(ScenarioError, match="tuned.toml.*changed since the scenario was read"):
        copy_inputs(scenario, folder)


def test_a_run_without_files_has_no_inputs(tmp_path):
    from wmrlab.experiments.config.load import get_scenario

    scenario = get_scenario("paper-straight")
    config = copy_inputs(scenario, tmp_path)
    assert config == scenario.to_dict() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_moved_camera_run_folder_reruns_to_the_same_bytes(tmp_path):
    scenario = _inputs(tmp_path / "src")
    first = tmp_path / "first"
    argv = ["--quiet", "--no-video", "--no-rerun"]
    assert main(["run", str(scenario), "--out", str(first), *argv]) == 0
    config = tomllib.loads((first / "config.toml").read_text())
    assert config["vision_params"] == "inputs/vision_params.toml"
    assert config["camera"]["file"] == "inputs/camera.toml"
    # Moved elsewhere, the files it was made from gone.
    moved = tmp_path / "elsewhere" / "moved"
    moved.parent.mkdir()
    shutil.move(first, moved)
    shutil.rmtree(tmp_path / "src")
    again = tmp_path / "again"
    assert main(["run", str(moved / "config.toml"), "--out", str(again), *argv]) == 0
    names = _same_outputs(moved, again)
    for name in ("config.toml", "metrics.json", "timeseries.csv", "frames.csv"):
        assert name in names
    assert "inputs/scenario.toml" in names  # the original scenario file, kept on reruns
    assert json.loads((again / "metrics.json").read_text())["vision"]["detection_rate"] > 0.9


@pytest.mark.slow
def test_a_moved_compare_folder_with_a_plugin_reruns_to_the_same_bytes(tmp_path):
    plugin = tmp_path / "mine" / "pid.py"
    plugin.parent.mkdir()
    plugin.write_text(WHEEL_PID.read_text())
    out = tmp_path / "cmp"
    argv = ["compare", "paper-straight", "--controllers", "asmdc,wheel-pid", "--duration", "1"]
    assert main([*argv, "--plugin", str(plugin), "--out", str(out), "--quiet"]) == 0
    sha = hashlib.sha256(plugin.read_bytes()).hexdigest()
    for label in ("asmdc", "wheel-pid"):
        recorded = tomllib.loads((out / label / "config.toml").read_text())["plugins"]
        assert recorded == [{"ref": "inputs/plugins/pid.py", "sha256": sha}]
    moved = tmp_path / "elsewhere" / "cmp"
    moved.parent.mkdir()
    shutil.move(out, moved)
    shutil.rmtree(plugin.parent)
    # A new process: it imports the run folder's copy of the plugin.
    again = tmp_path / "again"
    cmd = [sys.executable, "-m", "wmrlab.experiments.cli.main", "run"]
    cmd += [str(moved / "wheel-pid" / "config.toml"), "--out", str(again), "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    names = _same_outputs(moved / "wheel-pid", again)
    assert {"config.toml", "timeseries.csv", "inputs/plugins/pid.py"} <= set(names)


@pytest.mark.slow
def test_a_sweeps_kept_runs_are_self_contained(tmp_path):
    from wmrlab.experiments.studies.sweep.task import run_task

    src = tmp_path / "src"
    src.mkdir()
    (src / "pid.py").write_text(WHEEL_PID.read_text())
    (src / "scn.toml").write_text(
        'base = "paper-straight"\nduration = 0.5\ncontroller = "wheel-pid"\nplugins = ["pid.py"]\n'
    )
    config = load_scenario_file(src / "scn.toml").to_dict()
    keep = tmp_path / "runs"
    keep.mkdir()
    [row] = run_task(config, [0], ["r0"], keep_dir=str(keep))
    assert row["outcome"] == "ok", row["error"]
    recorded = tomllib.loads((keep / "r0" / "config.toml").read_text())["plugins"]
    assert recorded[0]["ref"] == "inputs/plugins/pid.py"
    assert (keep / "r0" / "inputs" / "plugins" / "pid.py").read_bytes() == (
        src / "pid.py"
    ).read_bytes()
