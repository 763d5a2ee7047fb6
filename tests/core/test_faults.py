"""Faults and attacks on the real reader, client and bridge: each is survived, counted and reported.

Every test runs the real reader subprocess and real sockets on 127.0.0.1. The
reproductions: a line of 200,000 ``[`` on the reader's stdin, from a reader to the
client, from a bridge to the ``tcp`` source and as a bridge's auth line; a reader
stopped with SIGSTOP (silence, the watchdog); too many bodies and too many frames
(the caps); 2,000 connections and 50 clients resetting mid-stream on a bridge.
Time-dependent checks use an injected clock (``FakeClock``), never wall time.
"""

from __future__ import annotations

import os
import signal
import socket
import struct
import threading
import time

import numpy as np
import pytest

from kinect_retarget.core.skeleton import Body, Frame, Take, TakeHeader
from kinect_retarget.io.krec import frame_to_dict, write_krec
from kinect_retarget.reader import protocol
from kinect_retarget.reader.client import ReaderClient
from tests.core.reader_util import fake_reader, hello, make_take, start_reader

TOKEN = "a-long-enough-bridge-token-for-tests"
NESTED = "[" * 200_000
HOSTILE_LINES = [NESTED, '{"type":"frame","t":' + "7" * 5000 + "}", "\udcff not utf-8",
                 '{"type":"frame","t":1,"seq":1,"bodies":[{"id":"x","p":[[1e999,0,0]]}]}',
                 '{"type":"frame","t":"soon","seq":[],"bodies":{}}', '{"type":"status","state":' + "{" * 40 + "}",
                 "null", "[]", '{"type":null}', "\x00" * 100]


class FakeClock:
    """A clock the test moves by hand, read from any thread."""

    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


def _frame_line(seq: int, n_bodies: int = 1) -> dict:
    bodies = [Body(str(b + 1), np.full((25, 3), 0.1 * b) + [0, 1, 2], np.full(25, 2, dtype=np.int8))
              for b in range(n_bodies)]
    return {"type": "frame", **frame_to_dict(Frame(t=seq / 30, seq=seq, bodies=bodies)), "sent": time.time()}


def _read_until(proc, predicate, timeout: float = 20) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        raw = proc.stdout.readline()
        if not raw:
            break
        message = protocol.decode(raw)
        if predicate(message):
            return message
    raise AssertionError("the reader never sent the line expected")


def test_a_deeply_nested_command_gets_an_error_and_the_reader_still_obeys(tmp_path):
    """Before: the command thread died on RecursionError; ping got no reply, closing stdin did not stop it."""
    make_take(tmp_path / "take.krec", frames=30)
    proc = start_reader("--source", "replay", "--input", tmp_path / "take.krec", "--loop")
    try:
        assert protocol.decode(proc.stdout.readline())["type"] == "hello"
        proc.stdin.write(NESTED.encode() + b"\n" + b'{"cmd":' + b"9" * 5000 + b"}\n" + b'{"cmd": "ping", "id": 1}\n')
        proc.stdin.flush()
        errors = []
        reply = _read_until(proc, lambda m: (m["type"] == "error" and errors.append(m)) or m.get("id") == 1)
        assert reply["state"] == "running" and reply["ok"] is True
        assert len(errors) == 2 and "nested 200000 deep" in errors[0]["message"]
        assert "longer than 40 digits" in errors[1]["message"]
        frame = _read_until(proc, lambda m: m["type"] == "frame")  # the stream goes on
        assert frame["bodies"]
        proc.stdin.close()  # and closing stdin still stops it
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_hostile_lines_from_a_reader_are_rejected_and_the_frames_after_them_arrive(tmp_path):
    """Before: the client's I/O thread died on the nested line; status stayed 'running', no frame came again."""
    lines = "".join(f"sys.stdout.buffer.write({line.encode('utf-8', 'surrogateescape')!r} + b'\\n')\n"
                    for line in HOSTILE_LINES) + "sys.stdout.flush()\n"
    body = (f"out({hello()!r})\n" + "out(" + repr(_frame_line(0)) + ")\n" + lines
            + "".join(f"out({_frame_line(k)!r})\n" for k in range(1, 6)) + "sys.stdin.read()\n")
    with ReaderClient(command=fake_reader(tmp_path, body), restart=False) as client:
        assert client.wait_frames(6, timeout=20), client.stats()
        stats = client.stats()
        assert client.status == "running" and client._io_thread.is_alive()
    assert [f.seq for f in client.drain()] == list(range(6))
    assert stats["rejected"] == len(HOSTILE_LINES) and stats["restarts"] == 0
    assert "not a protocol message" in stats["last_error"] or "bad frame" in stats["last_error"]


def test_a_crash_while_handling_a_line_restarts_the_reader_and_says_why(tmp_path, monkeypatch):
    """The last resort: whatever escapes the per-line handling kills and restarts the reader, with the reason."""
    make_take(tmp_path / "take.krec", frames=30)
    calls = {"n": 0}
    original = ReaderClient._read_stdout

    def fails_once(self, proc):
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("injected")
        return original(self, proc)

    monkeypatch.setattr(ReaderClient, "_read_stdout", fails_once)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--loop"],
                      backoff=(0.05, 0.1)) as client:
        assert client.wait_frames(5, timeout=30), client.stats()
        stats = client.stats()
    assert stats["crashes"] == 1 and stats["restarts"] == 1 and stats["status"] == "running"
    assert "reading its output failed (RuntimeError: injected)" in stats["last_error"]


class HostileBridge:
    """A stand-in for a remote reader's bridge: auth, hello, then what the test queues, line by line."""

    def __init__(self, fps: float = 30.0):
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.lines: list[bytes] = []
        self.ready = threading.Condition()
        self.connections = 0
        self.sent = 0
        self.fps = fps
        self.hello_extra: dict = {}
        self.closed = False
        threading.Thread(target=self._serve, daemon=True).start()

    def queue(self, *messages) -> None:
        with self.ready:
            for m in messages:
                self.lines.append(m if isinstance(m, bytes) else protocol.encode(m) if isinstance(m, dict)
                                  else m.encode("utf-8", "surrogatepass") + b"\n")
            self.ready.notify_all()

    def _serve(self) -> None:
        while not self.closed:
            try:
                sock, _ = self.listener.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._client, args=(sock,), daemon=True).start()

    def _client(self, sock) -> None:
        try:
            sock.makefile("rb").readline()  # the auth line
            sock.sendall(protocol.encode(hello(**{"fps": self.fps, "source": "hostile-bridge", **self.hello_extra})))
            while not self.closed:
                with self.ready:
                    while not self.lines and not self.closed:
                        self.ready.wait(0.1)
                    if self.closed:
                        return
                    data = self.lines.pop(0)
                sock.sendall(data)
                self.sent += 1
        except OSError:
            return
        finally:
            sock.close()

    def close(self) -> None:
        self.closed = True
        self.listener.close()


def test_the_tcp_source_rejects_hostile_bridge_lines_and_keeps_streaming(tmp_path):
    """Before: a bridge could end the reader at will with one nested line (RecursionError, exit 1)."""
    bridge = HostileBridge()
    try:
        with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{bridge.port}"], restart=False,
                          env={"KINECT_RETARGET_TOKEN": TOKEN}) as client:
            assert client.wait_status("running", timeout=30), client.stats()
            bridge.queue(_frame_line(0), *HOSTILE_LINES, *[_frame_line(k) for k in range(1, 20)])
            assert client.wait_frames(20, timeout=20), client.stats()
            assert client.wait_for(lambda c: (c.reader_status.get("source") or {}).get("rejected")
                                   == len(HOSTILE_LINES), timeout=10), client.reader_status
            assert client.status == "running" and client.alive and client.counters["restarts"] == 0
        assert [f.seq for f in client.drain()] == list(range(20))
    finally:
        bridge.close()


def test_a_nested_auth_line_is_refused_and_logged_and_the_bridge_serves_on(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    server = ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--loop", "--serve",
                           "127.0.0.1:0"], env={"KINECT_RETARGET_TOKEN": TOKEN}).start()
    try:
        assert server.wait_for(lambda c: c.serving is not None, timeout=30), server.stats()
        port = server.serving["port"]
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(b"[" * 4000 + b"\n")
            assert protocol.decode(sock.makefile("rb").readline())["kind"] == "AuthError"
        assert server.wait_for(lambda c: any("bad auth line (nested 4000 deep" in line for line in c.stderr_tail),
                               timeout=10), server.stderr_tail
        assert not any("Traceback" in line for line in server.stderr_tail)
        with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}"],
                          env={"KINECT_RETARGET_TOKEN": TOKEN}) as remote:
            assert remote.wait_frames(10, timeout=30), remote.stats()
    finally:
        server.close()


def _stopped(pid: int, timeout: float = 10.0) -> bool:
    """Wait until the kernel shows the process stopped (a signal takes a moment to be delivered)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with open(f"/proc/{pid}/stat") as fh:
            if fh.read().rsplit(")", 1)[1].split()[0] in ("T", "t"):
                return True
        time.sleep(0.005)
    return False


def _wait_quiet(client: ReaderClient, seconds: float = 0.3) -> None:
    """Wait (wall time) until no line has arrived for ``seconds``: the pipe holds nothing more."""
    last, since = client.counters["lines"], time.monotonic()
    while time.monotonic() - since < seconds:
        time.sleep(0.02)
        if client.counters["lines"] != last:
            last, since = client.counters["lines"], time.monotonic()


def test_a_stopped_reader_is_reported_silent_and_its_gap_marked(tmp_path):
    """Before: 6 s of SIGSTOP looked healthy. Now: silent_for() by the injected clock, a gap marker, no restart."""
    make_take(tmp_path / "take.krec", frames=60)
    clock = FakeClock()
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--loop"], clock=clock,
                      silence_restart=10.0) as client:
        assert client.wait_frames(10, timeout=30)
        os.kill(client.pid, signal.SIGSTOP)
        try:
            assert _stopped(client.pid)
            _wait_quiet(client)
            before = client.counters["frames"]
            clock.advance(0.9)
            assert client.check_watchdog() == pytest.approx(0.9)
            clock.advance(4.1)
            assert client.check_watchdog() == pytest.approx(5.0) and client.alive  # under 10 s: no restart
        finally:
            os.kill(client.pid, signal.SIGCONT)
        assert client.wait_frames(before + 5, timeout=30)
        assert client.silent_for() < 1.0 and client.counters["restarts"] == 0
    frames = client.drain()
    marked = [f for f in frames if f.meta and "gap" in f.meta]
    assert len(marked) == 1 and marked[0] is frames[before]
    gap = marked[0].meta["gap"]
    assert gap["reason"] == "reader silent for 5.0 s" and gap["seconds"] == pytest.approx(5.0)
    assert gap["after_t"] == pytest.approx(frames[before - 1].t)


def test_the_watchdog_restarts_a_reader_silent_too_long_and_time_goes_on(tmp_path):
    make_take(tmp_path / "take.krec", frames=60)
    clock = FakeClock()
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec"], clock=clock,
                      silence_restart=3.0, backoff=(0.05, 0.1)) as client:
        assert client.wait_frames(10, timeout=30)
        pid = client.pid
        os.kill(pid, signal.SIGSTOP)
        assert _stopped(pid)
        _wait_quiet(client)
        before = client.counters["frames"]
        clock.advance(3.5)
        client.check_watchdog()
        assert client.wait_for(lambda c: c.generation == 2 and c.counters["frames"] > before + 3, timeout=30), \
            client.stats()
        stats = client.stats()
    assert stats["watchdog_restarts"] == 1 and stats["restarts"] == 1
    frames = client.drain()
    first = frames[before]
    gap = first.meta["gap"]
    assert gap["reason"].startswith("reader restarted (reader silent for 4 s; killed by SIGKILL)")
    assert first.seq == 0  # the new reader starts its take again…
    assert first.t == pytest.approx(frames[before - 1].t + 3.5)  # …but the stream's time continues
    assert np.all(np.diff([f.t for f in frames]) > 0)


def test_an_idle_reader_sends_heartbeats(tmp_path):
    """Nobody tracked (an OSC source nobody sends to): heartbeats keep the client from calling it silent."""
    with ReaderClient(["--source", "osc", "--port", "0"], restart=False) as client:
        assert client.wait_status("running", timeout=30)
        lines = client.counters["lines"]
        assert client.wait_for(lambda c: c.counters["lines"] >= lines + 3, timeout=10)
        assert client.counters["frames"] == 0
        assert client.reader_status["heartbeat"] is True and client.reader_status["caps"]["max_bodies"] == 6


def _crowd_take(path, n_bodies: int, frames: int, fps: float = 30.0) -> None:
    out = []
    for k in range(frames):
        bodies = []
        for b in range(n_bodies):
            states = np.full(25, 2, dtype=np.int8)
            states[: b % 4] = 0  # bodies 0, 4, 8 fully tracked; the others lose a few joints
            bodies.append(Body(str(b), np.full((25, 3), 0.01 * b) + [0, 1, 2.5], states))
        out.append(Frame(t=k / fps, seq=k, bodies=bodies))
    write_krec(path, Take(TakeHeader(fps=fps, source="crowd"), out))


def test_bodies_per_frame_are_capped_best_tracked_first_and_counted(tmp_path):
    """Before: one bundle became a frame of 1,400 bodies."""
    _crowd_take(tmp_path / "crowd.krec", 40, 20)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "crowd.krec", "--speed", "4"]) as client:
        assert client.wait_status("ended", timeout=30)
        frames = client.drain()
        caps = client.reader_status.get("caps") or {}
    assert len(frames) == 20 and all(len(f.bodies) == 6 for f in frames)
    assert [b.id for b in frames[0].bodies] == ["0", "4", "8", "12", "16", "20"]
    assert caps["frames_over_body_cap"] == 20 and caps["bodies_cut"] == 20 * 34


def test_the_output_rate_is_capped_by_merging(tmp_path):
    """Before: an OSC flood became ~4,900 frames/s to Blender. A take replayed 40x over a 60 fps cap:
    the frames that exceed it are merged (counted), never queued up, and the last frame still arrives."""
    make_take(tmp_path / "take.krec", frames=300)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--speed", "40",
                       "--max-fps", "60"]) as client:
        assert client.wait_status("ended", timeout=30)
        frames = client.drain()
        caps = client.reader_status.get("caps") or {}
    assert caps["max_fps"] == 60 and caps["frames_merged"] > 0
    assert len(frames) + caps["frames_merged"] == 300
    assert frames[-1].seq == 299 and all(len(f.bodies) == 2 for f in frames)


def test_two_thousand_connections_and_fifty_resetting_clients_leave_the_bridge_serving(tmp_path):
    """Bounded and loopback only: 2,000 connections (no token, garbage, wrong token, nothing at all),
    then 50 authenticated clients that reset mid-stream; a good client still gets every frame in order."""
    make_take(tmp_path / "take.krec", frames=30)
    server = ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--loop", "--speed", "4",
                           "--serve", "127.0.0.1:0"], env={"KINECT_RETARGET_TOKEN": TOKEN}).start()
    try:
        assert server.wait_for(lambda c: c.serving is not None, timeout=30), server.stats()
        port = server.serving["port"]
        payloads = [b"", b'{"type":"auth","token":"wrong"}\n', b"[" * 3000 + b"\n", b"\xff\xfe\n"]

        def hammer(worker: int) -> None:  # 20 threads x 100 connections, so loopback's odd 1 s SYN retry overlaps
            for k in range(100):
                with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                    s.sendall(payloads[(worker + k) % len(payloads)])

        threads = [threading.Thread(target=hammer, args=(w,)) for w in range(20)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        resetting = []
        for _ in range(50):
            s = socket.create_connection(("127.0.0.1", port), timeout=10)
            s.sendall(protocol.encode({"type": "auth", "token": TOKEN}))
            resetting.append(s)
        for s in resetting:
            assert s.recv(4096)  # the hello at least: it is being streamed to
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            s.close()  # RST mid-stream
        with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}"],
                          env={"KINECT_RETARGET_TOKEN": TOKEN}) as remote:
            assert remote.wait_frames(40, timeout=60), remote.stats()
            frames = remote.drain()
        server.send("stats", id="s")
        assert server.wait_for(lambda c: any(e.get("id") == "s" for e in c._events), timeout=10)
        bridge = next(e for e in server.events() if e.get("id") == "s")["stats"]["bridge"]
        assert server.alive and server.counters["restarts"] == 0
    finally:
        server.close()
    assert np.all(np.diff([f.seq for f in frames]) == 1)
    assert bridge["accepted"] == 51
    assert bridge["refused"] + bridge["busy"] + bridge["failed"] >= 1500  # the rest closed before their line
