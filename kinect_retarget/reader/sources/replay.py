"""The ``replay`` source: plays a recorded take in real time, as if a sensor were sending it.

Pacing follows the take's own timestamps (``t``), divided by ``--speed``; ``--start``
skips the first seconds; ``--loop`` plays it again and again with time and frame
numbers continuing, so downstream filters never see time go backwards.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import threading
import time
from pathlib import Path
from typing import Iterator

from ...core.skeleton import Frame, Take, TakeHeader
from ...errors import ConfigError, FormatError
from .base import Source


def read_any_take(path: Path) -> Take:
    """The take at ``path`` through the io layer (any format it reads), ``.krec`` at least."""
    try:
        from ...io import read_take
    except ImportError:
        read_take = None
    if read_take is not None:
        return read_take(path)
    if path.suffix.lower() != ".krec":
        raise ConfigError(f"{path}: this build replays only .krec takes (convert it first: "
                          "python -m kinect_retarget convert)")
    from ...io.krec import read_krec

    return read_krec(path)


class ReplaySource(Source):
    """A take file played back at its recorded pace (times ``--speed``)."""

    name = "replay"

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--input", required=True, metavar="TAKE", help="the take to play (.krec or any importable)")
        parser.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1)")
        parser.add_argument("--loop", action="store_true", help="start over at the end, for ever")
        parser.add_argument("--start", type=float, default=0.0, metavar="SECONDS",
                            help="skip this many seconds from the take's start")

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        if not (math.isfinite(args.speed) and args.speed > 0):
            raise ConfigError(f"--speed must be a positive number, got {args.speed}")
        if not (math.isfinite(args.start) and args.start >= 0):
            raise ConfigError(f"--start must be zero or more seconds, got {args.start}")
        self.path = Path(args.input)
        self.speed = float(args.speed)
        self.loop = bool(args.loop)
        self.start = float(args.start)
        self._closed = threading.Event()
        self._frames: list[Frame] = []
        self.frames_played = 0
        self.loops = 0

    def open(self) -> TakeHeader:
        if not self.path.is_file():
            raise ConfigError(f"{self.path}: no such take file")
        if not os.access(self.path, os.R_OK):
            raise ConfigError(f"{self.path}: cannot read the take (permission denied)")
        take = read_any_take(self.path)
        if not take.frames:
            raise FormatError("the take has no frames", path=self.path)
        t0 = take.frames[0].t
        self._frames = [f for f in take.frames if f.t - t0 >= self.start - 1e-9]
        if not self._frames:
            duration = take.frames[-1].t - t0
            raise ConfigError(f"--start {self.start} s is past the end of {self.path} ({duration:.2f} s long)")
        header = dataclasses.replace(take.header)
        header.meta = {**(header.meta or {}), "replay_of": self.path.name}
        self.fps = header.fps
        self.nominal_fps = header.fps * self.speed  # what the output-rate cap allows twice of
        return header

    def frames(self) -> Iterator[Frame]:
        frames = self._frames
        first_t = frames[0].t
        period = frames[-1].t - first_t + 1.0 / self.fps  # one loop, including the gap back to the start
        seq_step = frames[-1].seq - frames[0].seq + 1
        clock0 = time.monotonic()
        offset_t, offset_seq = 0.0, 0
        while not self._closed.is_set():
            for f in frames:
                due = clock0 + (f.t - first_t + offset_t) / self.speed
                delay = due - time.monotonic()
                if delay > 0 and self._closed.wait(delay):
                    return
                if self._closed.is_set():
                    return
                self.frames_played += 1
                yield dataclasses.replace(f, t=f.t + offset_t, seq=f.seq + offset_seq, sent=None)
            if not self.loop:
                return
            self.loops += 1
            offset_t += period
            offset_seq += seq_step

    def stats(self) -> dict:
        return {"frames_played": self.frames_played, "loops": self.loops}

    def close(self) -> None:
        self._closed.set()


SOURCE = ReplaySource
