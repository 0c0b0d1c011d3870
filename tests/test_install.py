"""wmrlab installs beside python-control: one fresh virtual environment holds both, and each
package is the one its name says (python-control's ``control``, our ``wmrlab.control``).

The environments get wmrlab and python-control without their dependencies; the dependencies
(numpy, scipy, matplotlib, ...) come from the test's own environment, whose site-packages is
added by a ``.pth`` line (a folder added that way does not run its own ``.pth`` files, so the
test environment's wmrlab is not seen there). Needs python-control from the package index.
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECK = """
import control, wmrlab.control, wmrlab.vision, wmrlab.experiments
assert control.__file__.endswith("control/__init__.py"), control.__file__
system = control.tf([1.0], [1.0, 1.0])  # python-control's transfer function
assert abs(control.dcgain(system) - 1.0) < 1e-12
assert "wmrlab" in wmrlab.control.__name__ and wmrlab.control.RobotParams().m == 4.0
print("ok", wmrlab.control.__file__)
"""


def _environment(path: Path) -> Path:
    venv.EnvBuilder(with_pip=True).create(path)
    python = path / "bin" / "python"
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # Ours after theirs: the new environment's own packages come first.
    Path(site, "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python


def _pip(python: Path, *args: str) -> None:
    subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", "--no-deps", *args],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="POSIX paths")
@pytest.mark.parametrize("editable", [False, True], ids=["install", "editable"])
def test_wmrlab_and_python_control_in_one_environment(tmp_path, editable):
    python = _environment(tmp_path / "env")
    try:
        _pip(python, "control==0.10.2")
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"python-control not installable here: {exc.stderr.decode()[-200:]}")
    _pip(python, *(["-e"] if editable else []), str(ROOT))
    done = subprocess.run([str(python), "-c", CHECK], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    where = done.stdout.split()[1]
    if editable:
        assert where == str(ROOT / "control" / "__init__.py")
    else:
        assert str(tmp_path / "env") in where
