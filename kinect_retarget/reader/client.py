"""``ReaderClient``: starts and owns the reader subprocess and collects its frames (bpy-free).

One I/O thread per client reads the reader's stdout, parses each line into a
``Frame`` (``io.krec.frame_from_dict``) and keeps two views of the stream:
``latest()`` — the newest pose of each body, for display — and ``drain()`` —
every frame since the last drain, for the take (nothing already received is
ever lost, not even across a reader restart). A reader that dies is restarted
with exponential back-off; a reader that is incompatible or misconfigured is
not (a restart would fail the same way) and ``status`` says why. The main
thread never waits on the child except in ``close()``.

    with ReaderClient(["--source", "replay", "--input", "take.krec"]) as client:
        client.wait_frames(30, timeout=5)
        frames = client.drain()
"""

from __future__ import annotations

import collections
import importlib.util
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..core.skeleton import Body, Frame, TakeHeader, joint_set
from ..errors import ReaderError
from ..io.krec import frame_from_dict
from . import protocol

log = logging.getLogger("kinect_retarget.reader.client")

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The add-on package folder, whatever it is imported as (``kinect_retarget``, ``bl_ext.user_default.…``)."""

# Client states (``ReaderClient.status``).
IDLE, STARTING, RUNNING, RESTARTING, ENDED, STOPPED, FAILED, CLOSED = (
    "idle", "starting", "running", "restarting", "ended", "stopped", "failed", "closed")

EXIT_USAGE = 2
SILENT_AFTER_S = 1.0
"""No line at all from a running reader for this long is silence (it sends a heartbeat at least every
0.5 s, see ``reader.main.HEARTBEAT_S``): the UI says so and the next frame carries a gap marker."""
SILENCE_RESTART_S = 10.0
"""Default silence after which ``check_watchdog()`` kills the reader, so the restart policy starts a new one."""


def reader_command(source_args: Sequence[str], *, interpreter: str | None = None,
                   package_dir: Path = PACKAGE_DIR) -> list[str]:
    """The argv that starts the reader of the package in ``package_dir``.

    ``-m <folder name>.reader`` runs the package under its folder's own name with the
    folder's parent on ``PYTHONPATH`` (see ``reader_env``), so it works whatever name
    Blender imports the extension under. ``-P`` (Python 3.11+) keeps the current
    directory off ``sys.path``, so a different ``kinect_retarget`` folder there cannot
    shadow this one.
    """
    name = package_dir.name
    if not name.isidentifier():
        raise ReaderError(f"the add-on folder {package_dir} is not a valid Python package name; "
                          "reinstall the extension so its folder is named like 'kinect_retarget'")
    return [interpreter or sys.executable, "-P", "-m", f"{name}.reader", *map(str, source_args)]


def default_wheel_paths() -> list[str]:
    """Folders this interpreter imports the reader's third-party packages from (Blender adds the
    extension wheels' folder to ``sys.path`` at run time; a child process would not have it)."""
    paths = []
    for module in ("pythonosc", "usb", "numpy"):
        mod = sys.modules.get(module)
        if mod is None:
            try:
                spec = importlib.util.find_spec(module)
            except (ImportError, ValueError):
                spec = None
            origin = spec.origin if spec is not None else None
        else:
            origin = getattr(mod, "__file__", None)
        if origin:
            folder = str(Path(origin).resolve().parents[1])
            if folder not in paths:
                paths.append(folder)
    return paths


def reader_env(*, package_dir: Path = PACKAGE_DIR, wheels_dirs: Sequence[str | os.PathLike] = (),
               extra: dict | None = None) -> dict:
    """The child's environment: ours plus ``PYTHONPATH`` = package parent, wheels, the old value."""
    env = dict(os.environ)
    parts = [str(package_dir.parent), *map(str, wheels_dirs)]
    if env.get("PYTHONPATH"):
        parts.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(parts))
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONIOENCODING"] = "utf-8"
    env.pop("PYTHONSTARTUP", None)
    if extra:
        env.update(extra)
    return env


def describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class ReaderClient:
    """The reader subprocess and everything it sent, shared safely with one I/O thread.

    ``source_args`` are the reader's arguments, e.g. ``["--source", "osc", "--port", "7000"]``.
    ``interpreter`` overrides ``sys.executable``; ``command`` replaces the whole argv (tests use
    it for fake readers). ``restart``: restart a reader that died, waiting ``backoff[0]`` s, then
    twice as long each time up to ``backoff[1]``; the wait resets after ``stable_after`` s of
    running. ``max_pending`` bounds the undrained frames (the oldest beyond it are counted in
    ``overflow``); ``latency_samples`` bounds the receive-latency sample.

    ``clock`` (seconds, ``time.monotonic`` by default; tests inject their own) stamps every line
    that arrives: ``silent_for()`` is how long the running reader has said nothing, and
    ``check_watchdog()``, called by the consumer (each capture tick, the record loop), kills a
    reader silent for ``silence_restart`` s. The first frame after a restart or a silence
    carries ``meta["gap"]`` (docs/FORMATS.md), and a restarted reader's times are shifted so
    the stream's ``t`` never goes back. A line that cannot be decoded, or any exception while
    handling one, is counted in ``rejected`` and skipped; the stream goes on.
    """

    def __init__(self, source_args: Sequence[str] = (), *, interpreter: str | None = None,
                 command: Sequence[str] | None = None, wheels_dirs: Sequence[str | os.PathLike] | None = None,
                 env: dict | None = None, restart: bool = True, backoff: tuple[float, float] = (0.5, 8.0),
                 stable_after: float = 10.0, max_pending: int = 1_000_000, latency_samples: int = 4096,
                 package_dir: Path | None = None, clock: Callable[[], float] = time.monotonic,
                 silence_restart: float | None = SILENCE_RESTART_S):
        self.source_args = list(map(str, source_args))
        self.package_dir = Path(package_dir) if package_dir is not None else PACKAGE_DIR
        self._command = list(command) if command is not None else reader_command(
            self.source_args, interpreter=interpreter, package_dir=self.package_dir)
        wheels = default_wheel_paths() if wheels_dirs is None else list(wheels_dirs)
        self._env = reader_env(package_dir=self.package_dir, wheels_dirs=wheels, extra=env)
        self.restart_enabled = restart
        self.backoff = (float(backoff[0]), float(backoff[1]))
        self.stable_after = float(stable_after)
        self.clock = clock
        self.silence_restart = silence_restart

        # Re-entrant so a wait_for() predicate may call stats(), latest() or stderr_tail.
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._closing = threading.Event()
        self._pending: collections.deque[Frame] = collections.deque()
        self._max_pending = int(max_pending)
        self._latest: dict[str, tuple[float, Body]] = {}
        self._latest_frame: Frame | None = None
        self._events: collections.deque[dict] = collections.deque(maxlen=256)
        self._latency_ms: collections.deque[float] = collections.deque(maxlen=int(latency_samples))
        self._stderr_tail: collections.deque[str] = collections.deque(maxlen=40)
        self._proc: subprocess.Popen | None = None
        self._io_thread: threading.Thread | None = None
        self._stderr_threads: list[threading.Thread] = []

        self.header: TakeHeader | None = None
        self.hello: dict | None = None
        """The newest reader's ``hello`` as sent (``pid``, ``reader`` folder, header fields)."""
        self.generation = 0
        """How many readers have said hello; it goes up by one at each restart."""
        self.status = IDLE
        self.last_error: str | None = None
        self.serving: dict | None = None
        self.source_status: str | None = None
        self._n_joints = 0
        self._last_seq: int | None = None
        self._ended = False
        self._fatal: str | None = None
        self._incompatible = False
        self.counters = collections.Counter(frames=0, dropped=0, overflow=0, parse_errors=0, protocol_errors=0,
                                            restarts=0, oversized=0, lines=0, rejected=0, crashes=0,
                                            watchdog_restarts=0, gaps=0)
        self.reader_status: dict = {}
        """The reader's newest heartbeat ``status`` (its own counters: ``caps``, frames sent)."""
        self._last_line_at: float | None = None
        self._last_frame_at: float | None = None
        self._last_t: float | None = None
        self._gap: dict | None = None
        self._rebase = False
        self._t_shift = 0.0
        self._kill_reason: str | None = None
        self._fps = 30.0

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> "ReaderClient":
        """Start the reader and the I/O thread; returns at once (frames arrive in the background)."""
        with self._lock:
            if self._io_thread is not None:
                raise ReaderError("this ReaderClient was started already; make a new one")
            self.status = STARTING
        self._io_thread = threading.Thread(target=self._run, name="reader-client-io", daemon=True)
        self._io_thread.start()
        return self

    def close(self, timeout: float = 2.0) -> None:
        """Stop the reader (stdin closed, then SIGTERM, then SIGKILL) and join every thread."""
        with self._lock:
            self._closing.set()
            proc = self._proc
            self._changed.notify_all()
        if proc is not None:
            _stop_process(proc, timeout)
        if self._io_thread is not None:
            self._io_thread.join(timeout + 2.0)
        for t in self._stderr_threads:
            t.join(1.0)
        with self._lock:
            self.status = CLOSED
            self._changed.notify_all()

    def __enter__(self) -> "ReaderClient":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def pid(self) -> int | None:
        proc = self._proc
        return None if proc is None or proc.poll() is not None else proc.pid

    @property
    def alive(self) -> bool:
        return self.pid is not None

    # ---------------------------------------------------------------- data out

    def drain(self) -> list[Frame]:
        """Every frame received since the last drain, in arrival order (for the take)."""
        with self._lock:
            frames = list(self._pending)
            self._pending.clear()
        return frames

    @property
    def pending(self) -> int:
        """How many frames ``drain()`` would return now."""
        with self._lock:
            return len(self._pending)

    def latest(self, max_age: float | None = None) -> dict[str, Body]:
        """The newest pose of each body (for display), by body id.

        ``max_age`` (seconds of take time) leaves out bodies not seen for that long before the
        newest frame, so a performer who walked away does not stay on screen for ever.
        """
        with self._lock:
            if self._latest_frame is None:
                return {}
            now = self._latest_frame.t
            return {bid: body for bid, (t, body) in self._latest.items() if max_age is None or now - t <= max_age}

    def latest_frame(self) -> Frame | None:
        """The newest frame received, or None."""
        with self._lock:
            return self._latest_frame

    def events(self) -> list[dict]:
        """Status and error messages received since the last call (command replies among them)."""
        with self._lock:
            out = list(self._events)
            self._events.clear()
        return out

    def stats(self) -> dict:
        """Counters for the UI and the benchmarks: frames, dropped (sequence gaps the source or a
        bridge left), overflow, parse/protocol errors, restarts, and receive latency in ms (reader's
        ``sent`` stamp to parsed here) as p50/p95/mean over the last ``latency_samples`` frames."""
        with self._lock:
            out = dict(self.counters)
            lat = np.array(self._latency_ms, dtype=np.float64)
            out.update(status=self.status, last_error=self.last_error, pending=len(self._pending),
                       source_status=self.source_status,
                       generation=self.generation, latency_samples=int(lat.size), silent_for=self.silent_for(),
                       caps=dict(self.reader_status.get("caps") or {}))
        if lat.size:
            out["latency_recv_ms_p50"] = float(np.percentile(lat, 50))
            out["latency_recv_ms_p95"] = float(np.percentile(lat, 95))
            out["latency_recv_ms_mean"] = float(lat.mean())
        else:
            out["latency_recv_ms_p50"] = out["latency_recv_ms_p95"] = out["latency_recv_ms_mean"] = None
        return out

    def silent_for(self) -> float:
        """Seconds (of ``clock``) since the running reader's last line; 0 unless it is running."""
        with self._lock:
            if self.status != RUNNING or self._last_line_at is None:
                return 0.0
            return max(0.0, self.clock() - self._last_line_at)

    def check_watchdog(self) -> float:
        """``silent_for()``, after killing the reader when it is ``silence_restart`` s or more (a hung
        driver, a stopped process): the restart policy then starts a new one, and says why."""
        silent = self.silent_for()
        if self.silence_restart is None or silent < self.silence_restart:
            return silent
        with self._lock:
            proc = self._proc
            if proc is None or proc.poll() is not None or self._kill_reason is not None:
                return silent
            self._kill_reason = f"reader silent for {silent:.0f} s"
            self.counters["watchdog_restarts"] += 1
        log.warning("%s: killing it so it restarts", self._kill_reason)
        _kill(proc)
        return silent

    def wait_for(self, predicate: Callable[["ReaderClient"], bool], timeout: float) -> bool:
        """Block until ``predicate(self)`` holds (checked on every message) or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
            return True

    def wait_frames(self, count: int, timeout: float) -> bool:
        """Block until ``count`` frames in all have arrived (not drained ones: all since start)."""
        return self.wait_for(lambda c: c.counters["frames"] >= count, timeout)

    def wait_status(self, states: str | Sequence[str], timeout: float) -> bool:
        states = (states,) if isinstance(states, str) else tuple(states)
        return self.wait_for(lambda c: c.status in states, timeout)

    # ---------------------------------------------------------------- commands

    def send(self, cmd: str, **args) -> None:
        """Send one command to the reader, e.g. ``send("tilt", degrees=10)``; the reply comes back
        as a ``status`` or ``error`` event. ``ReaderError`` if no reader is running."""
        line = protocol.encode({"cmd": cmd, **args})
        # Its own lock, not self._lock: a write that waits on a full pipe must never hold up the I/O thread.
        with self._send_lock:
            proc = self._proc
            if proc is None or proc.poll() is not None or proc.stdin is None:
                raise ReaderError(f"cannot send {cmd!r}: the reader is not running ({self.status})")
            try:
                proc.stdin.write(line)
                proc.stdin.flush()
            except (BrokenPipeError, OSError, ValueError):
                raise ReaderError(f"cannot send {cmd!r}: the reader has gone away") from None

    # ---------------------------------------------------------------- I/O thread

    def _spawn(self) -> subprocess.Popen | None:
        kwargs: dict = {}
        if os.name == "posix":
            kwargs["start_new_session"] = True  # Ctrl-C in Blender's terminal is ours to handle, not the reader's
        else:
            kwargs["creationflags"] = getattr(subprocess, "CREATE_NEW_PROCESS_GROUP", 0)
        with self._lock:
            if self._closing.is_set():
                return None
            self._proc = subprocess.Popen(self._command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, env=self._env, **kwargs)
            self._ended, self._fatal, self._incompatible = False, None, False
            self._stderr_tail.clear()
            proc = self._proc
        t = threading.Thread(target=self._read_stderr, args=(proc,), name="reader-client-stderr", daemon=True)
        t.start()
        self._stderr_threads = [x for x in self._stderr_threads if x.is_alive()] + [t]
        return proc

    def _run(self) -> None:
        try:
            self._run_readers()
        except BaseException as e:  # the last resort: say why, never a silent dead thread
            log.exception("the reader client's I/O thread failed")
            proc = self._proc
            if proc is not None:
                _kill(proc)
            self._set_status(FAILED, f"the reader connection failed ({type(e).__name__}: {e})")

    def _run_readers(self) -> None:
        attempt = 0
        while not self._closing.is_set():
            try:
                proc = self._spawn()
            except OSError as e:
                self._set_status(FAILED, f"cannot start the reader ({self._command[0]}): {e}")
                return
            if proc is None:
                return
            started = time.monotonic()
            try:
                self._read_stdout(proc)
            except Exception as e:  # a bug in handling one line must not end the capture: restart instead
                log.exception("reading the reader's output failed")
                with self._lock:
                    self.counters["crashes"] += 1
                    self._kill_reason = f"reading its output failed ({type(e).__name__}: {e})"
                _kill(proc)
            code = proc.wait()
            self._release(proc)
            if self._closing.is_set():
                return
            ran_for = time.monotonic() - started
            reason = describe_exit(code)
            with self._lock:
                killed_because, self._kill_reason = self._kill_reason, None
            if killed_because is not None:
                reason = f"{killed_because}; {reason}"
            if self._incompatible:
                self._set_status(FAILED, self.last_error)
                return
            if code == 0:
                self._set_status(ENDED if self._ended else STOPPED, None if self._ended else f"reader stopped ({reason})")
                return
            detail = self._fatal or self._stderr_problem() or reason
            if code == EXIT_USAGE:
                self._set_status(FAILED, f"reader refused to run: {detail}")
                return
            if not self.restart_enabled:
                self._set_status(FAILED, f"reader died ({reason}): {detail}")
                return
            if ran_for >= self.stable_after:
                attempt = 0
            delay = min(self.backoff[1], self.backoff[0] * (2 ** attempt))
            attempt += 1
            with self._lock:
                self.counters["restarts"] += 1
                self._gap = {"reason": f"reader restarted ({reason})"}
            self._set_status(RESTARTING, f"reader died ({reason}); restarting in {delay:.1f} s"
                             + (f" — {detail}" if detail != reason else ""))
            log.warning("%s", self.last_error)
            if self._closing.wait(delay):
                return

    def _stderr_problem(self) -> str | None:
        """The last error the dead reader logged (an ERROR line or an exception's last line), if any."""
        with self._lock:
            lines = list(self._stderr_tail)
        for line in reversed(lines):
            if " ERROR " in line or " CRITICAL " in line or re.match(r"^[\w.]+(Error|Exception)\b", line):
                return line
        return None

    def _release(self, proc: subprocess.Popen) -> None:
        """Close a finished reader's pipes once its stderr is read to the end."""
        for t in self._stderr_threads:
            t.join(1.0)
        for stream in (proc.stdout, proc.stderr):
            try:
                stream.close()
            except (OSError, ValueError):
                pass
        with self._send_lock:
            try:
                proc.stdin.close()
            except (OSError, ValueError):
                pass

    def _read_stdout(self, proc: subprocess.Popen) -> None:
        stream = proc.stdout
        limit = protocol.MAX_LINE_BYTES
        while True:
            try:
                raw = stream.readline(limit + 1)
            except (OSError, ValueError):
                return
            if not raw:
                return
            if len(raw) > limit and not raw.endswith(b"\n"):
                self._skip_rest_of_line(stream, limit)
                self._problem("oversized", f"reader sent a line longer than {limit} bytes; skipped it")
                continue
            self._note_line()
            if raw.strip():
                try:
                    self._handle_line(raw, proc)
                except Exception as e:  # one line, however odd, is one rejected line
                    self._problem("rejected", f"reader sent a line that could not be handled "
                                              f"({type(e).__name__}: {e}); skipped it")

    def _note_line(self) -> None:
        """Stamp a line's arrival; a running reader quiet for ``SILENT_AFTER_S`` leaves a gap marker."""
        now = self.clock()
        with self._lock:
            self.counters["lines"] += 1
            last, self._last_line_at = self._last_line_at, now
            if (last is not None and self.status == RUNNING and now - last >= SILENT_AFTER_S
                    and self._gap is None):
                self._gap = {"reason": f"reader silent for {now - last:.1f} s"}

    @staticmethod
    def _skip_rest_of_line(stream, limit: int) -> None:
        while True:
            chunk = stream.readline(limit)
            if not chunk or chunk.endswith(b"\n"):
                return

    def _problem(self, counter: str, message: str) -> None:
        with self._lock:
            self.counters[counter] += 1
            if counter == "oversized":
                self.counters["protocol_errors"] += 1
            self.last_error = message
            self._changed.notify_all()
        log.warning("%s", message)

    def _handle_line(self, raw: bytes, proc: subprocess.Popen) -> None:
        if self._incompatible:
            return  # its hello said it speaks another protocol: nothing after it can be trusted
        try:
            message = protocol.decode(raw)
        except protocol.ProtocolError as e:
            self._problem("parse_errors", f"reader sent a line that is not a protocol message: {e}")
            with self._lock:
                self.counters["rejected"] += 1
            return
        kind = message["type"]
        if kind == "frame":
            self._handle_frame(message)
        elif kind == "hello":
            self._handle_hello(message, proc)
        elif kind == "status" and message.get("heartbeat"):
            with self._lock:
                self.reader_status = message
                self._changed.notify_all()
        else:
            with self._lock:
                if kind == "status" and "caps" in message:
                    self.reader_status = message
                self._events.append(message)
                if kind == "error":
                    self.last_error = str(message.get("message"))
                    if message.get("fatal"):
                        self._fatal = self.last_error
                elif message.get("state") == "ended":
                    self._ended = True
                if message.get("source_status"):  # what the source found (the OSC sender it recognised)
                    self.source_status = str(message["source_status"])[:300]
                if message.get("state") == "serving":
                    self.serving = {"host": message.get("host"), "port": message.get("port")}
                self._changed.notify_all()

    def _handle_hello(self, message: dict, proc: subprocess.Popen) -> None:
        try:
            header = protocol.header_from_hello(message)
        except protocol.ProtocolError as e:
            with self._lock:
                self.counters["protocol_errors"] += 1
                self._incompatible = True
                self.header = None
            self._set_status(FAILED, str(e))
            log.error("%s", e)
            try:
                proc.terminate()  # it will never speak our language: stop it rather than restart it
            except OSError:
                pass
            return
        with self._lock:
            self.header = header
            self.hello = message
            self._n_joints = len(joint_set(header.joint_set))
            self._last_seq = None
            self._rebase = True
            self._fps = header.fps
            self.generation += 1
            self.status = RUNNING
            self._changed.notify_all()

    def _handle_frame(self, message: dict) -> None:
        received = time.time()
        with self._lock:
            n_joints = self._n_joints if self.header is not None else 0
        if not n_joints:
            self._problem("protocol_errors", "reader sent a frame before its hello (or after an incompatible one)")
            return
        try:
            frame = frame_from_dict(message, n_joints)
        except ValueError as e:
            self._problem("parse_errors", f"reader sent a bad frame (seq {message.get('seq')!r}): {e}")
            with self._lock:
                self.counters["rejected"] += 1
            return
        now = self.clock()
        with self._lock:
            self._continue_stream(frame, now)
            self.counters["frames"] += 1
            if frame.sent is not None:
                self._latency_ms.append((received - frame.sent) * 1000.0)
            if self._last_seq is not None and frame.seq > self._last_seq + 1:
                self.counters["dropped"] += frame.seq - self._last_seq - 1
            self._last_seq = frame.seq
            if len(self._pending) >= self._max_pending:
                self._pending.popleft()
                self.counters["overflow"] += 1
            self._pending.append(frame)
            self._latest_frame = frame
            for body in frame.bodies:
                self._latest[body.id] = (frame.t, body)
            self._changed.notify_all()

    def _continue_stream(self, frame: Frame, now: float) -> None:
        """A restarted reader's times continue the stream; the first frame after a gap says so."""
        since = self._last_frame_at
        if self._rebase:
            self._rebase = False
            shift = 0.0
            if self._last_t is not None and frame.t <= self._last_t:
                waited = now - since if since is not None else 0.0
                shift = self._last_t + max(waited, 1.0 / self._fps) - frame.t
            self._t_shift = shift
        if self._t_shift:
            frame.t += self._t_shift
        if self._gap is not None and self._last_t is not None:
            gap = {**self._gap, "after_t": round(self._last_t, 6),
                   "seconds": round(now - since, 3) if since is not None else None}
            if self._t_shift:
                gap["t_shift"] = round(self._t_shift, 6)
            frame.meta = {**(frame.meta or {}), "gap": gap}
            self.counters["gaps"] += 1
        self._gap = None
        self._last_t, self._last_frame_at = frame.t, now

    def _read_stderr(self, proc: subprocess.Popen) -> None:
        for raw in iter(proc.stderr.readline, b""):
            text = raw.decode("utf-8", errors="replace").rstrip()
            if text:
                with self._lock:
                    self._stderr_tail.append(text)
                    self._changed.notify_all()
                log.debug("reader: %s", text)

    def _set_status(self, status: str, error: str | None) -> None:
        with self._lock:
            self.status = status
            if error is not None:
                self.last_error = error
            self._changed.notify_all()

    @property
    def stderr_tail(self) -> list[str]:
        """The reader's last lines of log (for an error report)."""
        with self._lock:
            return list(self._stderr_tail)


def _kill(proc: subprocess.Popen) -> None:
    """SIGKILL: the one signal a stopped (SIGSTOP) or hung reader cannot ignore or postpone."""
    try:
        proc.kill()
    except OSError:
        pass


def _stop_process(proc: subprocess.Popen, timeout: float) -> None:
    """Ask the reader to stop (close its stdin), then SIGTERM, then SIGKILL; always reap it."""
    try:
        if proc.stdin is not None:
            proc.stdin.close()
    except OSError:
        pass
    try:
        proc.wait(timeout)
        return
    except subprocess.TimeoutExpired:
        pass
    proc.terminate()
    try:
        proc.wait(1.0)
        return
    except subprocess.TimeoutExpired:
        pass
    proc.kill()
    proc.wait()
