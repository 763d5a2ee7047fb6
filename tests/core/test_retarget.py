"""Core retargeting (numpy only): quaternion math, swing/twist, hierarchy solve, batching, missing joints."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.io.bvh import simulate_bvh
from kinect_retarget.core import quat as Q
from kinect_retarget.core import retarget as R
from kinect_retarget.core.skeleton import J
from kinect_retarget.errors import ConfigError, RigError
from tests.core._retarget_rigs import (angle_deg, body_from_heads, perpendicular_part, random_local, world_heads,
                                       ybot_rest)


@pytest.fixture(scope="module")
def mixamo():
    rest = ybot_rest()
    return R.bind(rest, P.load_preset("mixamo"))


def _posed_bodies(rest, rng, n, max_angle=0.9):
    local = random_local(rng, (n, len(rest.bone_names)), max_angle)
    return body_from_heads(rest, world_heads(rest, local))


def _direction_errors(rig, joints, local, root_loc=None):
    """Per mapped bone: angle (deg) between the posed bone direction (head → lead bone head) and base → lead."""
    heads = world_heads(rig.rest, local, root_loc)
    tails = None
    out = {}
    for m, e in enumerate(rig.entries):
        b = rig.mapped[m]
        lb = rig.lead_bones[m]
        if lb < 0:
            if tails is None:
                pose = R.forward_kinematics(rig.rest, local)
                t_arm = np.einsum("...ij,j->...i", pose[..., :3, :3], np.array([0, 1.0, 0]))
                tails = t_arm @ rig.rest.object_matrix[:3, :3].T
            d = tails[..., b, :]
        else:
            d = heads[..., lb, :] - heads[..., b, :]
        t = joints[..., J[e.lead[0]], :] - joints[..., J[e.base[0]], :]
        out[rig.rest.bone_names[b]] = angle_deg(d, t)
    return out


# ---------------------------------------------------------------- quaternion math


def test_quat_between_takes_a_onto_b_including_parallel_and_antiparallel(rng):
    a = rng.normal(size=(500, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(500, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[:50] = a[:50]            # parallel
    b[50:100] = -a[50:100]     # antiparallel
    b[100:150] = -a[100:150] + 1e-9 * rng.normal(size=(50, 3))  # nearly antiparallel
    b[100:150] /= np.linalg.norm(b[100:150], axis=1, keepdims=True)
    q = Q.quat_between(a, b)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(Q.quat_rotate(q, a), b, atol=1e-7)
    assert np.allclose(q[:50], [1, 0, 0, 0])
    # Antiparallel: a half turn, about an axis perpendicular to a.
    assert np.allclose(q[50:100, 0], 0.0, atol=1e-9)
    assert np.allclose((q[50:100, 1:] * a[50:100]).sum(1), 0.0, atol=1e-9)


def test_quaternion_matrix_round_trip_and_product(rng):
    q = random_local(rng, (200,), np.pi)
    q *= np.where(q[:, :1] < 0, -1, 1)
    m = Q.matrix_from_quat(q)
    assert np.allclose(m @ np.swapaxes(m, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(m), 1.0)
    assert np.allclose(Q.quat_from_matrix(m), q, atol=1e-9)
    q2 = random_local(rng, (200,), np.pi)
    v = rng.normal(size=(200, 3))
    assert np.allclose(Q.quat_rotate(Q.quat_multiply(q, q2), v), Q.quat_rotate(q, Q.quat_rotate(q2, v)))
    assert np.allclose(Q.matrix_from_quat(Q.quat_multiply(q, q2)), m @ Q.matrix_from_quat(q2))


def test_hemisphere_continuity_removes_sign_flips(rng):
    q = random_local(rng, (1,), 0.5)[0]
    track = np.stack([q * (1 if k % 3 else -1) for k in range(10)])[:, None, :]  # (F, M=1, 4) with flips
    fixed = Q.hemisphere_continuous(track, axis=0)
    assert np.all((fixed[1:] * fixed[:-1]).sum(-1) > 0)
    assert np.allclose(np.abs(fixed), np.abs(track))


# ---------------------------------------------------------------- swing and twist on a real skeleton


def test_every_mapped_bone_points_along_its_segment(mixamo, rng):
    joints = _posed_bodies(mixamo.rest, rng, 200)
    res = R.retarget_frames(mixamo, joints)
    assert res.local.shape == (200, len(mixamo.rest.bone_names), 4)
    assert res.valid.all()
    errors = _direction_errors(mixamo, joints, res.local)
    assert len(errors) == 18
    worst = max(float(e.max()) for e in errors.values())
    assert worst < 1e-3, {k: float(v.max()) for k, v in errors.items()}


def test_twist_follows_lines_and_hinge_planes(mixamo, rng):
    rest = mixamo.rest
    joints = _posed_bodies(rest, rng, 200)
    res = R.retarget_frames(mixamo, joints)
    heads = world_heads(rest, res.local)
    idx = rest.index
    checked = 0
    for m, e in enumerate(mixamo.entries):
        if e.twist is None or mixamo.twist_kind[m] == 0:
            continue
        b = mixamo.mapped[m]
        axis = joints[:, J[e.lead[0]]] - joints[:, J[e.base[0]]]
        if e.twist.kind == "line":
            want = joints[:, J[e.twist.joints[1]]] - joints[:, J[e.twist.joints[0]]]
            got = heads[:, idx(mixamo.bone_map[e.twist.bones[1]])] - heads[:, idx(mixamo.bone_map[e.twist.bones[0]])]
            usable = np.linalg.norm(perpendicular_part(want, axis), axis=1) > 0.4 * np.linalg.norm(want, axis=1)
        else:
            base, mid, end = (joints[:, J[j]] for j in e.twist.joints)
            want = perpendicular_part(end - mid, mid - base)
            lead = mixamo.lead_bones[m]
            child = [k for k, mm in enumerate(mixamo.mapped) if mm == lead][0]
            grand = mixamo.lead_bones[child]
            got = perpendicular_part(heads[:, grand] - heads[:, lead], heads[:, lead] - heads[:, b])
            usable = angle_deg(mid - base, end - mid) > 20.0
        err = angle_deg(perpendicular_part(got, axis), perpendicular_part(want, axis))[usable]
        assert usable.sum() > 20
        assert err.max() < 0.01, (rest.bone_names[b], float(err.max()))
        checked += 1
    assert checked == 8  # hips, chest, two hands (lines), two upper arms and two thighs (hinges)


def test_batched_performers_equal_one_at_a_time(mixamo, rng):
    joints = np.stack([_posed_bodies(mixamo.rest, rng, 12) for _ in range(3)])  # (P=3, F=12, 25, 3)
    joints[1, 4:7, J["WristLeft"]] = np.nan  # a lost wrist for one performer
    batched = R.retarget_frames(mixamo, joints).local
    for p in range(3):
        single = R.retarget_frames(mixamo, joints[p]).local
        assert np.allclose(batched[p], single, atol=1e-12)
    live = R.Retargeter(mixamo)
    frames = np.stack([live.solve(joints[:, f]) for f in range(12)], axis=1)
    assert np.allclose(np.abs((frames * batched).sum(-1)), 1.0, atol=1e-9)  # same rotations (up to sign)


def test_hierarchy_solve_matches_numpy_forward_kinematics(mixamo, rng):
    """The pose matrices of the solved local rotations equal each mapped bone's rotation from rest (the
    chest's is that of the top of its spine chain, Spine2: the chain shares the chest's twist)."""
    joints = _posed_bodies(mixamo.rest, rng, 30)
    res = R.retarget_frames(mixamo, joints)
    pose = R.forward_kinematics(mixamo.rest, res.local)
    bones = mixamo.mapped.copy()
    bones[mixamo.spine_ends[1]] = mixamo.spine_chain[-1]
    assert mixamo.rest.bone_names[bones[mixamo.spine_ends[1]]] == "mixamorig:Spine2"
    rest_rot = mixamo.rest.rest_matrices[bones, :3, :3]
    want = Q.matrix_from_quat(res.world) @ rest_rot
    assert np.allclose(pose[:, bones, :3, :3], want, atol=1e-6)  # rest matrices are float32 measurements
    assert np.allclose(np.abs((R.mapped_world(mixamo, res.local[0]) * res.world[0]).sum(-1)), 1.0, atol=1e-9)


@pytest.mark.parametrize("variant", ["gltf_like", "rotated_object", "rolled_bones", "metres"])
def test_any_object_transform_and_bone_roll(variant, rng):
    obj = None
    roll = 0.0
    if variant == "gltf_like":
        obj = np.diag([0.01, 0.01, 0.01, 1.0]) @ np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
    elif variant == "rotated_object":
        c, s = np.cos(0.7), np.sin(0.7)
        obj = np.array([[c, -s, 0, 0.3], [s, c, 0, -2.0], [0, 0, 1, 0.1], [0, 0, 0, 1]]) @ \
            np.array([[0.02, 0, 0, 0], [0, 0, -0.02, 0], [0, 0.02, 0, 0], [0, 0, 0, 1]])
    elif variant == "rolled_bones":
        roll = 37.0
    else:
        obj = np.array([[0.01, 0, 0, 0], [0, 0, -0.01, 0], [0, 0.01, 0, 0], [0, 0, 0, 1]])
    rest = ybot_rest("mixamorig9:", obj, roll)
    rig = R.bind(rest, P.load_preset("mixamo"))
    joints = _posed_bodies(rest, rng, 50)
    res = R.retarget_frames(rig, joints)
    worst = max(float(e.max()) for e in _direction_errors(rig, joints, res.local).values())
    assert worst < 1e-3


def test_yaw_correction_turns_captured_directions_into_character_space(mixamo, rng):
    joints = _posed_bodies(mixamo.rest, rng, 20)
    alpha = np.radians(40.0)
    turned = Q.rotate_about_z(joints, alpha)
    a = R.retarget_frames(mixamo, joints).local
    b = R.retarget_frames(mixamo, turned, yaw_correction=np.full(20, -alpha)).local
    assert np.allclose(np.abs((a * b).sum(-1)), 1.0, atol=1e-9)


def test_missing_joints_hold_or_rest_and_zero_length_segments(mixamo, rng):
    joints = _posed_bodies(mixamo.rest, rng, 6)
    states = np.full(joints.shape[:-1], 2, dtype=np.int8)
    states[2:5, J["ElbowLeft"]] = 0          # lost elbow: upper arm and forearm have no segment
    joints[3, J["KneeRight"]] = joints[3, J["HipRight"]]  # zero-length thigh segment
    joints[4, J["AnkleLeft"]] = np.nan
    joints[4, J["FootLeft"]] = np.nan  # and its fallback
    fore = mixamo.mapped_names.index("mixamorig:LeftForeArm")
    arm = mixamo.mapped_names.index("mixamorig:LeftArm")
    thigh = mixamo.mapped_names.index("mixamorig:RightUpLeg")
    shin = mixamo.mapped_names.index("mixamorig:LeftLeg")
    held = R.retarget_frames(mixamo, joints, states, missing="hold")
    rest = R.retarget_frames(mixamo, joints, states, missing="rest")
    assert not held.valid[2:5, arm].any() and not held.valid[3, thigh] and not held.valid[4, shin]
    assert np.isfinite(held.local).all() and np.isfinite(rest.local).all()
    for m in (arm, fore):
        b = mixamo.mapped[m]
        assert np.allclose(held.local[2:5, b], held.local[1, b])
        assert np.allclose(rest.local[2:5, b], [1, 0, 0, 0])
    b = mixamo.mapped[thigh]
    assert np.allclose(held.local[3, b], held.local[2, b])
    # Inferred joints count by default, not with min_state=2.
    states[5, J["WristRight"]] = states[5, J["HandRight"]] = 1
    strict = R.retarget_frames(mixamo, joints, states, min_state=2)
    assert not strict.valid[5, mixamo.mapped_names.index("mixamorig:RightForeArm")]


def test_fallback_lead_joint_for_joint_sets_without_one(mixamo, rng):
    joints = _posed_bodies(mixamo.rest, rng, 10)
    states = np.full(joints.shape[:-1], 2, dtype=np.int8)
    states[:, J["WristLeft"]] = 0  # OpenNI has no wrist: the forearm aims at the hand instead
    res = R.retarget_frames(mixamo, joints, states)
    fore = mixamo.mapped_names.index("mixamorig:LeftForeArm")
    assert res.valid[:, fore].all()


def test_bad_input_is_a_clear_error(mixamo):
    with pytest.raises(ConfigError, match="25, 3"):
        R.retarget_frames(mixamo, np.zeros((4, 20, 3)))
    with pytest.raises(ConfigError, match="hold"):
        R.retarget_frames(mixamo, np.zeros((4, 25, 3)), missing="sometimes")
    rest = ybot_rest()
    keep = [i for i, n in enumerate(rest.bone_names) if "LeftArm" not in n]
    # A rig without the left upper arm cannot take the Mixamo preset.
    with pytest.raises(RigError, match="LeftArm"):
        P.resolve(P.load_preset("mixamo"), [rest.bone_names[i] for i in keep])


def test_round_trip_bvh_through_noise_free_simulator_recovers_directions():
    """BVH → simulated Kinect (no noise) → retarget: bone directions within 2° of the BVH's joints."""
    simulator = pytest.importorskip("kinect_retarget.core.simulator")
    from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings
    from tests.conftest import SAMPLES

    bvh = SAMPLES / "bvh" / "CMU_13_29.bvh"
    if not bvh.exists():
        pytest.skip("samples/bvh/CMU_13_29.bvh not committed yet")
    take, truth = simulate_bvh(bvh, noise=False)
    t, p, s = take.arrays()
    rig = R.bind(ybot_rest(), P.load_preset("mixamo"))
    camera = simulator.world_pose(truth)
    # Only tracked joints: even without noise the simulator moves occluded joints (state 1) like a Kinect does.
    # The pelvis drive: the captured shoulders as they are (the chest drive replaces them by its estimate).
    pipe = PerformerPipeline(rig, PipelineSettings(use_filter=True, use_root=False, min_state=2, torso_drive="pelvis",
                                                   swaps_when_back_facing=take.header.swaps), camera=camera)
    res = pipe.run(t, p, s)
    truth_joints = np.asarray(truth["joints"])
    n = min(len(truth_joints), len(t))
    truth_char = Q.rotate_about_z(truth_joints[:n], np.radians(res.yaw_correction_deg[:n])[:, None])
    errors = _direction_errors(rig, truth_char, res.quats[:n])
    # Side-on, the simulator also moves tracked joints (it reproduces the Kinect's collapse): compare the
    # frames where the segment's two joints reached the retarget as the BVH has them.
    exact = np.linalg.norm(res.input_joints[:n] - truth_joints[:n], axis=-1) < 0.01  # (F, 25)
    for m, (name, err) in enumerate(errors.items()):
        e = rig.entries[m]
        use = res.valid[:n, m] & exact[:, J[e.base[0]]] & exact[:, J[e.lead[0]]]
        assert use.mean() > 0.8, name
        assert np.percentile(err[use], 99) < 2.0, (name, float(np.percentile(err[use], 99)))


def _odd_preset():
    """Mixamo plus non-humanoid options (remap, neutral, gain) on some bones, to exercise every code path."""
    d = P.preset_to_dict(P.load_preset("mixamo"))
    d["name"] = "odd"
    d["bones"]["LeftArm"].update({"neutral": [1, 0, 0], "gain": 1.5})
    d["bones"]["RightArm"].update({"remap": [[0, -1, 0], [1, 0, 0], [0, 0, 1]]})
    d["bones"]["Hips"].update({"remap": [[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]]})
    return P.preset_from_dict(d)


@pytest.mark.parametrize("missing", ["hold", "rest"])
def test_level_batched_solver_equals_the_per_bone_reference(rng, missing):
    rest = ybot_rest()
    for preset in (P.load_preset("mixamo"), _odd_preset()):
        rig = R.bind(rest, preset)
        joints = np.stack([_posed_bodies(rest, rng, 15, max_angle=1.4) for _ in range(2)])
        states = np.full(joints.shape[:-1], 2, dtype=np.int8)
        states[0, 3:6, J["WristLeft"]] = 0
        states[1, :4, J["KneeRight"]] = 1
        joints[1, 7, J["Head"]] = np.nan
        joints[0, 9, J["ShoulderRight"]] = joints[0, 9, J["ElbowRight"]]
        yaw = rng.uniform(-1, 1, size=(2, 15))
        initial = random_local(rng, (2, len(rig.mapped)), 0.5)
        kwargs = dict(yaw_correction=yaw, missing=missing, min_state=2, initial=initial)
        fast = R.retarget_frames(rig, joints, states, **kwargs)
        slow = R._retarget_frames_per_bone(rig, joints, states, **kwargs)
        assert np.allclose(fast.local, slow.local, atol=1e-12)
        assert np.allclose(fast.world, slow.world, atol=1e-12)
        assert (fast.valid == slow.valid).all()
        assert not fast.valid.all()


def test_bind_reports_rig_problems():
    rest = ybot_rest()
    d = P.preset_to_dict(P.load_preset("mixamo"))
    d["name"] = "drifting"
    d["bones"]["Hips"]["lead_bone"] = ["Neck"]  # the mapped Spine1 sits between Hips and Neck
    d["bones"]["Spine1"]["twist"] = {"line": ["ShoulderRight", "ShoulderLeft"], "bones": ["NoSuch", "Bone"]}
    rig = R.bind(rest, P.preset_from_dict(d))
    assert any("Spine1" in w and "drift" in w for w in rig.warnings)
    assert any("twist bones" in w for w in rig.warnings)
    flat = ybot_rest()
    i = flat.index("mixamorig:LeftHand")
    flat.tails[i] = flat.heads[i]  # a zero-length hand whose lead bone is missing too
    keep = [k for k, n in enumerate(flat.bone_names) if "LeftHand" not in n or n.endswith("LeftHand")]
    from kinect_retarget.core.rig import RestData
    sub = RestData([flat.bone_names[k] for k in keep], [keep.index(flat.parents[k]) if flat.parents[k] >= 0 else -1
                                                         for k in keep], flat.rest_matrices[keep], flat.tails[keep],
                   flat.object_matrix, name="Broken")
    with pytest.raises(RigError, match="LeftHand.*zero length"):
        R.bind(sub, P.load_preset("mixamo"))
