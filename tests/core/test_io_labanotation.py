"""Labanotation Kinect v2 CSVs: the seven real samples, hand-checked values, round trips via .krec and CSV."""

import numpy as np
import pytest

from kinect_retarget.core.skeleton import J, KINECT_V2
from kinect_retarget.errors import FormatError
from kinect_retarget.io.krec import read_krec, write_krec
from kinect_retarget.io.labanotation import (
    TICKS_PER_SECOND, looks_like_labanotation, read_labanotation_csv, write_labanotation_csv,
)
from tests.conftest import SAMPLES

LABAN = SAMPLES / "labanotation"
# Frame counts counted by hand (wc -l; Ges06 lacks its final newline, so 159 + 1).
FRAME_COUNTS = {
    "Ges01_wavehand.csv": 154, "Ges02_balancinghands.csv": 161, "Ges03_drawlines.csv": 213,
    "Ges04_comehere.csv": 172, "Ges05_demopoint.csv": 190, "Ges06_chickenwing.csv": 160,
    "KinectReader_Data_joints.csv": 371,
}


@pytest.mark.parametrize("name", sorted(FRAME_COUNTS))
def test_every_sample_parses_with_its_frame_count(name):
    take = read_labanotation_csv(LABAN / name)
    t, pos, st = take.arrays()
    assert len(take.frames) == FRAME_COUNTS[name]
    assert pos.shape == (FRAME_COUNTS[name], 25, 3) and st.shape == (FRAME_COUNTS[name], 25)
    assert take.header.joint_set == "kinect_v2" and take.header.space == "kinect_camera"
    assert take.body_ids == ["0"]
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert 29.0 < take.header.fps < 31.0  # nominal 30 fps (the files step 330,000 ticks = 30.3 fps)
    assert np.isfinite(pos).all() and set(np.unique(st)) <= {0, 1, 2}


def test_hand_checked_coordinates_of_ges01():
    take = read_labanotation_csv(LABAN / "Ges01_wavehand.csv")
    first, last = take.frames[0].bodies[0], take.frames[-1].bodies[0]
    # Line 1: 89810293609,0.0111604,-0.367822,2.69467,2,0.000256572,-0.0594427,2.68357,2,...
    np.testing.assert_array_equal(first.positions[J["SpineBase"]], [0.0111604, -0.367822, 2.69467])
    np.testing.assert_array_equal(first.positions[J["SpineMid"]], [0.000256572, -0.0594427, 2.68357])
    assert first.states[J["SpineBase"]] == 2
    # Line 154, columns 18-21 (ShoulderLeft): 89861962952, ..., -0.178788,0.136642,2.65995,2
    np.testing.assert_array_equal(last.positions[J["ShoulderLeft"]], [-0.178788, 0.136642, 2.65995])
    assert take.frames[-1].t == pytest.approx((89861962952 - 89810293609) / TICKS_PER_SECOND, abs=1e-12)
    assert take.header.meta["first_tick"] == 89810293609


def test_last_line_without_newline_is_read_in_full():
    take = read_labanotation_csv(LABAN / "Ges06_chickenwing.csv")
    # Last line, columns 98-101 (ThumbRight): 0.16384,-0.306053,2.52163,2,  (no final newline)
    np.testing.assert_array_equal(take.frames[-1].bodies[0].positions[J["ThumbRight"]], [0.16384, -0.306053, 2.52163])


def test_facing_performer_has_left_shoulder_at_smaller_x():
    """docs/DESIGN.md#coordinates: a person facing a Kinect has ShoulderLeft.x < ShoulderRight.x."""
    for name in FRAME_COUNTS:
        _, pos, _ = read_labanotation_csv(LABAN / name).arrays()
        assert np.median(pos[:, J["ShoulderLeft"], 0] - pos[:, J["ShoulderRight"], 0]) < -0.2, name


@pytest.mark.parametrize("name", sorted(FRAME_COUNTS))
def test_krec_round_trip_is_exact(tmp_path, name):
    take = read_labanotation_csv(LABAN / name)
    back = read_krec(write_krec(tmp_path / "take.krec", take))
    assert back.header == take.header
    assert len(back.frames) == len(take.frames)
    for a, b in zip(take.frames, back.frames):
        assert a.t == b.t and a.seq == b.seq
        np.testing.assert_array_equal(a.bodies[0].positions, b.bodies[0].positions)
        np.testing.assert_array_equal(a.bodies[0].states, b.bodies[0].states)


def test_csv_writer_round_trip_keeps_ticks_and_values(tmp_path):
    take = read_labanotation_csv(LABAN / "Ges02_balancinghands.csv")
    out = write_labanotation_csv(tmp_path / "copy.csv", take)
    back = read_labanotation_csv(out)
    assert back.header.meta["first_tick"] == take.header.meta["first_tick"]
    np.testing.assert_array_equal(back.arrays()[0], take.arrays()[0])
    np.testing.assert_array_equal(back.arrays()[1], take.arrays()[1])
    np.testing.assert_array_equal(back.arrays()[2], take.arrays()[2])
    original_ticks = [line.split(",")[0] for line in (LABAN / "Ges02_balancinghands.csv").read_text().split()]
    assert [line.split(",")[0] for line in out.read_text().split()] == original_ticks


def test_sniffing_tells_the_layout_from_a_header_row():
    first = (LABAN / "Ges01_wavehand.csv").read_text().splitlines()[0]
    assert looks_like_labanotation(first)
    assert not looks_like_labanotation("t,body," + ",".join(f"{n}_x,{n}_y,{n}_z" for n in KINECT_V2.joints))
    assert not looks_like_labanotation(first.replace(",2,", ",x,", 1))


def test_timestamps_that_go_back_are_rejected_with_the_line(tmp_path):
    lines = (LABAN / "Ges01_wavehand.csv").read_text().splitlines()[:5]
    lines[3], lines[2] = lines[2], lines[3]
    bad = tmp_path / "swapped.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError) as err:
        read_labanotation_csv(bad)
    assert err.value.line == 4 and err.value.path == str(bad)
    assert "does not increase" in str(err.value)


def test_tracking_state_must_be_0_1_or_2(tmp_path):
    lines = (LABAN / "Ges01_wavehand.csv").read_text().splitlines()[:3]
    cells = lines[1].split(",")
    cells[4] = "7"
    lines[1] = ",".join(cells)
    bad = tmp_path / "state.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=r"state\.csv:2: .*tracking state 7") as err:
        read_labanotation_csv(bad)
    assert err.value.line == 2
