"""The osc source: a real python-osc client on 127.0.0.1 sends NI mate and OSCeleton streams."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from pythonosc.udp_client import SimpleUDPClient
from pythonosc.osc_message_builder import OscMessageBuilder

from kinect_retarget.core.skeleton import OPENNI_15, J
from kinect_retarget.reader.client import ReaderClient
from kinect_retarget.reader.sources.osc import joint_key, with_leading_slash

NIMATE_NAMES = ["Head", "Neck", "Torso", "Left_Shoulder", "Left_Elbow", "Left_Hand", "Right_Shoulder",
                "Right_Elbow", "Right_Hand", "Left_Hip", "Left_Knee", "Left_Foot", "Right_Hip", "Right_Knee",
                "Right_Foot"]
OSCELETON_NAMES = ["head", "neck", "torso", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow",
                   "r_hand", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot"]


def position(user: int, joint: int, frame: int) -> tuple[float, float, float]:
    return (0.1 * joint - 0.7 + user, 1.0 + 0.01 * frame, 2.0 + 0.1 * user)


def osc_port(client: ReaderClient) -> int:
    return client.header.meta["osc"]["port"]


def raw_datagram(address: str, *args) -> bytes:
    b = OscMessageBuilder(address)
    for a in args:
        b.add_arg(a)
    return b.build().dgram


def stats_of(client: ReaderClient) -> dict:
    client.send("stats", id="s")
    assert client.wait_for(lambda c: any(e.get("id") == "s" for e in c._events), timeout=10)
    return next(e for e in client.events() if e.get("id") == "s")["stats"]["source"]


def test_nimate_two_users_with_orientations_and_sync():
    args = ["--source", "osc", "--osc-format", "nimate", "--port", "0"]
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30), client.stats()
        header = client.header
        sender = SimpleUDPClient("127.0.0.1", osc_port(client))
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(3):
            for user in (1, 2):
                for j, name in enumerate(NIMATE_NAMES):
                    x, y, z = position(user, j, k)
                    sender.send_message(f"/{name}_{user}", [x, y, z, 1.0, 0.1 * user, 0.2, 0.3])
            # NI mate's own add-on would exec() these: we must ignore them.
            raw.sendto(_slashless("@bpy.ops.wm.quit_blender()", 1.0), ("127.0.0.1", osc_port(client)))
            sender.send_message("/?bpy.ops.render.render()", [])
            sender.send_message("/Some_Gesture_Controller", [0.5])
            sender.send_message("/NI_mate_sync", ["sync"])
        assert client.wait_frames(3, timeout=10), client.stats()
        frames = client.drain()
        stats = stats_of(client)
        raw.close()
    assert header.joint_set == "openni_15" and header.swaps and header.source == "osc:nimate"
    assert len(frames) == 3
    for k, frame in enumerate(frames):
        assert [b.id for b in frame.bodies] == ["1", "2"]
        for b in frame.bodies:
            user = int(b.id)
            assert (b.states == 2).all()
            for j, name in enumerate(OPENNI_15.joints):
                x, y, z = position(user, NIMATE_NAMES.index(_nimate_name(name)), k)
                np.testing.assert_allclose(b.positions[j], (-x, y, -z), rtol=1e-6)  # NI mate axes → camera
            # Delicode's Blender add-on reading, brought into camera space: (w, x, y, z) -> (w, x, -y, z).
            np.testing.assert_allclose(b.orientations[0], (1.0, 0.1 * user, -0.2, 0.3), rtol=1e-6)
    canonical = frames[0].bodies[0].to_canonical("openni_15")
    assert canonical.states[J["ShoulderLeft"]] == 2 and canonical.states[J["ThumbLeft"]] == 0
    assert stats["ignored_expressions"] == 6  # three '@' and three '?' addresses
    assert stats["unknown_addresses"] == 3 and "/Some_Gesture_Controller" in stats["unknown_examples"]
    assert stats["profile"] == "nimate" and stats["rejected"] == 9


def _nimate_name(openni_name: str) -> str:
    for n in NIMATE_NAMES:
        if joint_key(n) == joint_key(openni_name):
            return n
    raise KeyError(openni_name)


def test_osceleton_two_users_lost_user_and_frames_by_repetition():
    # OSCeleton has no frame marker; a long silence gap keeps a descheduled sender from splitting frames.
    args = ["--source", "osc", "--osc-format", "osceleton", "--port", "0", "--frame-gap", "0.5"]
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30), client.stats()
        sender = SimpleUDPClient("127.0.0.1", osc_port(client))
        sender.send_message("/new_user", [1])
        sender.send_message("/new_user", [2])
        for k in range(3):
            users = (1, 2) if k < 2 else (1,)
            if k == 2:
                sender.send_message("/lost_user", [2])
            for user in users:
                for j, name in enumerate(OSCELETON_NAMES):
                    x, y, z = position(user, j, k)
                    sender.send_message("/joint", [name, user, x * 1000, y * 1000, z * 1000])
        sender.send_message("/joint", ["l_finger", 1, 0.0, 0.0, 0.0])  # not one of the 15: counted
        assert client.wait_frames(3, timeout=10), client.stats()  # the last one ends by silence
        frames = client.drain()
        stats = stats_of(client)
    assert [[b.id for b in f.bodies] for f in frames[:3]] == [["1", "2"], ["1", "2"], ["1"]]
    for k, frame in enumerate(frames[:2]):
        b = frame.bodies[1]
        j = OPENNI_15.index("LeftShoulder")
        np.testing.assert_allclose(b.positions[j], position(2, OSCELETON_NAMES.index("l_shoulder"), k), rtol=1e-5)
    assert stats["users_lost"] == 1 and stats["unknown_joints"] == 1


def test_osceleton_kinectsdk_variant_with_sensor_confidence_and_time():
    args = ["--source", "osc", "--osc-format", "osceleton_kinectsdk", "--port", "0", "--joint-set", "kinect_v2",
            "--frame-gap", "0.5"]
    with ReaderClient(args) as client:
        assert client.wait_status("running", timeout=30)
        sender = SimpleUDPClient("127.0.0.1", osc_port(client))
        # "siiffffd": joint, sensor 0, user 5, x, -y, z (mm), confidence (1 / 0.5 / 0.1), time stamp
        sender.send(_sdk("l_shoulder", 5, 100.0, -200.0, 3000.0, 1.0))
        sender.send(_sdk("l_elbow", 5, 100.0, 0.0, 3000.0, 0.5))
        sender.send(_sdk("l_hand", 5, 100.0, 0.0, 3000.0, 0.1))
        assert client.wait_frames(1, timeout=10)
        frame = client.drain()[0]
    (body,) = frame.bodies
    assert client.header.joint_set == "kinect_v2" and body.id == "5"
    np.testing.assert_allclose(body.positions[J["ShoulderLeft"]], (0.1, 0.2, 3.0), rtol=1e-6)
    assert body.states[J["ShoulderLeft"]] == 2 and body.states[J["ElbowLeft"]] == 1
    assert body.states[J["HandLeft"]] == 0  # 0.1 is the bridge's "not tracked", not an inferred joint
    assert body.states[J["Head"]] == 0 and np.isnan(body.positions[J["Head"]]).all()


def test_auto_format_and_slashless_nimate_addresses():
    with ReaderClient(["--source", "osc", "--port", "0"]) as client:
        assert client.wait_status("running", timeout=30)
        port = osc_port(client)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for name in ("Head", "Left_Hand"):  # NI mate may send addresses without the leading slash
            sock.sendto(_slashless(name, 0.5, 1.5, 2.5), ("127.0.0.1", port))
        sock.sendto(b"\x00garbage", ("127.0.0.1", port))
        sock.sendto(_slashless("NI_mate_sync", 1.0), ("127.0.0.1", port))
        assert client.wait_frames(1, timeout=10)
        frame = client.drain()[0]
        stats = stats_of(client)
        sock.close()
    (body,) = frame.bodies
    assert body.id == "0" and client.header.joint_set == "kinect_v2"  # auto announces the set every sender fits
    assert body.states[J["HandLeft"]] == 2 and body.states[J["HandRight"]] == 0
    np.testing.assert_allclose(body.positions[J["Head"]], (-0.5, 1.5, -2.5), rtol=1e-6)
    assert stats["malformed"] == 1 and stats["profile"] == "nimate"


def _sdk(name, user, x, y, z, confidence):
    b = OscMessageBuilder("/joint")
    for value, tag in ((name, "s"), (0, "i"), (user, "i"), (x, "f"), (y, "f"), (z, "f"), (confidence, "f"),
                       (1.7e12, "d")):
        b.add_arg(value, tag)
    return b.build()


def _slashless(address: str, *args) -> bytes:
    """An OSC message whose address lacks the leading '/' (as NI mate's own docs show them)."""
    dgram = raw_datagram("/" + address, *args)
    end = dgram.index(b"\0")
    rest = dgram[(end + 4) // 4 * 4:]
    name = address.encode()
    return name + b"\0" * (4 - len(name) % 4) + rest


def test_leading_slash_round_trip():
    for name in ("a", "ab", "abc", "abcd", "Right_Hand_1"):
        assert with_leading_slash(_slashless(name, 1.0)) == raw_datagram("/" + name, 1.0)


@pytest.mark.parametrize("name, key", [("l_shoulder", ("shoulder", "left")), ("ShoulderLeft", ("shoulder", "left")),
                                       ("Right_Hand", ("hand", "right")), ("HandTipRight", ("handtip", "right")),
                                       ("torso", ("torso", ""))])
def test_joint_key_spellings(name, key):
    assert joint_key(name) == key


def test_port_in_use_is_a_clear_error():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    try:
        with ReaderClient(["--source", "osc", "--port", str(port)]) as client:
            assert client.wait_status("failed", timeout=30)
            assert f"cannot listen for OSC on 127.0.0.1:{port}" in client.last_error
    finally:
        sock.close()
