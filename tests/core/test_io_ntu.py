"""NTU RGB+D .skeleton: the synthetic two-body sample, bit-exact round trips, the real files when ../shared exists."""

import numpy as np
import pytest

from kinect_retarget.core.skeleton import J, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import FormatError
from kinect_retarget.io.krec import read_krec, write_krec
from kinect_retarget.io.ntu import ntu_text, read_ntu, write_ntu
from tests.conftest import SAMPLES, SHARED_DATA, needs_shared

SYNTHETIC = SAMPLES / "ntu" / "synthetic_two_body.skeleton"
ID_A, ID_B = "72057594037931648", "72057594037931901"


def test_synthetic_sample_frames_and_bodies():
    take = read_ntu(SYNTHETIC)
    assert len(take.frames) == 60 and take.header.fps == 30.0
    assert take.body_ids == [ID_A, ID_B]
    counts = [len(f.bodies) for f in take.frames]
    assert counts[:20] == [2] * 20 and counts[20:35] == [1] * 15 and counts[50:52] == [0, 0]
    assert [b.id for b in take.frames[25].bodies] == [ID_A]
    t, pos, st = take.arrays(ID_B)
    assert np.isnan(pos[20:35]).all() and (st[20:35] == 0).all()
    assert np.isfinite(pos[:20]).all()
    assert take.frames[59].t == pytest.approx(59 / 30)


def test_synthetic_sample_hand_checked_values():
    text = SYNTHETIC.read_text().splitlines()
    # Line 3: body A's line; line 5: its SpineBase (from Labanotation Ges01 row 1, rounded to 6 digits).
    assert text[2].split()[:6] == [ID_A, "0", "0", "2", "0", "3"]
    assert text[4].split()[:3] == ["0.01116", "-0.367822", "2.69467"]
    body = read_ntu(SYNTHETIC).frames[0].bodies[0]
    np.testing.assert_array_equal(body.positions[J["SpineBase"]], [0.01116, -0.367822, 2.69467])
    assert body.hands == (2, 3) and body.clipped == 0
    np.testing.assert_array_equal(body.orientations[J["SpineBase"]], [1.0, 0.0, 0.0, 0.0])
    assert np.isnan(body.orientations[J["HandTipLeft"]]).all()  # all-zero leaf = no orientation
    assert body.id == ID_A and int(body.id) > 2 ** 53  # kept as text: a float would lose digits


def test_body_ids_beyond_2_53_survive_krec(tmp_path):
    take = read_ntu(SYNTHETIC)
    back = read_krec(write_krec(tmp_path / "t.krec", take))
    assert back.body_ids == [ID_A, ID_B]


def _random_take(rng, frames=12) -> Take:
    out = []
    for i in range(frames):
        bodies = []
        for k, bid in enumerate(("18446744073709551615", "72057594037931648")):
            if k == 1 and 4 <= i < 8:
                continue  # the second body vanishes for four frames
            q = rng.normal(size=(25, 4))
            q /= np.linalg.norm(q, axis=1, keepdims=True)
            q[[J["Head"], J["FootLeft"], J["ThumbRight"]]] = np.nan
            bodies.append(Body(id=bid, positions=rng.normal(size=(25, 3)) + [0, 0, 3],
                               states=rng.integers(0, 3, size=25).astype(np.int8), orientations=q,
                               hands=(int(rng.integers(0, 5)), int(rng.integers(0, 5))),
                               clipped=int(rng.integers(0, 16))))
        out.append(Frame(t=i / 30, seq=i, bodies=bodies))
    return Take(TakeHeader(source="test"), out)


def test_write_read_round_trip_is_bit_exact_including_a_missing_body(tmp_path, rng):
    take = _random_take(rng)
    back = read_ntu(write_ntu(tmp_path / "r.skeleton", take))
    assert len(back.frames) == len(take.frames)
    for a, b in zip(take.frames, back.frames):
        assert a.t == pytest.approx(b.t, abs=1e-12) and a.seq == b.seq
        assert [x.id for x in a.bodies] == [x.id for x in b.bodies]
        for x, y in zip(a.bodies, b.bodies):
            np.testing.assert_array_equal(x.positions, y.positions)
            np.testing.assert_array_equal(x.states, y.states)
            np.testing.assert_array_equal(x.orientations, y.orientations)  # NaN == NaN here
            assert x.hands == y.hands and x.clipped == y.clipped
    assert [len(f.bodies) for f in back.frames][3:9] == [2, 1, 1, 1, 1, 2]


def test_regenerating_the_sample_gives_the_committed_file(tmp_path):
    """The committed file is exactly what samples/ntu/make_synthetic.py writes."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_synthetic", SAMPLES / "ntu" / "make_synthetic.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert ntu_text(module.build()) == SYNTHETIC.read_bytes().decode()


def test_a_two_body_frame_with_one_body_missing_is_an_error_naming_the_line(tmp_path):
    lines = SYNTHETIC.read_bytes().decode().split("\r\n")
    # Frame 0 announces 2 bodies on line 2; drop body B's 27 lines (line 30 onward) of frame 0.
    assert lines[1] == "2" and lines[29].split()[0] == ID_B
    broken = lines[:29] + lines[29 + 27:]
    path = tmp_path / "missing.skeleton"
    path.write_bytes("\r\n".join(broken).encode())
    with pytest.raises(FormatError) as err:
        read_ntu(path)
    # Line 30 is now frame 1's body count "2", read where body B's line should be.
    assert err.value.path == str(path) and err.value.line == 30
    assert "body line has 10 values" in str(err.value)


def test_too_many_bodies_and_wrong_joint_count_are_rejected(tmp_path):
    text = SYNTHETIC.read_bytes().decode().split("\r\n")
    for line_index, value, message in ((1, "9", "body count 9 is outside 0..6"), (3, "20", "joint count 20")):
        changed = list(text)
        changed[line_index] = value
        path = tmp_path / f"bad{line_index}.skeleton"
        path.write_bytes("\r\n".join(changed).encode())
        with pytest.raises(FormatError, match=message) as err:
            read_ntu(path)
        assert err.value.line == line_index + 1


def test_extra_data_after_the_last_frame_is_rejected(tmp_path):
    path = tmp_path / "extra.skeleton"
    path.write_bytes(SYNTHETIC.read_bytes() + b"1\r\n")
    with pytest.raises(FormatError, match="after the last of 60 frames"):
        read_ntu(path)


@needs_shared
def test_real_ntu_files_hand_checked():
    take = read_ntu(SHARED_DATA / "ntu" / "S002C001P003R001A003.skeleton")
    assert len(take.frames) == 100 and take.body_ids == ["72057594037932033"]
    b0, b_last = take.frames[0].bodies[0], take.frames[-1].bodies[0]
    # Line 3: "72057594037932033 0 0 0 0 3 0 0.1447954 -0.1587347 2"
    assert b0.hands == (0, 3) and b0.clipped == 0
    # Line 9 (frame 0, ShoulderLeft): -0.03031214 0.4070116 2.71841 ... 0.1899713 0.7149722 -0.6721908 -0.02975312 2
    np.testing.assert_array_equal(b0.positions[J["ShoulderLeft"]], [-0.03031214, 0.4070116, 2.71841])
    np.testing.assert_array_equal(b0.orientations[J["ShoulderLeft"]], [0.1899713, 0.7149722, -0.6721908, -0.02975312])
    # Line 2801 (last frame, ThumbRight): 0.1229285 0.5358315 2.4055 ... 0 0 0 0 2
    np.testing.assert_array_equal(b_last.positions[J["ThumbRight"]], [0.1229285, 0.5358315, 2.4055])
    assert np.isnan(b_last.orientations[J["ThumbRight"]]).all()
    other = read_ntu(SHARED_DATA / "ntu" / "S001C001P001R001A011.skeleton")
    assert len(other.frames) == 82 and other.body_ids == ["72057594037931648"]
