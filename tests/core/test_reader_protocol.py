"""The reader protocol's encode/decode and hello checks, without a subprocess."""

from __future__ import annotations

import math

import pytest

from kinect_retarget.core.skeleton import TakeHeader
from kinect_retarget.reader import protocol


def test_hello_round_trips_the_take_header():
    header = TakeHeader(joint_set="azure_kinect", fps=30.0, source="azure", swaps_when_back_facing=True,
                        floor=(0.0, 1.0, 0.0, 0.9), sensor={"height": 0.9}, meta={"serial": "x"})
    line = protocol.encode(protocol.hello_message(header, pid=1))
    message = protocol.decode(line)
    assert message["type"] == "hello" and message["protocol"] == protocol.PROTOCOL_VERSION
    assert "format" not in message and "version" not in message
    assert protocol.header_from_hello(message) == header


@pytest.mark.parametrize("version, advice", [(2, "update the add-on"), (0, "different versions"),
                                             (None, "different versions")])
def test_a_hello_of_another_version_is_refused_with_advice(version, advice):
    message = protocol.hello_message(TakeHeader())
    message["protocol"] = version
    with pytest.raises(protocol.ProtocolError, match=advice):
        protocol.header_from_hello(message)


def test_a_hello_with_bad_header_fields_is_a_protocol_error():
    message = protocol.hello_message(TakeHeader())
    message["joint_set"] = "kinect_v9"
    with pytest.raises(protocol.ProtocolError, match="bad hello: unknown joint_set 'kinect_v9'"):
        protocol.header_from_hello(message)


@pytest.mark.parametrize("line, reason", [
    (b"hello there", "not JSON"), (b"[1, 2]", "not a JSON object"), (b'{"type": "gossip"}', "unknown message type"),
    (b"\xff\xfe{}", "not UTF-8"), (b"{" * (protocol.MAX_LINE_BYTES + 1), "exceeds"),
])
def test_decode_rejects_what_is_not_a_message(line, reason):
    with pytest.raises(protocol.ProtocolError, match=reason):
        protocol.decode(line)


def test_encode_refuses_nan_and_oversized_messages():
    with pytest.raises(ValueError):
        protocol.encode({"type": "status", "x": math.nan})
    with pytest.raises(protocol.ProtocolError, match="line limit"):
        protocol.encode({"type": "status", "blob": "x" * protocol.MAX_LINE_BYTES})


def test_commands_must_be_objects_with_a_cmd():
    assert protocol.decode_command(b'{"cmd": "tilt", "degrees": 10}\n') == {"cmd": "tilt", "degrees": 10}
    for bad in (b'{"degrees": 10}', b'"tilt"', b'{"cmd": 5}', b"tilt 10"):
        with pytest.raises(protocol.ProtocolError):
            protocol.decode_command(bad)
