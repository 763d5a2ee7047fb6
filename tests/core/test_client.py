"""ReaderClient against the real reader and against misbehaving fake readers."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading

import pytest

from kinect_retarget.reader import client as client_mod
from kinect_retarget.reader.client import ReaderClient
from tests.conftest import REPO
from tests.core.reader_util import fake_reader, hello, make_take

def fake_frames(n: int, start: int = 0) -> str:
    return (f"for k in range({start}, {start + n}):\n"
            "    out({'type': 'frame', 't': k / 30, 'seq': k, 'sent': time.time(),\n"
            "         'bodies': [{'id': '1', 'p': [[0.0, 1.0, 2.0]] * 25}]})\n")


def test_sigkill_mid_stream_restarts_and_loses_nothing_received(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    args = ["--source", "replay", "--input", tmp_path / "take.krec", "--loop", "--speed", "3"]
    with ReaderClient(args, backoff=(0.2, 1.0)) as client:
        assert client.wait_frames(20, timeout=30), client.stats()
        first_pid = client.pid
        os.kill(first_pid, signal.SIGKILL)
        assert client.wait_for(lambda c: c.counters["restarts"] >= 1, timeout=10), client.stats()
        assert "SIGKILL" in client.last_error
        received_before_restart = client.counters["frames"]
        assert client.wait_for(lambda c: c.generation == 2 and c.status == "running", timeout=20), client.stats()
        assert client.pid != first_pid
        assert client.wait_frames(received_before_restart + 10, timeout=20)
        frames = client.drain()
        stats = client.stats()
    assert stats["restarts"] == 1
    assert len(frames) == stats["frames"]
    first_run = frames[:received_before_restart]
    assert [f.seq for f in first_run] == list(range(received_before_restart))  # every one, in order
    assert frames[received_before_restart].seq == 0  # the new reader starts the take again
    # no zombie: the killed reader was reaped
    with pytest.raises(ChildProcessError):
        os.waitpid(first_pid, os.WNOHANG)


def test_garbage_and_oversized_lines_are_counted_and_survived(tmp_path):
    body = ("out('this is not json')\n"
            f"out({hello()!r})\n"
            + fake_frames(3)
            + "out('[1, 2, 3]')\n"
            "out('{\"type\": \"nonsense\"}')\n"
            "sys.stdout.write('x' * (2 * 1024 * 1024) + '\\n'); sys.stdout.flush()\n"
            "out({'type': 'frame', 't': 1.0, 'seq': 3, 'bodies': [{'id': '1', 'p': [[0, 0]]}]})\n"
            + fake_frames(3, start=4)
            + "out({'type': 'status', 'state': 'ended'})\n")
    with ReaderClient(command=fake_reader(tmp_path, body), restart=False) as client:
        assert client.wait_status("ended", timeout=20), client.stats()
        frames = client.drain()
        stats = client.stats()
    assert [f.seq for f in frames] == [0, 1, 2, 4, 5, 6]
    assert stats["parse_errors"] == 4  # garbage, a list, an unknown type, a malformed frame
    assert stats["oversized"] == 1 and stats["protocol_errors"] == 1
    assert stats["dropped"] == 1  # seq 3 never arrived intact
    assert stats["restarts"] == 0


def test_wrong_protocol_version_fails_clearly_without_restarting(tmp_path):
    body = f"out({hello(protocol=99)!r})\n" + fake_frames(3) + "time.sleep(30)\n"
    with ReaderClient(command=fake_reader(tmp_path, body)) as client:
        assert client.wait_status("failed", timeout=20), client.stats()
        assert "protocol 99" in client.last_error and "update the add-on" in client.last_error
        stats = client.stats()
        assert client.drain() == []
        assert client.wait_for(lambda c: not c.alive, timeout=10)  # the incompatible reader was stopped
    assert stats["restarts"] == 0 and stats["protocol_errors"] >= 1


def test_frames_before_hello_are_protocol_errors(tmp_path):
    body = fake_frames(2) + f"out({hello()!r})\n" + fake_frames(2, start=2) + "out({'type':'status','state':'ended'})\n"
    with ReaderClient(command=fake_reader(tmp_path, body), restart=False) as client:
        assert client.wait_status("ended", timeout=20)
        assert [f.seq for f in client.drain()] == [2, 3]
        assert client.stats()["protocol_errors"] == 2


def test_reader_refusing_its_arguments_is_not_restarted(tmp_path):
    with ReaderClient(["--source", "replay", "--input", tmp_path / "nope.krec"]) as client:
        assert client.wait_status("failed", timeout=20), client.stats()
        assert "nope.krec: no such take file" in client.last_error
        assert client.stats()["restarts"] == 0


def test_crash_loop_backs_off_and_says_so(tmp_path):
    body = f"out({hello()!r})\n" + fake_frames(1) + "sys.exit(1)\n"
    with ReaderClient(command=fake_reader(tmp_path, body), backoff=(0.1, 0.4)) as client:
        assert client.wait_for(lambda c: c.counters["restarts"] >= 3, timeout=20), client.stats()
        assert "exit code 1" in client.last_error and "restarting in 0.4 s" in client.last_error
        assert client.stats()["frames"] >= 3


def test_close_leaves_no_process_and_no_thread(tmp_path):
    make_take(tmp_path / "take.krec", frames=30)
    before = set(threading.enumerate())
    client = ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--loop"]).start()
    assert client.wait_frames(3, timeout=30)
    proc = client._proc
    client.close()
    assert proc.returncode == 0  # it stopped by itself when its stdin closed
    assert client.status == "closed"
    assert set(threading.enumerate()) - before == set()
    with pytest.raises(ChildProcessError):
        os.waitpid(proc.pid, os.WNOHANG)
    with pytest.raises(client_mod.ReaderError):
        client.send("ping")


def test_latest_keeps_the_newest_pose_of_each_body(tmp_path):
    make_take(tmp_path / "take.krec", frames=12, bodies=("7", "9"))
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--speed", "4"]) as client:
        assert client.wait_status("ended", timeout=30)
        latest = client.latest()
        newest = client.latest_frame()
    assert set(latest) == {"7", "9"} and newest.seq == 11
    assert latest["9"] is newest.bodies[1]


def test_a_vanished_body_leaves_latest_after_max_age(tmp_path):
    from kinect_retarget.io.krec import write_krec

    take = make_take(tmp_path / "full.krec", frames=20, bodies=("7", "9"))
    for f in take.frames[10:]:
        f.bodies = f.bodies[:1]  # body 9 walks out of view at frame 10
    write_krec(tmp_path / "take.krec", take)
    with ReaderClient(["--source", "replay", "--input", tmp_path / "take.krec", "--speed", "4"]) as client:
        assert client.wait_status("ended", timeout=30)
        frames = client.drain()
        assert set(client.latest()) == {"7", "9"}  # the last pose seen of each
        assert set(client.latest(max_age=0.2)) == {"7"}  # 9 was last seen 1/3 s before the newest frame
    assert [len(f.bodies) for f in frames] == [2] * 10 + [1] * 10


def test_reader_starts_from_an_extension_folder_under_any_import_name(tmp_path):
    """The Blender layout: <ext>/user_default/kinect_retarget imported as bl_ext.user_default.kinect_retarget."""
    ext = tmp_path / "extensions" / "user_default"
    shutil.copytree(REPO / "kinect_retarget", ext / "kinect_retarget",
                    ignore=shutil.ignore_patterns("__pycache__"))
    make_take(tmp_path / "take.krec", frames=10)
    script = f"""
import importlib, sys, types
for name, path in (("bl_ext", []), ("bl_ext.user_default", [{str(ext)!r}])):
    mod = types.ModuleType(name); mod.__path__ = path; sys.modules[name] = mod
client_mod = importlib.import_module("bl_ext.user_default.kinect_retarget.reader.client")
assert "kinect_retarget" not in sys.modules, "the repository copy leaked in"
client = client_mod.ReaderClient(["--source", "replay", "--input", {str(tmp_path / "take.krec")!r}, "--speed", "4"])
with client:
    assert client.wait_status("ended", timeout=30), client.stats()
    frames = client.drain()
    print(len(frames), client.header.meta["replay_of"], client.hello["reader"])
"""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    count, name, reader_dir = out.stdout.split()
    assert (count, name) == ("10", "take.krec")
    assert reader_dir == str((ext / "kinect_retarget" / "reader").resolve())  # the copy ran, not the repository


def test_reader_command_uses_the_package_folder_name(tmp_path):
    cmd = client_mod.reader_command(["--source", "osc"], package_dir=tmp_path / "kinect_retarget")
    assert cmd[:4] == [sys.executable, "-P", "-m", "kinect_retarget.reader"] and cmd[4:] == ["--source", "osc"]
    env = client_mod.reader_env(package_dir=tmp_path / "kinect_retarget", wheels_dirs=[tmp_path / "wheels"])
    assert env["PYTHONPATH"].split(os.pathsep)[:2] == [str(tmp_path), str(tmp_path / "wheels")]
    with pytest.raises(client_mod.ReaderError, match="not a valid Python package name"):
        client_mod.reader_command([], package_dir=tmp_path / "kinect-retarget")
