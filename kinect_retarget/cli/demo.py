"""``demo --out DIR``: the bundled takes, live through the reader, onto the bundled character; bake, export, preview."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import ConfigError
from . import from_checkout


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    parser.add_argument("--quick", action="store_true",
                        help="short takes and a tiny preview (seconds, for tests)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="replay speed of the reader (default 1 = real time)")
    parser.add_argument("--no-render", action="store_true", help="skip the preview video and contact sheet")


def run(args: argparse.Namespace) -> int:
    if not 0.1 <= args.speed <= 10.0:
        raise ConfigError(f"--speed {args.speed:g}: give a replay speed between 0.1 and 10")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ConfigError(f"--out {args.out} is a file; give a folder for the demo's outputs")
    try:
        import bpy  # noqa: F401  (the demo needs Blender's Python module)
    except ImportError:
        raise ConfigError("the demo needs the bpy module: run it with .venv/bpy45/bin/python (make setup)") from None
    run_demo = from_checkout("demo.run").run_demo

    start = time.perf_counter()
    summary = run_demo(args.out, quick=args.quick, speed=args.speed, render=not args.no_render,
                       report=lambda line: print(line, flush=True))
    for line in summary.lines():
        print(line)
    print(f"demo done in {time.perf_counter() - start:.1f} s")
    return 0
