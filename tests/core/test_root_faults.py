"""Root motion under tracking faults, without Blender: σ on bad legs, bounded IK root correction, simulator faults."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from kinect_retarget.cli.eval import world_bodies
from kinect_retarget.core import ik, simulator
from kinect_retarget.io import bvh
from kinect_retarget.core import presets as P
from kinect_retarget.core import retarget as R
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings
from kinect_retarget.core.retarget import forward_kinematics
from kinect_retarget.core.plausibility import gate_take, untangle_ids
from kinect_retarget.core.rootmotion import HIP_HEIGHT_RANGE, RootMotion, measure_hip_height, root_rig_for
from kinect_retarget.core.skeleton import INFERRED, J, TRACKED
from kinect_retarget.core.rootbounds import RigFrame, check_root
from tests.conftest import SAMPLES
from tests.core._retarget_rigs import ybot_rest
from tests.core.test_plausibility import standing

HOP = SAMPLES / "bvh" / "scaled_131_03.bvh"
SQUATS = SAMPLES / "bvh" / "CMU_13_29.bvh"


@pytest.fixture(scope="module")
def rig():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


# ---------------------------------------------------------------- σ and the performer measurement

def test_a_flat_body_never_divides_by_zero(rig):
    flat = np.stack([standing() for _ in range(10)])
    flat[..., 2] = 0.9  # every joint at the same height
    motion = RootMotion(root_rig_for(rig))
    motion.calibrate(flat)
    assert np.isfinite(motion.sigma)
    lo, hi = HIP_HEIGHT_RANGE
    assert root_rig_for(rig).hip_height / hi <= motion.sigma <= root_rig_for(rig).hip_height / lo
    assert motion.message  # the user is told


def test_sigma_survives_legs_pulled_up_to_the_pelvis():
    """The real squat failure: pelvis and ankles within 5 cm, legs measuring 0.52 m (simulated on 13_29)."""
    take, truth = bvh.simulate_bvh(SQUATS, seed=1, faults=("legs_mistracked",))
    t, p, s, _ = world_bodies(take)
    pel, ank = p[:30, J["SpineBase"], 2], np.nanmin(p[:30, [J["AnkleLeft"], J["AnkleRight"]], 2], axis=1)
    assert np.nanmedian(pel - ank) < 0.05  # the fault reproduces the take
    legs = [np.linalg.norm(p[:, J["Knee" + x]] - p[:, J["Hip" + x]], axis=-1)
            + np.linalg.norm(p[:, J["Ankle" + x]] - p[:, J["Knee" + x]], axis=-1) for x in ("Left", "Right")]
    assert np.nanmedian(legs) == pytest.approx(0.52, abs=0.02)
    true_hip = measure_hip_height(truth["joints"]).hip_height
    raw = measure_hip_height(p, s)  # without the gate: the plain measure is implausible and is overruled
    gated_p, gated_s, _ = gate_take(t, p, s)
    gated = measure_hip_height(gated_p, gated_s)
    assert raw.source not in ("ankles", "default") and raw.evidence["ankles"] < HIP_HEIGHT_RANGE[0]
    assert raw.message and "\n" not in raw.message
    for m in (raw, gated):  # the gate stands the lost legs under the hips: the plain measure is right again
        assert m.hip_height == pytest.approx(true_hip, rel=0.1)


def test_agreeing_evidence_keeps_the_plain_measure_and_says_nothing():
    take, _ = bvh.simulate_bvh(SQUATS, seed=1)
    t, p, s, _ = world_bodies(take)
    m = measure_hip_height(p, s)
    assert m.source == "ankles" and m.message == ""


def test_a_hand_set_hip_height_wins_but_disagreement_is_reported():
    body = np.stack([standing() for _ in range(40)])
    m = measure_hip_height(body, calibration=0.6)
    assert m.hip_height == 0.6 and m.source == "calibration" and "disagrees" in m.message


# ---------------------------------------------------------------- bounded IK root correction

LENGTHS = {"arm.L": (0.28, 0.26), "arm.R": (0.28, 0.26), "leg.L": (0.42, 0.40), "leg.R": (0.42, 0.40)}


def _bases(dz=0.0):
    b = {"arm.L": np.array([0.15, 0, 1.3]), "arm.R": np.array([-0.15, 0, 1.3]),
         "leg.L": np.array([0.09, 0, 0.9]), "leg.R": np.array([-0.09, 0, 0.9]),
         "pelvis": np.array([0, 0, 0.95]), "spine": np.array([0, 0, 1.35])}
    return {k: v + (0, 0, dz) for k, v in b.items()}


def test_hips_never_farther_from_a_planted_foot_than_the_leg_reaches():
    t = ik.IKTargets(LENGTHS)
    st = np.full(25, TRACKED, np.int8)
    body = standing(y=0.0)
    for k in range(30):
        out = t.update(k / 30, body, st, _bases(), ankle_height=0.08)
    assert out["leg.L"].locked
    lifts = []
    for k in range(30, 60):  # the character's hips fly 50 m up (the occluded-legs failure)
        out = t.update(k / 30, body, st, _bases(50.0), ankle_height=0.08)
        lifts.append(t.root_lift)
        hip = _bases(50.0)["leg.L"] + (0, 0, t.root_lift)
        if out["leg.L"].locked:
            assert np.linalg.norm(hip - out["leg.L"].target) <= sum(LENGTHS["leg.L"]) + 1e-6


def test_the_correction_is_bounded_and_changes_slowly():
    s = ik.IKSettings()
    t = ik.IKTargets(LENGTHS, s)
    st = np.full(25, TRACKED, np.int8)
    body = standing(y=0.0)
    for k in range(20):
        t.update(k / 30, body, st, _bases(), ankle_height=0.08)
    leg = sum(LENGTHS["leg.L"])
    prev = t.root_lift
    for k in range(20, 40):  # the hips sink 0.7 m: legs cannot fold that far
        t.update(k / 30, body, st, _bases(-0.7), ankle_height=0.08)
        assert abs(t.root_lift) <= s.max_root_correction * leg + 1e-9
        assert abs(t.root_lift - prev) <= s.max_root_speed * leg / 30 + 1e-9
        prev = t.root_lift
    assert t.root_lift > 0.0


def test_no_lower_than_a_full_crouch_unless_the_hips_already_are():
    t = ik.IKTargets(LENGTHS)
    st = np.full(25, TRACKED, np.int8)
    body = standing(y=0.0)
    body[J["AnkleLeft"]] += (0.0, -0.6, 0.0)  # a planted foot far ahead: lowering would help reach it
    for k in range(40):
        t.update(k / 30, body, st, _bases(-0.5), ankle_height=0.08)
        crouch = 0.08 + ik.min_reach(LENGTHS["leg.L"])
        assert _bases(-0.5)["leg.L"][2] + t.root_lift >= min(crouch, _bases(-0.5)["leg.L"][2]) - 1e-9


def test_held_feet_do_not_move_the_root():
    t = ik.IKTargets(LENGTHS)
    st = np.full(25, TRACKED, np.int8)
    body = standing(y=0.0)
    for k in range(20):
        t.update(k / 30, body, st, _bases(), ankle_height=0.08)
    lost = st.copy()
    for leg in ("Left", "Right"):
        lost[[J["Knee" + leg], J["Ankle" + leg]]] = INFERRED
    for k in range(20, 40):
        t.update(k / 30, body, lost, _bases(3.0), ankle_height=0.08)
    assert abs(t.root_lift) < 1e-9


# ---------------------------------------------------------------- simulator faults

DIGEST = "5f3283afd31a810a86198ef4409c0cfbf0a380a40b1ef22709c4ea0dd3da619a"


def test_a_take_without_faults_is_byte_identical_to_before_faults_existed():
    take, truth = bvh.simulate_bvh(HOP, seed=2, camera_yaw_deg=45)
    t, p, s = take.arrays()
    h = hashlib.sha256()
    for a in (t, p, s, truth["joints"], truth["yaw_deg"], truth["lost"], truth["swapped"]):
        h.update(np.ascontiguousarray(a).tobytes())
    assert h.hexdigest() == DIGEST
    assert "faults" not in truth and "faults" not in take.header.meta
    again, _ = bvh.simulate_bvh(HOP, seed=2, camera_yaw_deg=45, faults=())
    assert np.array_equal(again.arrays()[1], p, equal_nan=True)


@pytest.fixture(scope="module")
def clean():
    return bvh.simulate_bvh(HOP, seed=3)


def _faulty(mode):
    return bvh.simulate_bvh(HOP, seed=3, faults=(mode,))


def test_unknown_faults_are_a_clear_error():
    with pytest.raises(Exception, match="unknown simulator fault"):
        bvh.simulate_bvh(HOP, seed=3, faults=("legs_on_fire",))


def test_legs_mistracked_pull_the_ankles_up_and_stay_tracked(clean):
    take, truth = _faulty("legs_mistracked")
    _, p, s = take.arrays("1")
    _, p0, _ = clean[0].arrays("1")
    up = lambda q: q[:, J["SpineBase"], 1] - q[:, J["AnkleLeft"], 1]  # camera +Y is up
    assert np.nanmedian(up(p)) < 0.1 < np.nanmedian(up(p0))
    assert np.array_equal(s, clean[0].arrays("1")[2])  # the sensor still says "tracked" where it did
    assert truth["fault_frames"].all() and list(truth["faults"]) == ["legs_mistracked"]


def test_legs_occluded_by_a_second_person_in_front(clean):
    take, truth = _faulty("legs_occluded")
    assert take.body_ids == ["1", "2"]
    _, p, s = take.arrays("1")
    _, other, _ = take.arrays("2")
    hidden = truth["fault_frames"]
    assert 0.5 < hidden.mean() < 0.9
    assert np.nanmedian(other[:, J["SpineBase"], 2]) < np.nanmedian(p[:, J["SpineBase"], 2]) - 0.8  # in front
    _, p0, _ = clean[0].arrays("1")
    moved = np.linalg.norm(p[hidden, J["AnkleLeft"]] - p0[hidden, J["AnkleLeft"]], axis=-1)
    assert np.nanmedian(moved) > 0.3
    assert (s[hidden, J["AnkleLeft"]] == INFERRED).mean() > 0.3


def test_cropped_at_the_knees(clean):
    take, truth = _faulty("cropped_knees")
    _, p, s = take.arrays("1")
    edge = np.nanmax(p[:, J["AnkleLeft"], 1] - p[:, J["KneeLeft"], 1])
    assert edge > -0.1  # ankles reported up at the image edge near the knees
    assert (s[:, J["FootLeft"]][np.isfinite(p[:, 0, 0])] == INFERRED).mean() > 0.9


def test_a_body_that_enters_and_leaves(clean):
    take, truth = _faulty("enter_leave")
    present = np.array([bool(f.bodies) for f in take.frames])
    n = len(present)
    assert not present[: int(0.2 * n)].any() and not present[n - int(0.2 * n):].any()
    assert present[int(0.3 * n): int(0.7 * n)].mean() > 0.9
    assert truth["lost"][0] and truth["lost"][-1]


def test_an_id_swap_between_two_people(clean):
    take, truth = _faulty("id_swap")
    _, p, _ = take.arrays("1")
    _, p0, _ = clean[0].arrays("1")
    swap = truth["fault_frames"]
    d = np.linalg.norm(p[:, J["SpineBase"]] - p0[:, J["SpineBase"]], axis=-1)
    assert np.nanmin(d[swap]) > 1.0 and np.nanmax(d[~swap]) < 0.05
    both = np.stack([take.arrays(b)[1] for b in take.body_ids])
    fixed, _, n = untangle_ids(both)
    assert n >= 1
    back = np.linalg.norm(fixed[0, :, J["SpineBase"]] - p0[:, J["SpineBase"]], axis=-1)
    assert np.nanmax(back) < 0.05


def test_a_single_joint_jumps_for_a_few_frames(clean):
    take, truth = _faulty("joint_jump")
    _, p, _ = take.arrays("1")
    _, p0, _ = clean[0].arrays("1")
    d = np.linalg.norm(p - p0, axis=-1)
    jumped = d > 0.4
    assert 1 <= jumped.any(axis=0).sum() <= 3 and jumped.sum() == 3 * simulator.JUMP_FRAMES
    assert (d[~jumped & np.isfinite(d)] < 1e-12).all()


@pytest.mark.parametrize("mode", simulator.FAULT_MODES)
def test_every_fault_take_keeps_the_root_in_bounds_in_the_core_chain(rig, mode):
    """Core chain (no Blender): Hips within the bounds on every fault take (the bake test checks the rig)."""
    take, truth = bvh.simulate_bvh(HOP, seed=1, faults=(mode,))
    t, p, s, swaps = world_bodies(take, "1")
    if len(take.body_ids) > 1:  # as the bake does: ids that jumped between people go back
        bodies = [world_bodies(take, b) for b in take.body_ids]
        both, sts, _ = untangle_ids(np.stack([b[1] for b in bodies]), np.stack([b[2] for b in bodies]))
        p, s = both[0], sts[0]
    pipe = PerformerPipeline(rig, PipelineSettings(smoothing="one_euro", swaps_when_back_facing=swaps))
    res = pipe.run(t, p, s)
    root = pipe.root.root
    pose = forward_kinematics(rig.rest, res.quats, res.root_location, root.index)
    om = rig.rest.object_matrix
    heads = pose[..., :3, 3] @ om[:3, :3].T + om[:3, 3]
    present = np.isfinite(p).all(-1).any(-1)
    heads[~present] = np.nan
    feet = tuple(rig.bone_map.get(b, b) for b in rig.preset.foot_bones.values())
    frame = RigFrame.from_rest(rig.rest, root.name, feet)
    check = check_root(frame, heads, p[:, J["SpineBase"]], pipe.root.sigma)  # the one checker of every table
    assert check.ok and check.frames > 0, check
