"""IK targets without Blender: reach normalisation, holds, foot locking, torso volume, limits, curls."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import ik, limits
from kinect_retarget.core.skeleton import HAND_CLOSED, HAND_LASSO, HAND_OPEN, INFERRED, J, TRACKED

LENGTHS = {"arm.L": (0.28, 0.26), "arm.R": (0.28, 0.26), "leg.L": (0.42, 0.40), "leg.R": (0.42, 0.40)}


def _body():
    p = np.zeros((25, 3))
    pts = {"SpineBase": (0, 0, 1.0), "SpineShoulder": (0, 0, 1.45), "ShoulderLeft": (0.2, 0, 1.45),
           "ElbowLeft": (0.2, 0, 1.15), "WristLeft": (0.2, 0, 0.9), "ShoulderRight": (-0.2, 0, 1.45),
           "ElbowRight": (-0.2, 0, 1.15), "WristRight": (-0.2, 0, 0.9), "HipLeft": (0.1, 0, 1.0),
           "KneeLeft": (0.1, -0.02, 0.55), "AnkleLeft": (0.1, 0, 0.1), "HipRight": (-0.1, 0, 1.0),
           "KneeRight": (-0.1, -0.02, 0.55), "AnkleRight": (-0.1, 0, 0.1)}
    for k, v in pts.items():
        p[J[k]] = v
    return p


def _bases(scale=1.0):
    return {"arm.L": np.array([0.15, 0, 1.3]) * scale, "arm.R": np.array([-0.15, 0, 1.3]) * scale,
            "leg.L": np.array([0.09, 0, 0.9]) * scale, "leg.R": np.array([-0.09, 0, 0.9]) * scale,
            "pelvis": np.array([0, 0, 0.95]) * scale, "spine": np.array([0, 0, 1.35]) * scale}


def test_full_reach_stays_full_reach_on_a_smaller_character():
    body = _body()
    body[J["ElbowLeft"]] = body[J["ShoulderLeft"]] + (0.3, 0, 0)
    body[J["WristLeft"]] = body[J["ShoulderLeft"]] + (0.6, 0, 0)  # arm straight out, fully stretched
    small = {k: (u * 0.6, l * 0.6) for k, (u, l) in LENGTHS.items()}
    target, pole = ik.reach_target(np.zeros(3), small["arm.L"], body[J["ShoulderLeft"]], body[J["ElbowLeft"]],
                                   body[J["WristLeft"]])
    assert np.allclose(target, [sum(small["arm.L"]), 0, 0])
    # Half the reach on the performer: half the reach on the character, same direction.
    body[J["WristLeft"]] = body[J["ShoulderLeft"]] + (0.3, 0, 0)
    body[J["ElbowLeft"]] = body[J["ShoulderLeft"]] + (0.15, -0.26, 0)
    target, pole = ik.reach_target(np.zeros(3), small["arm.L"], body[J["ShoulderLeft"]], body[J["ElbowLeft"]],
                                   body[J["WristLeft"]])
    reach = 0.3 / (2 * np.hypot(0.15, 0.26))  # the performer's wrist distance over their arm length
    assert np.linalg.norm(target) == pytest.approx(reach * sum(small["arm.L"]), rel=1e-9)
    # The pole lies on the captured bend side (the elbow went toward −Y).
    assert pole[1] < -0.05


def test_an_inferred_arm_holds_then_glides_back():
    t = ik.IKTargets(LENGTHS)
    body, st = _body(), np.full(25, TRACKED, np.int8)
    out = t.update(0.0, body, st, _bases())
    held = out["arm.L"].target.copy()
    moved = body.copy()
    moved[J["WristLeft"]] += (0.0, -0.3, 0.3)
    moved[J["ElbowLeft"]] += (0.0, -0.15, 0.1)
    inferred = st.copy()
    inferred[[J["ElbowLeft"], J["WristLeft"]]] = INFERRED
    for k in range(1, 16):  # half a second of inferred joints wandering away
        out = t.update(k / 30, moved, inferred, _bases())
        assert np.allclose(out["arm.L"].target, held) and out["arm.L"].held
    live = ik.reach_target(_bases()["arm.L"], LENGTHS["arm.L"], *(moved[J[n]] for n in ik.LIMBS["arm.L"]))[0]
    for k in range(16, 23):  # tracked again: within 0.2 s it is back on the live target
        out = t.update(k / 30, moved, st, _bases())
    assert np.linalg.norm(out["arm.L"].target - live) < 0.01


def test_foot_contact_locks_and_releases_with_hysteresis():
    t = ik.IKTargets(LENGTHS)
    st = np.full(25, TRACKED, np.int8)
    locked = []
    for k in range(90):
        body = _body()
        # Planted for 1 s with sensor jitter, then the left foot lifts 20 cm and comes back.
        lift = 0.2 * np.sin(np.pi * (k - 30) / 30) if 30 <= k < 60 else 0.0
        body[J["AnkleLeft"]] += (0.002 * np.sin(k), 0.0, lift)
        out = t.update(k / 30, body, st, _bases(), ankle_height=0.08)
        locked.append(out["leg.L"].locked)
        assert out["leg.L"].target[2] >= 0.08 - 1e-9  # never below the floor
    locked = np.array(locked)
    assert locked[5:30].all() and not locked[38:52].any() and locked[-10:].all()


def test_planted_foot_does_not_slide_while_jittering():
    t = ik.IKTargets(LENGTHS)
    st = np.full(25, TRACKED, np.int8)
    targets = []
    for k in range(60):
        body = _body()
        body[J["AnkleLeft"]] += (0.004 * np.sin(3 * k), 0.004 * np.cos(2 * k), 0.002 * np.sin(k))
        targets.append(t.update(k / 30, body, st, _bases(), ankle_height=0.08)["leg.L"].target)
    targets = np.array(targets)[10:]
    assert np.ptp(targets, axis=0).max() < 1e-9


def test_deep_squat_lifts_the_hips_instead_of_folding_past_the_knee_limit():
    t = ik.IKTargets(LENGTHS)
    st = np.full(25, TRACKED, np.int8)
    for k in range(20):
        t.update(k / 30, _body(), st, _bases(), ankle_height=0.08)
    bases = _bases()
    for name in ("leg.L", "leg.R", "pelvis", "spine", "arm.L", "arm.R"):
        bases[name] = bases[name] - np.array([0, 0, 0.65])  # the character's hips sink to 0.25 m
    out = t.update(1.0, _body(), st, bases, ankle_height=0.08)
    assert t.root_lift > 0.0
    hip = bases["leg.L"] + (0, 0, t.root_lift)
    assert np.linalg.norm(out["leg.L"].target - hip) >= ik.min_reach(LENGTHS["leg.L"]) - 1e-6


def test_hand_driven_into_the_chest_stays_outside_the_torso():
    t = ik.IKTargets(LENGTHS)
    body, st = _body(), np.full(25, TRACKED, np.int8)
    body[J["WristLeft"]] = (0.0, 0.0, 1.25)  # the wrist inside the chest
    body[J["ElbowLeft"]] = (0.25, -0.1, 1.25)
    bases = _bases()
    out = t.update(0.0, body, st, bases, char_spine=(bases["pelvis"], bases["spine"]))
    p = out["arm.L"].target
    a, b = bases["pelvis"], bases["spine"]
    s = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
    assert np.linalg.norm(p - (a + s * (b - a))) >= t.s.torso_radius - 1e-9


def test_hand_states_curl_the_fingers_smoothly():
    t = ik.IKTargets(LENGTHS)
    body, st = _body(), np.full(25, TRACKED, np.int8)
    t.update(0.0, body, st, _bases(), hands=(HAND_OPEN, HAND_OPEN))
    curls = [t.update(k / 30, body, st, _bases(), hands=(HAND_CLOSED, HAND_LASSO)) and t.curl["left"].value.copy()
             for k in range(1, 12)]
    assert 0.0 < curls[0].mean() < 0.5  # eased, not snapped
    assert np.allclose(curls[-1], 1.0, atol=0.05)
    assert t.curl["right"].value[1] < 0.05 and t.curl["right"].value[4] > 0.95  # lasso: index straight


def test_seated_mode_puts_the_feet_in_front_of_the_hips():
    t = ik.IKTargets(LENGTHS, ik.IKSettings(seated=True))
    body, st = _body(), np.zeros(25, np.int8)  # legs lost: the sensor sees a seated person's upper body only
    st[:12] = TRACKED
    out = t.update(0.0, body, st, _bases())
    assert out["leg.L"].target[1] < -0.3 and out["leg.L"].target[2] < 0.9 - 0.3


def test_swing_twist_clamp_respects_the_range_and_keeps_what_is_inside(rng):
    from scipy.spatial.transform import Rotation

    q = Rotation.random(200, random_state=3).as_quat(scalar_first=True)[:, None, :]
    table = {"knee": (np.array([-150.0, -10.0, -10.0]), np.array([5.0, 10.0, 10.0]))}
    clamped = limits.clamp_rotations(q, ["knee"], table)
    assert limits.violations(clamped, ["knee"], table, tolerance_deg=0.01) == {}
    inside = np.atleast_2d(Rotation.from_euler("x", -90.0, degrees=True).as_quat(scalar_first=True))[:, None, :]
    assert np.allclose(limits.clamp_rotations(inside, ["knee"], table), inside)
    sw, tw = limits.swing_twist(q[:, 0])
    back = limits._from_swing_twist(sw, tw)
    assert np.allclose(np.abs((back * q[:, 0]).sum(1)), 1.0, atol=1e-9)


def _knee_azimuth(tgt, base) -> float:
    """Degrees from the front (−Y) toward +X of the pole's offset from the hip base."""
    off = np.asarray(tgt.pole) - base
    return float(np.degrees(np.arctan2(off[0], -off[1])))


def test_a_nearly_straight_knee_bends_toward_the_front_not_where_the_sensor_noise_points():
    """Standing knees Kinect v2 reads 1.5 cm off the hip–ankle line, pointing 65° outward (Labanotation Ges02):
    the pole follows the performer's front; a really bent knee keeps its own direction."""
    body = _body()
    body[J["KneeLeft"]] = (0.1 + 0.0135, -0.006, 0.55)  # 1.5 cm off the line, 65° outward
    targets = ik.IKTargets(LENGTHS)
    out = targets.update(0.0, body, np.full(25, TRACKED), _bases())
    assert abs(_knee_azimuth(out["leg.L"], _bases()["leg.L"])) < 25.0  # was 65°
    bent = _body()
    bent[J["KneeLeft"]] = (0.1 + 0.10, -0.10, 0.55)  # knee 14 cm off the line, 45° outward (a squat, knees out)
    out = ik.IKTargets(LENGTHS).update(0.0, bent, np.full(25, TRACKED), _bases())
    assert 30.0 < _knee_azimuth(out["leg.L"], _bases()["leg.L"]) < 45.0  # mostly its own
    turned = _body()  # the performer turned to face +X: the front follows the hips
    for side, y in (("Left", 0.1), ("Right", -0.1)):
        for joint in ("Hip", "Knee", "Ankle"):
            p = turned[J[joint + side]]
            turned[J[joint + side]] = (0.0, y, p[2])
    turned[J["KneeLeft"]] = (0.0, 0.1 + 0.015, 0.55)  # 1.5 cm off the line, outward for that performer
    out = ik.IKTargets(LENGTHS).update(0.0, turned, np.full(25, TRACKED), _bases())
    off = np.asarray(out["leg.L"].pole) - _bases()["leg.L"]
    assert off[0] > 3 * abs(off[1])  # toward +X, the way she faces


def test_a_leg_inferred_for_long_stops_holding_its_last_tracked_target():
    """A take recorded too near the sensor infers the legs for minutes: the leg holds its last tracked target
    for ``hold_s``, then glides to the captured (inferred) leg, still on the floor and never moving the root."""
    targets = ik.IKTargets(LENGTHS)
    states = np.full(25, TRACKED)
    body = _body()
    dt = 1 / 30
    targets.update(0.0, body, states, _bases())
    held = targets._held["leg.L"].target.copy()
    moved = _body()
    moved[J["KneeLeft"]] += (0.0, -0.15, 0.0)
    moved[J["AnkleLeft"]] += (0.0, -0.3, 0.0)  # the inferred foot is 0.3 m forward of where it was tracked
    inferred = states.copy()
    inferred[[J["KneeLeft"], J["AnkleLeft"]]] = INFERRED
    out = [targets.update((k + 1) * dt, moved, inferred, _bases()) for k in range(90)]
    early, late = out[10]["leg.L"], out[-1]["leg.L"]
    assert early.held and np.allclose(early.target, held)  # held at first (a short occlusion)
    assert late.held and late.target[1] < held[1] - 0.2  # then follows the inferred leg...
    assert late.target[2] >= 0.08 - 1e-9  # ...with the foot on the floor (ankle height 0.08 above 0)
    assert ik.IKSettings().hold_s == pytest.approx(1.0)


def test_a_leg_lost_with_its_foot_pulled_up_comes_down_to_the_floor_while_it_is_held():
    """The last tracked frame before a leg is lost is often one the sensor already got wrong (the ankle pulled
    up to the knee): the held target keeps its place across but comes down to the floor within a fraction of
    a second (``held_foot_down_s``) instead of hovering for the whole hold (KinectReader_Data_joints.csv:
    0.43 m for a second)."""
    targets = ik.IKTargets(LENGTHS)
    states = np.full(25, TRACKED)
    dt = 1 / 30
    targets.update(0.0, _body(), states, _bases())
    folded = _body()
    folded[J["AnkleLeft"]] = (0.1, 0.05, 0.45)  # the last tracked frame: the foot pulled up to the knee
    targets.update(dt, folded, states, _bases())
    up = targets._held["leg.L"].target.copy()
    lost = states.copy()
    lost[[J["KneeLeft"], J["AnkleLeft"]]] = INFERRED
    out = [targets.update((k + 2) * dt, folded, lost, _bases())["leg.L"] for k in range(20)]
    assert up[2] > 0.3 and all(o.held for o in out)
    assert out[0].target[2] < up[2]  # it starts down at once...
    assert out[-1].target[2] == pytest.approx(0.08, abs=0.01)  # ...and stands on the floor (ankle height 0.08)
    assert np.allclose(out[-1].target[:2], up[:2])  # where it was across


def test_one_wild_ankle_frame_does_not_lift_the_feet_for_the_rest_of_the_take():
    """The feet's targets are grounded on the lowest recent ankle height: one frame with the ankles 12 cm
    under the floor (the simulated squats' first frame) set it at once, and the feet stood 12–19 cm up for
    seconds. An ankle deep under the floor lowers nothing, and the height goes down at most ``ANKLE_FLOOR_DROP`` a
    frame."""
    targets = ik.IKTargets(LENGTHS)
    states = np.full(25, TRACKED)
    dt = 1 / 30
    wild = _body()
    wild[[J["AnkleLeft"], J["AnkleRight"]], 2] = -0.12
    targets.update(0.0, wild, states, _bases())
    out = [targets.update((k + 1) * dt, _body(), states, _bases()) for k in range(5)]
    for chain in ("leg.L", "leg.R"):
        assert out[-1][chain].target[2] == pytest.approx(0.08, abs=0.005)  # standing: on the floor
