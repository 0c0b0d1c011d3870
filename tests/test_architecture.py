"""The layering rules of docs/architecture.md, checked on the source (every import statement,
function-level ones included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("control", "vision", "sim_camera", "experiments")

# Which of our packages each package may import.
ALLOWED = {
    "control": {"control"},
    "vision": {"vision"},
    "sim_camera": {"sim_camera", "vision"},
    "experiments": set(PACKAGES),
}
# sim_camera builds on vision's geometry only (the camera and its lens, rotations, markers,
# the calibration targets), never on detection, pose, tracking or calibration. An allow-list:
# a new vision module is out of bounds for the simulator until it is added here on purpose.
SIM_CAMERA_VISION_MODULES = {"camera", "errors", "lens", "markers", "rotations", "targets"}


def _imports(path: Path):
    """(line, dotted module) for every import of one of our packages in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module
            # ``from vision import tracker`` names a module too.
            for alias in node.names:
                yield node.lineno, f"{node.module}.{alias.name}"


def _sources(package: str):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_packages_import_only_what_the_layering_allows(package):
    bad = []
    for path in _sources(package):
        for line, module in _imports(path):
            top = module.split(".")[0]
            if top in PACKAGES and top not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
            parts = module.split(".")
            if (
                package == "sim_camera"
                and top == "vision"
                and (len(parts) < 2 or parts[1] not in SIM_CAMERA_VISION_MODULES)
            ):
                allowed = ", ".join(sorted(SIM_CAMERA_VISION_MODULES))
                bad.append(
                    f"{path.relative_to(ROOT)}:{line} imports {module} (sim_camera may "
                    f"import only vision.{{{allowed}}})"
                )
    assert not bad, "\n".join(bad)


@pytest.mark.slow
def test_the_simulator_loads_no_vision_beyond_its_geometry():
    # The import statements are not the whole story: a package __init__ could pull detection in.
    # In a fresh interpreter, importing the whole simulator loads only the allowed modules.
    import subprocess
    import sys

    code = (
        "import sys, sim_camera; "
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('vision.'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    loaded = {m.split(".")[1] for m in out.stdout.split()}
    assert loaded and loaded <= SIM_CAMERA_VISION_MODULES, sorted(loaded)


def test_the_rules_see_imports():
    # The walker must find the imports it judges: these modules import our packages (the
    # command line itself imports them lazily, by name).
    found = {
        m.split(".")[0]
        for name in ("run_folder.py", "cmd_render.py")
        for _, m in _imports(ROOT / "experiments" / name)
    }
    assert {"control", "vision", "sim_camera", "experiments"} <= found


@pytest.mark.slow
def test_scenario_registry_is_filled_by_importing_the_scenario_module():
    # A user's own script needs no side import to get a built-in scenario.
    import subprocess
    import sys

    code = (
        "from experiments.scenario import SCENARIOS, get_scenario; "
        "print(get_scenario('paper-straight').name, 'field-round-rectangle' in SCENARIOS)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.split() == ["paper-straight", "True"]
