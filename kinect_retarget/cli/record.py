"""``python -m kinect_retarget record``: record a live (or replayed) source to a ``.krec`` take, headless.

    python -m kinect_retarget record --out take.krec --duration 10 -- --source kinect2
    python -m kinect_retarget record --out copy.krec -- --source tcp --connect host:7400 --token T

Everything after ``--`` goes to the reader subprocess unchanged (see docs/PROTOCOL.md).
The take is written as frames arrive (append-only, flushed per frame), so Ctrl-C or a
crash keeps what was recorded; a reader that dies, or stays silent for 10 s, is restarted and
recording goes on, the gap marked in the take (docs/FORMATS.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..errors import ConfigError, ReaderError
from ..io.krec import KrecWriter
from ..reader.client import ENDED, FAILED, ReaderClient, STOPPED

HELLO_TIMEOUT_S = 15.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="the take file to write (.krec)")
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="stop after this many seconds (default: until the source ends or Ctrl-C)")
    parser.add_argument("--frames", type=int, default=None, metavar="N", help="stop after N frames")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    parser.add_argument("--python", default=None, help="interpreter for the reader (default: this one)")
    parser.add_argument("reader_args", nargs=argparse.REMAINDER,
                        help="-- then the reader's arguments, e.g. -- --source replay --input take.krec")


def run(args: argparse.Namespace) -> int:
    reader_args = list(args.reader_args)
    if reader_args[:1] == ["--"]:
        reader_args = reader_args[1:]
    if "--source" not in reader_args:
        raise ConfigError("record needs the reader's arguments after --, e.g. -- --source kinect2")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.frames is not None and args.frames <= 0:
        raise ConfigError(f"--frames must be positive, got {args.frames}")
    if args.out.suffix.lower() != ".krec":
        raise ConfigError(f"--out {args.out}: takes are recorded as .krec")
    if args.out.exists():
        if not args.overwrite:
            raise ConfigError(f"--out {args.out} exists; pass --overwrite to replace it")
        args.out.unlink()

    done_states = (ENDED, STOPPED, FAILED)
    written = 0
    with ReaderClient(reader_args, interpreter=args.python) as client:
        client.wait_for(lambda c: c.header is not None or c.status in done_states, HELLO_TIMEOUT_S)
        if client.header is None:
            raise ReaderError(f"the reader did not start: {client.last_error or 'no hello within 15 s'}")
        started = time.monotonic()
        with KrecWriter(args.out, client.header) as writer:
            try:
                while True:
                    for frame in client.drain():
                        writer.write(frame)
                        written += 1
                        if args.frames is not None and written >= args.frames:
                            break
                    if args.frames is not None and written >= args.frames:
                        break
                    if args.duration is not None and time.monotonic() - started >= args.duration:
                        break
                    if client.status in done_states:
                        for frame in client.drain():  # what arrived before it ended
                            writer.write(frame)
                            written += 1
                        break
                    client.check_watchdog()  # a reader silent for too long is killed, so it restarts
                    # Sleep until something arrives (or the next deadline check), never spin.
                    client.wait_for(lambda c: c.pending > 0 or c.status in done_states, 0.5)
            except KeyboardInterrupt:
                print("interrupted: the take keeps what was recorded", file=sys.stderr)
        stats = client.stats()
    print(f"recorded {written} frames to {args.out} (dropped {stats['dropped']}, restarts {stats['restarts']}, "
          f"reader {stats['status']})", file=sys.stderr)
    if stats["status"] == FAILED and written == 0:
        raise ReaderError(f"nothing recorded: {stats['last_error']}")
    return 0
