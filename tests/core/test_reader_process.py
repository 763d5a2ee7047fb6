"""The reader subprocess itself: protocol lines, real-time replay, commands, exit paths."""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np
import pytest

from kinect_retarget.reader import protocol
from kinect_retarget.reader.client import ReaderClient
from tests.conftest import SAMPLES
from tests.core.reader_util import make_take, start_reader


def read_message(proc, timeout_lines: int = 1000) -> dict:
    for _ in range(timeout_lines):
        line = proc.stdout.readline()
        assert line, f"reader ended early; stderr: {proc.stderr.read().decode()[-2000:]}"
        return protocol.decode(line)
    raise AssertionError("no message")


def messages_until(proc, kind: str, state: str | None = None) -> list[dict]:
    seen = []
    while True:
        line = proc.stdout.readline()
        assert line, f"reader ended before a {kind}; stderr: {proc.stderr.read().decode()[-2000:]}"
        m = protocol.decode(line)
        seen.append(m)
        if m["type"] == kind and (state is None or m.get("state") == state):
            return seen


def test_replay_at_30fps_delivers_every_frame_in_order(tmp_path):
    take = make_take(tmp_path / "take.krec", frames=45)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec"]) as client:
        assert client.wait_status("ended", timeout=30), client.stats()
        frames = client.drain()
        stats = client.stats()
    assert [f.seq for f in frames] == list(range(45))
    assert client.header.fps == 30.0 and client.header.joint_set == "kinect_v2"
    assert client.header.source == "synthetic-test"
    for got, want in zip(frames, take.frames):
        assert got.t == pytest.approx(want.t)
        assert [b.id for b in got.bodies] == ["7", "9"]
        np.testing.assert_allclose(got.bodies[0].positions, want.bodies[0].positions, equal_nan=True)
        np.testing.assert_array_equal(got.bodies[1].states, want.bodies[1].states)
    # Paced in real time: 45 frames at 30 fps span 1.47 s of sending (a lower bound, not a speed test).
    sent = [f.sent for f in frames]
    assert sent[-1] - sent[0] >= 1.3
    assert np.all(np.diff(sent) > 0)
    assert stats["frames"] == 45 and stats["parse_errors"] == 0 and stats["dropped"] == 0
    assert stats["latency_samples"] == 45 and stats["latency_recv_ms_p50"] is not None


def test_replay_speed_loop_start_keep_time_and_seq_increasing(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    args = ["--source", "replay", "--input", tmp_path / "take.krec", "--speed", "8", "--loop", "--start", "0.5"]
    with ReaderClient(args) as client:
        assert client.wait_frames(40, timeout=30), client.stats()
        frames = client.drain()
    seqs = [f.seq for f in frames]
    times = [f.t for f in frames]
    assert seqs[0] == 15 and times[0] == pytest.approx(0.5)  # --start 0.5 s skips 15 frames
    assert np.all(np.diff(seqs) == 1), seqs  # the loop continues the numbering
    assert np.all(np.diff(times) > 0)
    assert np.allclose(np.diff(times), 1 / 30)


class Drain:
    """Reads a stream to its end in a thread (as a client would), so the reader never blocks on it."""

    def __init__(self, stream):
        self.data = b""
        self._stream = stream
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        self.data = self._stream.read()

    def join(self, timeout):
        self._thread.join(timeout)
        return self.data


@pytest.mark.parametrize("how", ["sigterm", "stdin_close", "stop_command"])
def test_reader_exits_promptly(tmp_path, how):
    make_take(tmp_path / "take.krec", frames=30)
    proc = start_reader("--source", "replay", "--input", tmp_path / "take.krec", "--loop")
    try:
        assert read_message(proc)["type"] == "hello"
        assert read_message(proc)["type"] == "frame"
        out, err = Drain(proc.stdout), Drain(proc.stderr)
        t0 = time.monotonic()
        if how == "sigterm":
            proc.send_signal(signal.SIGTERM)
        elif how == "stdin_close":
            proc.stdin.close()
        else:
            proc.stdin.write(b'{"cmd": "stop"}\n')
            proc.stdin.flush()
        code = proc.wait(timeout=10)  # never hangs the suite, even if the reader does
        elapsed = time.monotonic() - t0
        rest = out.join(10)
        err.join(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if not stream.closed:
                stream.close()
    last = protocol.decode(rest.splitlines()[-1])
    assert code == 0
    assert last["type"] == "status" and last["state"] == "stopped"
    assert {"sigterm": "SIGTERM", "stdin_close": "stdin", "stop_command": "stop"}[how] in last["reason"]
    # docs/FORMATS.md says within a second; the margin keeps a loaded CI machine from flaking.
    assert elapsed < 3.0, elapsed


def test_sigterm_works_even_when_nobody_reads_the_output(tmp_path):
    """A frozen client leaves the reader's stdout pipe full; SIGTERM must still end it."""
    make_take(tmp_path / "take.krec", frames=30, bodies=tuple("123456"))
    proc = start_reader("--source", "replay", "--input", tmp_path / "take.krec", "--loop", "--speed", "20")
    try:
        assert read_message(proc)["type"] == "hello"
        time.sleep(1.0)  # ~20 kB frames at 600 fps: the 64 kB pipe is full long before this
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert time.monotonic() - t0 < 3.0  # 0.8 s by design (source grace + last-line grace), plus margin
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            stream.close()


def test_commands_get_replies_and_bad_ones_do_not_stop_the_stream(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--loop", "--speed", "4"]) as client:
        assert client.wait_status("running", timeout=30)
        client.send("stats", id=7)
        client.send("tilt", degrees=10)
        proc_stdin = client._proc.stdin
        proc_stdin.write(b"this is not json\n")
        proc_stdin.write(b"{" * (protocol.MAX_LINE_BYTES + 100) + b"\n")
        proc_stdin.flush()
        assert client.wait_for(lambda c: len(c._events) >= 4, timeout=10), client.events()
        events = client.events()
        n = client.counters["frames"]
        assert client.wait_frames(n + 5, timeout=10)
    stats_reply = next(e for e in events if e.get("cmd") == "stats")
    assert stats_reply["ok"] is True and stats_reply["id"] == 7
    assert stats_reply["stats"]["source"]["loops"] == 0 and "frames_played" in stats_reply["stats"]["source"]
    tilt = next(e for e in events if e.get("cmd") == "tilt")
    assert tilt["type"] == "error" and "does not understand command 'tilt'" in tilt["message"]
    garbage = next(e for e in events if e["type"] == "error" and e.get("kind") == "ProtocolError")
    assert "not JSON" in garbage["message"]
    assert sum("longer than" in e.get("message", "") for e in events) == 1
    assert len(events) == 4


def run_reader(*args, timeout=30):
    proc = start_reader(*args)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out.decode(), err.decode()


def test_bad_usage_exits_2_with_a_clear_error_line(tmp_path):
    code, out, err = run_reader("--source", "nosuch")
    assert code == 2
    msg = json.loads(out.splitlines()[-1])
    assert msg["type"] == "error" and msg["fatal"] and "unknown source 'nosuch'" in msg["message"]
    assert "replay" in msg["message"]

    code, out, err = run_reader("--source", "replay", "--input", tmp_path / "missing.krec")
    assert code == 2
    msg = json.loads(out.splitlines()[-1])
    assert "missing.krec: no such take file" in msg["message"] and msg["kind"] == "ConfigError"

    bad = tmp_path / "bad.krec"
    bad.write_text('{"format":"krec","version":1,"joint_set":"kinect_v2"}\n{"t": 0, "bodies": 5}\n')
    code, out, err = run_reader("--source", "replay", "--input", bad)
    assert code == 2
    msg = json.loads(out.splitlines()[-1])
    assert "bad.krec:2" in msg["message"] and msg["kind"] == "FormatError"
    assert "Traceback" not in err

    code, out, err = run_reader("--source", "replay", "--input", bad, "--speed", "0")
    assert code == 2 and "--speed must be a positive number" in out


def test_list_devices_prints_json_and_exits_0():
    code, out, err = run_reader("--list-devices")
    assert code == 0, err
    assert isinstance(json.loads(out)["devices"], list)


@pytest.mark.skipif(not (SAMPLES / "labanotation" / "Ges01_wavehand.csv").is_file(), reason="sample missing")
def test_replay_of_a_real_kinect_take(tmp_path):
    io = pytest.importorskip("kinect_retarget.io")
    read_take = getattr(io, "read_take", None)
    if read_take is None:
        pytest.skip("io.read_take is not built yet (engineer A)")
    from kinect_retarget.io.krec import write_krec

    take = read_take(SAMPLES / "labanotation" / "Ges01_wavehand.csv")
    take.frames = take.frames[:60]
    write_krec(tmp_path / "real.krec", take)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "real.krec", "--speed", "2"]) as client:
        assert client.wait_status("ended", timeout=30), client.stats()
        frames = client.drain()
    assert [f.seq for f in frames] == [f.seq for f in take.frames]
    np.testing.assert_allclose(frames[-1].bodies[0].positions, take.frames[-1].bodies[0].positions, equal_nan=True)
