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
    return coach.make_reference("squat", t, p, *coach_eval.EXERCISES["squat"]["reference"])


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
    ref = coach.make_reference(name, t0, p0, *ex["reference"])
    t, p = coach_eval.seen_by_kinect(truth, 30.0, 7)
    sel = (t >= ex["performance"][0]) & (t <= ex["performance"][1])
    ts, a = coach.angle_series(t[sel], p[sel], ref.fps)
    assert len(coach.score_repetitions(ref, ts, a)) == ex["repetitions"]
    online = coach.OnlineCoach(ref)
    for ti, pi in zip(t[sel], p[sel]):
        online.push(ti, pi)
    assert online.repetitions == ex["repetitions"]


@pytest.mark.parametrize("speed", [0.7, 1.5])
def test_slower_or_faster_performer_still_aligns(mocap, squat_ref, speed):
    _, truth, _, _ = mocap
    t, p = coach_eval.seen_by_kinect(truth, 0.0, 3)
    sel = (t >= 31.5) & (t <= 38.2)
    ts, a = coach.angle_series(t[sel] / speed, p[sel], squat_ref.fps)
    reps = coach.score_repetitions(squat_ref, ts, a)
    assert len(reps) == 2
    assert min(r.score for r in reps) > 60


def test_shallow_squat_scores_worse_and_says_bend_more(mocap, squat_ref):
    bvh, truth, _, _ = mocap
    shallow = coach_eval.truth_take(coach_eval.scaled_motion(bvh, coach_eval.EXERCISES["squat"]["wrong"][2]["joints"],
                                                             0.5, 31.5, 38.2, root_height=True))
    good, bad = [], []
    for take, out in ((truth, good), (shallow, bad)):
        t, p = coach_eval.seen_by_kinect(take, 30.0, 5)
        out += coach_eval._score(squat_ref, t, p, (31.5, 38.2))
    assert len(bad) == 2
    assert max(r.score for r in bad) + 10 < min(r.score for r in good)
    assert all(("knee" in r.hint or "hip" in r.hint) and "bend more" in r.hint for r in bad)


def test_squat_scores_the_same_from_any_camera_angle(mocap, squat_ref):
    _, truth, _, _ = mocap
    means = []
    for yaw in (0.0, 30.0, 60.0):
        t, p = coach_eval.seen_by_kinect(truth, yaw, 9)
        means.append(np.mean([r.score for r in coach_eval._score(squat_ref, t, p, (31.5, 38.2))]))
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
