"""``python -m kinect_retarget <command>``: the headless command line (docs/DESIGN.md#command-line).

Each command lives in its own module ``kinect_retarget.cli.<name>`` with
``add_arguments(parser)`` and ``run(args) -> int``; they are imported only when
used, so ``--help`` is fast and a command's heavy imports (bpy, sklearn) cost
nothing elsewhere. Exit codes: 0 ok, 2 bad usage or input (one clear line on
stderr), 1 internal error.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from ..errors import ConfigError, FormatError, KinectRetargetError

def from_checkout(module: str):
    """Import ``module`` of a top-level folder of the repository (``demo``, ``bench``): they are not part of
    the extension and import only when the repository root is the working directory (``python -m``) or on
    ``PYTHONPATH``; ``ConfigError`` saying so otherwise."""
    top = module.split(".")[0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name not in (top, module):
            raise
        raise ConfigError(f"this command runs from a checkout of the repository: run it in the repository root "
                          f"({top}/ is not importable here)") from None


COMMANDS = {
    "devices": "list plugged-in sensors and what each needs",
    "record": "record a take from a live source to .krec",
    "convert": "convert NTU/CSV/KERAAL/BVH (optionally simulated) to .krec",
    "bake": "retarget a take onto a rig and save .blend/.bvh/.fbx/.npz",
    "eval": "evaluate the turning filter and the IK ablation",
    "classify": "train, evaluate and run the action classifier",
    "score": "coach mode, offline: score a take against a reference",
    "coach-model": "train or cross-validate a learned model of correct repetitions for score --coach-model",
    "batch": "bake many takes with a process pool or a Dask cluster",
    "bench": "run the benchmarks and write out/bench.json",
    "demo": "the bundled demo: takes onto the bundled character -> out/",
}


class UsageExit(Exception):
    """Raised by the parser instead of exiting, so the code is ours to set."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors become one line on stderr and exit code 2."""

    def error(self, message):
        raise UsageExit(f"{self.prog}: {message} (see --help)")


def _module(name: str):
    name = name.replace("-", "_")  # a command's module: coach-model → cli/coach_model.py
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as e:
        if e.name == f"{__name__}.{name}":
            return None
        raise


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command's parser; with ``only`` (a command name) every command is listed but only that one's
    module is imported and given its arguments (a ``bake`` process, a batch worker: the other commands'
    imports cost a tenth of a second)."""
    parser = _Parser(prog="python -m kinect_retarget", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod = _module(name) if only is None or name == only else None
        if mod is not None:
            mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    try:
        args = parser.parse_args(argv)
    except UsageExit as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.command is None:
        parser.print_help()
        return 2
    if args._module is None:
        print(f"error: '{args.command}' is not implemented yet in this version", file=sys.stderr)
        return 2
    try:
        return int(args._module.run(args) or 0)
    except (ConfigError, FormatError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KinectRetargetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception:  # the one place an unexpected failure becomes exit code 1
        traceback.print_exc()
        return 1
