"""Every OSC sender profile, fed by an encoder written from that sender's source, through the real
reader subprocess over UDP on 127.0.0.1: units, axes, sides, tracking states, auto recognition,
and broken datagrams mixed in."""

from __future__ import annotations

import random
import socket

import numpy as np
import pytest

from kinect_retarget.core.skeleton import INFERRED, TRACKED
from kinect_retarget.io import read_take
from kinect_retarget.reader.client import ReaderClient
from tests.conftest import REPO
from tests.core.osc_senders import CARRIES_STATES, PROFILE_OF, SENDERS, V2, message

TAKE = REPO / "samples" / "labanotation" / "Ges01_wavehand.csv"
LONG_TAKE = REPO / "samples" / "labanotation" / "KinectReader_Data_joints.csv"
LOCKSTEP_FRAMES = 5
"""Frames sent before waiting for the reader to catch up (well inside its 4 MB socket buffer)."""
WITH_FRAME_END = {"nimate", "osceleton", "osceleton_mm", "osceleton_midas", "osceleton_kinectsdk",
                  "osceleton_kinectsdk2", "kinectv2osc", "nuitrack"}


NO_RATE_CAP = ["--max-fps", "0"]
"""The tests send in lockstep, faster than real time: the reader's output-rate cap would merge frames."""


def _stats(client: ReaderClient, tag: str) -> dict:
    client.send("stats", id=tag)
    assert client.wait_for(lambda c: any(e.get("id") == tag for e in c._events), timeout=20)
    return next(e for e in client.events() if e.get("id") == tag)["stats"]["source"]


def send_lockstep(client: ReaderClient, frames_of_datagrams, *, between=None, explicit_end: bool = True):
    """Send each frame's datagrams, then wait for the reader to write it (no UDP overrun, no real-time wait)."""
    port = client.header.meta["osc"]["port"]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    try:
        for k, datagrams in enumerate(frames_of_datagrams):
            for d in datagrams:
                sock.sendto(d, ("127.0.0.1", port))
                sent += 1
            if between is not None:
                for d in between(k):
                    sock.sendto(d, ("127.0.0.1", port))
                    sent += 1
            if k % LOCKSTEP_FRAMES == LOCKSTEP_FRAMES - 1:
                want = k + 1 if explicit_end else k
                assert client.wait_frames(want, timeout=20), (k, client.stats(), client.stderr_tail[-5:])
        assert client.wait_frames(len(frames_of_datagrams), timeout=20), client.stats()
    finally:
        sock.close()
    return sent


def check_take(fixture: str, take_frames, got_frames, table) -> None:
    """Every sent joint within 1 mm of the take, head above pelvis, left hand left, states kept."""
    assert len(got_frames) == len(take_frames)
    inferred_seen = 0
    for k, (want, got) in enumerate(zip(take_frames, got_frames)):
        (body,) = got.bodies
        src = want.bodies[0]
        for name, joint in table.items():
            i = V2[joint]
            state = int(src.states[i])
            if fixture == "nuitrack" and state != TRACKED:
                continue  # not sent: nuitrack-osceleton drops joints below confidence 0.5
            if fixture in ("osceleton", "osceleton_mm") and state == 0:
                continue
            np.testing.assert_allclose(body.positions[i], src.positions[i], atol=1e-3,
                                       err_msg=f"{fixture} frame {k} {name}->{joint}")
            if fixture in CARRIES_STATES:
                assert body.states[i] == state, (fixture, k, joint, body.states[i], state)
                inferred_seen += state == INFERRED
            else:
                assert body.states[i] == TRACKED
        head = body.positions[V2["Head"]]
        pelvis = (body.positions[V2["HipLeft"]] + body.positions[V2["HipRight"]]) / 2
        if np.isfinite(head).all() and np.isfinite(pelvis).all():
            assert head[1] > pelvis[1], (fixture, k, "upside down")
        else:  # only a joint the sender drops (not tracked; for Nuitrack also inferred) may be missing
            assert fixture not in CARRIES_STATES, (fixture, k)
            needed = [src.states[V2[j]] for j in ("Head", "HipLeft", "HipRight")]
            assert min(needed) < TRACKED, (fixture, k, needed)
        hl, hr = body.positions[V2["HandLeft"]], body.positions[V2["HandRight"]]
        tl, tr = src.positions[V2["HandLeft"]], src.positions[V2["HandRight"]]
        if np.isfinite(hl).all() and np.isfinite(hr).all():
            assert np.sign(hl[0] - hr[0]) == np.sign(tl[0] - tr[0]), (fixture, k, "left/right swapped")
    if fixture in CARRIES_STATES and len(take_frames) > 100:
        assert inferred_seen > 0, "the take must exercise inferred joints"


@pytest.fixture(scope="module")
def take():
    return read_take(TAKE)


@pytest.mark.parametrize("fixture", sorted(SENDERS))
def test_sender_through_reader_with_auto(fixture, take):
    datagrams, table = SENDERS[fixture](take.frames)
    profile = PROFILE_OF.get(fixture, fixture)
    args = ["--source", "osc", "--port", "0", "--frame-gap", "0.5"] + NO_RATE_CAP
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30), client.stats()
        send_lockstep(client, datagrams, explicit_end=fixture in WITH_FRAME_END)
        got = client.drain()
        stats = _stats(client, "s")
        assert client.wait_for(lambda c: c.source_status is not None, timeout=10)
        source_status = client.source_status
    assert client.header.joint_set == "kinect_v2" and client.header.meta["osc"]["format"] == "auto"
    assert stats["profile"] == profile, stats
    assert stats["rejected"] == 0 and stats["malformed"] == 0, stats
    assert "OSC sender:" in source_status and stats["profile_title"].split(" (")[0] in source_status
    if profile == "osceleton":  # the two OSCeleton outputs share their type tags: the line says so
        assert "--osceleton-coords" in source_status
    check_take(fixture, take.frames, got, table)


@pytest.mark.parametrize("fixture", sorted(SENDERS))
def test_sender_through_reader_with_its_profile_named(fixture, take):
    frames = take.frames[:30]
    datagrams, table = SENDERS[fixture](frames)
    profile = PROFILE_OF.get(fixture, fixture)
    args = ["--source", "osc", "--osc-format", profile, "--joint-set", "kinect_v2", "--port", "0",
            "--frame-gap", "0.5"] + NO_RATE_CAP
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30), client.stats()
        send_lockstep(client, datagrams, explicit_end=fixture in WITH_FRAME_END)
        got = client.drain()
        stats = _stats(client, "s")
    assert client.header.meta["osc"]["profile"] == profile and stats["profile_why"] == "set by --osc-format"
    assert stats["rejected"] == 0
    check_take(fixture, frames, got, table)


def test_sender_profiles_explicit_native_joint_sets(take):
    """An explicit profile announces itself in hello and maps onto the sender's own joint set."""
    datagrams, _ = SENDERS["osceleton_kinectsdk"](take.frames[:20])
    args = ["--source", "osc", "--osc-format", "osceleton_kinectsdk", "--port", "0",
            "--frame-gap", "0.5"] + NO_RATE_CAP
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30)
        send_lockstep(client, datagrams)
        got = client.drain()
    assert client.header.joint_set == "kinect_v1"
    assert client.header.meta["osc"]["profile"] == "osceleton_kinectsdk"
    from kinect_retarget.core.skeleton import KINECT_V1

    v1 = {n: i for i, n in enumerate(KINECT_V1.joints)}
    for want, frame in zip(take.frames[:20], got):
        b, src = frame.bodies[0], want.bodies[0]
        # "waist" is HipCenter and "neck" ShoulderCenter in the SDK 1.8 bridge (oscMapping).
        np.testing.assert_allclose(b.positions[v1["HipCenter"]], src.positions[V2["SpineBase"]], atol=1e-3)
        np.testing.assert_allclose(b.positions[v1["ShoulderCenter"]], src.positions[V2["SpineShoulder"]], atol=1e-3)
        assert b.positions[v1["Head"]][1] > b.positions[v1["HipCenter"]][1]


def test_a_wrong_axis_or_unit_would_fail(take):
    """The check itself catches the old bugs: SDK2 read with y as it comes, and millimetres as metres."""
    datagrams, table = SENDERS["osceleton_kinectsdk2"](take.frames[:3])
    flipped = [f.bodies[0].positions.copy() for f in take.frames[:3]]
    with pytest.raises(AssertionError):
        from kinect_retarget.core.skeleton import Body, Frame

        bad = [Frame(t=0, seq=k, bodies=[Body(id="1", positions=p * [1, -1, 1], states=f.bodies[0].states)])
               for k, (p, f) in enumerate(zip(flipped, take.frames[:3]))]
        check_take("osceleton_kinectsdk2", take.frames[:3], bad, table)


def broken_datagrams(rng: random.Random, valid: list[bytes], address: str, tags_example: bytes):
    """One broken datagram of a random kind: random bytes, truncated, oversize, NaN/inf, wrong tags,
    an expression, a 5000-digit user."""
    kind = rng.randrange(8)
    if kind == 0:
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120)))
        return data if data[:1] not in (b"/", b"#", b"@", b"?") else b"\x01" + data
    if kind == 1:
        d = rng.choice(valid)
        end = 20 + int.from_bytes(d[16:20], "big") if d.startswith(b"#bundle") else len(d)
        cut = rng.randrange(1, end)
        return d[:cut - 1 if cut % 4 == 0 else cut]  # a cut at a 4-byte boundary can be a whole shorter message
    if kind == 2:
        return bytes(rng.randrange(16385, 20000))  # over the default --max-datagram
    if kind == 3:
        bad = rng.choice([float("nan"), float("inf"), float("-inf")])
        return tags_example(bad)
    if kind == 4:
        return message(address, (1, "i"), ("x", "s"), (2.0, "f")) if address != "/NI_mate_sync" else \
            message("/Head", ("a", "s"))
    if kind == 5:
        return message("@bpy.ops.wm.quit_blender()", (1.0, "f"))
    if kind == 6:
        return message("/Right_Hand_" + "7" * 5000, (1.0, "f"), (2.0, "f"), (3.0, "f"))
    return message(address, (1e9, "f"), (1e9, "f"), (1e9, "f")) if address == "/Head" else \
        bytes(8)


NAN_MESSAGES = {
    "nimate": ("/Head", lambda v: message("/Head", (v, "f"), (1.0, "f"), (2.0, "f"))),
    "osceleton_mm": ("/joint", lambda v: message("/joint", ("head", "s"), (1, "i"), (v, "f"), (1.0, "f"), (2.0, "f"))),
    "osceleton_kinectsdk": ("/joint", lambda v: message("/joint", ("head", "s"), (0, "i"), (1, "i"), (v, "f"),
                                                        (1.0, "f"), (2.0, "f"), (1.0, "f"), (0.0, "d"))),
    "osceleton_kinectsdk2": ("/osceleton2/joint", lambda v: message(
        "/osceleton2/joint", ("head", "s"), (0, "i"), (1, "i"), (v, "f"), (1.0, "f"), (2.0, "f"), (1.0, "f"),
        (0.0, "d"))),
    "kinectv2osc": ("/bodies/72057594037928971/joints/Head", lambda v: message(
        "/bodies/72057594037928971/joints/Head", (v, "f"), (1.0, "f"), (2.0, "f"), ("Tracked", "s"))),
    "nuitrack": ("/joint", lambda v: message("/joint", (1, "i"), ("head", "s"), (v, "f"), (0.5, "f"), (2000.0, "f"))),
}


@pytest.mark.parametrize("fixture", sorted(NAN_MESSAGES))
def test_ten_seconds_of_sender_with_ten_thousand_broken_datagrams(fixture):
    """300 frames (10 s at 30 fps) and 10,000 broken datagrams mixed in: the reader keeps running,
    every frame arrives whole and every broken datagram is counted."""
    take = read_take(LONG_TAKE)
    frames = take.frames[:300]
    datagrams, table = SENDERS[fixture](frames)
    rng = random.Random(21)
    flat = [d for f in datagrams for d in f]
    address, nan_message = NAN_MESSAGES[fixture]
    per_frame = [10000 // len(frames) + (1 if k < 10000 % len(frames) else 0) for k in range(len(frames))]
    per_frame[0] = 0  # the first frame arrives clean, so auto has picked the sender before the garbage
    per_frame[-1] = 0  # and the last frame's end proves the reader has read everything before it
    per_frame[1] += 10000 - sum(per_frame)
    broken = [[broken_datagrams(rng, flat, address, nan_message) for _ in range(n)] for n in per_frame]
    args = ["--source", "osc", "--port", "0", "--frame-gap", "0.5"] + NO_RATE_CAP
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30)
        sent = send_lockstep(client, datagrams, between=lambda k: broken[k])
        got = client.drain()
        stats = _stats(client, "soak")
        assert client.alive and client.counters["restarts"] == 0
    assert sent == sum(len(f) for f in datagrams) + 10000
    assert stats["datagrams"] == sent, stats
    assert stats["rejected"] == 10000, stats
    assert stats["oversize"] > 0 and stats["nonfinite"] > 0 and stats["malformed"] > 0
    check_take(fixture, frames, got, table)


def test_unknown_sender_is_explained_in_one_line():
    with ReaderClient(["--source", "osc", "--port", "0"]) as client:
        assert client.wait_status("running", timeout=30)
        port = client.header.meta["osc"]["port"]
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.sendto(message("/joint/l_knee/3", (0.1, "f"), (0.5, "f"), (0.4, "f")), ("127.0.0.1", port))
        sock.close()
        assert client.wait_for(lambda c: c.source_status is not None, timeout=10)
        line = client.source_status
        stats = _stats(client, "u")
    assert "/joint/l_knee/3 ,fff" in line and "Quartz Composer" in line and "\n" not in line
    assert stats["first_unknown"]["type_tags"] == "fff" and stats["profile"] is None
    assert stats["note"].endswith(stats["first_unknown"]["line"])
