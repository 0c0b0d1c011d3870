"""The ``wmrlab`` command line.

Each sub-command lives in its own module exposing ``register(subparsers)``, which adds its parser
and sets ``func(args) -> int``. User mistakes (bad files, names, values) raise one of
``USER_ERRORS``; :func:`main` prints them as one line and exits with code 2.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import importlib.metadata
import sys
import tomllib

from control.errors import ControlConfigError
from experiments.errors import ScenarioError
from sim_camera.errors import SceneError
from vision.errors import VisionError

# What counts as a user mistake (exit code 2, one line). Anything else is a bug and keeps its
# traceback.
USER_ERRORS = (
    ScenarioError,
    ControlConfigError,
    VisionError,
    SceneError,
    OSError,
    tomllib.TOMLDecodeError,
)

# Modules that provide sub-commands, in the order ``wmrlab --help`` lists them.
COMMAND_MODULES = [
    "experiments.cmd_scenarios",
    "experiments.cmd_run",
    "experiments.cmd_compare",
    "experiments.cmd_reproduce",
    "experiments.cmd_render",
    "experiments.cmd_locate",
    "experiments.cmd_calibrate",
    "experiments.cmd_calibration_views",
    "experiments.cmd_tune_vision",
    "experiments.cmd_sweep",
]


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Every ``--help`` shows the defaults, written once in the parser, never in help strings.

    Options without a default of their own (``None``: the scenario's value, or not used) and
    on/off flags (``False``) show no default; descriptions keep their line breaks.
    """

    def _get_help_string(self, action):
        if action.default is None or action.default is False or not action.help:
            return action.help
        return super()._get_help_string(action)

    def _expand_help(self, action):
        if isinstance(action.default, float):
            # 1/60 shows as 0.0166667, not 0.016666666666666666.
            action = copy.copy(action)
            action.default = float(f"{action.default:.6g}")
        return super()._expand_help(action)


def version() -> str:
    """The installed package's version (``pip install -e .`` records it), else the source's."""
    try:
        return importlib.metadata.version("wmrlab")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmrlab",
        description="Vision-guided control experiments with wheeled mobile robots.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"wmrlab {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    # One formatter for every sub-command, set here so no command module has to remember it.
    for p in sub.choices.values():
        p.formatter_class = HelpFormatter
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        message = str(exc) or exc.__class__.__name__
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in message:
            message = f"{message}: {exc.filename}"
        print(f"wmrlab {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C: the run folder is not written (``run`` stages its files), no traceback.
        print(f"wmrlab {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
