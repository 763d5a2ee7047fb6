"""The action classifier: features, the numpy SVM, model files, splits and online recognition."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.cli.classify import cross_validate, fold_of, subject_fold_of
from kinect_retarget.core import actions
from kinect_retarget.core.skeleton import J, canonical_from_joint_set
from kinect_retarget.errors import ConfigError, ModelError
from kinect_retarget.io.manifest import build_dataset, read_manifest, world_arrays
from tests.conftest import REPO, SAMPLES, SHARED_DATA, needs_shared

MANIFEST = SAMPLES / "actions" / "manifest.json"
BUNDLED = REPO / "kinect_retarget" / "models" / "actions_default.npz"


@pytest.fixture(scope="module")
def dataset():
    return build_dataset(read_manifest(MANIFEST))


@pytest.fixture(scope="module")
def model(dataset):
    return actions.train(dataset.features, dataset.labels)


def _rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_numpy_svm_matches_scikit_learn(rng):
    from sklearn.svm import SVC

    x = rng.normal(size=(120, 6))
    y = np.array(["a", "b", "c", "d"])[rng.integers(0, 4, 120)]
    x[y == "b"] += 1.5
    x[y == "c", 0] -= 2.0
    svc = SVC(kernel="rbf", C=3.0, gamma="scale", decision_function_shape="ovo").fit(x, y)
    m = actions.ActionModel(classes=svc.classes_, mean=np.zeros(6), scale=np.ones(6),
                            support_vectors=svc.support_vectors_, dual_coef=svc.dual_coef_,
                            intercept=svc.intercept_, n_support=svc.n_support_, gamma=svc._gamma,
                            train_features=x, train_labels=np.searchsorted(svc.classes_, y),
                            novelty_radius=np.ones(4))
    probe = rng.normal(size=(40, 6)) * 1.5
    assert np.allclose(m.decision_ovo(probe), svc.decision_function(probe), atol=1e-8)
    labels, _, _ = m.predict(probe, reject=False)
    assert labels == list(svc.predict(probe))


def test_two_class_model_predicts_as_scikit_learn(rng):
    """Two classes: scikit-learn flips the sign of the one decision; the numpy model must not."""
    from sklearn.svm import SVC

    x = rng.normal(size=(60, 4))
    y = np.array(["a", "b"])[rng.integers(0, 2, 60)]
    x[y == "b"] += 2.0
    m = actions.train(x, y, gamma_factor=1.0)
    svc = SVC(kernel="rbf", C=10.0, gamma=m.gamma, decision_function_shape="ovo").fit((x - m.mean) / m.scale, y)
    probe = rng.normal(size=(30, 4)) * 2.0 + 1.0
    labels, _, _ = m.predict(probe, reject=False)
    assert labels == list(svc.predict((probe - m.mean) / m.scale))
    assert set(labels) == {"a", "b"}


def test_features_ignore_position_facing_and_size(dataset):
    t, p, _s = world_arrays(_cmu_take(), 0)
    sel = slice(300, 346)  # 1.5 s of jumping jacks at 30 fps
    base = actions.window_features(t[sel], p[sel])
    moved = (p[sel] * 1.3) @ _rot_z(70).T + np.array([2.0, -1.0, 0.0])
    other = actions.window_features(t[sel], moved)
    scale = np.abs(dataset.features).max(0) + 1e-6
    assert np.max(np.abs(base - other) / scale) < 0.05


def test_kinect_v1_body_gives_nearly_the_same_features():
    t, p, _s = world_arrays(_cmu_take(), 0)
    sel = slice(960, 1006)  # squatting
    v2 = actions.window_features(t[sel], p[sel])
    # The same joints as a Kinect v1 reports them: no Neck, HandTip, Thumb.
    v1_names = ("SpineBase", "SpineMid", "SpineShoulder", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
                "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft",
                "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight")
    v1 = p[sel][:, [J[n] for n in v1_names]]
    canon, _ = canonical_from_joint_set(v1, None, "kinect_v1")
    assert np.allclose(actions.window_features(t[sel], canon), v2)


def test_splits_never_share_a_source_stretch(dataset):
    fold = fold_of(dataset.labels, dataset.groups, 2)
    for g in np.unique(dataset.groups):
        assert len(set(fold[dataset.groups == g])) == 1
    # The same mocap stretch seen from three cameras is one group.
    assert len(np.unique(dataset.groups)) < len(read_manifest(MANIFEST))


def test_cross_validation_on_held_out_stretches(dataset):
    rep = cross_validate(dataset, by="group", folds=2)
    conf = np.array(rep["confusion"])
    wrong = conf[:, :-1].sum() - np.trace(conf[:, :-1])
    assert rep["windows"] > 200
    # Mistakes between actions are rare; doubtful windows are rejected instead.
    assert wrong / rep["windows"] < 0.05
    assert rep["accuracy"] > 0.7
    assert "wave_hand" in rep["train_only"]


def test_model_file_round_trip(tmp_path, model, dataset):
    path = model.save(tmp_path / "m.npz")
    loaded = actions.ActionModel.load(path)
    a, ca, _ = model.predict(dataset.features[:50])
    b, cb, _ = loaded.predict(dataset.features[:50])
    assert a == b
    assert np.allclose(ca, cb, atol=1e-4)


@pytest.mark.parametrize("case", ["garbage", "empty", "version", "format", "missing", "pickle", "shape"])
def test_bad_model_files_are_refused(tmp_path, model, case):
    path = tmp_path / "bad.npz"
    good = tmp_path / "good.npz"
    model.save(good)
    arrays = dict(np.load(good, allow_pickle=False))
    if case == "garbage":
        path.write_bytes(b"\x00\x01not a zip at all" * 10)
    elif case == "empty":
        path.write_bytes(b"")
    elif case == "version":
        arrays["version"] = np.array(99)
        np.savez(path, **arrays)
    elif case == "format":
        arrays["format"] = np.array("something.else")
        np.savez(path, **arrays)
    elif case == "missing":
        del arrays["dual_coef"]
        np.savez(path, **arrays)
    elif case == "pickle":
        arrays["classes"] = np.array([{"evil": 1}, "b"], dtype=object)
        np.savez(path, **arrays)
    elif case == "shape":
        arrays["intercept"] = arrays["intercept"][:-1]
        np.savez(path, **arrays)
    with pytest.raises(ModelError):
        actions.ActionModel.load(path)


def _cmu_take():
    from kinect_retarget.io.bvh import simulate_bvh

    take, _ = simulate_bvh(SAMPLES / "bvh" / "CMU_13_29.bvh", camera_yaw_deg=20.0, seed=11)
    return take


def test_recognizer_follows_a_squat_and_waits_when_still(model):
    t, p, s = world_arrays(_cmu_take(), 0)
    rec = actions.ActionRecognizer(model)
    labels = [rec.push(ti, pi, si) for ti, pi, si in zip(t, p, s)]
    squat = [lab for ti, lab in zip(t, labels) if 34.0 <= ti <= 38.0]
    assert squat.count("squat") > 0.8 * len(squat)
    # A performer standing still: nothing is recognised, the rig waits.
    still = actions.ActionRecognizer(model)
    rng = np.random.default_rng(3)
    pose = p[np.argmin(np.abs(t - 34.6))]
    out = [still.push(i / 30, pose + rng.normal(0, 0.004, pose.shape)) for i in range(120)]
    assert set(out) == {None}


def test_unknown_motion_is_rejected(model):
    t, p, _s = world_arrays(_cmu_take(), 0)
    pose = p[np.argmin(np.abs(t - 34.6))].copy()
    rec = actions.ActionRecognizer(model)
    out = []
    for i in range(150):  # the right hand circles far out to the side, the rest of the body still
        ang = i / 30 * 2 * np.pi
        q = pose.copy()
        q[J["HandRight"]] = q[J["ShoulderRight"]] + np.array([-0.6, 0.3 * np.cos(ang), 0.3 * np.sin(ang)])
        q[J["WristRight"]] = q[J["HandRight"]]
        out.append(rec.push(i / 30, q))
    assert out.count(None) > 0.8 * len(out)


def test_bundled_model_loads_and_knows_the_committed_actions():
    m = actions.ActionModel.load(BUNDLED)
    assert {"squat", "wave_hand", "keraal_rtk", "jumping_jacks"} <= set(map(str, m.classes))


def test_classify_cli_train_eval_predict(tmp_path):
    entries = json.loads(MANIFEST.read_text())
    small = [e for e in entries if e["label"] in ("squat", "kick", "twist")]
    for e in small:
        e["file"] = str((MANIFEST.parent / e["file"]).resolve())
    man = tmp_path / "m.json"
    man.write_text(json.dumps(small))
    model = tmp_path / "model.npz"
    run = lambda *a: subprocess.run([sys.executable, "-m", "kinect_retarget", "classify", *a], cwd=REPO,
                                    capture_output=True, text=True, timeout=300)
    r = run("train", "--data", str(man), "--out", str(model))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "eval.json"
    r = run("eval", "--model", str(model), "--data", str(man), "--json", str(out))
    assert r.returncode == 0, r.stderr
    rep = json.loads(out.read_text())
    assert set(rep) >= {"accuracy", "labels", "confusion", "recall"}
    assert rep["labels"] == ["kick", "squat", "twist"]
    assert rep["accuracy"] > 0.8
    conf = np.array(rep["confusion"])
    for i, lab in enumerate(rep["labels"]):  # recall is the diagonal over the row, rejections included
        assert rep["recall"][lab] == pytest.approx(conf[i, i] / conf[i].sum())
    r = run("eval", "--model", str(model), "--data", str(man), "--per", "entry", "--json", str(out))
    assert r.returncode == 0, r.stderr
    rep = json.loads(out.read_text())
    assert rep["unit"] == "entries" and rep["windows"] == len(small)
    r = run("predict", "--model", str(tmp_path / "nope.npz"), str(SAMPLES / "labanotation" / "Ges01_wavehand.csv"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    bad = tmp_path / "bad.json"
    bad.write_text("[{\"file\": \"missing.krec\", \"label\": \"x\"}]")
    r = run("train", "--data", str(bad), "--out", str(model))
    assert r.returncode == 2 and "not found" in r.stderr


def test_subject_folds_keep_each_subject_on_one_side():
    labels = np.array(["a", "a", "b", "b", "b", "c"])
    subjects = np.array(["s1", "s2", "s1", "s3", "s2", "s3"])
    fold = subject_fold_of(labels, subjects, 2)
    for s in set(subjects):
        assert len(set(fold[(subjects == s) & (labels != "c")])) == 1
    assert fold[labels == "c"].tolist() == [-1]  # one subject only: train-only
    assert fold[subjects == "s1"][0] != fold[subjects == "s2"][0]


def test_short_stretch_still_gets_a_window_and_a_label(model):
    t, p, _s = world_arrays(_cmu_take(), 0)
    sel = (t >= 34.0) & (t < 34.9)  # 0.9 s of squatting, shorter than the 1.5 s window
    assert list(actions.windows(t[sel], p[sel], model.config)) == []
    feats = actions.stretch_windows(t[sel], p[sel], model.config)
    assert feats.shape == (1, len(actions.feature_names()))
    labels, _, _ = model.predict(feats, reject=False)
    assert labels == ["squat"]


def test_vote_takes_the_most_common_accepted_label():
    assert actions.vote(["a", None, "b", "b"]) == "b"
    assert actions.vote([None, None]) is None
    assert actions.vote(["a", "b"]) == "a"


def test_augmented_copies_change_speed_and_pose_but_not_the_action(dataset):
    t, p, _s = world_arrays(_cmu_take(), 0)
    sel = slice(960, 1006)  # squatting
    rng = np.random.default_rng(5)
    ta, pa = actions.augment(t[sel], p[sel], rng)
    assert np.all(np.diff(ta) > 0) and ta[-1] - ta[0] <= t[sel][-1] - t[sel][0] + 1e-9
    assert not np.allclose(np.diff(ta), np.diff(ta)[0])  # the speed profile changed
    base, varied = actions.window_features(t[sel], p[sel]), actions.window_features(ta, pa)
    scale = np.abs(dataset.features).max(0) + 1e-6
    assert 0 < np.median(np.abs(base - varied) / scale) < 0.05


def _lean_deg(positions):
    spine = positions[:, J["SpineShoulder"]] - positions[:, J["SpineBase"]]
    return np.degrees(np.arccos(spine[:, 2] / np.linalg.norm(spine, axis=-1)))


def test_augmented_copies_tilt_the_body_as_another_sensor_pitch_would():
    """A still body from a real take: the copy leans by at most ``TILT_DEG`` more or less; without tilt not at all."""
    t, p, _s = world_arrays(_cmu_take(), 0)
    times = np.arange(30) / 30.0
    still = np.repeat(p[960:961], 30, axis=0)  # one real pose held: trimming and time warping change nothing
    lean = _lean_deg(still)[0]
    changes = []
    for seed in range(20):
        _ta, flat = actions.augment(times, still, np.random.default_rng(seed), tilt_deg=0.0)
        assert np.allclose(_lean_deg(flat), lean, atol=1e-6)  # the turn about the vertical keeps the lean
        _ta, tilted = actions.augment(times, still, np.random.default_rng(seed))
        changes.append(abs(_lean_deg(tilted)[0] - lean))
        bones = np.linalg.norm(tilted[:, J["KneeLeft"]] - tilted[:, J["HipLeft"]], axis=-1)
        flat_bones = np.linalg.norm(flat[:, J["KneeLeft"]] - flat[:, J["HipLeft"]], axis=-1)
        assert np.allclose(bones, flat_bones)  # a rotation: the same size as the untilted copy
    assert max(changes) <= actions.TILT_DEG + 1e-6
    assert max(changes) > actions.TILT_DEG / 2


def test_an_entrys_augmented_copies_do_not_depend_on_the_other_entries():
    """``classify train --subjects`` trains on the copies the whole manifest would have made."""
    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick")]
    kicks = [e for e in entries if e.label == "kick"]
    both = build_dataset(entries, augment=2)
    alone = build_dataset(kicks, augment=2)
    sel = both.labels == "kick"
    assert np.array_equal(both.features[sel], alone.features)
    assert alone.augmented.any()
    other = build_dataset(kicks, augment=2, seed=1)
    assert not np.allclose(other.features[other.augmented], alone.features[alone.augmented])


def test_augmented_windows_train_but_are_never_tested():
    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick")]
    ds = build_dataset(entries, augment=1)
    assert ds.augmented.sum() == (~ds.augmented).sum()
    rep = cross_validate(ds, by="group", folds=2)
    assert rep["windows"] == int((~ds.augmented).sum())


MSR_MANIFEST = SAMPLES / "actions" / "msr_action3d.json"


@needs_shared
def test_msr_manifest_cross_subject_cli(tmp_path):
    """`classify cv --by subject --folds 5` on the MSR manifest; odd subjects train, even subjects are labelled."""
    out = tmp_path / "cv.json"
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "classify", "cv", "--data", str(MSR_MANIFEST),
                        "--by", "subject", "--folds", "5", "--per", "entry", "--whole", "--json", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    rep = json.loads(out.read_text())
    assert rep["split"] == "subject" and rep["windows"] == 286 and len(rep["labels"]) == 10
    assert rep["accuracy"] > 0.75
    entries = read_manifest(MSR_MANIFEST)
    assert {e.subject for e in entries} == {f"s{k:02d}" for k in range(1, 11)}
    assert all(e.file.is_relative_to(SHARED_DATA) for e in entries)


def test_msr_eval_section_skips_with_a_note_without_shared(tmp_path):
    from kinect_retarget.cli import eval_ablation  # noqa: F401  (registers the section)
    from kinect_retarget.cli.eval import SECTIONS, EvalContext

    (tmp_path / "repo" / "samples").mkdir(parents=True)
    res = SECTIONS["classifier_msr"].run(EvalContext(samples=tmp_path / "repo" / "samples", out=tmp_path))
    assert res.skipped and "msr_action3d" in res.skipped and "not present" in res.skipped


def test_angle_covariance_columns_are_named_in_order():
    """``cov.A.A`` is the variance of angle signal A over the window (names and values in the same order)."""
    t, p, _s = world_arrays(_cmu_take(), 0)
    sel = slice(960, 1006)
    f = actions.window_features(t[sel], p[sel])
    names = actions.feature_names()
    assert len(f) == len(names) and names[-1] == "motion_energy"
    samples = actions.WindowConfig.samples
    for a in ("trunk_lean", "Right.knee", "Left.hand_z"):
        std = f[names.index(f"{a}.std")]
        assert f[names.index(f"cov.{a}.{a}")] == pytest.approx(std ** 2 * samples / (samples - 1), rel=1e-9)
    knee = f[names.index("cov.Left.knee.Right.knee")]  # a squat bends both knees together
    assert knee > 0.5 * np.sqrt(f[names.index("cov.Left.knee.Left.knee")] * f[names.index("cov.Right.knee.Right.knee")])


def test_whole_stretch_is_one_window_per_entry_and_the_model_remembers_it(tmp_path):
    from kinect_retarget.cli import main

    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick")]
    ds = build_dataset(entries, whole=True, augment=1)
    assert sorted(ds.entries[~ds.augmented].tolist()) == sorted(e.index for e in entries)
    assert ds.augmented.sum() == len(entries)
    small = [{k: v for k, v in (("file", str(e.file.resolve())), ("label", e.label), ("start", e.start),
                                ("end", e.end), ("simulate", e.simulate)) if v is not None} for e in entries]
    man = tmp_path / "m.json"
    man.write_text(json.dumps(small))
    model = tmp_path / "model.npz"
    assert main(["classify", "train", "--data", str(man), "--out", str(model), "--whole"]) == 0
    assert actions.ActionModel.load(model).meta["whole"] is True
    out = tmp_path / "eval.json"
    assert main(["classify", "eval", "--model", str(model), "--data", str(man), "--per", "entry",
                 "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["windows"] == len(entries) and rep["accuracy"] > 0.8


def test_body_size_comes_from_the_limbs_whatever_the_pose_and_the_torso_line():
    t, p, _s = world_arrays(_cmu_take(), 0)
    jumping, squatting = p[300:346], p[960:1006]
    size = actions.body_size(jumping)
    assert 0.3 < size < 0.9
    assert actions.body_size(squatting) == pytest.approx(size, rel=0.02)  # folded legs: the same bones
    assert actions.body_size(jumping * 1.3) == pytest.approx(size * 1.3, rel=1e-9)
    # Joint sets put SpineShoulder differently (the torso line was the previous measure): the size stays.
    raised = jumping.copy()
    raised[:, J["SpineShoulder"], 2] += 0.1
    assert actions.body_size(raised) == size
    base = actions.window_features(t[300:346], jumping)
    assert np.allclose(actions.window_features(t[300:346], raised)[:16 * 12][_no_spine_columns()],
                       base[:16 * 12][_no_spine_columns()])
    # No wrists or ankles (OpenNI): measured to the hands and feet instead, a little longer.
    openni = jumping.copy()
    openni[:, [J[n] for n in ("WristLeft", "WristRight", "AnkleLeft", "AnkleRight")]] = np.nan
    assert size < actions.body_size(openni) < size * 1.25
    # No limbs at all: the feature joints' torso, else half a metre.
    bare = np.full_like(jumping, np.nan)
    bare[:, J["SpineBase"]], bare[:, J["SpineShoulder"]] = jumping[:, J["SpineBase"]], jumping[:, J["SpineShoulder"]]
    assert actions.body_size(bare) == 0.5
    torso = np.stack([bare[:, J["SpineBase"]], bare[:, J["SpineBase"]], bare[:, J["SpineShoulder"]]], axis=1)
    assert actions.body_size(bare, torso) == pytest.approx(
        np.nanmedian(np.linalg.norm(jumping[:, J["SpineShoulder"]] - jumping[:, J["SpineBase"]], axis=-1)))


def _no_spine_columns():
    """Columns of the per-joint statistics that do not belong to SpineShoulder."""
    names = actions.feature_names()[:16 * 12]
    return np.array([not n.startswith("SpineShoulder.") for n in names])


def _bagged_data():
    """Real windows of four committed actions with four augmented copies each: two draws of two."""
    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick", "twist", "toe_touch")]
    return build_dataset(entries, augment=4)


@pytest.mark.parametrize("labels", [("squat", "kick", "twist", "toe_touch"), ("squat", "kick")])
def test_bagged_model_is_one_svm_whose_decisions_average_the_draws(tmp_path, labels):
    """K SVMs on K draws of the copies, one scaler and width: the saved model's decisions are their mean."""
    from sklearn.svm import SVC

    ds = _bagged_data()
    ds = ds.subset(np.isin(ds.labels, labels))
    bags = ds.bags(2)
    assert set(bags[ds.copy == 0]) == {-1} and set(bags[ds.copy <= 2][ds.copy[ds.copy <= 2] > 0]) == {0}
    assert set(bags[ds.copy > 2]) == {1}
    m = actions.train(ds.features, ds.labels, references=~ds.augmented, bags=bags)
    x = (ds.features - m.mean) / m.scale
    probe = x[~ds.augmented] + 0.3 * np.random.default_rng(2).normal(size=x[~ds.augmented].shape)
    each, n_sv = [], 0
    for b in (0, 1):
        rows = (bags == b) | (bags < 0)
        svc = SVC(kernel="rbf", C=10.0, gamma=m.gamma, decision_function_shape="ovo").fit(x[rows], ds.labels[rows])
        d = svc.decision_function(probe)
        each.append(-d[:, None] if len(labels) == 2 else d)  # two classes: scikit-learn's opposite sign
        n_sv += len(svc.support_)
    mean = np.mean(each, axis=0)
    assert np.allclose(m.decision_ovo(probe), mean, atol=1e-9)
    assert not np.allclose(each[0], each[1], atol=1e-3)  # the draws do differ
    # Real windows that are support vectors of both SVMs are kept once.
    assert len(m.support_vectors) < n_sv
    row_of = [int(np.flatnonzero((x == sv).all(1))[0]) for sv in m.support_vectors]  # grouped by class, in order
    assert ds.labels[row_of].tolist() == np.repeat(m.classes, m.n_support).tolist()
    # Saved and read back it is the same numpy model, predicting as the averaged decisions vote.
    back = actions.ActionModel.load(m.save(tmp_path / "bagged.npz"))
    assert np.allclose(back.decision_ovo(probe), mean, atol=1e-9)
    labels_out, _, _ = back.predict(probe * m.scale + m.mean, reject=False)
    c = len(m.classes)
    pairs = [(i, j) for i in range(c) for j in range(i + 1, c)]
    votes = np.zeros((len(probe), c))
    for p, (i, j) in enumerate(pairs):
        votes[:, i] += mean[:, p] > 0
        votes[:, j] += mean[:, p] <= 0
    assert labels_out == [str(m.classes[k]) for k in votes.argmax(1)]


def test_one_bag_is_the_single_model_and_draws_need_whole_copies():
    ds = _bagged_data()
    assert ds.bags(1) is None
    single = actions.train(ds.features, ds.labels, references=~ds.augmented)
    one = actions.train(ds.features, ds.labels, references=~ds.augmented, bags=np.where(ds.augmented, 0, -1))
    assert np.allclose(single.decision_ovo(single.support_vectors), one.decision_ovo(single.support_vectors))
    with pytest.raises(ConfigError, match="multiple of 3"):
        ds.bags(3)


def test_classify_cli_bags_train_and_cv(tmp_path):
    from kinect_retarget.cli import main

    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick")]
    small = [{k: v for k, v in (("file", str(e.file.resolve())), ("label", e.label), ("start", e.start),
                                ("end", e.end), ("simulate", e.simulate)) if v is not None} for e in entries]
    man = tmp_path / "m.json"
    man.write_text(json.dumps(small))
    model = tmp_path / "model.npz"
    assert main(["classify", "train", "--data", str(man), "--out", str(model), "--augment", "1", "--bags", "2"]) == 0
    m = actions.ActionModel.load(model)
    assert m.meta["bags"] == 2 and m.meta["augment"] == 1
    single = tmp_path / "single.npz"
    assert main(["classify", "train", "--data", str(man), "--out", str(single), "--augment", "1"]) == 0
    assert len(m.support_vectors) > len(actions.ActionModel.load(single).support_vectors)  # two draws' union
    reseeded = tmp_path / "seed1.npz"
    assert main(["classify", "train", "--data", str(man), "--out", str(reseeded), "--augment", "1", "--bags", "2",
                 "--seed", "1"]) == 0
    other = actions.ActionModel.load(reseeded)
    assert other.meta["seed"] == 1 and m.meta["seed"] == 0
    assert other.support_vectors.shape != m.support_vectors.shape or not np.allclose(other.support_vectors,
                                                                                      m.support_vectors)
    out = tmp_path / "cv.json"
    assert main(["classify", "cv", "--data", str(man), "--augment", "1", "--bags", "2", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["windows"] == len(build_dataset(entries).labels)
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "classify", "train", "--data", str(man), "--out",
                        str(model), "--bags", "2"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--bags" in r.stderr and r.stderr.count("\n") == 1


def test_the_first_copies_of_a_larger_whole_file_build_are_a_smaller_build():
    """Each entry's generator draws its copies in order: with one window per entry, ``copy <= n`` of a build
    of 4 is the build of 2 (the MSR section builds the most copies once and takes fewer from it). With several
    windows an entry's later windows draw after the earlier ones' copies, so there it does not hold."""
    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick")]
    four, two = build_dataset(entries, augment=4, whole=True), build_dataset(entries, augment=2, whole=True)
    assert sorted(set(four.copy.tolist())) == [0, 1, 2, 3, 4]
    first = four.subset(four.copy <= 2)
    assert np.array_equal(first.features, two.features) and np.array_equal(first.copy, two.copy)
    windows_four, windows_two = build_dataset(entries, augment=4), build_dataset(entries, augment=2)
    assert np.array_equal(windows_four.features[windows_four.copy == 0], windows_two.features[windows_two.copy == 0])


def _plain_dtw(a, b):
    """Textbook dynamic time warping of two sequences (S, D), one cell at a time, over 2 S."""
    n, m = len(a), len(b)
    acc = [[np.inf] * (m + 1) for _ in range(n + 1)]
    acc[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost = float(np.sqrt(sum((x - y) ** 2 for x, y in zip(a[i - 1], b[j - 1]))))
            acc[i][j] = cost + min(acc[i - 1][j], acc[i][j - 1], acc[i - 1][j - 1])
    return acc[n][m] / (2 * n)


def test_dtw_distances_match_a_plain_implementation(rng):
    q = rng.normal(size=(9, 4))
    refs = rng.normal(size=(5, 9, 4))
    refs[0] = q
    refs[1] = np.repeat(q[::3], 3, axis=0)  # the same motion, held at every third instant
    d = actions.dtw_distances(q, refs)
    assert np.allclose(d, [_plain_dtw(q, r) for r in refs], rtol=1e-9, atol=1e-7)  # |a-b|² expanded: rounding
    assert d[0] == pytest.approx(0.0, abs=1e-7)
    assert d[1] < np.sqrt(((q - refs[1]) ** 2).sum(-1)).sum() / 18  # warping finds a cheaper alignment than 1:1


@pytest.fixture(scope="module")
def sequence_data():
    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick", "twist", "toe_touch")]
    return build_dataset(entries, augment=2, sequences=True)


def test_fused_model_votes_on_svm_decisions_plus_weighted_nearest_neighbour_scores(tmp_path, sequence_data):
    """The fusion against a plain reference: DTW to every real training window (plain loops), each class's
    nearest, standardised over the classes; every one-vs-one decision plus weight × the pair's difference."""
    ds = sequence_data
    real = ~ds.augmented
    assert ds.sequences.shape == (len(ds.labels), 24, len(actions.ANGLE_SIGNALS))
    nth = np.cumsum(real) - 1  # each real window's number
    train_rows = real & (nth % 3 != 0)
    probe = real & (nth % 3 == 0)
    probe_idx = np.flatnonzero(probe)[:12]
    fit = ~probe
    kw = dict(references=train_rows[fit], bags=None, sequences=ds.sequences[fit])
    fused = actions.train(ds.features[fit], ds.labels[fit], dtw_weight=0.7, **kw)
    plain = actions.train(ds.features[fit], ds.labels[fit], **kw)
    assert not plain.fused and fused.fused and len(fused.dtw_references) == int(train_rows.sum())

    refs = ds.sequences[train_rows]
    spread = refs.reshape(-1, refs.shape[-1]).std(0)
    ref_y = np.searchsorted(fused.classes, ds.labels[train_rows])
    feats, seqs = ds.features[probe_idx], ds.sequences[probe_idx]
    dec = plain.decision_ovo(plain.scale_features(feats))
    assert np.allclose(fused.decision_ovo(fused.scale_features(feats)), dec)  # the same SVM
    c = len(fused.classes)
    pairs = [(i, j) for i in range(c) for j in range(i + 1, c)]
    expected, zs = [], []
    for n in range(len(probe_idx)):
        dist = np.array([_plain_dtw(seqs[n] / spread, r / spread) for r in refs])
        score = np.array([-dist[ref_y == k].min() for k in range(c)])
        z = (score - score.mean()) / score.std()
        zs.append(z)
        votes = np.zeros(c)
        for p, (i, j) in enumerate(pairs):
            votes[i if dec[n, p] + 0.7 * (z[i] - z[j]) > 0 else j] += 1
        expected.append(str(fused.classes[votes.argmax()]))
    assert np.allclose(fused.dtw_scores(seqs), zs, atol=1e-9)
    assert np.allclose(fused.fuse_ovo(dec, np.array(zs)),
                       [[dec[n, p] + 0.7 * (z[i] - z[j]) for p, (i, j) in enumerate(pairs)] for n, z in enumerate(zs)])
    got, _, _ = fused.predict(feats, reject=False, sequences=seqs)
    assert got == expected
    # Without sequences, or with weight 0, it is the SVM alone; a very large weight is the nearest neighbour.
    alone = plain.predict(feats, reject=False)[0]
    assert fused.predict(feats, reject=False)[0] == alone
    loud = actions.train(ds.features[fit], ds.labels[fit], dtw_weight=1e6, **kw)
    nearest = loud.classes[loud.dtw_scores(seqs).argmax(1)]
    assert loud.predict(feats, reject=False, sequences=seqs)[0] == nearest.tolist()
    # Saved and read back it predicts the same.
    back = actions.ActionModel.load(fused.save(tmp_path / "fused.npz"))
    assert back.fused and back.dtw_weight == pytest.approx(0.7)
    assert back.predict(feats, reject=False, sequences=seqs)[0] == got
    arrays = dict(np.load(tmp_path / "fused.npz", allow_pickle=False))
    arrays["dtw_labels"] = arrays["dtw_labels"][:-1]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ModelError, match="nearest-neighbour"):
        actions.ActionModel.load(tmp_path / "bad.npz")
    with pytest.raises(ModelError, match="sequences"):
        actions.train(ds.features[fit], ds.labels[fit], dtw_weight=0.5, references=train_rows[fit])


def test_classify_cli_dtw_weight_trains_a_fused_model_the_recognizer_uses(tmp_path):
    from kinect_retarget.cli import main

    entries = [e for e in read_manifest(MANIFEST) if e.label in ("squat", "kick", "twist")]
    small = [{k: v for k, v in (("file", str(e.file.resolve())), ("label", e.label), ("start", e.start),
                                ("end", e.end), ("simulate", e.simulate)) if v is not None} for e in entries]
    man = tmp_path / "m.json"
    man.write_text(json.dumps(small))
    model = tmp_path / "fused.npz"
    assert main(["classify", "train", "--data", str(man), "--out", str(model), "--dtw-weight", "0.3"]) == 0
    m = actions.ActionModel.load(model)
    assert m.fused and m.dtw_weight == pytest.approx(0.3)
    out = tmp_path / "eval.json"
    assert main(["classify", "eval", "--model", str(model), "--data", str(man), "--per", "entry",
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["accuracy"] > 0.9
    t, p, s = world_arrays(_cmu_take(), 0)
    rec = actions.ActionRecognizer(m)
    seen = {rec.push(ti, pi, si) for ti, pi, si in zip(t, p, s)}
    assert "squat" in seen
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "classify", "cv", "--data", str(man),
                        "--dtw-weight", "-1"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--dtw-weight" in r.stderr and r.stderr.count("\n") == 1
