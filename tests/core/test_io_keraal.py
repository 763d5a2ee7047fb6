"""KERAAL Kinect and Vicon text: the six real samples, hand-checked values, quaternion order, Vicon axes, yaw."""

import numpy as np
import pytest

from kinect_retarget.core.skeleton import J
from kinect_retarget.errors import ConfigError, FormatError
from kinect_retarget.io.keraal import (
    VICON_SEGMENTS, VICON_TO_BLENDER, keraal_kinect_text, read_keraal_kinect, read_keraal_vicon,
)
from kinect_retarget.io.krec import read_krec, write_krec
from tests.conftest import SAMPLES

KERAAL = SAMPLES / "keraal"
KINECT_FRAMES = {"CTK": 197, "ELK": 193, "RTK": 193}
VICON_FRAMES = {"CTK": 390, "ELK": 385, "RTK": 389}


def kinect(ex):
    return KERAAL / f"G3-Kinect-{ex}-P1T1-Unknown-C-0.txt"


def vicon(ex):
    return KERAAL / f"G3-Vicon-{ex}-P1T1-Unknown-C-0.txt"


@pytest.mark.parametrize("ex", sorted(KINECT_FRAMES))
def test_kinect_samples_parse(ex):
    take = read_keraal_kinect(kinect(ex))
    t, pos, st = take.arrays()
    assert pos.shape == (KINECT_FRAMES[ex], 25, 3)
    assert (st == 2).all()  # no joint at (0, 0, 0) in these takes
    assert take.header.fps == 30.0 and t[-1] == pytest.approx((KINECT_FRAMES[ex] - 1) / 30)
    q = np.stack([f.bodies[0].orientations for f in take.frames])
    leaves = [J[n] for n in ("Head", "FootLeft", "FootRight", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight")]
    assert np.isnan(q[:, leaves]).all()
    others = np.delete(q, leaves, axis=1)
    np.testing.assert_allclose(np.linalg.norm(others, axis=-1), 1.0, atol=1e-5)


def test_kinect_hand_checked_values_and_quaternion_order():
    take = read_keraal_kinect(kinect("CTK"))
    body = take.frames[0].bodies[0]
    # Line 1, values 1-7: 0.314218 -0.552000 3.070075 -0.056832 0.036671 0.994682 -0.077671 (x y z qx qy qz qw)
    np.testing.assert_array_equal(body.positions[J["SpineBase"]], [0.314218, -0.552, 3.070075])
    np.testing.assert_array_equal(body.orientations[J["SpineBase"]], [-0.077671, -0.056832, 0.036671, 0.994682])
    # Line 1, values 29-35 (ShoulderLeft): 0.173780 -0.144985 3.011248 0.093075 0.710864 -0.696156 0.037090
    np.testing.assert_array_equal(body.positions[J["ShoulderLeft"]], [0.17378, -0.144985, 3.011248])
    np.testing.assert_array_equal(body.orientations[J["ShoulderLeft"]], [0.03709, 0.093075, 0.710864, -0.696156])
    # Line 197, values 1-3: 0.298553 -0.547787 3.046195
    np.testing.assert_array_equal(take.frames[-1].bodies[0].positions[J["SpineBase"]], [0.298553, -0.547787, 3.046195])


def test_kinect_text_writer_reproduces_the_file_and_krec_round_trip(tmp_path):
    take = read_keraal_kinect(kinect("ELK"))
    assert keraal_kinect_text(take) == kinect("ELK").read_bytes().decode()
    back = read_krec(write_krec(tmp_path / "k.krec", take))
    for a, b in zip(take.frames, back.frames):
        np.testing.assert_array_equal(a.bodies[0].positions, b.bodies[0].positions)
        np.testing.assert_array_equal(a.bodies[0].orientations, b.bodies[0].orientations)


def test_a_joint_at_the_origin_is_read_as_lost(tmp_path):
    rows = kinect("CTK").read_text().splitlines()[:3]
    values = rows[1].split()
    values[7 * J["HandLeft"]: 7 * J["HandLeft"] + 3] = ["0.000000"] * 3
    rows[1] = " ".join(values)
    path = tmp_path / "lost.txt"
    path.write_text("\n".join(rows) + "\n")
    st = read_keraal_kinect(path).arrays()[2]
    assert st[1, J["HandLeft"]] == 0 and st[0, J["HandLeft"]] == 2 and (st[1] == 0).sum() == 1


@pytest.mark.parametrize("ex", sorted(VICON_FRAMES))
def test_vicon_samples_parse_in_metres(ex):
    rec = read_keraal_vicon(vicon(ex))
    assert rec.positions.shape == (VICON_FRAMES[ex], 17, 3) and rec.orientations.shape == (VICON_FRAMES[ex], 17, 4)
    assert rec.fps == 60.0 and rec.time[1] == pytest.approx(1 / 60)
    np.testing.assert_allclose(np.linalg.norm(rec.orientations, axis=-1), 1.0, atol=1e-5)
    # Vicon about twice the Kinect's rate (docs/EVALUATION.md): frame-count ratio of each pair.
    assert 1.95 < VICON_FRAMES[ex] / KINECT_FRAMES[ex] < 2.05


def test_vicon_hand_checked_values():
    rec = read_keraal_vicon(vicon("CTK"))
    # Line 1, values 92-98 (segment 13, Hips): 574.679566 230.206572 667.958035 0.017654 0.678608 0.051915 0.732451
    np.testing.assert_allclose(rec.position("Hips")[0], [0.574679566, 0.230206572, 0.667958035], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rec.orientations[0, VICON_SEGMENTS.index("Hips")],
                                  [0.732451, 0.017654, 0.678608, 0.051915])
    # Line 1, values 1-3 (segment 0, Right Forearm): 687.672296 -36.125421 674.598052
    np.testing.assert_allclose(rec.position("RightForearm")[0], [0.687672296, -0.036125421, 0.674598052], atol=1e-12)
    with pytest.raises(ConfigError, match="no Vicon segment 'Pelvis'"):
        rec.position("Pelvis")


@pytest.mark.parametrize("ex", sorted(VICON_FRAMES))
def test_vicon_axes_are_z_up_y_left_x_forward(ex):
    """The axes documented in keraal.py, checked on every sample."""
    rec = read_keraal_vicon(vicon(ex))
    z = lambda seg: np.median(rec.position(seg)[:, 2])  # noqa: E731
    assert z("Head") > 1.0 > z("Chest") > z("Hips") > z("RightTibia") > z("RightFoot") < 0.2
    for side in ("Thigh", "Tibia", "Foot", "Shoulder"):
        assert np.median(rec.position("Left" + side)[:, 1] - rec.position("Right" + side)[:, 1]) > 0.15, side
    assert np.median(rec.position("RightTibia")[:, 0] - rec.position("Hips")[:, 0]) > 0.2  # shins ahead of the sacrum
    for seg in ("Hips", "Chest"):
        np.testing.assert_array_less(rec.axis(seg, 0)[0] @ [0, 0, 1], -0.9)  # local +X down
        np.testing.assert_array_less(0.9, rec.axis(seg, 1)[0] @ [0, 1, 0])  # local +Y left
        np.testing.assert_array_less(0.9, rec.axis(seg, 2)[0] @ [1, 0, 0])  # local +Z forward


def test_vicon_yaw_from_orientation_agrees_with_the_thigh_line():
    # Measured p95 |Hips yaw - thigh-line yaw|: CTK 1.9, ELK 6.6, RTK 18.0 degrees (in RTK the
    # pelvis turns with the trunk while the thigh targets stay put).
    for ex, bound in (("CTK", 5), ("ELK", 10), ("RTK", 25)):
        rec = read_keraal_vicon(vicon(ex))
        pelvis = rec.pelvis_yaw_deg()
        thighs = rec.line_yaw_deg("LeftThigh", "RightThigh")
        assert np.abs(np.median(pelvis)) < 10 and np.abs(np.median(thighs)) < 10
        assert np.percentile(np.abs(pelvis - thighs), 95) < bound
    rtk = read_keraal_vicon(vicon("RTK")).torso_yaw_deg()  # the trunk-rotation exercise turns the chest
    assert rtk.max() - rtk.min() > 60


def test_vicon_to_blender_turns_forward_to_minus_y():
    assert np.allclose(VICON_TO_BLENDER @ [1, 0, 0], [0, -1, 0])  # forward -> -Y
    assert np.allclose(VICON_TO_BLENDER @ [0, 1, 0], [1, 0, 0])  # performer's left -> +X
    assert np.linalg.det(VICON_TO_BLENDER) == pytest.approx(1.0)
    rec = read_keraal_vicon(vicon("CTK"))
    np.testing.assert_allclose(rec.blender_positions()[..., 2], rec.positions[..., 2])
    np.testing.assert_allclose(rec.blender_positions()[..., 0], rec.positions[..., 1])


def test_kinect_and_vicon_files_are_told_apart_in_the_error(tmp_path):
    with pytest.raises(FormatError, match=r"got 119 \(this looks like a KERAAL Vicon file\)") as err:
        read_keraal_kinect(vicon("CTK"))
    assert err.value.line == 1
    with pytest.raises(FormatError, match=r"got 175 \(this looks like a KERAAL Kinect file\)"):
        read_keraal_vicon(kinect("CTK"))


def test_vicon_quaternion_that_is_not_unit_is_rejected(tmp_path):
    rows = vicon("CTK").read_text().splitlines()[:4]
    values = rows[2].split()
    values[6] = "3.0"  # w of segment 0
    rows[2] = " ".join(values)
    path = tmp_path / "v.txt"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(FormatError, match="RightForearm: quaternion norm") as err:
        read_keraal_vicon(path)
    assert err.value.line == 3
