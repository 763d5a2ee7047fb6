"""The reader process: runs one source, writes protocol lines on stdout, obeys commands on stdin.

Threads: the source thread pulls frames from ``Source.frames()`` and writes them;
the command thread reads stdin (its end means "stop"); the main thread waits for
a stop (SIGTERM, SIGINT, stdin closed, ``stop`` command, source finished) and
then closes the source, so the process exits within a second. Logs go to stderr.

A housekeeping thread sends a heartbeat ``status`` whenever nothing was written for
``HEARTBEAT_S`` (nobody tracked, a silent sender), so the client can tell a quiet
stream from a hung reader, and flushes frames the output-rate cap held back. Two caps
protect the client: at most ``--max-bodies`` bodies per frame (the best-tracked are
kept) and at most ``--max-fps`` frames per second (about twice the source's nominal
rate; frames that come sooner are merged into the next one written). Their counters
travel in every heartbeat and in the ``stats`` reply (``caps``).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from ..core.skeleton import Frame
from ..errors import ConfigError, DeviceError, FormatError, KinectRetargetError, ReaderError
from ..io.krec import frame_to_dict
from . import protocol
from .sources import SOURCES
from .sources.base import Source

log = logging.getLogger("kinect_retarget.reader")

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE = 0, 1, 2
STOP_GRACE_S = 0.5
"""How long the source thread gets to notice ``close()`` before the process exits anyway."""
LAST_LINE_GRACE_S = 0.3
"""How long the last ``stopped`` line may take to write (a client that stopped reading never takes it)."""
SIGNAL_POLL_S = 0.1
"""How often the main thread looks at the signal flag (a handler must not set an Event: see ``main``)."""
HEARTBEAT_S = 0.5
"""A ``status`` heartbeat goes out when nothing else was written for this long (the client calls 1 s silence)."""
REPORT_EVERY_S = 0.25
REPORT_EVERY_FRAMES = 8
"""A counter that changed (a cap, the source's rejected messages) is reported in a heartbeat after at
most this many frames or seconds, whichever comes first, so a steady stream cannot hide it."""
DEFAULT_MAX_BODIES = 6
"""Kinect v2 and Azure track at most six people; more in one frame is a sender gone wrong (or hostile)."""
RATE_CAP_FACTOR = 2.0
"""``--max-fps`` defaults to this times the source's nominal frame rate."""
RATE_BURST_S = 0.5
"""The rate cap is a token bucket: a burst of this many seconds' worth of frames passes unmerged
(scheduling jitter, a sender catching up), a sustained excess does not."""


class LineWriter:
    """Thread-safe writer of protocol lines to a binary stream; remembers when the reader went away."""

    def __init__(self, stream, on_broken=None):
        self._stream = stream
        self._lock = threading.Lock()
        self._on_broken = on_broken
        self.broken = False
        self.lines = 0
        self.oversized = 0
        self.last_write = time.monotonic()

    def write(self, message: dict) -> bool:
        try:
            data = protocol.encode(message)
        except protocol.ProtocolError as e:
            self.oversized += 1
            log.warning("not sent: %s", e)
            return False
        with self._lock:
            if self.broken:
                return False
            try:
                self._stream.write(data)
                self._stream.flush()
            except (BrokenPipeError, OSError, ValueError):
                self.broken = True
                if self._on_broken is not None:
                    self._on_broken()
                return False
            self.lines += 1
            self.last_write = time.monotonic()
        return True


class OutputCaps:
    """The two caps on what the reader writes: bodies per frame and frames per second, with counters.

    ``admit(frame, now)`` returns the frame to write now (capped to ``max_bodies``), or None
    when the rate is over ``max_fps`` (a token bucket holding ``RATE_BURST_S`` of frames); such a
    frame is held and merged with what follows (the newest frame's bodies win, bodies only in the
    held one are kept), and ``due(now)`` hands it over once a token is there. Thread-safe.
    """

    def __init__(self, max_bodies: int = DEFAULT_MAX_BODIES, max_fps: float = 0.0):
        self.max_bodies = int(max_bodies)
        self.max_fps = float(max_fps)
        self._lock = threading.Lock()
        self._held: Frame | None = None
        self._tokens: float | None = None
        self._refilled = 0.0
        self.counters = {"bodies_cut": 0, "frames_over_body_cap": 0, "frames_merged": 0}

    def _cap_bodies(self, frame: Frame) -> Frame:
        if self.max_bodies <= 0 or len(frame.bodies) <= self.max_bodies:
            return frame
        self.counters["frames_over_body_cap"] += 1
        self.counters["bodies_cut"] += len(frame.bodies) - self.max_bodies
        ranked = sorted(range(len(frame.bodies)), key=lambda i: -int(np.count_nonzero(frame.bodies[i].states)))
        keep = sorted(ranked[:self.max_bodies])
        return dataclasses.replace(frame, bodies=[frame.bodies[i] for i in keep])

    def admit(self, frame: Frame, now: float) -> Frame | None:
        frame = self._cap_bodies(frame)
        with self._lock:
            if self._held is not None:
                frame = _merge(self._held, frame)
                self._held = None
                self.counters["frames_merged"] += 1
            if not self._take_token(now):
                self._held = frame
                return None
            return frame

    def due(self, now: float) -> Frame | None:
        with self._lock:
            if self._held is None or not self._take_token(now):
                return None
            frame, self._held = self._held, None
            return frame

    def flush(self) -> Frame | None:
        """The held frame, if any, whatever the rate (the source has ended)."""
        with self._lock:
            frame, self._held = self._held, None
            return frame

    def _take_token(self, now: float) -> bool:
        if self.max_fps <= 0:
            return True
        capacity = max(2.0, self.max_fps * RATE_BURST_S)
        if self._tokens is None:
            self._tokens = capacity
        else:
            self._tokens = min(capacity, self._tokens + (now - self._refilled) * self.max_fps)
        self._refilled = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def report(self) -> dict:
        with self._lock:
            return {**self.counters, "max_bodies": self.max_bodies, "max_fps": round(self.max_fps, 3)}


def _merge(older: Frame, newer: Frame) -> Frame:
    ids = {b.id for b in newer.bodies}
    bodies = list(newer.bodies) + [b for b in older.bodies if b.id not in ids]
    return dataclasses.replace(newer, bodies=bodies)


def load_source_class(name: str):
    """The ``Source`` subclass for ``--source NAME``; ``ConfigError`` naming the known ones otherwise."""
    module_name = SOURCES.get(name)
    if module_name is None:
        raise ConfigError(f"unknown source {name!r}; known: {', '.join(sorted(SOURCES))}")
    try:
        module = importlib.import_module(f"{__package__}.sources.{module_name}")
    except ModuleNotFoundError as e:
        if e.name and e.name.endswith(f"sources.{module_name}"):
            raise ConfigError(f"source {name!r} is not available in this version") from None
        raise DeviceError(f"source {name!r} needs the Python package {e.name!r}, which is missing; "
                          "reinstall the add-on (its wheels carry it)") from None
    cls = getattr(module, "SOURCE", None)
    if cls is None:  # no SOURCE alias: the module's Source subclass of that name

        found = [v for v in vars(module).values()
                 if isinstance(v, type) and issubclass(v, Source) and v is not Source and v.name == name]
        if len(found) != 1:
            raise ConfigError(f"module {module.__name__} must define one Source subclass named {name!r} "
                              "(or SOURCE = that class)")
        cls = found[0]
    return cls


def build_parser(source_cls=None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m kinect_retarget.reader",
        description="Kinect Retarget reader: body frames as NDJSON on stdout (docs/PROTOCOL.md).")
    parser.add_argument("--source", default=None, help=f"one of: {', '.join(SOURCES)}")
    parser.add_argument("--list-devices", action="store_true", help="print what is plugged in as JSON and exit")
    parser.add_argument("--serve", metavar="[HOST:]PORT", default=None,
                        help="also serve hello+frames to TCP clients (binds 127.0.0.1 unless HOST is given)")
    parser.add_argument("--token", default=None,
                        help="shared secret a TCP client must send first (or set KINECT_RETARGET_TOKEN)")
    parser.add_argument("--ignore-stdin", action="store_true",
                        help="do not stop when stdin closes (for a standalone bridge under nohup/systemd)")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    parser.add_argument("--max-bodies", type=int, default=DEFAULT_MAX_BODIES, metavar="N",
                        help=f"bodies per frame at most, the best-tracked kept (default {DEFAULT_MAX_BODIES}; 0 = no cap)")
    parser.add_argument("--max-fps", type=float, default=None, metavar="F",
                        help=f"frames per second at most, sooner ones merged into the next (default "
                             f"{RATE_CAP_FACTOR:g} x the source's rate; 0 = no cap)")
    if source_cls is not None:
        group = parser.add_argument_group(f"{source_cls.name} source")
        source_cls.add_arguments(group)
    return parser


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, type | None]:
    pre, _ = build_parser().parse_known_args(argv)
    if pre.list_devices:
        return pre, None
    if pre.source is None:
        raise ConfigError("--source NAME is required (or --list-devices)")
    source_cls = load_source_class(pre.source)
    args = build_parser(source_cls).parse_args(argv)
    if args.token is None:
        args.token = os.environ.get(protocol.TOKEN_ENV) or None
    return args, source_cls


def list_devices_json() -> dict:
    """What ``--list-devices`` prints: engineer D's ``devices.list_devices()`` when it is there."""
    try:
        devices = importlib.import_module(f"{__package__}.devices")
    except ModuleNotFoundError as e:
        if e.name and e.name.endswith(".devices"):
            return {"devices": [], "note": "device detection is not part of this build yet"}
        return {"devices": [], "note": f"device detection needs the Python package {e.name!r} (missing)"}
    scan = getattr(devices, "scan_devices", None)
    if scan is not None:  # the full scan also says why USB could not be listed, in words to act on
        result = scan()
        out = result.as_dict()
        out["text"] = result.text()
        return out
    found = devices.list_devices()
    return {"devices": [d if isinstance(d, dict) else getattr(d, "__dict__", str(d)) for d in found]}


class Reader:
    """One run of the reader: a source, the output, the command loop and the optional TCP bridge."""

    def __init__(self, args: argparse.Namespace, source_cls, out_stream, in_stream):
        self.args = args
        self.source_cls = source_cls
        self.stop = threading.Event()
        self.stop_reason = "running"
        self.exit_code = EXIT_OK
        self.out = LineWriter(out_stream, on_broken=lambda: self.request_stop("stdout closed"))
        self.in_stream = in_stream
        self.source = None
        self.bridge = None
        self.frames_sent = 0
        self.signalled: int | None = None
        self._frame_lock = threading.Lock()
        self.caps = OutputCaps(getattr(args, "max_bodies", DEFAULT_MAX_BODIES), 0.0)
        self.rejected_commands = 0
        self._reported: dict | None = None
        self._reported_at = 0.0
        self._frames_since_report = 0

    # ---------------------------------------------------------------- output

    def emit(self, message: dict) -> None:
        self.out.write(message)
        if self.bridge is not None:
            self.bridge.broadcast(message)

    def request_stop(self, reason: str, code: int | None = None) -> None:
        if not self.stop.is_set():
            self.stop_reason = reason
            if code is not None:
                self.exit_code = code
            self.stop.set()

    # ---------------------------------------------------------------- threads

    def _source_loop(self) -> None:
        try:
            for frame in self.source.frames():
                if self.stop.is_set():
                    break
                frame = self.caps.admit(frame, time.monotonic())
                if frame is not None:
                    self._write_frame(frame)
            else:
                if not self.stop.is_set():
                    held = self.caps.flush()
                    if held is not None:  # the source's last frame is never lost to the rate cap
                        self._write_frame(held)
                    with self._frame_lock:
                        self.emit(protocol.status_message("ended", frames=self.frames_sent, **self._counters()))
                    self.request_stop("source ended", EXIT_OK)
        except KinectRetargetError as e:
            if not self.stop.is_set():
                log.error("%s", e)
                self.emit(protocol.error_message(str(e), kind=type(e).__name__, fatal=True))
                self.request_stop(f"source failed: {e}", EXIT_USAGE if isinstance(e, (ConfigError, FormatError))
                                  else EXIT_INTERNAL)
        except Exception as e:  # a source bug: say so on both channels, exit 1 so the client restarts
            if not self.stop.is_set():
                traceback.print_exc()
                self.emit(protocol.error_message(f"source crashed: {type(e).__name__}: {e}",
                                                 kind=type(e).__name__, fatal=True))
                self.request_stop("source crashed", EXIT_INTERNAL)

    def _write_frame(self, frame: Frame) -> None:
        with self._frame_lock:
            message = {"type": "frame", **frame_to_dict(frame), "sent": time.time()}
            self.emit(message)
            self.frames_sent += 1
            self._frames_since_report += 1
            if self._frames_since_report >= REPORT_EVERY_FRAMES:
                self._report(time.monotonic(), only_if_changed=True)

    def _counters(self) -> dict:
        out = {"caps": self.caps.report(), "rejected_commands": self.rejected_commands}
        source_stats = getattr(self.source, "stats", None)
        if callable(source_stats):
            out["source"] = source_stats()
        return out

    def _report(self, now: float, *, only_if_changed: bool) -> None:
        """A heartbeat ``status`` with the counters; ``only_if_changed``: skip it when they are as last sent."""
        counters = self._counters()
        if only_if_changed and counters == self._reported:
            return
        self._reported, self._reported_at, self._frames_since_report = counters, now, 0
        self.emit(protocol.status_message("running", heartbeat=True, frames=self.frames_sent, **counters))

    def _housekeeping(self) -> None:
        """Its own thread, as a write may block on a client that stopped reading (the main thread must not)."""
        while not self.stop.wait(SIGNAL_POLL_S):
            try:
                self._tick()
            except Exception:  # housekeeping must never end the reader
                traceback.print_exc()

    def _tick(self) -> None:
        """Every ``SIGNAL_POLL_S``: held frames that are due, heartbeats."""
        now = time.monotonic()
        held = self.caps.due(now)
        if held is not None:
            self._write_frame(held)
        quiet = now - self.out.last_write >= HEARTBEAT_S
        if quiet or now - self._reported_at >= REPORT_EVERY_S:
            with self._frame_lock:
                self._report(now, only_if_changed=not quiet)

    def _command_loop(self) -> None:
        try:
            self._read_commands()
        except BaseException as e:  # the last resort: a reader that cannot hear "stop" must not go on
            traceback.print_exc()
            self.emit(protocol.error_message(f"command thread failed: {type(e).__name__}: {e}",
                                             kind=type(e).__name__, fatal=True))
            self.request_stop("command thread failed", EXIT_INTERNAL)

    def _read_commands(self) -> None:
        while not self.stop.is_set():
            try:
                raw = self.in_stream.readline(protocol.MAX_LINE_BYTES + 1)
            except (OSError, ValueError):
                raw = b""
            if not raw:
                if not self.args.ignore_stdin:
                    self.request_stop("stdin closed")
                return
            if not raw.strip():
                continue
            if len(raw) > protocol.MAX_LINE_BYTES and not raw.endswith(b"\n"):
                while raw and not raw.endswith(b"\n"):  # drop the rest of it, so it is one error, not many
                    raw = self.in_stream.readline(protocol.MAX_LINE_BYTES)
                self.rejected_commands += 1
                self.emit(protocol.error_message(f"command line longer than {protocol.MAX_LINE_BYTES} bytes ignored",
                                                 kind="ProtocolError"))
                continue
            try:
                reply = self.handle_command_line(raw)
            except Exception as e:  # one command, however odd, gets one error reply; the loop goes on
                traceback.print_exc()
                self.rejected_commands += 1
                reply = protocol.error_message(f"command failed: {type(e).__name__}: {e}", kind=type(e).__name__)
            self.emit(reply)

    def handle_command_line(self, raw: bytes) -> dict:
        """The reply (a ``status`` or ``error`` message) to one command line."""
        try:
            command = protocol.decode_command(raw)
        except protocol.ProtocolError as e:
            self.rejected_commands += 1
            log.warning("command rejected: %s", e)
            return protocol.error_message(str(e), kind="ProtocolError")
        name = command.pop("cmd")
        reply_id = command.pop("id", None)
        extra = {"cmd": name} if reply_id is None else {"cmd": name, "id": reply_id}
        if name == "stop":
            self.request_stop("stop command")
            return protocol.status_message("stopping", ok=True, **extra)
        if name == "ping":
            return protocol.status_message("running", ok=True, **extra)
        if name == "stats":
            stats = {"frames_sent": self.frames_sent, "lines": self.out.lines, "oversized": self.out.oversized,
                     **self._counters()}
            if self.bridge is not None:
                stats["bridge"] = self.bridge.stats()
            return protocol.status_message("running", ok=True, stats=stats, **extra)
        try:
            result = self.source.command(name, command)
        except KinectRetargetError as e:
            return protocol.error_message(str(e), kind=type(e).__name__, ok=False, **extra)
        except Exception as e:  # a source bug in one command must not end the stream
            traceback.print_exc()
            return protocol.error_message(f"command {name!r} failed: {type(e).__name__}: {e}",
                                          kind=type(e).__name__, ok=False, **extra)
        return protocol.status_message("running", ok=True, result=result or {}, **extra)

    # ---------------------------------------------------------------- run

    def run(self) -> int:
        self.source = self.source_cls(self.args)
        if hasattr(self.source, "notify"):  # a source that reports what it found (the osc sender profile)
            self.source.notify = lambda **fields: self.emit(protocol.status_message("running", **fields))
        try:
            header = self.source.open()
            self.caps.max_fps = self._max_fps(header)
            if self.args.serve:
                from .sources.tcp import BridgeServer

                self.bridge = BridgeServer.from_spec(self.args.serve, self.args.token)
            hello = protocol.hello_message(header, pid=os.getpid(), reader=str(Path(__file__).resolve().parent))
            if self.bridge is not None:
                self.bridge.start(hello)
            self.out.write(hello)
            if self.bridge is not None:
                self.out.write(protocol.status_message("serving", host=self.bridge.host, port=self.bridge.port))
            log.info("reader started: source %s, joint set %s, %.0f fps", header.source, header.joint_set,
                     header.fps)
            threading.Thread(target=self._command_loop, name="reader-commands", daemon=True).start()
            source_thread = threading.Thread(target=self._source_loop, name="reader-source", daemon=True)
            source_thread.start()
            threading.Thread(target=self._housekeeping, name="reader-heartbeat", daemon=True).start()
            while not self.stop.wait(SIGNAL_POLL_S):
                if self.signalled is not None:
                    self.request_stop(f"signal {signal.Signals(self.signalled).name}")
            log.info("reader stopping: %s", self.stop_reason)
        finally:
            self._shutdown()
        source_thread.join(STOP_GRACE_S)
        if source_thread.is_alive():
            log.warning("the source did not stop within %.1f s; exiting anyway", STOP_GRACE_S)
        self._write_last(protocol.status_message("stopped", reason=self.stop_reason, frames=self.frames_sent,
                                                 **self._counters()))
        return self.exit_code

    def _max_fps(self, header) -> float:
        """``--max-fps``, else twice the source's nominal rate (a replay's is its take's rate times --speed)."""
        given = getattr(self.args, "max_fps", None)
        if given is not None:
            return max(0.0, float(given))
        nominal = float(getattr(self.source, "nominal_fps", None) or header.fps or 30.0)
        return RATE_CAP_FACTOR * nominal

    def _write_last(self, message: dict) -> None:
        """Best effort: a client that stopped reading (a frozen Blender) has a full pipe, and the
        write would block for ever; the process exits after ``LAST_LINE_GRACE_S`` either way."""
        writer = threading.Thread(target=self.out.write, args=(message,), name="reader-last-line", daemon=True)
        writer.start()
        writer.join(LAST_LINE_GRACE_S)

    def _shutdown(self) -> None:
        self.stop.set()
        try:
            self.source.close()
        except Exception:  # closing a half-open device must not hide why we stopped
            traceback.print_exc()
        if self.bridge is not None:
            self.bridge.close()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = sys.stdout.buffer
    # Everything else that prints goes to stderr, so stray prints cannot corrupt the protocol.
    sys.stdout = sys.stderr
    out_writer = LineWriter(out)
    try:
        args, source_cls = parse_args(argv)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        out_writer.write(protocol.error_message(str(e), kind="ConfigError", fatal=True))
        return EXIT_USAGE
    except DeviceError as e:
        print(f"error: {e}", file=sys.stderr)
        out_writer.write(protocol.error_message(str(e), kind="DeviceError", fatal=True))
        return EXIT_USAGE
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s reader[%(process)d] %(levelname)s %(message)s")
    if args.list_devices:
        out.write((json.dumps(list_devices_json(), indent=2) + "\n").encode("utf-8"))
        out.flush()
        return EXIT_OK
    reader = Reader(args, source_cls, out, sys.stdin.buffer)

    def on_signal(signum, _frame):
        # Only a plain assignment: the handler runs in the main thread between two bytecodes, possibly
        # while that thread holds the stop Event's lock inside Event.wait(), and Event.set() would then
        # deadlock on it (seen under load). The main loop turns the flag into a stop within 0.1 s.
        reader.signalled = signum

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        code = reader.run()
    except (ConfigError, DeviceError, ReaderError, KinectRetargetError) as e:
        log.error("%s", e)
        reader.out.write(protocol.error_message(str(e), kind=type(e).__name__, fatal=True))
        # Bad settings, bad input and a missing device are the user's to fix: a restart cannot help.
        code = EXIT_USAGE if isinstance(e, (ConfigError, DeviceError, FormatError)) else EXIT_INTERNAL
    except Exception as e:
        traceback.print_exc()
        reader.out.write(protocol.error_message(f"reader crashed: {type(e).__name__}: {e}",
                                                kind=type(e).__name__, fatal=True))
        code = EXIT_INTERNAL
    return code
