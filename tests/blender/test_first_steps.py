"""A new user's first steps in a checkout: Start Capture without a take names Try the Sample, Try the Sample moves
the selected armature, retraining really uses the bundled samples. (The installed zip: test_install_extension.py.)"""

from __future__ import annotations

import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.actions import model as actions_model  # noqa: E402
from kinect_retarget.blender.actions import teach  # noqa: E402
from kinect_retarget.blender.capture import session as live  # noqa: E402
from kinect_retarget.blender.coach.trainer import trainer_exercises  # noqa: E402
from kinect_retarget.blender.ui import selftest  # noqa: E402
from kinect_retarget.coach_report import bundled_references  # noqa: E402
from kinect_retarget.core.actions import ActionModel, feature_names  # noqa: E402
from kinect_retarget.errors import ConfigError  # noqa: E402


def _clean_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_start_capture_without_a_take_names_the_sample_button(addon):
    _clean_scene()
    settings = bpy.context.scene.kinect
    settings.source = "replay"
    for path in ("", "/nonexistent/take.krec"):
        settings.replay_path = path
        with pytest.raises(RuntimeError, match="Try the Sample"):
            bpy.ops.kinect.start_capture()
        assert live.active_session() is None


def test_try_the_sample_drives_the_selected_armature_and_adds_the_mannequin_only_when_none(addon):
    _clean_scene()
    scene = bpy.context.scene
    mine = selftest.add_mannequin(scene)
    mine.name = "Mine"
    bpy.context.view_layer.objects.active = mine
    assert bpy.ops.kinect.try_sample() == {"FINISHED"}
    session = live.active_session()
    try:
        assert scene.kinect.slots[0].armature == mine and scene.kinect.replay_loop
        assert [o.name for o in scene.objects if o.type == "ARMATURE"] == ["Mine"]  # no second character
        rest = np.array([tuple(pb.rotation_quaternion) for pb in mine.pose.bones])
        for _ in range(30):
            session.tick()
            time.sleep(1 / 30)
        now = np.array([tuple(pb.rotation_quaternion) for pb in mine.pose.bones])
        assert np.abs(now - rest).max() > 1e-3
    finally:
        live.stop_active("test over")
    _clean_scene()
    scene = bpy.context.scene
    assert bpy.ops.kinect.try_sample() == {"FINISHED"}
    live.stop_active("test over")
    assert [o.type for o in scene.objects if o.type == "ARMATURE"] == ["ARMATURE"]
    assert scene.kinect.slots[0].armature.name.startswith("Mannequin")


def test_retraining_uses_the_bundled_samples(tmp_path):
    features, labels = teach.bundled_samples()
    bundled = set(actions_model.bundled_labels())
    assert set(labels.tolist()) == bundled and len(features) > 100
    assert features.shape[1] == len(feature_names())  # made by this version's features (tools/make_bundled_data.py)
    model = teach.train_model(None, tmp_path / "m.npz", include_bundled=True)
    assert set(map(str, model.classes)) == bundled
    assert set(map(str, ActionModel.load(tmp_path / "m.npz").classes)) == bundled
    with pytest.raises(Exception, match="nothing to train on"):
        teach.train_model(None, tmp_path / "n.npz", include_bundled=False)


def test_missing_bundled_samples_say_so(tmp_path, monkeypatch):
    monkeypatch.setattr(teach, "BUNDLED_SAMPLES", tmp_path / "gone.npz")
    with pytest.raises(ConfigError, match="not installed"):
        teach.train_model(None, tmp_path / "m.npz", include_bundled=True)


def test_every_bundled_reference_has_its_trainer_motion():
    assert trainer_exercises() == sorted(bundled_references())


def test_check_installation_goes_in_bounded_pieces(monkeypatch):
    """The button does one piece per timer event: count the pieces and the frames of Blender work in each
    (not wall time). Here the capture, the bake and one coach trainer; the whole check runs from the
    installed zip in test_install_extension.py."""
    _clean_scene()
    monkeypatch.setattr(selftest, "STEPS", selftest.STEPS[:3])
    monkeypatch.setattr(selftest, "trainer_exercises", lambda: ["squat"])
    pieces, results = [], []
    for item in selftest.steps():
        (results if isinstance(item, selftest.StepResult) else pieces).append(item)
        if isinstance(item, selftest.Work) and item.frames == 0:
            time.sleep(1 / 30)  # as the button's timer does: the reader runs meanwhile
    assert [r.passed for r in results] == [True, True, True], results
    by_step = {s: [w for w in pieces if w.step == s] for s in ("capture", "bake", "coach")}
    ticks = [w for w in by_step["capture"] if w.what == "one capture tick"]
    assert len(ticks) == selftest.CAPTURE_TICKS
    baking = [w for w in by_step["bake"] if w.what == "baking"]
    export = [w for w in by_step["bake"] if w.what.startswith("BVH export")]
    frames = export[0].frames  # the recorded take's frames, exported in one piece (one operator call)
    assert len(export) == 1 and frames > 2 * selftest.BAKE_CHUNK
    assert max(w.frames for w in baking) <= selftest.BAKE_CHUNK
    # FK: the filters in pieces; visual: the filters and then the depsgraph updates, in pieces.
    assert len(baking) >= 3 * (frames // selftest.BAKE_CHUNK) - 3, len(baking)
    coach = by_step["coach"]
    assert coach and max(w.frames for w in coach) <= selftest.BAKE_CHUNK and len(coach) >= 10
    assert results[1].events == len(by_step["bake"]) + 1 and results[1].max_frames == frames
    assert results[2].max_frames <= selftest.BAKE_CHUNK
    assert not [o for o in bpy.data.objects]  # the clean-up ran
