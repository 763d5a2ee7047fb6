"""Property-based fuzzing of every decoder of what arrives: one bad message is one rejection, never a crash.

Seeded (``derandomize``) and bounded by example count, with no example database,
so a run is the same everywhere and takes a few seconds. Each property: any input
either decodes or raises the decoder's own rejection (``ProtocolError``,
``JSONRejected``, ``ValueError`` for a frame, ``FormatError`` for a take file) and
nothing else, and the stream after a hostile line still decodes. The OSC source's
decoding is fuzzed by the real-senders work that owns it.
"""

from __future__ import annotations

import io
import json
import socket
import time
import warnings
from argparse import Namespace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinect_retarget.core.skeleton import TakeHeader
from kinect_retarget.errors import FormatError, ReaderError
from kinect_retarget.io import jsonsafe
from kinect_retarget.io.krec import TruncatedTakeWarning, frame_from_dict, read_krec
from kinect_retarget.reader import protocol
from kinect_retarget.reader.sources.tcp import BridgeServer, TcpSource

FUZZ = settings(max_examples=150, derandomize=True, database=None, deadline=None,
                suppress_health_check=list(HealthCheck))
FEW = settings(FUZZ, max_examples=40)
SIZES = st.sampled_from([1, 2, 31, 32, 33, 40, 41, 100, 4300, 4301, 5000, 200_000])

# JSON-ish values: what a sender could put in a line, including deep and odd shapes.
scalars = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=20)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner,
                                                                                            max_size=5), max_leaves=20)
FRAME_KEYS = ("type", "t", "seq", "bodies", "sent", "meta", "id", "p", "s", "q", "hands", "clipped", "face_yaw")
frame_like = st.fixed_dictionaries({"type": st.just("frame")},
                                   optional={k: values for k in FRAME_KEYS[1:]})
body_like = st.fixed_dictionaries({"id": scalars}, optional={
    "p": st.lists(st.lists(scalars | st.floats(), max_size=4), max_size=26) | values,
    "s": st.lists(st.integers(-3, 5), max_size=26) | values,
    "q": st.lists(st.none() | st.lists(scalars, max_size=5), max_size=26) | values,
    "hands": values, "clipped": values, "face_yaw": values})
hostile_text = st.one_of(
    SIZES.map(lambda n: "[" * n),
    SIZES.map(lambda n: '{"a":' * n + "1" + "}" * n),
    SIZES.map(lambda n: '{"type":"frame","t":' + "9" * n + "}"),
    SIZES.map(lambda n: '{"type":"frame","t":1e' + "9" * n + "}"),
    st.text(max_size=200),
)


GOOD_SEQ = 10**9


def _good_frame_line(seq: int) -> bytes:
    body = {"id": "1", "p": [[0.1, 1.0, 2.0]] * 25, "s": [2] * 25}
    return protocol.encode({"type": "frame", "t": seq / 30, "seq": GOOD_SEQ + seq, "bodies": [body], "sent": 0.0})


@FUZZ
@given(st.binary(max_size=2000) | hostile_text.map(lambda s: s.encode("utf-8", "surrogatepass")))
def test_protocol_decode_accepts_or_rejects_any_line(raw):
    try:
        message = protocol.decode(raw)
    except protocol.ProtocolError:
        return
    assert isinstance(message, dict) and message["type"] in protocol.MESSAGE_TYPES


@FUZZ
@given(hostile_text | values.map(json.dumps))
def test_command_decode_accepts_or_rejects_any_line(text):
    try:
        command = protocol.decode_command(text.encode("utf-8", "surrogatepass"))
    except protocol.ProtocolError:
        return
    assert isinstance(command["cmd"], str)


@FUZZ
@given(values)
def test_jsonsafe_reads_back_what_json_writes(value):
    assert jsonsafe.loads(json.dumps(value)) == value


@FUZZ
@given(hostile_text)
def test_jsonsafe_never_raises_anything_but_its_rejection(text):
    try:
        jsonsafe.loads(text)
    except jsonsafe.JSONRejected as e:
        assert str(e)


def test_jsonsafe_limits_at_their_edges():
    """Nesting counts brackets outside strings only, at the limit and one past it, however the brackets are
    spread (many opening brackets that never nest deep are scanned and accepted); a number of 40 digits
    passes and one of 41 is refused, in an integer, a fraction or an exponent, but not inside a string."""
    deep = jsonsafe.MAX_DEPTH
    assert jsonsafe.loads(b"[" * deep + b"]" * deep) is not None
    with pytest.raises(jsonsafe.JSONRejected, match=f"nested {deep + 1} deep"):
        jsonsafe.loads(b"[" * (deep + 1) + b"]" * (deep + 1))
    wide = b"[" + b",".join([b"[[1]]"] * 40) + b"]"  # 81 opening brackets, 3 deep
    assert len(jsonsafe.loads(wide)) == 40 and jsonsafe.nesting_depth(wide) == 3
    quoted = b'{"a": "' + b"[" * 100 + b'"}'
    assert jsonsafe.loads(quoted) == {"a": "[" * 100} and jsonsafe.nesting_depth(quoted) == 1
    digits = jsonsafe.MAX_DIGITS
    for number in (b"9" * digits, b"0." + b"1" * digits, b"1e" + b"2" * (digits - 2)):
        jsonsafe.loads(b"[" + number + b"]")
    for number in (b"9" * (digits + 1), b"0." + b"1" * (digits + 1), b"-" + b"3" * (digits + 1)):
        with pytest.raises(jsonsafe.JSONRejected, match=f"longer than {digits} digits"):
            jsonsafe.loads(b"[" + number + b"]")
    assert jsonsafe.loads(b'["' + b"9" * 100 + b'"]') == ["9" * 100]
    # A quoted run does not hide a long number beside it, nor quoted brackets a real nesting past the limit.
    with pytest.raises(jsonsafe.JSONRejected, match=f"longer than {digits} digits"):
        jsonsafe.loads(b'["' + b"9" * 100 + b'", ' + b"9" * (digits + 1) + b"]")
    with pytest.raises(jsonsafe.JSONRejected, match=f"nested {deep + 1} deep"):
        jsonsafe.loads(b"[" * (deep + 1) + b'"[{"' + b"]" * (deep + 1))


def test_the_two_reported_lines_are_rejected_not_raised():
    """The reproductions: 200,000 ``[`` (RecursionError before) and a 5,000-digit number."""
    for line in (b"[" * 200_000 + b"\n", b'{"type":"frame","t":' + b"7" * 5000 + b"}\n"):
        with pytest.raises(protocol.ProtocolError):
            protocol.decode(line)
        with pytest.raises(protocol.ProtocolError):
            protocol.decode_command(line)


@FEW
@given(frame_like, st.lists(body_like, max_size=3))
def test_frame_decoder_returns_a_frame_or_a_value_error(frame, bodies):
    if bodies:
        frame = {**frame, "bodies": bodies}
    try:
        decoded = frame_from_dict(json.loads(json.dumps(frame)), 25)
    except ValueError:
        return
    assert all(b.positions.shape == (25, 3) for b in decoded.bodies)


@FEW
@given(st.lists(st.binary(max_size=300) | hostile_text.map(lambda s: s[:20_000].encode("utf-8", "surrogatepass")),
                min_size=1, max_size=8))
def test_tcp_source_rejects_each_hostile_line_and_keeps_the_frames_after_it(hostile):
    lines = []
    for i, h in enumerate(hostile):
        lines.append(h.replace(b"\n", b" ") + b"\n")
        lines.append(_good_frame_line(i))
    src = TcpSource(Namespace(connect="127.0.0.1:1", token="t", connect_timeout=1.0))
    src._stream, src._n_joints = io.BytesIO(b"".join(lines)), 25
    got = []
    with pytest.raises(ReaderError, match="closed the connection"):
        for frame in src.frames():
            got.append(frame.seq)
    # Every good frame, in order (a hostile line that happens to be a valid frame decodes too).
    assert [seq - GOOD_SEQ for seq in got if seq >= GOOD_SEQ] == list(range(len(hostile)))


@FEW
@given(st.binary(max_size=3000))
def test_take_files_read_or_fail_with_a_format_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "x.krec"
    header = b'{"format":"krec","version":1,"joint_set":"kinect_v2","fps":30}\n'
    path.write_bytes(header + data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedTakeWarning)
        try:
            read_krec(path)
        except FormatError as e:
            assert e.line is not None


def test_take_file_with_a_deeply_nested_line_names_the_line(tmp_path):
    path = tmp_path / "deep.krec"
    path.write_bytes(b'{"format":"krec","version":1,"joint_set":"kinect_v2","fps":30}\n' + b"[" * 200_000 + b"\n")
    with pytest.raises(FormatError, match="nested") as info:
        read_krec(path)
    assert info.value.line == 2


@pytest.fixture(scope="module")
def bridge():
    server = BridgeServer("127.0.0.1", 0, "s3cret-token")
    server.start(protocol.hello_message(TakeHeader(source="fuzz")))
    yield server
    server.close()


@FEW
@given(st.binary(max_size=3000) | hostile_text.map(lambda s: s[:3000].encode("utf-8", "surrogatepass")))
def test_bridge_auth_refuses_any_hostile_first_line(bridge, line):
    refused = bridge.refused
    with socket.create_connection(("127.0.0.1", bridge.port), timeout=5) as sock:
        sock.sendall(line.replace(b"\n", b" ") + b"\n")
        reply = sock.makefile("rb").readline()
    if reply:  # a line over the auth limit is cut off without a reply; anything else gets the refusal
        assert protocol.decode(reply)["kind"] == "AuthError"
    deadline = time.monotonic() + 60
    while bridge.refused == refused and time.monotonic() < deadline:
        time.sleep(0.001)
    assert bridge.refused == refused + 1


def test_a_deeply_nested_manifest_is_one_clear_error_for_classify_and_batch(tmp_path):
    """A manifest of 200,000 ``[`` (a RecursionError for plain ``json.loads``) is refused in one sentence."""
    from kinect_retarget.batch import collect_takes
    from kinect_retarget.errors import ConfigError
    from kinect_retarget.io.manifest import read_manifest

    bad = tmp_path / "manifest.json"
    bad.write_text("[" * 200_000)
    with pytest.raises(FormatError, match="nested"):
        read_manifest(bad)
    with pytest.raises(ConfigError, match="nested"):
        collect_takes(str(bad))
