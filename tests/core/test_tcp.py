"""The TCP bridge over loopback: token check, end to end, a slow client that must not stall a fast one."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

from kinect_retarget.errors import ConfigError
from kinect_retarget.reader import protocol
from kinect_retarget.reader.client import ReaderClient
from kinect_retarget.reader.sources.tcp import parse_endpoint
from tests.core.reader_util import make_take

TOKEN = "correct horse battery staple"


def serving_reader(take_path, *extra) -> ReaderClient:
    client = ReaderClient(["--source", "replay", "--input", take_path, "--loop", "--serve", "127.0.0.1:0",
                           "--token", TOKEN, *extra])
    client.start()
    assert client.wait_for(lambda c: c.serving is not None, timeout=30), client.stats()
    return client


def bridge_stats(client: ReaderClient, tag: str) -> dict:
    client.send("stats", id=tag)
    assert client.wait_for(lambda c: any(e.get("id") == tag for e in c._events), timeout=10)
    return next(e for e in client.events() if e.get("id") == tag)["stats"]["bridge"]


def raw_connect(port: int, token: str | None) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    if token is not None:
        sock.sendall(protocol.encode({"type": "auth", "token": token}))
    return sock


def test_end_to_end_over_loopback_with_the_right_token(tmp_path):
    take = make_take(tmp_path / "take.krec", frames=30)
    server = serving_reader(tmp_path / "take.krec", "--speed", "2")
    try:
        port = server.serving["port"]
        with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}", "--token", TOKEN]) as remote:
            assert remote.wait_frames(20, timeout=30), remote.stats()
            frames = remote.drain()
            header = remote.header
            assert remote.stats()["dropped"] == 0
            server.close()  # the sensor machine goes away: the remote reader exits 1 and is restarted
            assert remote.wait_for(lambda c: c.counters["restarts"] >= 1, timeout=30), remote.stats()
            assert "closed the connection" in remote.last_error or "cannot reach the bridge" in remote.last_error
    finally:
        server.close()
    assert header.source == "synthetic-test" and header.meta["bridge"] == f"127.0.0.1:{port}"
    seqs = [f.seq for f in frames]
    assert np.all(np.diff(seqs) == 1)  # in order, none missing
    for f in frames:
        want = take.frames[f.seq % 30]
        np.testing.assert_allclose(f.bodies[1].positions, want.bodies[1].positions, equal_nan=True)
        np.testing.assert_array_equal(f.bodies[0].states, want.bodies[0].states)


@pytest.mark.parametrize("token", ["wrong", None, ""])
def test_a_wrong_or_missing_token_is_refused_and_logged(tmp_path, token):
    make_take(tmp_path / "take.krec", frames=30)
    server = serving_reader(tmp_path / "take.krec")
    try:
        port = server.serving["port"]
        sock = raw_connect(port, token)
        if token is None:
            sock.sendall(b'{"type": "hello"}\n')  # anything but an auth line
        reply = sock.makefile("rb").readline()
        assert json.loads(reply) == {"type": "error", "message": "token refused", "kind": "AuthError", "fatal": True}
        assert sock.recv(100) == b""  # and then it hangs up: no hello, no frames
        sock.close()
        stats = bridge_stats(server, "refused")
        assert stats["refused"] == 1 and stats["accepted"] == 0
        assert server.wait_for(lambda c: any("refused client" in line for line in c.stderr_tail), timeout=10)
    finally:
        server.close()


def test_the_tcp_source_with_a_wrong_token_fails_without_retrying(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    server = serving_reader(tmp_path / "take.krec")
    try:
        port = server.serving["port"]
        with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}", "--token", "nope"]) as remote:
            assert remote.wait_status("failed", timeout=30), remote.stats()
            assert "refused us: token refused (check --token)" in remote.last_error
            assert remote.stats()["restarts"] == 0
    finally:
        server.close()


def test_serving_without_a_token_is_refused(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--serve", "0.0.0.0:0"],
                      env={"KINECT_RETARGET_TOKEN": ""}) as client:
        assert client.wait_status("failed", timeout=30)
        assert "--serve needs --token" in client.last_error


def test_a_slow_client_does_not_stall_the_fast_one(tmp_path):
    # Six bodies per frame (~20 kB a line) at 60 fps fill a non-reading client's socket buffers in ~2 s.
    make_take(tmp_path / "take.krec", frames=30, bodies=tuple("123456"))
    server = serving_reader(tmp_path / "take.krec", "--speed", "2")
    slow = None
    try:
        port = server.serving["port"]
        slow = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.connect(("127.0.0.1", port))
        slow.sendall(protocol.encode({"type": "auth", "token": TOKEN}))  # ... and never reads a byte
        with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}", "--token", TOKEN]) as fast:
            assert fast.wait_status("running", timeout=30), fast.stats()

            def slow_client_dropping(_):
                clients = bridge_stats(server, f"s{time.monotonic()}")["clients"]
                return len(clients) == 2 and max(c["dropped"] for c in clients) > 0

            deadline = time.monotonic() + 60
            while not slow_client_dropping(None):
                assert time.monotonic() < deadline, "the slow client never filled its queue"
                time.sleep(0.25)
            n = fast.counters["frames"]
            assert fast.wait_frames(n + 60, timeout=30), fast.stats()  # the fast one keeps going
            frames = fast.drain()
            stats = fast.stats()
            clients = sorted(bridge_stats(server, "final")["clients"], key=lambda c: c["dropped"])
        assert stats["dropped"] == 0 and np.all(np.diff([f.seq for f in frames]) == 1)
        # Seen by the bridge while both were connected: only the slow one lost lines.
        assert len(clients) == 2 and clients[0]["dropped"] == 0 and clients[1]["dropped"] > 0
    finally:
        if slow is not None:
            slow.close()
        server.close()


def test_oversized_lines_from_a_bridge_stop_the_tcp_source(tmp_path):
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}", "--token", TOKEN], restart=False) as c:
        conn, _ = listener.accept()
        conn.settimeout(10)
        assert json.loads(conn.makefile("rb").readline())["token"] == TOKEN
        hello = {"type": "hello", "protocol": 1, "joint_set": "kinect_v2", "fps": 30, "source": "fake"}
        conn.sendall(protocol.encode(hello) + b"[" * (protocol.MAX_LINE_BYTES + 10) + b"\n")
        assert c.wait_status("failed", timeout=30), c.stats()
        assert "longer than" in c.last_error
        conn.close()
    listener.close()


def test_parse_endpoint():
    assert parse_endpoint("7400") == ("127.0.0.1", 7400)
    assert parse_endpoint("0.0.0.0:7400") == ("0.0.0.0", 7400)
    assert parse_endpoint("[::1]:7400") == ("::1", 7400)
    with pytest.raises(ConfigError, match="expected \\[HOST:\\]PORT"):
        parse_endpoint("host:port")
    with pytest.raises(ConfigError, match="0..65535"):
        parse_endpoint("70000")


def test_an_unreachable_bridge_is_retried_with_back_off():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now
    with ReaderClient(["--source", "tcp", "--connect", f"127.0.0.1:{port}", "--token", TOKEN],
                      backoff=(0.1, 0.2)) as remote:
        assert remote.wait_for(lambda c: c.counters["restarts"] >= 2, timeout=30), remote.stats()
        assert f"cannot reach the bridge at 127.0.0.1:{port}" in remote.last_error
        assert remote.status in ("restarting", "starting")
