"""IK targets over a whole take at once (vectorised) against frame by frame; T-pose limb lengths."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import ik
from kinect_retarget.core.coords import pose_from_floor
from kinect_retarget.core.simulator import simulate_take
from kinect_retarget.core.skeleton import HAND_CLOSED, HAND_LASSO, INFERRED, TRACKED, Body, Frame, J, Take
from kinect_retarget.io.bvh import bvh_to_take
from tests.conftest import SAMPLES

CHAR = {"arm.L": (0.28, 0.26), "arm.R": (0.28, 0.26), "leg.L": (0.42, 0.40), "leg.R": (0.42, 0.40)}
LENGTH_TOLERANCE_M = 0.015  # a simulated 1.5 s T-pose gives every segment within this of the truth


@pytest.fixture(scope="module")
def mocap():
    return bvh_to_take(SAMPLES / "bvh" / "CMU_13_29.bvh")


def _world(take: Take):
    t, p, s = take.arrays()
    return t, pose_from_floor(take.header.floor).apply(p), s


def _bases(w: np.ndarray) -> dict:
    """A character 0.9× the performer standing where the performer stands: its bases per frame (F, 3)."""
    out = {c: np.nan_to_num(w[:, J[ik.LIMBS[c][0]]]) * 0.9 for c in ik.LIMBS}
    out["pelvis"] = np.nan_to_num(w[:, J["SpineBase"]]) * 0.9
    out["spine"] = np.nan_to_num(w[:, J["SpineShoulder"]]) * 0.9
    return out


def _tpose(mocap: Take, frames: int = 45) -> tuple[Take, dict]:
    """The mocap performer's first-frame body with the arms straight out sideways, held ``frames``
    frames; and its true segment lengths (``ik.SEGMENTS`` keys)."""
    body = mocap.arrays()[1][0].copy()
    for side in ("Left", "Right"):
        chain = [f"Shoulder{side}", f"Elbow{side}", f"Wrist{side}", f"Hand{side}", f"HandTip{side}"]
        out = body[J[chain[0]]] - body[J["SpineShoulder"]]
        out[2] = 0.0
        out /= np.linalg.norm(out)
        lengths = [np.linalg.norm(body[J[b]] - body[J[a]]) for a, b in zip(chain, chain[1:])]
        for a, b, length in zip(chain, chain[1:], lengths):
            body[J[b]] = body[J[a]] + out * length
        body[J[f"Thumb{side}"]] = body[J[f"Hand{side}"]] + (0.0, -0.03, 0.0)
    truth = {k: float(np.linalg.norm(body[J[b]] - body[J[a]])) for k, (a, b) in ik.SEGMENTS.items()}
    states = np.full(25, TRACKED, np.int8)
    held = [Frame(t=i / 30.0, seq=i, bodies=[Body(id="0", positions=body.copy(), states=states.copy())])
            for i in range(frames)]
    return Take(mocap.header, held), truth


def test_a_whole_take_gives_the_targets_of_frame_by_frame_updates(mocap):
    take, _truth = simulate_take(mocap, camera_yaw_deg=20.0, seed=4)
    t, w, s = _world(take)
    s = s.copy()
    s[100:130, J["WristLeft"]] = INFERRED  # a held then gliding arm
    w[200:205, J["KneeRight"]] = np.nan  # a lost leg
    chest = 0.5 * (w[:, J["SpineBase"]] + w[:, J["SpineShoulder"]])
    w[300:340, J["WristLeft"]] = chest[300:340] + (0.0, -0.03, 0.0)  # a hand in the chest: pushed out
    w[300:340, J["ElbowLeft"]] = (0.5 * (w[300:340, J["ShoulderLeft"]] + w[300:340, J["WristLeft"]])
                                  + (0.0, -0.15, 0.0))
    hands = np.zeros((len(t), 2), dtype=int)
    hands[50:80] = (HAND_CLOSED, HAND_LASSO)
    bases = _bases(w)
    spine = (bases["pelvis"], bases["spine"])
    one = ik.IKTargets(CHAR, scale=0.9)
    frames, lifts = [], []
    for f in range(len(t)):
        frames.append(one.update(t[f], w[f], s[f], {k: v[f] for k, v in bases.items()}, hands=tuple(hands[f]),
                                 char_spine=(spine[0][f], spine[1][f])))
        lifts.append(one.root_lift)
    many, many_lifts, curls = ik.IKTargets(CHAR, scale=0.9).update_take(t, w, s, bases, hands=hands, char_spine=spine)
    assert len(many) == len(frames)
    locked = held = 0
    for a, b in zip(frames, many):
        assert a.keys() == b.keys()
        for chain in a:
            np.testing.assert_allclose(b[chain].target, a[chain].target, rtol=0, atol=1e-12)
            if a[chain].pole is not None:
                np.testing.assert_allclose(b[chain].pole, a[chain].pole, rtol=0, atol=1e-12)
            assert (b[chain].locked, b[chain].held, b[chain].influence) == (a[chain].locked, a[chain].held,
                                                                            a[chain].influence)
            locked += a[chain].locked
            held += a[chain].held
    np.testing.assert_allclose(many_lifts, lifts, rtol=0, atol=1e-12)
    radius = 0.11 * 0.9  # IKSettings.torso_radius × scale

    def on_the_capsule(f: int) -> bool:
        axis = spine[1][f] - spine[0][f]
        if "arm.L" not in frames[f] or np.linalg.norm(axis) < 1e-6:
            return False
        off = np.cross(frames[f]["arm.L"].target - spine[0][f], axis)
        return abs(np.linalg.norm(off) / np.linalg.norm(axis) - radius) < 1e-9

    assert sum(on_the_capsule(f) for f in range(300, 340)) > 10  # the torso volume acted in both paths
    assert locked > 50 and held > 10 and np.ptp(lifts) > 0.0  # the state machine did its work
    np.testing.assert_allclose(curls[-1], [one.curl["left"].value, one.curl["right"].value], atol=1e-12)


def test_flat_on_floor_many_matches_one_at_a_time():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(300, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    rot = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                    np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                    np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], axis=1)
    ankles = np.c_[rng.normal(0, 0.3, (300, 2)), rng.uniform(0.0, 0.2, 300)]
    toes = np.array([[0.0, 0.15, -0.05], [0.02, 0.2, -0.07], [0.0, -0.04, -0.06]])
    one = np.stack([ik.flat_on_floor(rot[i], ankles[i], toes, 0.0) for i in range(300)])
    many = ik.flat_on_floor_many(rot, ankles, toes, 0.0)
    np.testing.assert_allclose(many, one, rtol=0, atol=1e-12)
    assert (np.abs(one - rot).max(axis=(1, 2)) > 1e-6).sum() > 50  # many feet were pitched up


def test_vectorised_torso_push_and_reach_limits_match_the_scalar_ones():
    rng = np.random.default_rng(8)
    n = 400
    a = rng.normal(0.0, 0.05, (n, 3)) + (0.0, 0.0, 0.95)
    b = a + (0.0, 0.0, 0.45) + rng.normal(0.0, 0.03, (n, 3))
    points = a + rng.normal(0.0, 0.15, (n, 3)) + (0.0, 0.0, 0.2)
    one = np.stack([ik.push_out_of_capsule(points[i], a[i], b[i], 0.1) for i in range(n)])
    np.testing.assert_allclose(ik.push_out_of_capsules(points, a, b, 0.1), one, rtol=0, atol=1e-12)
    assert (np.abs(one - points).max(-1) > 1e-6).sum() > 50
    base = rng.normal(0.0, 0.1, (n, 3))
    target = base + rng.normal(0.0, 0.2, (n, 3))
    target[:20] = base[:20]  # dead centre
    target[20:40, :2] = base[20:40, :2]  # straight below or above
    for keep_height in (False, True):
        one = np.stack([ik._keep_reachable(base[i], target[i], CHAR["leg.L"], keep_height=keep_height)
                        for i in range(n)])
        many = ik.keep_reachable_many(base, target, CHAR["leg.L"], keep_height=keep_height)
        np.testing.assert_allclose(many, one, rtol=0, atol=1e-12)
        assert (np.abs(one - target).max(-1) > 1e-6).sum() > 50


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_simulated_tpose_calibrates_the_limb_lengths(mocap, seed):
    tpose, truth = _tpose(mocap)
    take, _ = simulate_take(tpose, seed=seed)
    _t, p, s = take.arrays()
    lengths = ik.calibrate_lengths(p, s)
    assert set(lengths) == set(ik.SEGMENTS)
    for name, true in truth.items():
        assert abs(lengths[name] - true) < LENGTH_TOLERANCE_M, (name, lengths[name], true)
    chains = ik.performer_lengths(lengths)
    assert chains["arm.L"] == (lengths["upper_arm_l"], lengths["forearm_l"])
    assert set(chains) == set(ik.CHAIN_SEGMENTS)


def test_segments_not_tracked_in_the_tpose_stay_uncalibrated():
    p = np.zeros((10, 25, 3))
    p[:, J["ElbowLeft"]] = (0.3, 0.0, 0.0)
    s = np.full((10, 25), TRACKED, np.int8)
    s[:, J["ElbowLeft"]] = INFERRED
    lengths = ik.calibrate_lengths(p, s)
    assert "upper_arm_l" not in lengths and "forearm_l" not in lengths and "upper_arm_r" in lengths
    assert "arm.L" not in ik.performer_lengths(lengths)


def _elbow_noise_take(rng: np.random.Generator, frames: int = 120):
    """An arm reaching out and back (truth), then the same with noise on the elbow only."""
    t = np.arange(frames) / 30.0
    bend = np.radians(20.0 + 50.0 * (1 + np.sin(2 * np.pi * t / 2.0)) / 2)
    shoulder = np.array([0.2, 0.0, 1.45])
    upper, fore = 0.29, 0.26
    p = np.zeros((frames, 25, 3))
    p[:, J["ShoulderLeft"]] = shoulder
    p[:, J["ElbowLeft"]] = shoulder + np.c_[upper * np.ones(frames), np.zeros(frames), np.zeros(frames)]
    p[:, J["WristLeft"]] = p[:, J["ElbowLeft"]] + fore * np.c_[np.cos(bend), -np.sin(bend), np.zeros(frames)]
    noisy = p.copy()
    noisy[:, J["ElbowLeft"]] += rng.normal(0.0, 0.015, (frames, 3))
    return t, p, noisy, (upper, fore)


def test_calibrated_lengths_keep_the_reach_steady_under_elbow_noise():
    """The case calibration is for: a noisy elbow lengthens the measured segments and shrinks the reach."""
    t, clean, noisy, lengths = _elbow_noise_take(np.random.default_rng(5))
    s = np.full(clean.shape[:2], TRACKED, np.int8)
    bases = {"arm.L": np.tile([0.15, 0.0, 1.3], (len(t), 1))}

    def reach(p, calibrated):
        settings = ik.IKSettings(reach_from_calibration=calibrated)
        raw = ik.IKTargets(CHAR, settings, performer_lengths={"arm.L": lengths}).raw_targets(p, s, bases)
        return np.linalg.norm(raw.limbs["arm.L"][0] - bases["arm.L"], axis=1) / sum(CHAR["arm.L"])

    truth = reach(clean, False)
    measured, calibrated = reach(noisy, False), reach(noisy, True)
    spread = lambda r: float(np.std(np.diff(r - truth)))  # noqa: E731
    assert spread(calibrated) < 0.25 * spread(measured)
    assert np.abs(calibrated - truth).max() < 1e-9  # the wrist and shoulder are exact: so is the reach
    # Without the setting the calibrated lengths are stored but not used.
    assert np.array_equal(reach(noisy, False), measured)


def test_on_the_simulated_kinect_measured_segments_follow_the_true_reach_better(mocap):
    """Why ``reach_from_calibration`` is off by default: the simulated sensor foreshortens limbs (side-on
    collapse) and the measured segments shrink with them, which the calibrated lengths cannot."""
    tpose, truth = _tpose(mocap)
    _t, p, s = simulate_take(tpose, seed=0)[0].arrays()
    performer = ik.performer_lengths(ik.calibrate_lengths(p, s))
    errors = {False: [], True: []}
    for seed, yaw in ((3, 0.0), (4, 20.0), (5, 45.0)):
        take, sim_truth = simulate_take(mocap, seed=seed, camera_yaw_deg=yaw)
        _t, w, s = _world(take)
        bases = _bases(w)
        for calibrated in (False, True):
            targets = ik.IKTargets(CHAR, ik.IKSettings(reach_from_calibration=calibrated), performer_lengths=performer)
            raw = targets.raw_targets(w, s, bases)
            for side, (upper, lower) in (("arm.L", ("upper_arm_l", "forearm_l")),
                                         ("arm.R", ("upper_arm_r", "forearm_r"))):
                target, _pole, valid, _z, _gain = raw.limbs[side]
                ok = valid & targets.raw_targets(w, s, bases).tracked[side]
                r = np.linalg.norm(target - bases[side], axis=1) / sum(CHAR[side])
                tj = sim_truth["joints"]
                true = np.linalg.norm(tj[:, J[ik.LIMBS[side][2]]] - tj[:, J[ik.LIMBS[side][0]]], axis=1)
                true = np.minimum(true / (truth[upper] + truth[lower]), 1.0)
                errors[calibrated].append(np.sqrt(np.mean((r[ok] - true[ok]) ** 2)))
    assert np.mean(errors[False]) < np.mean(errors[True])
