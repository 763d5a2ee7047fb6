"""The learned coach model (core/coach_model.py): trained on synthetic people, saved, loaded, used by ``score``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.core import coach, coach_model
from kinect_retarget.errors import ModelError
from tests.conftest import REPO
from tests.core.test_coach_pose import _reference_with_pose
from tools.make_uiprmd_sample import tables, write_pair


def _joint(name: str) -> int:
    return coach.POSE_JOINTS.index(name)


def _people(rng, n_people: int = 4, reps: int = 6):
    """Each person's reference (the arm raise) and correct repetitions: the raised wrist and elbow stray by
    several centimetres from one repetition to the next, the trunk and legs by a few millimetres."""
    examples, refs = [], []
    for _ in range(n_people):
        ref = _reference_with_pose(rng)
        refs.append(ref)
        for _ in range(reps):
            pose = ref.pose + rng.normal(0, 0.003, ref.pose.shape)
            for name in ("ElbowRight", "WristRight"):
                pose[:, _joint(name)] += rng.normal(0, 0.06, 3)
            examples.append((ref, pose, None))
    return refs, examples


def _shifted(ref: coach.Reference, name: str, by: float) -> np.ndarray:
    pose = ref.pose.copy()
    pose[:, _joint(name), 2] += by  # up: it does not turn the pose about the vertical
    return pose


def test_a_learned_model_weighs_a_joint_by_how_much_correct_repetitions_move_it():
    rng = np.random.default_rng(7)
    refs, examples = _people(rng)
    model = coach_model.fit_exercise("raise", examples)
    assert model.sigma.shape == (coach_model.PHASES, len(coach.POSE_JOINTS))
    # The training people's median correct repetition scores MEDIAN_SCORE.
    scores = [100 * np.exp(-model.deviation(ref, pose).value) for ref, pose, _ in examples]
    assert np.median(scores) == pytest.approx(coach_model.MEDIAN_SCORE, abs=0.5)
    # A new person: the same 8 cm off on the head (which correct repetitions hold still) and on the right
    # wrist (which they move a lot). Without the model both cost about the same; with it the head far more.
    ref = _reference_with_pose(rng)
    head, wrist = _shifted(ref, "Head", 0.08), _shifted(ref, "WristRight", 0.08)
    plain = coach.pose_deviation(ref, head).value, coach.pose_deviation(ref, wrist).value
    assert plain[0] == pytest.approx(plain[1], rel=0.2)
    learned = model.deviation(ref, head).value, model.deviation(ref, wrist).value
    assert learned[0] / learned[1] > 1.25 * plain[0] / plain[1]
    # Left and right twins share a spread: the left wrist strays as the right one did in training.
    assert np.allclose(model.sigma[:, _joint("WristLeft")], model.sigma[:, _joint("WristRight")])
    # The model changes only the overall score: parts, hint, repetitions are the angles' as before.
    ts, idx = ref.times, np.arange(ref.length)
    with_model = coach._rep_score(ref, ts, ref.angles, idx, None, head, None, model)
    without = coach._rep_score(ref, ts, ref.angles, idx, None, head, None)
    assert with_model.parts == without.parts and with_model.hint == without.hint
    assert with_model.score < without.score
    assert without.score == pytest.approx(100 * np.exp(-plain[0] / coach.POSE_SCALE))


def test_a_model_survives_its_file_and_a_malformed_one_is_refused_in_one_line(tmp_path):
    rng = np.random.default_rng(3)
    _, examples = _people(rng, 3, 4)
    model = coach_model.CoachModel({"raise": coach_model.fit_exercise("raise", examples),
                                    "m04": coach_model.fit_exercise("m04", examples[:5])})
    back = coach_model.CoachModel.load(model.save(tmp_path / "model.npz"))
    assert list(back.exercises) == ["raise", "m04"]
    ref, pose, _ = examples[0]
    for name in back.exercises:
        assert back.exercises[name].deviation(ref, pose).value == pytest.approx(
            model.exercises[name].deviation(ref, pose).value, rel=1e-12)
    assert back.select(None, "m04_s06_e01").name == "m04"
    assert back.select("raise", "m04_s06_e01").name == "raise"
    with pytest.raises(ModelError, match="--exercise"):
        back.select(None, "squat")
    with np.load(tmp_path / "model.npz") as z:
        good = {k: z[k] for k in z.files}
    (tmp_path / "text.npz").write_text("not a zip")
    bad = {"text.npz": None,
           "shape.npz": {**good, "sigma": good["sigma"][:, :5]},
           "negative.npz": {**good, "sigma": -good["sigma"]},
           "version.npz": {**good, "version": np.array(99)},
           "other.npz": {**good, "format": np.array("kinect_retarget.coach_reference")},
           "lacks.npz": {k: v for k, v in good.items() if k != "scales"}}
    for name, arrays in bad.items():
        if arrays is not None:
            np.savez(tmp_path / name, **arrays)
        with pytest.raises(ModelError) as err:
            coach_model.CoachModel.load(tmp_path / name)
        assert "\n" not in str(err.value) and name in str(err.value)
    with pytest.raises(ModelError, match="at least two"):
        coach_model.fit_exercise("raise", examples[:1])


def _fake_uiprmd(root, subjects=(1, 2, 3)):
    """A UI-PRMD folder of a synthetic knee bend (movement m00): people of different sizes, correct
    repetitions of slightly different depth and length, incorrect ones leaning the trunk to the side."""
    rng = np.random.default_rng(11)
    for folder in ("kinect_pos", "kinect_ang", "kinect_pos_inc", "kinect_ang_inc"):
        (root / folder).mkdir(parents=True)
    for s in subjects:
        size = 0.9 + 0.1 * s
        for e in range(1, 11):
            pos, ang = tables(int(rng.integers(40, 50)), depth=rng.uniform(0.9, 1.1), size=size)
            write_pair(root / "kinect_pos" / f"m00_s{s:02d}_e{e:02d}", pos, ang, suffix=".txt.gz")
            (root / "kinect_pos" / f"m00_s{s:02d}_e{e:02d}_angles.txt.gz").rename(
                root / "kinect_ang" / f"m00_s{s:02d}_e{e:02d}_angles.txt.gz")
        pos, ang = tables(45, lean_deg=25.0, size=size)
        write_pair(root / "kinect_pos_inc" / f"m00_s{s:02d}_e01", pos, ang, suffix="_inc.txt.gz")
        (root / "kinect_pos_inc" / f"m00_s{s:02d}_e01_angles_inc.txt.gz").rename(
            root / "kinect_ang_inc" / f"m00_s{s:02d}_e01_angles_inc.txt.gz")


def _cli(*args, ok=True):
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", *map(str, args)], cwd=REPO, capture_output=True,
                       text=True, timeout=300)
    assert (r.returncode == 0) == ok, r.stderr
    return r


def test_coach_model_train_then_score_with_and_without_it(tmp_path):
    data = tmp_path / "ui_prmd"
    _fake_uiprmd(data)
    model_path = tmp_path / "model.npz"
    out = _cli("coach-model", "train", "--data", data, "--subjects", "1-2", "--movements", "0", "--out", model_path)
    assert "m00" in out.stdout
    model = coach_model.CoachModel.load(model_path)
    assert list(model.exercises) == ["m00"]
    ref = data / "kinect_ang" / "m00_s03_e01_angles.txt.gz"  # a person the model was not trained on
    scores = {}
    for key, take in (("good", data / "kinect_pos" / "m00_s03_e02_positions.txt.gz"),
                      ("bad", data / "kinect_pos_inc" / "m00_s03_e01_positions_inc.txt.gz")):
        for with_model in (False, True):
            js = tmp_path / f"{key}{with_model}.json"
            model_args = ("--coach-model", model_path) if with_model else ()
            _cli("score", take, "--reference", ref, "--json", js, *model_args)
            scores[key, with_model] = json.loads(js.read_text())
    # Absent model: the shipped score, as before (overall = 100·exp(−pose deviation)); no model named.
    assert "coach_model" not in scores["good", False]
    assert scores["good", True]["coach_model"] == "m00"
    for key in ("good", "bad"):
        assert scores[key, True]["overall"] != pytest.approx(scores[key, False]["overall"], abs=0.01)
        assert scores[key, True]["parts"] == scores[key, False]["parts"]
    assert scores["bad", True]["overall"] + 10 < scores["good", True]["overall"]
    # A malformed model file: one line, exit 2, and --exercise without a model is a usage error.
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 truncated")
    take = data / "kinect_pos" / "m00_s03_e02_positions.txt.gz"
    for command in (("score", take, "--reference", ref, "--coach-model", tmp_path / "bad.npz"),
                    ("score", take, "--reference", ref, "--exercise", "m00"),
                    ("eval", "all", "--out", tmp_path / "eval", "--sections", "coach", "--coach-model",
                     tmp_path / "bad.npz")):  # refused before any section runs
        r = _cli(*command, ok=False)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "eval" / "coach.json").exists()
