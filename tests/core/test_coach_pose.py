"""Coach mode's pose term: the symmetric DTW, the pose deviation, references that carry a pose, real UI-PRMD."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.core import coach
from kinect_retarget.errors import ModelError
from tests.conftest import REPO, SHARED_DATA, needs_shared

UIPRMD = SHARED_DATA / "ui_prmd"


def _naive_dtw(cost: np.ndarray) -> float:
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            acc[i, j] = cost[i - 1, j - 1] + min(acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1])
    return acc[n, m] / (n + m)


def test_vectorised_dtw_matches_the_textbook_recursion_and_its_path_is_a_warping():
    rng = np.random.default_rng(4)
    for n, m in ((1, 1), (1, 6), (7, 1), (9, 13), (20, 11)):
        cost = rng.random((n, m))
        distance, path = coach.dtw(cost)
        assert distance == pytest.approx(_naive_dtw(cost))
        assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (n - 1, m - 1)
        steps = np.diff(path, axis=0)
        assert ((steps >= 0) & (steps <= 1)).all() and (steps.sum(1) >= 1).all()
        assert cost[path[:, 0], path[:, 1]].sum() / (n + m) == pytest.approx(distance)


def _reference_with_pose(rng) -> coach.Reference:
    """A repetition: the right arm raised sideways and lowered, everything else still (pose from the pelvis)."""
    n = 40
    phase = np.sin(np.linspace(0, np.pi, n))
    rest = np.zeros((len(coach.POSE_JOINTS), 3))
    for k, name in enumerate(coach.POSE_JOINTS):
        side = 0.2 if "Left" in name else -0.2 if "Right" in name else 0.0
        height = {"Spine": 0.25, "Neck": 0.5, "Head": 0.65, "Shoulder": 0.45, "Elbow": 0.15, "Wrist": -0.1,
                  "Hip": 0.0, "Knee": -0.45, "Ankle": -0.9, "Foot": -1.0}
        key = next(h for h in height if name.startswith(h))
        rest[k] = (side if not name.startswith(("Hip", "Knee", "Ankle", "Foot")) else side / 2, 0.0, height[key])
    pose = np.repeat(rest[None], n, axis=0)
    for name, length in (("ElbowRight", 0.3), ("WristRight", 0.55)):
        k = coach.POSE_JOINTS.index(name)
        a = phase * np.pi / 2  # arm from hanging to horizontal
        pose[:, k] = rest[coach.POSE_JOINTS.index("ShoulderRight")] + np.stack(
            [-length * np.sin(a), np.zeros(n), -length * np.cos(a)], -1)
    angles = rng.normal(0, 1, (n, len(coach.ANGLES))) + phase[:, None] * 40 * (np.arange(len(coach.ANGLES)) == 7)
    return coach.Reference("raise", np.arange(n) / 15.0, angles, pose=pose + rng.normal(0, 0.002, pose.shape))


def test_pose_deviation_ignores_where_the_body_faces_and_grows_with_a_wrong_limb():
    rng = np.random.default_rng(1)
    ref = _reference_with_pose(rng)
    same = coach.pose_deviation(ref, ref.pose)
    assert same.value == pytest.approx(0.0, abs=1e-9)
    th = np.radians(40.0)  # the whole repetition turned about the vertical: the camera stood elsewhere
    turn = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    turned = coach.pose_deviation(ref, ref.pose @ turn.T)
    assert turned.value < 0.02
    # The left lower leg pulled back throughout (joints the exercise holds still): they differ most.
    bent = ref.pose.copy()
    for name in ("AnkleLeft", "FootLeft"):
        bent[:, coach.POSE_JOINTS.index(name), 1] -= 0.3
    wrong = coach.pose_deviation(ref, bent)
    assert wrong.value > 0.3 + turned.value
    assert coach.POSE_JOINTS[int(np.argmax(wrong.joints))] in ("AnkleLeft", "FootLeft")
    slow = coach.pose_deviation(ref, np.repeat(bent, 2, axis=0))  # the same, twice as slow: it costs more
    assert slow.value > 1.2 * wrong.value
    assert 100 * np.exp(-wrong.value / coach.POSE_SCALE) + 20 < 100 * np.exp(-turned.value / coach.POSE_SCALE)


def test_a_camera_sized_error_counts_little_and_a_wrong_limb_nearly_fully():
    """Every joint moved up by d: the path's cost per joint is √(d² + e²) − e (e the camera's error)."""
    ref = _reference_with_pose(np.random.default_rng(2))
    e = coach.POSE_JOINT_ERROR_M
    for d in (0.01, 0.3):
        dev = coach.pose_deviation(ref, ref.pose + (0.0, 0.0, d))
        assert np.allclose(dev.joints, d, atol=0.005)  # the joints' own distances stay in metres
        path_cost = dev.distance * 2 * len(ref.pose) / len(dev.path)  # the mean cost of a path step
        assert path_cost == pytest.approx(np.sqrt(d ** 2 + e ** 2) - e, rel=0.1)
    small = coach.pose_deviation(ref, ref.pose + (0.0, 0.0, 0.01))
    assert small.distance < 0.15 * 0.01  # 1 cm, within the camera's error, costs an eighth of its size


def test_a_reference_keeps_its_pose_through_a_file_and_a_bad_pose_is_refused(tmp_path):
    ref = _reference_with_pose(np.random.default_rng(2))
    back = coach.Reference.load(ref.save(tmp_path / "r.npz"))
    assert back.pose is not None and np.allclose(back.pose, ref.pose)
    assert np.allclose(back.pose_motion, ref.pose_motion)
    with np.load(tmp_path / "r.npz") as z:
        d = {k: z[k] for k in z.files}
    d["pose"] = d["pose"][:, :5]
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(ModelError, match="pose"):
        coach.Reference.load(tmp_path / "bad.npz")


def _score(path, reference, out) -> dict:
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "score", str(path), "--reference", str(reference),
                        "--json", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(out.read_text())


@needs_shared
@pytest.mark.skipif(not (UIPRMD / "kinect_pos").is_dir(), reason="UI-PRMD is not in ../shared/data")
def test_the_hint_check_takes_the_exercised_side_from_the_subjects_correct_take():
    """s07 abducts the left arm (in the sensor's labels), s01 the right one."""
    from kinect_retarget import coach_report
    from kinect_retarget.evaluation import coach_uiprmd
    from kinect_retarget.io import read_take
    from kinect_retarget.io.manifest import world_arrays

    for subject, side in ((1, "right"), (7, "left")):
        take = read_take(coach_uiprmd.episode_path(UIPRMD, 7, subject, 1, False))
        t, p, s = world_arrays(take)
        ref = coach.make_reference("m07", t, p, states=s, swaps=coach_report.sensor_flags(take)["swaps"])
        assert coach_uiprmd.exercised_parts(ref, "arm") == (f"{side} shoulder", f"{side} elbow")


@needs_shared
@pytest.mark.skipif(not (UIPRMD / "kinect_pos").is_dir(), reason="UI-PRMD is not in ../shared/data")
def test_score_reads_real_uiprmd_takes_and_ranks_an_incorrect_abduction_below_a_correct_one(tmp_path):
    """A tuning subject (s01) of shoulder abduction: either file of a pair, the reference given by its angles file."""
    ref = UIPRMD / "kinect_ang" / "m07_s01_e01_angles.txt.gz"
    good = _score(UIPRMD / "kinect_pos" / "m07_s01_e02_positions.txt.gz", ref, tmp_path / "good.json")
    bad = _score(UIPRMD / "kinect_ang_inc" / "m07_s01_e01_angles_inc.txt.gz", ref, tmp_path / "bad.json")
    assert len(good["repetitions"]) == len(bad["repetitions"]) == 1
    assert bad["overall"] + 3 < good["overall"]
    assert good["repetitions"][0]["score"] == pytest.approx(good["overall"])
    assert bad["hint"].split(":")[0] in coach.PARTS
