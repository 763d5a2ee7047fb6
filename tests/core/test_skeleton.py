"""Joint sets, the canonical body and the camera-to-world conversion."""

import numpy as np
import pytest

from kinect_retarget.core import coords, skeleton
from kinect_retarget.core.skeleton import J, NOT_TRACKED, INFERRED, TRACKED


def test_joint_set_sizes_and_parents():
    assert len(skeleton.KINECT_V2) == 25
    assert len(skeleton.KINECT_V1) == 20
    assert len(skeleton.AZURE_KINECT) == 32
    assert len(skeleton.OPENNI_15) == 15
    for js in skeleton.JOINT_SETS.values():
        roots = [i for i, p in enumerate(js.parents) if p < 0]
        assert len(roots) == 1, js.name
        assert all(p < len(js) for p in js.parents)


def test_mirror_pairs_are_involutions():
    for js in skeleton.JOINT_SETS.values():
        m = js.mirror
        assert np.array_equal(m[m], np.arange(len(js)))
    m = skeleton.MIRROR
    assert m[J["ShoulderLeft"]] == J["ShoulderRight"]
    assert m[J["HandTipRight"]] == J["HandTipLeft"]
    assert m[J["SpineBase"]] == J["SpineBase"]


def test_v1_maps_to_canonical_with_missing_joints_untracked(rng):
    p = rng.normal(size=(3, 20, 3))
    out, st = skeleton.canonical_from_joint_set(p, None, "kinect_v1")
    assert out.shape == (3, 25, 3)
    assert np.allclose(out[:, J["SpineBase"]], p[:, 0])
    assert np.allclose(out[:, J["SpineShoulder"]], p[:, 2])
    assert np.allclose(out[:, J["ElbowRight"]], p[:, 9])
    for name in ("Neck", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight"):
        assert (st[:, J[name]] == NOT_TRACKED).all()
        assert np.isnan(out[:, J[name]]).all()


def test_openni_pelvis_is_inferred_hip_midpoint(rng):
    p = rng.normal(size=(15, 3))
    out, st = skeleton.canonical_from_joint_set(p, None, "openni_15")
    assert np.allclose(out[J["SpineBase"]], (p[9] + p[12]) / 2)
    assert st[J["SpineBase"]] == INFERRED
    assert st[J["HipLeft"]] == TRACKED
    assert st[J["WristLeft"]] == NOT_TRACKED


def test_bad_shape_is_a_project_error():
    from kinect_retarget.errors import ConfigError
    with pytest.raises(ConfigError, match="expected positions"):
        skeleton.canonical_from_joint_set(np.zeros((24, 3)), None, "kinect_v2")


def test_camera_to_blender_is_a_proper_rotation_and_faces_minus_y():
    assert np.isclose(np.linalg.det(coords.CAMERA_TO_BLENDER), 1.0)
    pose = coords.pose_from_floor((0.0, 1.0, 0.0, 0.8))
    body = np.zeros((25, 3))
    body[:, 2] = 2.5
    body[J["ShoulderLeft"]] = (-0.18, 0.5, 2.5)
    body[J["ShoulderRight"]] = (0.18, 0.5, 2.5)
    body[J["FootLeft"]] = (-0.1, -0.8, 2.5)
    w = pose.apply(body)
    # The performer's left is the character's left, +X in Blender; the floor is z = 0.
    assert w[J["ShoulderLeft"], 0] > w[J["ShoulderRight"], 0]
    assert np.isclose(w[J["FootLeft"], 2], 0.0)
    assert np.isclose(w[J["ShoulderLeft"], 2], 1.3)
    # Farther from the sensor is +Y.
    assert np.isclose(w[0, 1], 2.5)


def test_tilted_floor_is_levelled():
    pose = coords.default_pose(sensor_height=1.2, tilt_deg=15)
    t = np.radians(15)
    # A point on the floor, 3 m ahead (level frame), seen by a camera pitched down by 15°.
    level = np.array([0.3, -1.2, 3.0])
    rot_x = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    cam = rot_x.T @ level
    w = pose.apply(cam[None])[0]
    assert abs(w[2]) < 1e-9


def test_mirror_swaps_labels_and_x():
    pose = coords.pose_from_floor((0, 1, 0, 1.0), mirror=True)
    body = np.zeros((25, 3))
    body[J["HandLeft"]] = (-0.5, 0.0, 2.0)
    states = np.full(25, TRACKED, dtype=np.int8)
    states[J["HandLeft"]] = INFERRED
    p, s = pose.apply(body, states)
    assert np.isclose(p[J["HandRight"], 0], -0.5)
    assert s[J["HandRight"]] == INFERRED


def test_azure_conversion_flips_two_axes():
    p = coords.azure_to_kinect_camera(np.array([[100.0, -200.0, 1500.0]]))
    assert np.allclose(p, [[-0.1, 0.2, 1.5]])


def test_floor_estimated_from_feet(rng):
    p = np.zeros((50, 25, 3))
    p[:, :, 1] = 0.2
    for j in coords.FOOT_JOINTS:
        p[:, j, 1] = -0.9 + rng.normal(0, 0.003, 50)
    pose = coords.estimate_pose_from_feet(p)
    w = pose.apply(p)
    assert abs(np.median(w[:, J["FootLeft"], 2])) < 0.02
    assert np.isclose(np.median(w[:, 0, 2]), 1.1, atol=0.02)
