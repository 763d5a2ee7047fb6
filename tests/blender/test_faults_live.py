"""Live capture under faults and attacks, headless under bpy with the real reader subprocess.

* a 60 s recording (session time) from a real OSC sender socket into the ``osc`` source, with
  a reader SIGKILL, a 5 s SIGSTOP, 10,000 hostile datagrams and a flat body mixed in: every
  frame the reader wrote is in the take, every gap is marked, and the sidebar shows each
  fault by the first tick at least 1 s of session time after it;
* flat, NaN and absurd bodies: capture survives, the good performer moves, the take keeps
  every frame, and the problem is reported;
* the bridge token: in no process's argv, in no saved ``.blend``.

Session time is an injected clock, advanced by the test with each tick; the sender is paced by
the test (a tick's frames are in before the next tick), so 60 s of session time take a few
seconds of wall time, and no check depends on how fast the machine is.
"""

from __future__ import annotations

import os
import random
import signal
import socket
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender import registration  # noqa: E402
from kinect_retarget.blender.capture import session as live  # noqa: E402
from kinect_retarget.blender.capture.session import CaptureSession  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.ui import panels  # noqa: E402
from kinect_retarget.blender.ui import prefs as ui_prefs  # noqa: E402
from kinect_retarget.blender.ui import settings as ui_settings  # noqa: E402
from kinect_retarget.blender.ui.selftest import SAMPLE_TAKE  # noqa: E402
from kinect_retarget.core.skeleton import Body, Frame  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import read_krec, write_krec  # noqa: E402
from kinect_retarget.reader.client import ReaderClient  # noqa: E402
from kinect_retarget.reader.main import build_parser  # noqa: E402
from kinect_retarget.reader.sources.osc import OscSource  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402
from tests.core.osc_senders import OSCELETON_JOINTS, V2, encode_osceleton, message  # noqa: E402
from tests.core.test_faults import FakeClock, _stopped, _wait_quiet  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

TOKEN = "tok-3f9a1c77e2b04d5e8a61-not-in-argv"
FPS = 30.0
TICK = 1.0 / FPS
OSC_JOINTS = [V2[joint] for _name, joint in OSCELETON_JOINTS]
"""The Kinect v2 joints OSCeleton sends (the others arrive as missing)."""


def _sidebar_mentions(session, words: str) -> bool:
    """What the capture panel shows: the status line, the error line and the listed faults."""
    shown = [session.stats.status, session.stats.last_error, session.stats.fault_counts(), *session.fault_lines()]
    return any(words in line for line in shown)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _nested_bundle(depth: int) -> bytes:
    """A bundle nested ``depth`` deep around a joint 1,000 km away (legal OSC, costly to parse, refused)."""
    d = message("/joint", ("head", "s"), (1, "i"), (1e6, "f"), (0.5, "f"), (0.5, "f"))
    for _ in range(depth):
        d = b"#bundle\0" + bytes(8) + len(d).to_bytes(4, "big") + d
    return d


def _hostile_datagrams(a_frame: bytes) -> list[bytes]:
    """One round of hostile datagrams for an OSCeleton listener, each refused whole by the source (checked
    in process before the run): the 5000-digit user of the reproduction, a cut-off bundle, an empty and an
    oversize datagram, expressions NI mate's own add-on would run, a NaN, a huge user, a joint 1,000 km
    away, wrong type tags, garbage arguments, a bundle nested 200 deep, and seeded random bytes."""
    rng = random.Random(18)
    return [message("/Right_Hand_" + "5" * 5000, (1.0, "f"), (2.0, "f"), (3.0, "f")),
            a_frame[:-3], b"", b"@import os; os.system('true')\0\0\0", b"?1+1\0\0\0\0",
            message("/joint", ("head", "s"), (1, "i"), (float("nan"), "f"), (0.5, "f"), (0.5, "f")),
            message("/joint", ("head", "s"), (2**31 - 1, "i"), (0.5, "f"), (0.5, "f"), (0.5, "f")),
            message("/joint", ("head", "s"), (1, "i"), (1e6, "f"), (0.5, "f"), (0.5, "f")),
            message("/joint", (1, "i"), (0.5, "f"), (0.5, "f"), (0.5, "f")),
            b"/joint\0\0,sifff\0\0" + b"\xff" * 40, bytes(17000), _nested_bundle(200),
            *[bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120))) for _ in range(38)]]


def _udp_drops(port: int) -> int:
    """The kernel's count of datagrams it dropped for the socket bound to ``port`` (a full receive buffer)."""
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if int(fields[1].split(":")[1], 16) == port:
            return int(fields[-1])
    return 0


def _same_frame(frame, sent: np.ndarray) -> bool:
    """Whether a frame the reader decoded carries ``sent`` (the joints OSCeleton sends, to 0.1 mm)."""
    if frame is None or not frame.bodies:
        return False
    got = frame.bodies[0].positions[OSC_JOINTS]
    return bool(np.isfinite(got).all() and np.allclose(got, sent[OSC_JOINTS], atol=1e-4))


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="needs /proc/net/udp (Linux)")
def test_sixty_seconds_of_osc_with_a_sigkill_a_sigstop_and_ten_thousand_hostile_datagrams(tmp_path):
    """A real OSC sender socket (OSCeleton's datagrams, one bundle per frame) into the reader's ``osc``
    source on 127.0.0.1. Session time: 60 s = 1,800 frames at 30 fps, ticked 5 times a second (6 frames
    a tick); each fault's sidebar check is due at the first tick at least 1 s of session time after it."""
    rig = make_fixtures.make_fixture("mixamo", with_mesh=False)
    n_frames, per_tick, hostile_total = 1800, 6, 10_000
    hostile_per_frame = hostile_total // n_frames + 1  # 6 after each frame until 10,000 are out
    sample = read_krec(SAMPLE_TAKE)  # the bundled take (Kinect v2 camera space), looped
    seen = [f.bodies[0].positions for f in sample.frames
            if f.bodies and np.isfinite(f.bodies[0].positions[OSC_JOINTS]).all()]
    poses = np.stack([seen[k % len(seen)] for k in range(n_frames)])
    poses[:, :, 0] += np.arange(n_frames)[:, None] * 2e-4  # a slow side-step: no two frames alike
    flat = range(900, 900 + per_tick)  # a sensor glitch for one tick: every joint at one height (the newest
    # frame of a tick is the one posed; it is rejected as a frame and recorded raw)
    poses[flat, :, 1] = poses[flat, :1, 1]
    frames = [Frame(t=k / FPS, seq=k, bodies=[Body("1", poses[k], np.full(25, 2, dtype=np.int8))])
              for k in range(n_frames)]
    datagrams = [d[0] for d in encode_osceleton(frames)[0]]  # one bundle per frame: a frame is lost whole or not
    hostile = _hostile_datagrams(datagrams[0])
    probe = OscSource(build_parser(OscSource).parse_args(["--source", "osc", "--osc-format", "osceleton"]))
    assert all(probe.handle_datagram(h) == [] for h in hostile) and probe.counts["joints"] == 0
    port = _free_udp_port()  # fixed, so the restarted reader listens where the sender sends
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    clock = FakeClock()
    session = CaptureSession([SlotConfig(rig.name, use_ik=False)], take_dir=tmp_path,
                             reader_args=["--source", "osc", "--port", str(port), "--osc-format", "osceleton",
                                          "--joint-set", "kinect_v2", "--max-fps", "3000"],
                             clock=clock, silence_restart=10.0)
    session.start()
    take_path = session.start_recording()
    client = session.client
    faults_seen = {}
    checks = []  # [due session time, what the sidebar must mention, fault name]
    sent_hostile = 0
    stopped_pid = stopped_at = None
    try:
        for first in range(0, n_frames, per_tick):
            for k in range(first, first + per_tick):
                sender.sendto(datagrams[k], ("127.0.0.1", port))
                for j in range(min(hostile_per_frame, hostile_total - sent_hostile)):
                    sender.sendto(hostile[(k * hostile_per_frame + j) % len(hostile)], ("127.0.0.1", port))
                    sent_hostile += 1
            if first == 0:
                checks.append([clock() + 1.0, "rejected by the reader", "hostile datagrams"])
            if first == flat[0]:
                checks.append([clock() + 1.0, "malformed body was rejected", "flat body"])
            if first == 600:  # SIGKILL: the client restarts the reader, which binds the same port again
                os.kill(client.pid, signal.SIGKILL)
                assert client.wait_for(lambda c: c.counters["restarts"] >= 1, timeout=20), client.stats()
                checks.append([clock() + 1.0, "restarted", "SIGKILL"])
            if first == 1200:  # SIGSTOP for 5 s of session time, then SIGCONT; the sender goes on sending
                stopped_pid = client.pid
                os.kill(stopped_pid, signal.SIGSTOP)
                assert _stopped(stopped_pid)
                _wait_quiet(client)  # what it wrote before the stop is read: from here on, silence
                stopped_at = clock()
                checks.append([stopped_at + 1.0, "reader silent for", "SIGSTOP"])
            if stopped_at is not None and clock() >= stopped_at + 5.0:
                os.kill(stopped_pid, signal.SIGCONT)
                stopped_at = None
            if stopped_at is None and client.status != "running":  # restarting: this tick's frames are lost
                assert client.wait_for(lambda c: c.status == "running", timeout=30), client.stats()
            elif stopped_at is None:  # pace the sender: this tick's frames are in before the next tick
                last = poses[first + per_tick - 1]
                client.wait_for(lambda c: _same_frame(c.latest_frame(), last), timeout=3.0)
            clock.advance(per_tick / FPS)
            session.tick()
            assert session.running
            for check in list(checks):
                if clock() >= check[0]:  # the first tick at least 1 s of session time after the fault
                    assert _sidebar_mentions(session, check[1]), (check[2], session.stats, session.fault_lines())
                    faults_seen[check[2]] = True
                    checks.remove(check)
        assert client.wait_for(lambda c: _same_frame(c.latest_frame(), poses[-1]), timeout=20), client.stats()
        session.tick()  # the last frames into the take
        received = client.counters["frames"]
        drops = _udp_drops(port)
        stats = session.stats
        assert stats.silent_for < 1.0 and session.stats.status == "capturing, recording"
    finally:
        if stopped_at is not None:
            os.kill(stopped_pid, signal.SIGCONT)
        session.stop()
        sender.close()
    assert sent_hostile == hostile_total
    assert set(faults_seen) == {"hostile datagrams", "flat body", "SIGKILL", "SIGSTOP"} and checks == []

    take = read_krec(take_path)
    assert len(take.frames) == received == stats.frames_recorded  # every frame the reader wrote is in the take
    index, at = [], 0
    for frame in take.frames:  # which sent frame each recorded one is, in order
        while at < n_frames and not _same_frame(frame, poses[at]):
            at += 1
        assert at < n_frames, f"recorded frame {len(index)} is no frame the sender sent (or out of order)"
        index.append(at)
        at += 1
    assert index[-1] == n_frames - 1
    gaps = [(index[i - 1], index[i], f.meta["gap"]) for i, f in enumerate(take.frames) if f.meta and "gap" in f.meta]
    reasons = [g[2]["reason"] for g in gaps]
    assert any(r.startswith("reader restarted") for r in reasons), reasons
    assert any(r.startswith("reader silent for") for r in reasons), reasons
    assert next(g for g in gaps if g[2]["reason"].startswith("reader silent"))[2]["seconds"] >= 4.9
    missing = sorted(set(range(n_frames)) - set(index))
    unmarked = [k for k in missing if not any(a < k < b for a, b, _ in gaps)]  # each gap is marked …
    # … except what the kernel itself dropped for the stopped reader when its receive buffer filled (OSC
    # carries no sequence number to tell): only inside the stop, never more than the kernel counted.
    assert all(1200 <= k < 1200 + 5 * FPS + per_tick for k in unmarked) and len(unmarked) <= drops, (unmarked, drops)
    assert len(missing) < 90, len(missing)
    assert stats.rejected >= 9_000 and stats.restarts == 1 and stats.gaps >= 2 and stats.pose_errors >= 1
    np.testing.assert_allclose(take.frames[0].bodies[0].positions[OSC_JOINTS], poses[index[0]][OSC_JOINTS],
                               atol=1e-4)


def _bad_bodies_take(path: Path) -> None:
    take = read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton")
    two = [f for f in take.frames if len(f.bodies) == 2]
    assert len(two) >= 40
    for f in take.frames:
        for b in f.bodies[:1]:
            b.positions[:, 1] = b.positions[0, 1]  # every joint at one height: a sensor glitch, or a hostile sender
    for f in two[30:34]:
        f.bodies[1].positions[:] = np.nan  # a body that is all NaN
    for f in two[36:38]:
        f.bodies[1].positions[:] *= 1000.0  # absurd sizes
    write_krec(path, take)


def test_flat_nan_and_absurd_bodies_leave_capture_running_and_reported(tmp_path):
    _bad_bodies_take(tmp_path / "bad.krec")
    a = make_fixtures.make_fixture("mixamo", with_mesh=False)
    b = make_fixtures.make_fixture("mixamo_tall", with_mesh=False)
    session = CaptureSession([SlotConfig(a.name), SlotConfig(b.name)], take_dir=tmp_path,
                             reader_args=["--source", "replay", "--input", str(tmp_path / "bad.krec")])
    session.start()
    session.start_recording()
    posed_after_calibration = 0
    try:
        deadline = time.monotonic() + 30
        while session.client.status != "ended" or session.client.pending:
            assert time.monotonic() < deadline
            posed = session.tick()  # never raises
            if session.stats.frames_received > 35:
                posed_after_calibration += posed
            time.sleep(TICK)
        session.tick()
        assert session.running
        stats = session.stats
        lines = session.fault_lines()
    finally:
        take_path = session.stop()
    assert posed_after_calibration > 0  # the good performer keeps moving
    assert len(read_krec(take_path).frames) == 60  # the take keeps every frame, bad ones too, raw
    assert stats.pose_errors > 0 or any("reject" in line for line in lines), (stats, lines)


def test_an_unexpected_exception_stops_capture_with_one_sentence_and_keeps_the_take(tmp_path, monkeypatch):
    rig = make_fixtures.make_fixture("mixamo", with_mesh=False)
    take = read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton")
    write_krec(tmp_path / "two.krec", take)
    session = CaptureSession([SlotConfig(rig.name)], take_dir=tmp_path,
                             reader_args=["--source", "replay", "--input", str(tmp_path / "two.krec"), "--loop"])
    session.start()
    path = session.start_recording()
    assert session.client.wait_frames(10, timeout=20)
    session.tick()
    recorded = session.stats.frames_recorded
    assert recorded > 0

    def broken(*_args, **_kw):
        raise KeyError("injected")

    monkeypatch.setattr(session.binder, "update", broken)
    assert session.client.wait_for(lambda c: c.pending > 0, timeout=20)  # the next tick has frames to bind
    with pytest.raises(live.CaptureError) as info:
        session.tick()
    sentence = str(info.value)
    assert sentence.startswith("capture stopped after an unexpected KeyError") and path.name in sentence
    assert "\n" not in sentence and not session.running and session.client is None
    assert len(read_krec(path).frames) == recorded  # closed cleanly, nothing lost
    live.fail_active(sentence)  # as the modal operator does: the sidebar keeps the sentence after the stop
    assert live.last_failure() == sentence


def _cmdlines() -> dict[int, bytes]:
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                out[int(entry.name)] = (entry / "cmdline").read_bytes()
            except OSError:
                pass
    return out


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc (Linux)")
def test_the_bridge_token_is_in_no_argv_and_no_saved_blend(addon, tmp_path):
    take = tmp_path / "take.krec"
    write_krec(take, read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton"))
    server = ReaderClient(["--source", "replay", "--input", take, "--loop", "--serve", "127.0.0.1:0"],
                          env=ui_settings.reader_env_for(TOKEN)).start()
    rig = make_fixtures.make_fixture("mixamo", with_mesh=False)
    scene = bpy.context.scene
    settings = scene.kinect
    try:
        assert server.wait_for(lambda c: c.serving is not None, timeout=30), server.stats()
        settings.source = "tcp"
        settings.network_address = f"127.0.0.1:{server.serving['port']}"
        slot = settings.slots.add()
        slot.armature = rig
        with pytest.raises(Exception, match="bridge token"):
            ui_settings.session_from_scene(scene, take_dir=tmp_path)  # no token set: one clear sentence
        session = ui_settings.session_from_scene(scene, take_dir=tmp_path, token=TOKEN)
        assert "--token" not in session.reader_args and TOKEN not in " ".join(session.reader_args)
        session.start()
        try:
            assert session.client.wait_frames(5, timeout=30)  # the token worked: the bridge let it in
            pid = session.client.pid
            assert TOKEN.encode() in Path(f"/proc/{pid}/environ").read_bytes()  # it went by the environment
            cmdlines = _cmdlines()
            assert pid in cmdlines and server.pid in cmdlines
            assert not [p for p, line in cmdlines.items() if TOKEN.encode() in line]
            assert TOKEN not in "\n".join(session.client.stderr_tail + server.stderr_tail)  # never logged
        finally:
            session.stop()
    finally:
        server.close()
    assert "network_token" not in settings.bl_rna.properties  # not a scene property any more
    prop = ui_prefs.KinectRetargetPreferences.bl_rna.properties["network_token"]  # an add-on preference,
    assert (prop.type, prop.subtype) == ("STRING", "PASSWORD")  # the same on 4.5 and 5.0 (run on both)
    scene.kinect["network_token"] = TOKEN  # …but a file from an older version still carries one
    assert registration.forget_saved_tokens() == 1
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=False)
    assert TOKEN.encode() not in blend.read_bytes()
    assert "tcp" == bpy.context.scene.kinect.source  # the file was saved with its settings


def test_the_sidebar_shows_silence_and_fault_counts(addon):
    from tests.blender.layout_recorder import RecordingLayout

    session = CaptureSession([SlotConfig("A")], reader_args=["--source", "replay"])
    session.stats.status = "reader silent for 3 s, recording"
    session.stats.rejected = 12
    session._fault("12 lines from the reader rejected (malformed or hostile); the stream goes on")
    live.set_active(session)
    try:
        log = []
        panels.VIEW3D_PT_kinect_capture.draw(SimpleNamespace(layout=RecordingLayout(log)), bpy.context)
    finally:
        live.set_active(None)
    labels = [e[1] for e in log if e[0] == "label"]
    assert "reader silent for 3 s, recording" in labels
    assert any(label.startswith("12 rejected, 0 bodies cut, 0 merged") for label in labels)
    assert any("12 lines from the reader rejected" in label for label in labels)
