"""BVH reader and writer: the real CMU clips parse, units and FK are right, bad files fail with file and line."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinect_retarget.core.skeleton import J, KINECT_V2, TRACKED
from kinect_retarget.errors import ConfigError, FormatError
from kinect_retarget.io.bvh import (BVH_TO_BLENDER, CMU_UNIT_M, bvh_to_take, kinect_joint_map, kinect_positions,
                                    read_bvh, write_bvh)
from tests.conftest import SAMPLES

BVH_DIR = SAMPLES / "bvh"
RAW = BVH_DIR / "131_03.bvh"
SCALED = BVH_DIR / "scaled_131_03.bvh"
JACKS = BVH_DIR / "CMU_13_29.bvh"

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 0 5
    }
  }
  JOINT Leg
  {
    OFFSET 3 0 0
    CHANNELS 2 Yrotation Xrotation
    End Site
    {
      OFFSET 0 -8 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
1 2 3 0 0 0 0 0 0 0 0
0 0 0 0 0 90 90 0 0 0 0
0 0 0 90 0 0 0 0 0 90 90
"""


@pytest.fixture(scope="module")
def raw():
    return read_bvh(RAW)


@pytest.fixture(scope="module")
def scaled():
    return read_bvh(SCALED)


def test_real_clips_frame_and_joint_counts(raw, scaled):
    jacks = read_bvh(JACKS)
    assert (raw.n_frames, scaled.n_frames, jacks.n_frames) == (1102, 1248, 4593)
    for b in (raw, scaled, jacks):
        assert len(b.names) == 38  # 31 joints with channels + 7 End Sites
        assert int(b.is_end_site.sum()) == 7
        assert b.motion.shape[1] == 6 + 30 * 3
        assert b.fps == pytest.approx(120.0, rel=1e-3)
    assert raw.names[:3] == ("Hips", "LHipJoint", "LeftHip")
    assert jacks.names[:3] == ("Hips", "LHipJoint", "LeftUpLeg")


def test_auto_scale_raw_cmu_matches_scaled_clip_in_metres(raw, scaled):
    assert raw.scale == pytest.approx(CMU_UNIT_M)
    assert scaled.scale == 1.0
    # The same skeleton: offsets in metres agree to the printing precision of the files.
    np.testing.assert_allclose(raw.offsets, scaled.offsets, atol=2e-5)
    # The same motion for the frames both have: the measured unit is 2.54/45 m.
    unscaled = read_bvh(RAW, scale=1.0)
    n = raw.n_frames
    ratio = scaled.motion[:n, :3] / unscaled.motion[:, :3]
    assert np.median(ratio) == pytest.approx(CMU_UNIT_M, rel=1e-4)
    np.testing.assert_allclose(raw.world_positions()[:n], scaled.world_positions()[:n], atol=1e-4)
    # A person-sized rest skeleton (CMU's toe-to-head-end span of subject 131 is 1.37 m).
    extent = np.ptp(raw.rest_positions()[:, 1])
    assert 1.2 < extent < 2.0


def test_named_and_numeric_scales():
    assert read_bvh(RAW, scale="cmu").scale == pytest.approx(CMU_UNIT_M)
    assert read_bvh(SCALED, scale=0.5).offsets[2] == pytest.approx(read_bvh(SCALED, scale=1).offsets[2] * 0.5)
    for bad in ("furlong", -1.0, 0.0, float("nan"), "x"):
        with pytest.raises(ConfigError):
            read_bvh(SCALED, scale=bad)


def test_fk_of_one_joint_against_scipy(raw):
    """LeftElbow at frame 500, composed by hand from the channels with scipy's intrinsic Euler angles."""
    frame = 500
    chain = ["Hips", "LeftCollar", "LeftShoulder", "LeftElbow"]
    j = raw.index("LeftElbow")
    path = []
    while j >= 0:
        path.append(j)
        j = int(raw.parents[j])
    path.reverse()
    assert [raw.names[i] for i in path if raw.names[i] in chain] == chain
    rot = np.eye(3)
    pos = np.zeros(3)
    for k, j in enumerate(path):
        chans = raw.channels[j]
        vals = raw.motion[frame, raw.channel_start[j]:raw.channel_start[j] + len(chans)]
        local_t = raw.offsets[j].copy()
        rot_names = [c[0] for c in chans if c.endswith("rotation")]
        rot_vals = [v for c, v in zip(chans, vals) if c.endswith("rotation")]
        for c, v in zip(chans, vals):
            if c.endswith("position"):
                local_t["XYZ".index(c[0])] = v
        pos = pos + rot @ local_t
        rot = rot @ Rotation.from_euler("".join(rot_names), rot_vals, degrees=True).as_matrix()
    world = raw.world_positions()[frame, raw.index("LeftElbow")]
    np.testing.assert_allclose(world, pos, atol=1e-9)


def test_small_file_by_hand(tmp_path):
    p = tmp_path / "small.bvh"
    p.write_text(SMALL)
    b = read_bvh(p, scale=1.0)
    assert b.names == ("Hips", "Chest", "Chest_End", "Leg", "Leg_End")
    assert b.channels[3] == ("Yrotation", "Xrotation")
    w = b.world_positions()
    # Frame 0: root translated to (1, 2, 3), no rotation.
    np.testing.assert_allclose(w[0, b.index("Chest_End")], [1, 12, 8])
    np.testing.assert_allclose(w[0, b.index("Leg_End")], [4, -6, 3])
    # Frame 1: root Yrotation 90, the chest's Xrotation 90.
    # Ry(90) takes (3, 0, 0) to (0, 0, -3); Ry(90)·Rx(90) takes (0, 0, 5) to (0, -5, 0).
    np.testing.assert_allclose(w[1, b.index("Chest")], [0, 10, 0], atol=1e-9)
    np.testing.assert_allclose(w[1, b.index("Chest_End")], [0, 5, 0], atol=1e-9)
    np.testing.assert_allclose(w[1, b.index("Leg")], [0, 0, -3], atol=1e-9)
    # Frame 2: root Zrotation 90; the leg's own Yrotation 90 then Xrotation 90.
    rz = Rotation.from_euler("Z", 90, degrees=True).as_matrix()
    leg = Rotation.from_euler("YX", [90, 90], degrees=True).as_matrix()
    np.testing.assert_allclose(w[2, b.index("Leg_End")], rz @ ([3, 0, 0] + leg @ [0, -8, 0]), atol=1e-9)
    # Blender axes: Y-up becomes Z-up, +Z (facing) becomes -Y.
    np.testing.assert_allclose(b.world_positions(blender=True)[0], w[0] @ BVH_TO_BLENDER.T)
    np.testing.assert_allclose(BVH_TO_BLENDER @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(BVH_TO_BLENDER @ [0, 0, 1], [0, -1, 0])
    assert np.linalg.det(BVH_TO_BLENDER) == pytest.approx(1.0)


def test_write_read_round_trip(tmp_path, raw):
    out = write_bvh(tmp_path / "copy.bvh", raw)
    back = read_bvh(out, scale=raw.scale)
    assert back.names == raw.names and back.channels == raw.channels
    np.testing.assert_array_equal(back.parents, raw.parents)
    np.testing.assert_allclose(back.offsets, raw.offsets, atol=1e-6 * raw.scale + 1e-12)
    np.testing.assert_allclose(back.motion, raw.motion, atol=1e-6)
    assert back.frame_time == pytest.approx(raw.frame_time, rel=1e-6)
    # Written in metres, it reads back in metres with the auto scale.
    metres = read_bvh(write_bvh(tmp_path / "m.bvh", raw, scale=1.0))
    assert metres.scale == 1.0
    np.testing.assert_allclose(metres.world_positions()[::50], raw.world_positions()[::50], atol=5e-6)


def test_bvh_to_take_kinect_joints(raw):
    take = bvh_to_take(RAW)
    h = take.header
    assert (h.space, h.joint_set, h.swaps_when_back_facing) == ("blender_world", "kinect_v2", False)
    assert h.fps == pytest.approx(120.0, rel=1e-3)
    assert len(take.frames) == 1102
    t, pos, st = take.arrays()
    assert pos.shape == (1102, 25, 3) and (st == TRACKED).all()
    np.testing.assert_allclose(t[1] - t[0], raw.frame_time)
    np.testing.assert_allclose(pos, kinect_positions(raw))
    m = h.meta["joint_map"]
    assert m["ShoulderLeft"] == ["LeftShoulder"] and m["SpineShoulder"] == ["lowerneck"]
    assert m["SpineBase"] == ["LeftHip", "RightHip"] and m["Head"] == ["Head", "Head_End"]
    assert m["HandTipRight"] == ["RFingers_End"] and m["FootLeft"] == ["LeftToe"]
    # Blender world, Z up; at the start the performer faces -Y: their left shoulder is at +X.
    f0 = pos[0]
    assert f0[J["Head"], 2] > f0[J["SpineShoulder"], 2] > f0[J["SpineMid"], 2] > f0[J["SpineBase"], 2]
    assert f0[J["SpineBase"], 2] > f0[J["KneeLeft"], 2] > f0[J["AnkleLeft"], 2]
    assert f0[J["ShoulderLeft"], 0] > f0[J["ShoulderRight"], 0]
    assert 0.25 < np.linalg.norm(f0[J["ShoulderLeft"]] - f0[J["ShoulderRight"]]) < 0.45
    # Joint index check against the raw FK: HipLeft is the femur head of the left leg.
    np.testing.assert_allclose(pos[:, J["HipLeft"]], raw.world_positions(blender=True)[:, raw.index("LeftHip")])


def test_motionbuilder_naming_maps_shoulders_to_the_humerus():
    jacks = read_bvh(JACKS)
    names = [[jacks.names[i] for i in src] for src in kinect_joint_map(jacks)]
    by_kinect = dict(zip(KINECT_V2.joints, names))
    assert by_kinect["ShoulderLeft"] == ["LeftArm"]  # not the clavicle, which this scheme calls LeftShoulder
    assert by_kinect["WristRight"] == ["RightHand"] and by_kinect["SpineShoulder"] == ["Neck"]
    assert by_kinect["Neck"] == ["Neck1"] and by_kinect["FootRight"] == ["RightToeBase"]


def test_skeleton_without_kinect_joints_is_refused(tmp_path):
    p = tmp_path / "small.bvh"
    p.write_text(SMALL)
    with pytest.raises(FormatError, match="no BVH joint for Kinect SpineBase"):
        bvh_to_take(p)


# ---------------------------------------------------------------- malformed input


@pytest.mark.parametrize("text, line, words", [
    ("", 1, "empty"),
    ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n}\n", 6, "no MOTION"),
    ("hello\n", 1, "not a BVH"),
    (SMALL.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"), 5, "unknown channel"),
    (SMALL.replace("CHANNELS 6", "CHANNELS 9"), 5, "count must be 0..6"),
    (SMALL.replace("OFFSET 3 0 0", "OFFSET 3 zero 0"), 17, "must be a number"),
    (SMALL.replace("OFFSET 3 0 0", "OFFSET 3 nan 0"), 17, "NaN"),
    (SMALL.replace("Frames: 3", "Frames: 4"), 30, "only 3 rows"),
    (SMALL.replace("Frames: 3", "Frames: 2"), 30, "more rows"),
    (SMALL.replace("Frames: 3", "Frames: x"), 26, "whole number"),
    (SMALL.replace("Frame Time: 0.04", "Frame Time: -1"), 27, "positive"),
    (SMALL.replace("0 0 0 0 0 90 90 0 0 0 0", "0 0 0 0 0 90 90 0 0 0"), 29, "10 values"),
    (SMALL.replace("0 0 0 0 0 90 90 0 0 0 0", "0 0 0 0 0 90 inf 0 0 0 0"), 29, "infinity"),
    (SMALL.replace("0 0 0 0 0 90 90 0 0 0 0", "0 0 0 0 0 90 ab 0 0 0 0"), 29, "not a number"),
    (SMALL.replace("JOINT Leg", "JOINT Chest"), 15, "appears twice"),
    (SMALL.replace("  JOINT Leg\n", "  BONE Leg\n"), 15, "unexpected 'BONE'"),
])
def test_malformed_files_name_file_and_line(tmp_path, text, line, words):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(FormatError) as e:
        read_bvh(p, scale=1.0)
    assert e.value.path == str(p)
    assert e.value.line == line, str(e.value)
    assert words in str(e.value)


def test_binary_garbage_and_truncations_never_escape_as_other_errors(tmp_path, rng):
    p = tmp_path / "garbage.bvh"
    p.write_bytes(bytes(rng.integers(0, 256, 4000, dtype=np.uint8)))
    with pytest.raises(FormatError):
        read_bvh(p)
    data = SMALL.encode()
    for cut in range(0, len(data), 3):
        p.write_bytes(data[:cut])
        try:
            b = read_bvh(p, scale=1.0)
        except FormatError as e:
            assert e.path == str(p)
        else:  # only a cut inside the last row's trailing whitespace can still be a whole file
            assert b.n_frames == 3 and cut >= len(data) - 2


def test_real_clip_truncated_mid_motion(tmp_path):
    lines = RAW.read_text().splitlines()
    p = tmp_path / "cut.bvh"
    p.write_text("\n".join(lines[:600]) + "\n" + lines[600][:40])
    with pytest.raises(FormatError) as e:
        read_bvh(p)
    assert e.value.line in (600, 601)


def test_windows_line_endings_and_tabs(tmp_path):
    p = tmp_path / "crlf.bvh"
    p.write_bytes(SMALL.replace("\n", "\r\n").replace("  ", "\t").encode())
    b = read_bvh(p, scale=1.0)
    np.testing.assert_allclose(b.world_positions()[0, b.index("Chest_End")], [1, 12, 8])
