"""``convert IN OUT``: any readable recording (NTU, CSV, KERAAL, BVH, .krec) to a take file.

``OUT`` is normally ``.krec``; ``.csv`` (the generic joint CSV) and
``.skeleton`` (NTU layout, Kinect v2 only) are written too. A BVH input is
read as a Kinect-like stream of its true joints; with ``--simulate`` it goes
through the Kinect simulator instead (camera placed by the ``--camera-*``
options) and the ground truth is written beside the take as
``NAME.truth.npz`` (for ``OUT = NAME.krec``). The output appears whole or not at all.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Iterator

from ..core import simulator
from ..core.skeleton import Frame, Take
from ..errors import ConfigError
from ..io import bvh, read_take, sniff_format
from ..io.generic_csv import write_generic_csv
from ..io.krec import write_krec
from ..io.ntu import write_ntu

PROGRESS_EVERY_S = 1.0
SIMULATE_ONLY = ("camera_yaw", "camera_distance", "camera_height", "seed", "no_noise")
OUTPUT_SUFFIXES = (".krec", ".csv", ".skeleton")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="recording to read: .krec .skeleton .csv .txt (KERAAL) .bvh")
    parser.add_argument("output", metavar="OUT", help="take to write: .krec (or .csv generic CSV, .skeleton NTU)")
    parser.add_argument("--body", metavar="N",
                        help="keep one body only: its id, or its index (0 = the first to appear)")
    parser.add_argument("--simulate", action="store_true",
                        help="BVH only: run the Kinect simulator and write NAME.truth.npz beside OUT = NAME.krec")
    parser.add_argument("--camera-yaw", type=float, metavar="DEG", help="with --simulate: camera yaw, degrees (0)")
    parser.add_argument("--camera-distance", type=float, metavar="M",
                        help="with --simulate: camera distance from the performer's start, metres (3.0)")
    parser.add_argument("--camera-height", type=float, metavar="M", help="with --simulate: camera height, metres (0.8)")
    parser.add_argument("--seed", type=int, metavar="N", help="with --simulate: random seed (0)")
    parser.add_argument("--no-noise", action="store_true", help="with --simulate: no jitter, noise or dropouts")


def _say(message: str) -> None:
    print(f"convert: {message}", file=sys.stderr, flush=True)


def _check(args: argparse.Namespace) -> tuple[Path, Path]:
    src, out = Path(args.input), Path(args.output)
    if not src.is_file():
        raise ConfigError(f"input {src} does not exist or is not a file")
    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise ConfigError(f"output {out} must end in {', '.join(OUTPUT_SUFFIXES)}")
    if out.resolve() == src.resolve():
        raise ConfigError(f"output {out} is the input; choose another name")
    if not out.parent.is_dir():
        raise ConfigError(f"output folder {out.parent} does not exist")
    if not args.simulate:
        used = [f"--{name.replace('_', '-')}" for name in SIMULATE_ONLY
                if getattr(args, name) not in (None, False)]
        if used:
            raise ConfigError(f"{', '.join(used)} only make sense with --simulate")
    elif src.suffix.lower() != ".bvh":
        raise ConfigError(f"--simulate needs a .bvh input (optical mocap); {src.name} is not one")
    if args.camera_distance is not None and not args.camera_distance > 0:
        raise ConfigError(f"--camera-distance must be positive, got {args.camera_distance}")
    return src, out


def _simulate(src: Path, args: argparse.Namespace) -> tuple[Take, dict, object]:
    options = {"camera_yaw_deg": args.camera_yaw, "camera_distance": args.camera_distance,
               "camera_height": args.camera_height, "seed": args.seed}
    options = {k: v for k, v in options.items() if v is not None}
    take, truth = bvh.simulate_bvh(src, noise=not args.no_noise, **options)
    return take, truth, simulator.write_truth


def select_body(take: Take, wanted: str) -> Take:
    """A copy of ``take`` with only the body whose id is ``wanted`` (or, failing that, index ``wanted``)."""
    ids = take.body_ids
    if wanted in ids:
        body_id = wanted
    elif wanted.isdigit() and int(wanted) < len(ids):
        body_id = ids[int(wanted)]
    else:
        raise ConfigError(f"--body {wanted}: the take has no such body; its bodies are "
                          f"{', '.join(ids) if ids else '(none)'} (ids, or index 0..{max(len(ids) - 1, 0)})")
    frames = [replace(f, bodies=[b for b in f.bodies if b.id == body_id]) for f in take.frames]
    return Take(take.header, frames)


def _with_progress(frames: list[Frame]) -> Iterator[Frame]:
    """The frames, saying on stderr how far the writing has got about once a second."""
    last = time.monotonic()
    for i, frame in enumerate(frames, start=1):
        now = time.monotonic()
        if now - last >= PROGRESS_EVERY_S:
            _say(f"{i}/{len(frames)} frames written")
            last = now
        yield frame


def _write(take: Take, out: Path) -> None:
    suffix = out.suffix.lower()
    if suffix == ".krec":
        write_krec(out, take.header, _with_progress(take.frames))
    elif suffix == ".csv":
        write_generic_csv(out, take)
    else:
        write_ntu(out, take)


def truth_path(out: Path) -> Path:
    """Where the ground truth of ``out`` goes: ``NAME.truth.npz`` beside it (docs/FORMATS.md)."""
    return out.with_name(out.stem + ".truth.npz")


def run(args: argparse.Namespace) -> int:
    src, out = _check(args)
    started = time.monotonic()
    truth = write_truth = None
    if args.simulate:
        _say(f"simulating a Kinect watching {src.name}")
        take, truth, write_truth = _simulate(src, args)
    else:
        _say(f"reading {src.name} ({sniff_format(src)})")
        take = read_take(src)
    if args.body is not None:
        take = select_body(take, args.body)
    if not take.frames:
        raise ConfigError(f"{src}: no frames to write")
    _say(f"{len(take.frames)} frames, bodies {', '.join(take.body_ids) or '(none)'}; writing {out.name}")
    _write(take, out)
    if truth is not None:
        write_truth(truth_path(out), truth)
        _say(f"ground truth in {truth_path(out).name}")
    _say(f"done in {time.monotonic() - started:.1f} s")
    return 0
