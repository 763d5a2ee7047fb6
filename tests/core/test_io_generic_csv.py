"""The generic joint CSV: hand-written files of every joint set, round trips, missing joints, clear errors."""

import numpy as np
import pytest

from kinect_retarget.core.skeleton import AZURE_KINECT, J, JOINT_SETS, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import FormatError
from kinect_retarget.io.generic_csv import read_generic_csv, write_generic_csv
from kinect_retarget.io.ntu import read_ntu
from tests.conftest import SAMPLES


def write(tmp_path, text, name="take.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_hand_written_minimal_file(tmp_path):
    path = write(tmp_path, "t,ShoulderLeft_x,ShoulderLeft_y,ShoulderLeft_z\n0.0,-0.18,0.13,2.65\n0.5,-0.17,0.14,2.60\n")
    take = read_generic_csv(path)
    assert take.header.joint_set == "kinect_v2" and take.header.fps == 2.0 and take.body_ids == ["0"]
    t, pos, st = take.arrays()
    np.testing.assert_array_equal(t, [0.0, 0.5])
    np.testing.assert_array_equal(pos[1, J["ShoulderLeft"]], [-0.17, 0.14, 2.60])
    assert st[0, J["ShoulderLeft"]] == 2 and (np.delete(st[0], J["ShoulderLeft"]) == 0).all()
    assert np.isnan(pos[0, J["Head"]]).all()


def test_settings_comment_bodies_states_and_empty_cells(tmp_path):
    path = write(tmp_path, "\n".join([
        "# exported by hand",
        "# kinect_retarget csv: joint_set=kinect_v1 fps=15 space=blender_world source=notebook",
        "t,body,HipCenter_x,HipCenter_y,HipCenter_z,HipCenter_s,Head_x,Head_y,Head_z",
        "0.0,7,0.0,0.1,1.0,1,0.0,0.2,1.7",
        "0.0,8,1.0,0.1,1.0,2,,,",
        "0.1,8,1.0,0.1,1.0,,1.0,0.2,1.7",
    ]) + "\n")
    take = read_generic_csv(path)
    h = take.header
    assert (h.joint_set, h.fps, h.space, h.source, h.swaps_when_back_facing) == (
        "kinect_v1", 15.0, "blender_world", "notebook", False)
    assert [len(f.bodies) for f in take.frames] == [2, 1] and take.body_ids == ["7", "8"]
    b7, b8 = take.frames[0].bodies
    assert b7.states[0] == 1 and b8.states[0] == 2
    assert np.isnan(b8.positions[3]).all() and b8.states[3] == 0  # empty Head cells: missing
    assert take.frames[1].bodies[0].states[0] == 2  # empty state cell: tracked by default
    assert b7.positions.shape == (20, 3)


def test_joint_set_is_inferred_from_the_names(tmp_path):
    cols = ",".join(f"{n}_{a}" for n in ("PELVIS", "NOSE") for a in "xyz")
    take = read_generic_csv(write(tmp_path, f"t,{cols}\n0,1,2,3,4,5,6\n"))
    assert take.header.joint_set == "azure_kinect"
    np.testing.assert_array_equal(take.frames[0].bodies[0].positions[AZURE_KINECT.index("NOSE")], [4, 5, 6])


@pytest.mark.parametrize("joint_set", sorted(JOINT_SETS))
def test_round_trip_every_joint_set(tmp_path, rng, joint_set):
    n = len(JOINT_SETS[joint_set])
    frames = []
    for i in range(6):
        bodies = []
        for bid in ("a", "b"):
            p = rng.normal(size=(n, 3))
            s = rng.integers(0, 3, size=n).astype(np.int8)
            p[i % n] = np.nan
            s[i % n] = 0
            bodies.append(Body(id=bid, positions=p, states=s))
        frames.append(Frame(t=i / 30, seq=i, bodies=bodies if i != 3 else bodies[:1]))
    take = Take(TakeHeader(joint_set=joint_set, fps=30.0, source="unit test"), frames)
    back = read_generic_csv(write_generic_csv(tmp_path / "rt.csv", take))
    assert back.header.joint_set == joint_set and back.header.fps == 30.0 and back.header.source == "unit_test"
    assert [len(f.bodies) for f in back.frames] == [2, 2, 2, 1, 2, 2]
    for a, b in zip(take.frames, back.frames):
        assert a.t == b.t
        for x, y in zip(a.bodies, b.bodies):
            assert x.id == y.id
            np.testing.assert_array_equal(x.positions, y.positions)
            np.testing.assert_array_equal(x.states, y.states)


def test_real_ntu_sample_round_trips_through_csv(tmp_path):
    take = read_ntu(SAMPLES / "ntu" / "synthetic_two_body.skeleton")
    back = read_generic_csv(write_generic_csv(tmp_path / "n.csv", take))
    occupied = [i for i, f in enumerate(take.frames) if f.bodies]  # a frame without bodies has no row
    assert len(back.frames) == len(occupied) == 58
    for body in take.body_ids:
        for x, y in zip(take.arrays(body), back.arrays(body)):
            np.testing.assert_array_equal(x[occupied], y)


@pytest.mark.parametrize("text, line, message", [
    ("t,Elbowleft_x,Elbowleft_y,Elbowleft_z\n0,1,2,3\n", 1, "joint 'Elbowleft' belongs to no known joint set"),
    ("t,Head_x,Head_y\n0,1,2\n", 1, "column Head_z is missing"),
    ("t,Head_x,Head_y,Head_z,Head_q\n0,1,2,3,4\n", 1, "column 5 'Head_q' is not"),
    ("time,Head_x,Head_y,Head_z\n0,1,2,3\n", 1, "no 't' (time in seconds)"),
    ("Head_x,Head_y,Head_z\n1,2,3\n", 1, "no 't'"),
    ("t,Head_x,Head_y,Head_z,Head_x\n0,1,2,3,4\n", 1, "'Head_x' appears twice"),
    ("t,Head_x,Head_y,Head_z\n0,1,2,3\n1,1,2\n", 3, "expected 4 columns"),
    ("t,Head_x,Head_y,Head_z\n0,1,nan,3\n", 2, "column 3 is 'nan'"),
    ("t,Head_x,Head_y,Head_z\n0,1,2,-inf\n", 2, "column 4 is '-inf'"),
    ("t,Head_x,Head_y,Head_z\n0,1,,3\n", 2, "give all of x, y, z"),
    ("t,Head_x,Head_y,Head_z\n1,1,2,3\n0,1,2,3\n", 3, "goes backwards"),
    ("t,body,Head_x,Head_y,Head_z\n0,1,1,2,3\n0,1,1,2,3\n", 3, "body 1 appears twice"),
    ("t,Head_x,Head_y,Head_z,Head_s\n0,1,2,3,5\n", 2, "state 5 is outside 0..2"),
    ("# kinect_retarget csv: fps=0\nt,Head_x,Head_y,Head_z\n0,1,2,3\n", 2, "fps=0 must be a positive"),
    ("# kinect_retarget csv: joint_set=kinect_v1\nt,SpineBase_x,SpineBase_y,SpineBase_z\n0,1,2,3\n", 2,
     "'SpineBase' is not in joint set kinect_v1"),
    ("# kinect_retarget csv: colour=red\nt,Head_x,Head_y,Head_z\n0,1,2,3\n", 1, "unknown setting 'colour'"),
    ("t,Head_x,Head_y,Head_z\n", 2, "no data rows"),
    ("# only a comment\n", 2, "no header row"),
])
def test_errors_name_the_line_and_the_problem(tmp_path, text, line, message):
    path = write(tmp_path, text)
    with pytest.raises(FormatError) as err:
        read_generic_csv(path)
    assert message in str(err.value)
    assert err.value.line == line and err.value.path == str(path)


def test_committed_example_file():
    """samples/generic/two_bodies.csv: frames 17-22 of the synthetic NTU sample, one joint blanked."""
    take = read_generic_csv(SAMPLES / "generic" / "two_bodies.csv")
    assert [len(f.bodies) for f in take.frames] == [2, 2, 2, 1, 1, 1] and take.header.fps == 30.0
    b = take.frames[1].bodies[1]
    assert np.isnan(b.positions[J["HandTipRight"]]).all() and b.states[J["HandTipRight"]] == 0
    ntu = read_ntu(SAMPLES / "ntu" / "synthetic_two_body.skeleton")
    np.testing.assert_array_equal(take.frames[0].bodies[0].positions, ntu.frames[17].bodies[0].positions)
    np.testing.assert_array_equal(take.frames[5].bodies[0].positions, ntu.frames[22].bodies[0].positions)
    assert take.frames[5].t == 0.166667  # rounded to 6 decimals when written
