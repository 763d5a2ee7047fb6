"""The .krec take file: fields round-trip, a cut-off last line warns, other malformed lines name file and line."""

import json
import math
import warnings

import numpy as np
import pytest

from kinect_retarget.core.skeleton import J, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import FormatError
from kinect_retarget.io.krec import (
    KrecWriter, TruncatedTakeWarning, header_from_dict, header_to_dict, iter_krec, read_krec, write_krec,
)


def full_take(rng, frames=5) -> Take:
    """A take using every optional field: orientations with NaN rows and all-zero leaves, NaN positions, hands, face."""
    out = []
    for i in range(frames):
        p = rng.normal(size=(25, 3))
        p[J["HandTipLeft"]] = np.nan  # becomes null in the file
        q = rng.normal(size=(25, 4))
        q[J["Head"]] = np.nan  # no orientation: null
        q[J["FootLeft"]] = 0.0  # Kinect v2's leaf: all zeros, read back as NaN
        s = rng.integers(0, 3, size=25).astype(np.int8)
        a = Body(id="72057594037931648", positions=p, states=s, orientations=q, face_yaw=12.5 - i,
                 hands=(2, 4), clipped=3)
        b = Body(id="b", positions=rng.normal(size=(25, 3)), states=np.full(25, 2, np.int8))
        out.append(Frame(t=i / 30, seq=i, bodies=[a, b] if i != 2 else [b], meta={"label": "wave"} if i == 1 else None))
    header = TakeHeader(joint_set="kinect_v2", fps=30.0, source="unit", space="kinect_camera",
                        floor=(0.0, 0.99, 0.1, 0.8), sensor={"height": 0.8, "tilt_deg": -3.0}, meta={"subject": "s01"})
    return Take(header, out)


def test_every_field_round_trips(tmp_path, rng):
    take = full_take(rng)
    back = read_krec(write_krec(tmp_path / "full.krec", take))
    assert back.header == take.header
    assert [len(f.bodies) for f in back.frames] == [2, 2, 1, 2, 2]
    assert back.frames[1].meta == {"label": "wave"} and back.frames[0].meta is None
    for fa, fb in zip(take.frames, back.frames):
        assert (fa.t, fa.seq) == (fb.t, fb.seq)
        for a, b in zip(fa.bodies, fb.bodies):
            assert a.id == b.id and a.face_yaw == b.face_yaw and a.hands == b.hands and a.clipped == b.clipped
            np.testing.assert_array_equal(a.positions, b.positions)  # NaN where NaN
            expected_states = a.states.copy()
            expected_states[~np.isfinite(a.positions).all(axis=1)] = 0  # a NaN joint cannot be tracked
            np.testing.assert_array_equal(b.states, expected_states)
            if a.orientations is None:
                assert b.orientations is None
            else:
                expected = a.orientations.copy()
                expected[J["FootLeft"]] = np.nan
                np.testing.assert_array_equal(b.orientations, expected)


def test_nan_is_written_as_null_and_zero_leaves_as_zeros(tmp_path, rng):
    path = write_krec(tmp_path / "n.krec", full_take(rng, frames=1))
    frame = json.loads(path.read_text().splitlines()[1])
    body = frame["bodies"][0]
    assert body["p"][J["HandTipLeft"]] == [None, None, None]
    assert body["q"][J["Head"]] is None and body["q"][J["FootLeft"]] == [0.0, 0.0, 0.0, 0.0]
    assert body["id"] == "72057594037931648" and "NaN" not in path.read_text()


def test_optional_fields_may_be_omitted_and_unknown_keys_are_ignored(tmp_path):
    path = tmp_path / "min.krec"
    path.write_text(json.dumps({"format": "krec", "version": 1, "joint_set": "kinect_v1", "future": 1}) + "\n"
                    + json.dumps({"t": 0.5, "bodies": [{"id": 3, "p": [[0, 0, 1]] * 20, "colour": "red"}],
                                  "extra": [1]}) + "\n")
    take = read_krec(path)
    assert take.header.fps == 30.0 and take.header.space == "kinect_camera" and take.header.swaps
    body = take.frames[0].bodies[0]
    assert body.id == "3" and (body.states == 2).all() and body.orientations is None and take.frames[0].seq == 0


def test_blender_world_header_does_not_swap(tmp_path):
    h = header_from_dict({"format": "krec", "version": 1, "joint_set": "openni_15", "space": "blender_world"})
    assert h.swaps_when_back_facing is False and not h.swaps
    assert header_to_dict(TakeHeader(space="blender_world"))["swaps_when_back_facing"] is False


def test_truncated_last_line_is_skipped_with_a_warning(tmp_path, rng):
    path = write_krec(tmp_path / "cut.krec", full_take(rng))
    raw = path.read_bytes()
    path.write_bytes(raw[: raw.rstrip(b"\n").rfind(b"\n") + 40])  # 40 bytes into the last frame
    with pytest.warns(TruncatedTakeWarning, match=r"cut\.krec:6: truncated last line"):
        take = read_krec(path)
    assert len(take.frames) == 4


@pytest.mark.parametrize("line, message", [
    ('{"t": 1.0, "bodies": [}', "not valid JSON"),
    ('[1, 2]', "a frame is not a JSON object"),
    ('{"t": "soon", "bodies": []}', "frame time 't' must be a finite number"),
    ('{"t": 1.0, "seq": 1.5, "bodies": []}', "'seq' must be an integer"),
    ('{"t": 1.0, "bodies": {}}', "'bodies' must be a list"),
    ('{"t": 1.0, "bodies": [{"p": []}]}', "a body has no id"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": [[0, 0, 0]]}]}', "'p' must list 25 joints, got 1"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": ' + json.dumps([[0, 0]] * 25) + '}]}', "joint 0 must be [x, y, z]"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": ' + json.dumps([[0, 0, "x"]] * 25) + '}]}', "is not a number"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": ' + json.dumps([[0, 0, 0]] * 25) + ', "s": [3]}]}', "'s' must list 25"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": ' + json.dumps([[0, 0, 0]] * 25) + ', "q": [[1, 0, 0, 0]]}]}',
     "'q' must list 25"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": ' + json.dumps([[0, 0, 0]] * 25) + ', "hands": [1]}]}',
     "'hands' must be [left, right]"),
    ('{"t": 1.0, "bodies": [{"id": "a", "p": ' + json.dumps([[0, 0, 1e999]] * 25) + '}]}', "infinite coordinate"),
])
def test_malformed_frame_lines_name_file_and_line(tmp_path, rng, line, message):
    path = write_krec(tmp_path / "bad.krec", full_take(rng, frames=3))
    lines = path.read_text().splitlines()
    lines.insert(2, line)  # becomes line 3, followed by good lines
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError) as err:
        read_krec(path)
    assert message in str(err.value) and err.value.line == 3 and err.value.path == str(path)


def test_a_non_utf8_frame_line_is_an_error(tmp_path, rng):
    path = write_krec(tmp_path / "bin.krec", full_take(rng, frames=2))
    lines = path.read_bytes().split(b"\n")
    lines.insert(2, b'{"t": 1, "bodies": [], "x": "\xff\xfe"}')
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(FormatError, match=r"bin\.krec:3: not UTF-8"):
        read_krec(path)


@pytest.mark.parametrize("header, message", [
    ({"format": "bvh", "version": 1, "joint_set": "kinect_v2"}, "not a krec take"),
    ({"format": "krec", "version": 0, "joint_set": "kinect_v2"}, "bad krec version 0"),
    ({"format": "krec", "version": 2, "joint_set": "kinect_v2"}, "newer than this add-on reads"),
    ({"format": "krec", "version": 1, "joint_set": "kinect_v3"}, "unknown joint_set 'kinect_v3'"),
    ({"format": "krec", "version": 1, "joint_set": "kinect_v2", "space": "world"}, "unknown space 'world'"),
    ({"format": "krec", "version": 1, "joint_set": "kinect_v2", "fps": -30}, "fps must be a positive number"),
    ({"format": "krec", "version": 1, "joint_set": "kinect_v2", "units": "mm"}, "units must be 'm'"),
    ({"format": "krec", "version": 1, "joint_set": "kinect_v2", "floor": [0, 1, 0]}, "floor must be four"),
    ({"format": "krec", "version": 1, "joint_set": "kinect_v2", "swaps_when_back_facing": "yes"},
     "swaps_when_back_facing must be true or false"),
])
def test_header_validation(tmp_path, header, message):
    path = tmp_path / "h.krec"
    path.write_text(json.dumps(header) + "\n")
    with pytest.raises(FormatError) as err:
        read_krec(path)
    assert message in str(err.value) and err.value.line == 1 and err.value.path == str(path)


def test_empty_file_and_header_that_is_not_an_object(tmp_path):
    empty = tmp_path / "empty.krec"
    empty.write_bytes(b"")
    with pytest.raises(FormatError, match=r"empty\.krec:1: empty file"):
        read_krec(empty)
    arr = tmp_path / "arr.krec"
    arr.write_text("[1]\n")
    with pytest.raises(FormatError, match=r"arr\.krec:1: the header is not a JSON object"):
        read_krec(arr)


def test_writer_refuses_to_overwrite_and_appends_when_asked(tmp_path, rng):
    take = full_take(rng, frames=3)
    path = tmp_path / "w.krec"
    with KrecWriter(path, take.header) as w:
        for f in take.frames[:2]:
            w.write(f)
    assert w.closed and w.frames_written == 2
    with pytest.raises(FileExistsError):
        KrecWriter(path, take.header)
    with KrecWriter(path, take.header, append=True) as w:
        w.write(take.frames[2])
    assert [f.seq for f in read_krec(path).frames] == [0, 1, 2]


def test_append_after_a_cut_off_line_gives_a_clean_file(tmp_path, rng):
    take = full_take(rng, frames=4)
    path = write_krec(tmp_path / "crash.krec", take)
    raw = path.read_bytes()
    path.write_bytes(raw[:-25])  # the last frame is cut off
    with KrecWriter(path, take.header, append=True) as w:
        w.write(take.frames[3])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no truncated line left anywhere
        back = read_krec(path)
    assert [f.seq for f in back.frames] == [0, 1, 2, 3]


def test_write_krec_is_atomic_and_iter_krec_is_lazy(tmp_path, rng):
    take = full_take(rng, frames=3)
    path = tmp_path / "a.krec"

    def failing():
        yield take.frames[0]
        raise RuntimeError("source died")

    with pytest.raises(RuntimeError):
        write_krec(path, take.header, failing())
    assert not path.exists()  # never a half-written take under the final name
    write_krec(path, take)
    header, frames = iter_krec(path)
    assert header.fps == 30.0 and math.isclose(next(frames).t, 0.0)
    assert len(list(frames)) == 2


def test_append_to_a_take_whose_header_was_cut_off_starts_it_again(tmp_path, rng):
    take = full_take(rng, frames=2)
    path = tmp_path / "headless.krec"
    path.write_bytes(b'{"format":"krec","vers')  # killed while writing the header
    with KrecWriter(path, take.header, append=True) as w:
        w.write(take.frames[0])
    back = read_krec(path)
    assert back.header == take.header and [f.seq for f in back.frames] == [0]
