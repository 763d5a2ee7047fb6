"""``bench``: run the benchmarks and write ``out/bench.json`` (and the ``docs/BENCHMARKS.md`` table).

``python -m kinect_retarget bench --out out/bench.json [--table docs/BENCHMARKS.md] [--quick]``
(docs/DESIGN.md#command-line). Needs the bpy module for the Blender parts (they run in subprocesses
of the same interpreter).
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from ..errors import ConfigError
from . import from_checkout


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="out/bench.json", help="the figures as JSON (default: out/bench.json)")
    parser.add_argument("--table", help="also write the Markdown table here (make bench: docs/BENCHMARKS.md)")
    parser.add_argument("--quick", action="store_true",
                        help="small sizes, well under a minute: checks the benchmarks run, figures not to be quoted")


def run(args) -> int:
    if importlib.util.find_spec("bpy") is None:
        raise ConfigError("bench needs Blender's bpy module for its Blender parts; run it with a bpy Python, e.g. "
                          ".venv/bpy45/bin/python -m kinect_retarget bench ...")
    for flag, path in (("--out", args.out), ("--table", args.table)):
        if path is not None:
            _check_writable(flag, Path(path))
    run_all = from_checkout("bench.runner").run_all

    figures = run_all(args.out, args.table, quick=args.quick)
    print(f"core {figures['core_fps_1']:.0f}/{figures['core_fps_6']:.0f} fps, Blender FK "
          f"{figures['blender_fps_1']:.0f}/{figures['blender_fps_6']:.0f} fps, IK "
          f"{figures['blender_fps_1_ik']:.0f}/{figures['blender_fps_6_ik']:.0f} fps (1/6 performers); "
          f"latency p50 {figures['latency_ms_p50']:.1f} ms; wrote {args.out}")
    return 0


def _check_writable(flag: str, path: Path) -> None:
    """Refuse an output path that cannot be written before minutes of measuring, not after."""
    if path.is_dir():
        raise ConfigError(f"{flag} {path}: that is a folder; give a file name")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{flag} {path}: cannot create the folder {parent} ({e.strerror or e})") from None
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"{flag} {path}: the folder {parent} is not writable; choose another path")
