"""Coach mode: body-frame angles, cyclic alignment, repetition counts, scores, hints, reports."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget import coach_report
from kinect_retarget.core import coach
from kinect_retarget.core.skeleton import J
from kinect_retarget.errors import ConfigError, ModelError
from kinect_retarget.evaluation import coach_eval
from kinect_retarget.io.bvh import read_bvh
from tests.conftest import REPO, SAMPLES


@pytest.fixture(scope="module")
def mocap():
    bvh = read_bvh(SAMPLES / "bvh" / "CMU_13_29.bvh")
    truth = coach_eval.truth_take(bvh)
    t, p, _ = truth.arrays()
    return bvh, truth, t, p


@pytest.fixture(scope="module")
def squat_ref(mocap):
    _, _, t, p = mocap
    return coach.make_reference("squat", t, p, *coach_eval.EXERCISES["squat"]["reference"], swaps=False)


def _standing():
    p = np.zeros((25, 3))
    pts = {"SpineBase": (0, 0, 1.0), "SpineMid": (0, 0, 1.25), "SpineShoulder": (0, 0, 1.45), "Neck": (0, 0, 1.5),
           "Head": (0, 0, 1.65), "ShoulderLeft": (0.2, 0, 1.45), "ElbowLeft": (0.2, 0, 1.15),
           "WristLeft": (0.2, 0, 0.9), "HandLeft": (0.2, 0, 0.85), "ShoulderRight": (-0.2, 0, 1.45),
           "ElbowRight": (-0.2, 0, 1.15), "WristRight": (-0.2, 0, 0.9), "HandRight": (-0.2, 0, 0.85),
           "HipLeft": (0.1, 0, 1.0), "KneeLeft": (0.1, 0, 0.55), "AnkleLeft": (0.1, 0, 0.1), "FootLeft": (0.1, -0.1, 0),
           "HipRight": (-0.1, 0, 1.0), "KneeRight": (-0.1, 0, 0.55), "AnkleRight": (-0.1, 0, 0.1),
           "FootRight": (-0.1, -0.1, 0)}
    for k, v in pts.items():
        p[J[k]] = v
    return p


def test_angles_of_known_poses():
    p = _standing()
    a = dict(zip(coach.ANGLES, coach.joint_angles(p)))
    assert abs(a["knee_flexion_left"]) < 1e-6 and abs(a["shoulder_elevation_right"]) < 1e-6
    # Left knee bent 90° (shank backward), right arm straight out to the side, left arm forward.
    p[J["AnkleLeft"]] = p[J["KneeLeft"]] + (0, 0.45, 0)
    p[J["ElbowRight"]] = p[J["ShoulderRight"]] + (-0.3, 0, 0)
    p[J["WristRight"]] = p[J["ShoulderRight"]] + (-0.55, 0, 0)
    p[J["ElbowLeft"]] = p[J["ShoulderLeft"]] + (0, -0.3, 0)
    p[J["WristLeft"]] = p[J["ShoulderLeft"]] + (0, -0.55, 0)
    a = dict(zip(coach.ANGLES, coach.joint_angles(p)))
    assert a["knee_flexion_left"] == pytest.approx(90, abs=1e-6)
    assert a["shoulder_elevation_right"] == pytest.approx(90, abs=1e-6)
    assert a["shoulder_outward_right"] == pytest.approx(90, abs=1e-6)
    assert a["shoulder_forward_left"] == pytest.approx(90, abs=1e-6)


def test_angles_do_not_depend_on_where_the_body_stands_or_faces(mocap, rng):
    _, _, _, p = mocap
    frames = p[::200]
    a = np.radians(rng.uniform(-180, 180))
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = frames @ rot.T + np.array([1.5, -2.0, 0.0])
    assert np.allclose(coach.joint_angles(frames), coach.joint_angles(moved), atol=1e-9)


@pytest.mark.parametrize("name", ["squat", "kick"])
def test_repetitions_counted_exactly_on_the_committed_takes(mocap, name):
    _, truth, t0, p0 = mocap
    ex = coach_eval.EXERCISES[name]
    ref = coach.make_reference(name, t0, p0, *ex["reference"], swaps=False)
    t, p, s = coach_eval.seen_by_kinect(truth, 30.0, 7)
    assert len(coach_eval._score(ref, t, p, s, ex["performance"])) == ex["repetitions"]
    sel = (t >= ex["performance"][0]) & (t <= ex["performance"][1])
    online = coach.OnlineCoach(ref)
    for ti, pi, si in zip(t[sel], p[sel], s[sel]):
        online.push(ti, pi, si)
    assert online.repetitions == ex["repetitions"]


@pytest.mark.parametrize("speed", [0.7, 1.5])
def test_slower_or_faster_performer_still_aligns(mocap, squat_ref, speed):
    _, truth, _, _ = mocap
    t, p, s = coach_eval.seen_by_kinect(truth, 0.0, 3)
    sel = (t >= 31.5) & (t <= 38.2)
    ts, a, c = coach.angle_series(t[sel] / speed, p[sel], s[sel], squat_ref.fps)
    reps = coach.score_repetitions(squat_ref, ts, a, c)
    assert len(reps) == 2
    assert min(r.score for r in reps) > 60


def test_shallow_squat_scores_worse_and_says_bend_more(mocap, squat_ref):
    bvh, truth, _, _ = mocap
    shallow = coach_eval.truth_take(coach_eval.scaled_motion(bvh, coach_eval.EXERCISES["squat"]["wrong"][2]["joints"],
                                                             0.5, 31.5, 38.2, root_height=True))
    good, bad = [], []
    for take, out in ((truth, good), (shallow, bad)):
        out += coach_eval._score(squat_ref, *coach_eval.seen_by_kinect(take, 30.0, 5), (31.5, 38.2))
    assert len(bad) == 2
    assert max(r.score for r in bad) + 10 < min(r.score for r in good)
    assert all(("knee" in r.hint or "hip" in r.hint) and "bend more" in r.hint for r in bad)


def test_squat_scores_the_same_from_any_camera_angle(mocap, squat_ref):
    _, truth, _, _ = mocap
    means = []
    for yaw in (0.0, 30.0, 60.0):
        reps = coach_eval._score(squat_ref, *coach_eval.seen_by_kinect(truth, yaw, 9), (31.5, 38.2))
        means.append(np.mean([r.score for r in reps]))
    assert max(means) - min(means) <= 5.0


def test_reference_files_round_trip_and_refuse_garbage(tmp_path, squat_ref):
    path = squat_ref.save(tmp_path / "ref.npz")
    back = coach.Reference.load(path)
    assert np.allclose(back.angles, squat_ref.angles) and back.name == "squat"
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 definitely not a reference")
    with pytest.raises(ModelError):
        coach.Reference.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", format=np.array("something"), version=np.array(1))
    with pytest.raises(ModelError):
        coach.Reference.load(tmp_path / "other.npz")
    with pytest.raises(ConfigError):
        coach_report.load_reference("no-such-exercise")


def test_seated_reference_ignores_the_legs(squat_ref):
    seated = coach.Reference(squat_ref.name, squat_ref.times, squat_ref.angles, seated=True)
    w = dict(zip(coach.ANGLES, seated.weights))
    assert w["knee_flexion_left"] == 0 and w["hip_flexion_right"] == 0
    assert np.isclose(seated.weights.sum(), 1.0)


def test_score_cli_json_and_session_report(tmp_path):
    take = tmp_path / "perf.krec"
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "convert", str(SAMPLES / "bvh" / "CMU_13_29.bvh"),
                        str(take), "--simulate", "--camera-yaw", "20", "--seed", "2"], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "score.json"
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "score", str(take), "--reference", "squat",
                        "--json", str(out), "--report", str(tmp_path / "sessions")], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert 0 <= data["overall"] <= 100
    assert data["repetitions"] and {"score", "start", "end", "parts"} <= set(data["repetitions"][0])
    assert set(data["parts"]["left knee"]) >= {"score", "hint"}
    sessions = coach_report.list_sessions(tmp_path / "sessions")
    assert len(sessions) == 1
    html = (sessions[0] / "report.html").read_text()
    assert "<svg" in html and "squat" in html
    assert (sessions[0] / "repetitions.csv").read_text().count("\n") == len(data["repetitions"]) + 1
    coach_report.delete_session(sessions[0])
    assert coach_report.list_sessions(tmp_path / "sessions") == []
    with pytest.raises(ConfigError):
        coach_report.delete_session(tmp_path)
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "score", str(take), "--reference", "nope"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "bundled exercise" in r.stderr


# ---------------------------------------------------------------- view-robust angles, confidence, range of motion


@pytest.fixture(scope="module")
def twist(mocap):
    bvh, truth, t0, p0 = mocap
    ex = coach_eval.EXERCISES["twist"]
    ref = coach.make_reference("twist", t0, p0, *ex["reference"], swaps=False)
    _label, _kind, opts = ex["wrong"]
    short = coach_eval.truth_take(coach_eval.scaled_motion(bvh, opts["joints"], opts["factor"], *ex["performance"],
                                                           root_rotation=True))
    return ref, ex["performance"], short


def test_trunk_rotation_follows_the_truth_through_side_on(mocap, twist):
    """Seen from in front, the twist's chest turns past side-on: the shoulder line itself is lost there,
    the turning filter's chest − pelvis yaw is not."""
    _, truth, t0, p0 = mocap
    _ref, (lo, hi), _ = twist
    t, p, s = coach_eval.seen_by_kinect(truth, 0.0, 4)
    rel, st, pelvis, chest = coach.body_yaws(t, p, s)
    sel = (t >= lo) & (t <= hi) & np.isfinite(p[:, 0, 0])
    k = coach.ANGLES.index("trunk_rotation")
    true = coach.joint_angles(np.stack([p0[np.argmin(np.abs(t0 - ti))] for ti in t[sel]]))[:, k]
    robust = coach.joint_angles(rel[sel], pelvis[sel], chest[sel])[:, k]
    lines = coach.joint_angles(rel[sel])[:, k]  # the sensor's own shoulder and hip lines
    # Most frames follow the truth; a depth-mirror slip of the filter for a few frames near side-on remains.
    assert np.median(np.abs(robust - true)) < 5.0 and np.mean(np.abs(robust - true) < 20.0) > 0.9
    assert np.abs(lines - true).max() > 60.0


def test_twist_cut_short_scores_worse_and_says_rotate_further(twist, mocap):
    _, truth, _, _ = mocap
    ref, stretch, short = twist
    good = coach_eval._score(ref, *coach_eval.seen_by_kinect(truth, 0.0, 6), stretch)
    bad = coach_eval._score(ref, *coach_eval.seen_by_kinect(short, 0.0, 6), stretch)
    assert len(good) == len(bad) == 1
    assert bad[0].parts["trunk"] + 30 < good[0].parts["trunk"]
    assert bad[0].score + 5 < good[0].score
    assert bad[0].hint == "trunk: rotate further"
    # The therapist's readout: the rotation reached, by the same view-robust measure.
    lo, hi = good[0].rom["trunk_rotation"]
    assert hi - lo > 70 and np.ptp(bad[0].rom["trunk_rotation"]) < 0.7 * (hi - lo)


@pytest.fixture(scope="module")
def three_views(mocap):
    """The whole mocap seen by the simulated Kinect from 0°, 30° and 60°, seeds 3–5: ``angle_series`` with pose."""
    _, truth, _, _ = mocap
    return {(yaw, seed): coach.angle_series(*coach_eval.seen_by_kinect(truth, yaw, seed), with_pose=True)
            for yaw in coach_eval.VIEWS for seed in (3, 4, 5)}


@pytest.mark.parametrize("name", ["twist", "toe_touch"])
def test_turning_exercises_score_the_same_from_any_camera_angle(mocap, three_views, name):
    """The exercises that turn the body side-on (twist) or hide one arm (toe touch) from the front."""
    _, _, t0, p0 = mocap
    ex = coach_eval.EXERCISES[name]
    ref = coach.make_reference(name, t0, p0, *ex["reference"], swaps=False)
    means = [np.mean([r.score for seed in (3, 4, 5)
                      for r in coach_eval._score_series(ref, three_views[yaw, seed], ex["performance"])])
             for yaw in coach_eval.VIEWS]
    assert max(means) - min(means) <= 5.0


def test_camera_visibility_of_a_body_turned_away():
    p = _standing() + (0.0, 3.0, 0.0)  # 3 m in front of the camera, facing it
    joints, chest = coach.camera_visibility(p, 0.0, 0.0)
    assert np.allclose(joints, 1.0) and chest == pytest.approx(1.0)
    # Turned 60° to its left: the left side is the far one, seen at cos 60°.
    joints, chest = coach.camera_visibility(p, 60.0, 60.0)
    assert chest == pytest.approx(0.5)
    for name in ("ShoulderLeft", "WristLeft", "KneeLeft", "FootLeft"):
        assert joints[J[name]] == pytest.approx(0.5), name
    for name in ("ShoulderRight", "WristRight", "KneeRight", "SpineBase", "Head"):
        assert joints[J[name]] == pytest.approx(1.0), name
    joints, _ = coach.camera_visibility(p, -60.0, 60.0)  # pelvis turned the other way: the right leg is far
    assert joints[J["KneeRight"]] == pytest.approx(0.5) and joints[J["KneeLeft"]] == pytest.approx(1.0)
    # A yaw that reads facing while the lines show half their frontal separation: the separation wins.
    assert coach.frontal_across_image(np.stack([p, p])) == pytest.approx((0.4, 0.2))
    joints, chest = coach.camera_visibility(p, 5.0, 5.0, frontal=(0.8, 0.4))  # turned a little left
    assert chest == pytest.approx(0.5) and joints[J["ElbowLeft"]] == pytest.approx(0.5)
    assert joints[J["ElbowRight"]] == pytest.approx(1.0) and joints[J["AnkleLeft"]] == pytest.approx(0.5)


def test_a_part_the_camera_did_not_see_is_not_scored(squat_ref, tmp_path):
    user = np.concatenate([squat_ref.angles, squat_ref.angles])
    conf = np.ones_like(user)
    conf[:, coach.ANGLES.index("knee_flexion_left")] = coach.INFERRED_WEIGHT  # inferred throughout
    times = np.arange(len(user)) / squat_ref.fps
    reps = coach.score_repetitions(squat_ref, times, user, conf)
    assert len(reps) == 2
    assert all(r.parts["left knee"] is None and r.rom["knee_flexion_left"] is None for r in reps)
    assert all(r.parts["right knee"] > 95 and not r.hint.startswith("left knee") for r in reps)
    summary = coach.session_summary(squat_ref, reps)
    assert summary["parts"]["left knee"]["score"] is None
    path = coach_report.write_csv(tmp_path / "reps.csv", summary)
    header, first = path.read_text().splitlines()[:2]
    assert first.split(",")[header.split(",").index("left knee score")] == ""


def test_a_repetition_that_stops_short_loses_its_range_of_motion(squat_ref):
    rest = np.median(squat_ref.angles, axis=0)
    half = rest + 0.5 * (squat_ref.angles - rest)  # the same shape, half as far
    dev = coach.angle_deviations(squat_ref, half, np.arange(squat_ref.length))
    assert np.allclose(dev.range, -0.25 * squat_ref.ranges)
    knee = coach.ANGLES.index("knee_flexion_left")
    assert dev.deviation[knee] == pytest.approx(0.25 * squat_ref.ranges[knee])
    assert dev.deviation[knee] > dev.shape[knee]  # the range says more than the shape
    idx = np.arange(squat_ref.length)
    parts, _devs, _overall = coach.part_scores(squat_ref, half, idx)
    assert coach.hint_for(squat_ref, half, idx, parts).endswith(("bend more", "bend more at the hip"))


def test_bundled_references_are_what_tools_make_references_makes(mocap):
    """The bundled CMU references follow the current angle definitions (else: python tools/make_references.py)."""
    _, _, t, p = mocap
    bundled = coach_report.bundled_references()
    assert {"squat", "twist", "toe_touch", "kick", "keraal_ctk", "keraal_elk", "keraal_rtk"} <= set(bundled)
    for name, ex in coach_eval.EXERCISES.items():
        made = coach.make_reference(name, t, p, *ex["reference"], swaps=False)
        loaded = coach.Reference.load(bundled[name])
        assert loaded.angles.shape == made.angles.shape and np.allclose(loaded.angles, made.angles, atol=1e-9), name
    for name in ("keraal_ctk", "keraal_elk", "keraal_rtk"):
        assert coach.Reference.load(bundled[name]).length > 40
