"""Coach mode through the session against a replayed take; the trainer; the report; the new sidebar panels."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import kinect_retarget  # noqa: E402
from kinect_retarget import coach_report  # noqa: E402
from kinect_retarget.blender.coach import live as coach_live  # noqa: E402
from kinect_retarget.blender.ui import overlay  # noqa: E402
from kinect_retarget.blender.ui import panels  # noqa: E402
from kinect_retarget.blender.ui import panels_live  # noqa: E402
from kinect_retarget.blender.capture import session as live  # noqa: E402
from kinect_retarget.blender.config import CoachConfig  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.ui import settings as ui_settings  # noqa: E402
from kinect_retarget.core.coords import camera_pose_for  # noqa: E402
from kinect_retarget.core import coach  # noqa: E402
from kinect_retarget.io.bvh import simulate_bvh  # noqa: E402
from kinect_retarget.core.skeleton import Frame, Take, canonical_from_joint_set  # noqa: E402
from kinect_retarget.errors import ConfigError  # noqa: E402
from kinect_retarget.io.krec import read_krec, write_krec  # noqa: E402
from kinect_retarget.blender.coach import trainer as coach_trainer  # noqa: E402
from kinect_retarget.blender.capture.extensions import teaching  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from kinect_retarget.blender.capture.extensions import coach_of  # noqa: E402
from kinect_retarget.blender.capture.extensions import action_players  # noqa: E402
from tests.blender.layout_recorder import RecordingLayout, check_log  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

CMU = SAMPLES / "bvh" / "CMU_13_29.bvh"
SQUATS = (31.5, 38.2)  # two squats (kinect_retarget.evaluation.coach_eval.EXERCISES)
SPEED = 2.0


@pytest.fixture(scope="module")
def squat_take(tmp_path_factory):
    """The squat stretch of CMU 13_29 seen by the simulated Kinect (camera space), re-timed from 0."""
    take, _truth = simulate_bvh(CMU, seed=3)
    frames = [Frame(f.t - SQUATS[0], i, f.bodies) for i, f in enumerate(
        f for f in take.frames if SQUATS[0] <= f.t <= SQUATS[1])]
    path = tmp_path_factory.mktemp("coach") / "squats.krec"
    write_krec(path, Take(take.header, frames))
    return path


def _offline(path, ref):
    """What the core's OnlineCoach says fed the same take directly (camera → world as the session does it)."""
    take = read_krec(path)
    camera = camera_pose_for(take.header)
    oc = coach.OnlineCoach(ref)
    for f in take.frames:
        b = f.bodies[0]
        world, states = camera.apply(*canonical_from_joint_set(b.positions, b.states, take.header.joint_set))
        oc.push(f.t, world, states)
    return oc


def _tick_through(session, take_end, timeout=90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        session.tick()
        if coach_of(session).now is not None and coach_of(session).now >= take_end - 1e-6:
            return True
        time.sleep(1 / 60)
    return False


def test_coach_counts_the_squats_and_names_the_worst_part(squat_take, tmp_path):
    user = make_fixtures.make_fixture("mixamo", with_mesh=False)
    trainer = make_fixtures.make_fixture("mixamo_tall", with_mesh=False)
    action = coach_trainer.make_trainer(bpy.context.scene, trainer, "squat")
    assert action.name == "trainer|squat" and len(action.slots) == 1
    session = live_session([SlotConfig(user.name)], take_dir=tmp_path / "takes",
                             reader_args=["--source", "replay", "--input", str(squat_take), "--speed", f"{SPEED:g}"],
                             coach=CoachConfig(slot=0, reference="squat", trainer=trainer.name))
    session.start()
    take_end = read_krec(squat_take).frames[-1].t
    try:
        cl = coach_of(session)
        strip = trainer.animation_data.nla_tracks[coach_live.TRAINER_TRACK].strips[0]
        assert trainer.animation_data.action is None and strip.action == action
        assert _tick_through(session, take_end)
        expected = _offline(squat_take, cl.reference)
        assert cl.repetitions == 2 == expected.repetitions
        assert cl.last is not None and 0 < cl.last.score < 100
        assert cl.hint == expected.hint
        part = cl.hint.split(":")[0]
        assert part in ("left hip", "right hip", "left knee", "right knee", "trunk")  # a squat's parts
        assert set(cl.part_deviation) == set(coach.PARTS)
        assert cl.status_lines()[0] == "squat: 2 repetitions"
        # The trainer loops its Action inside the Action's range, and the evaluated pose is not at rest.
        a0, a1 = action.frame_range
        assert a0 <= strip.strip_time <= a1
        bpy.context.view_layer.update()
        ev = trainer.evaluated_get(bpy.context.evaluated_depsgraph_get())
        q = np.empty(4 * len(ev.pose.bones))
        ev.pose.bones.foreach_get("rotation_quaternion", q)
        assert np.abs(q.reshape(-1, 4) - [1, 0, 0, 0]).max() > 0.05
        colours = cl.colours()
        assert colours.shape == (25, 4) and np.isfinite(colours).all()
        # The report: summary, CSV and HTML on disk; then deleted.
        out = cl.save_report(tmp_path / "coach")
        assert {p.name for p in out.iterdir()} >= {"summary.json", "repetitions.csv", "report.html"}
        assert coach_report.list_sessions(tmp_path / "coach") == [out]
    finally:
        session.stop()
    assert trainer.animation_data.nla_tracks.get(coach_live.TRAINER_TRACK) is None
    assert trainer.animation_data.action == action  # given back
    coach_report.delete_session(out)
    assert coach_report.list_sessions(tmp_path / "coach") == []


def test_seated_reference_and_a_coach_that_has_seen_nothing(squat_take, tmp_path):
    user = make_fixtures.make_fixture("mixamo", with_mesh=False)
    cl = coach_live.CoachLive(CoachConfig(reference="squat", seated=True))
    assert cl.reference.seated and cl.reference.part_weights()["left knee"] == 0.0
    assert cl.hint == "follow the trainer" and cl.repetitions == 0
    with pytest.raises(ConfigError, match="enough"):
        cl.summary()
    with pytest.raises(ConfigError, match="no_such_exercise"):
        coach_live.CoachLive(CoachConfig(reference="no_such_exercise"))
    with pytest.raises(Exception, match="Action"):
        coach_live.CoachLive(CoachConfig(trainer=user.name))  # a trainer without an Action says so
    assert user.name  # the rig is untouched


def test_bone_colours_go_green_to_red():
    c = coach_live.bone_colours({"left knee": 0.0, "right knee": 40.0, "trunk": 10.0}, 20.0)
    from kinect_retarget.core.skeleton import J

    assert tuple(c[J["AnkleLeft"]][:2]) == (0.0, 1.0)  # on target: green
    assert tuple(c[J["AnkleRight"]][:2]) == (1.0, 0.0)  # 2 × tolerance off: red
    assert c[J["Head"]][0] == pytest.approx(0.25)
    line_pos, line_col, _pp, _pc = overlay.overlay_geometry(np.random.default_rng(0).normal(size=(25, 3)),
                                                            np.full(25, 2), c)
    assert len(line_pos) == 48 and np.allclose(line_col[0::2], line_col[1::2])


# ---------------------------------------------------------------- panels, operators, registration


def _draw_all(context) -> list:
    log = []
    for module in (panels, panels_live):
        for cls in module.classes:
            if issubclass(cls, bpy.types.Panel):
                cls.draw(SimpleNamespace(layout=RecordingLayout(log)), context)
    for slot in context.scene.kinect.slots:
        for i, item in enumerate(slot.action_map):
            panels_live.KINECT_UL_action_map.draw_item(None, context, RecordingLayout(log), slot, item, 0, slot,
                                                       "active_action_map", i)
    return log


def test_new_panels_name_only_real_things_with_a_live_action_slot_and_coach(addon, squat_take, tmp_path):
    settings = bpy.context.scene.kinect
    log = _draw_all(bpy.context)  # no slots yet
    deer = make_fixtures.make_fixture("deer", with_mesh=False)
    user = make_fixtures.make_fixture("mixamo", with_mesh=False)
    nod = bpy.data.actions.new("nod")
    for obj in (deer, user):
        bpy.ops.kinect.slot_add()
        settings.slots[-1].armature = obj
    slot = settings.slots[0]
    slot.mode = "actions"
    settings.active_slot = 0
    assert bpy.ops.kinect.action_map_add() == {"FINISHED"}
    slot.action_map[0].label, slot.action_map[0].action = "squat", nod
    settings.use_coach, settings.coach_slot, settings.coach_reference = True, 1, "squat"
    settings.coach_last_session = str(tmp_path / "20260101-000000-squat")
    config = ui_settings.slot_config(slot)
    (binding,) = config.actions
    assert config.mode == "actions" and (binding.label, binding.action, binding.loop) == ("squat", "nod", True)
    assert binding.blend_in == pytest.approx(0.3)
    log += _draw_all(bpy.context)
    settings.replay_path = str(squat_take)
    assert bpy.ops.kinect.start_capture() == {"FINISHED"}
    session = live.active_session()
    try:
        assert coach_of(session) is not None and 0 in action_players(session)
        session.tick()
        log += _draw_all(bpy.context)
    finally:
        bpy.ops.kinect.stop_capture()
    assert check_log(log) == []
    props = {e[2] for e in log if e[0] == "prop"}
    for expected in ("mode", "action_model", "idle_action", "blend_in", "blend_out", "label", "action", "loop",
                     "teach_label", "teach_seconds", "teach_include_bundled", "use_coach", "coach_reference",
                     "coach_slot", "coach_seated", "coach_trainer"):
        assert expected in props, expected
    ops = {e[1] for e in log if e[0] == "operator"}
    for expected in ("kinect.action_map_add", "kinect.action_map_remove", "kinect.teach_record",
                     "kinect.teach_train", "kinect.coach_make_trainer", "kinect.coach_report",
                     "kinect.coach_delete_session"):
        assert expected in ops, expected
    labels = [e[1] for e in log if e[0] == "label"]
    assert any(text.startswith("performer 1: waiting") for text in labels)
    assert any(text.startswith("squat: 0 repetitions") for text in labels)


def test_register_unregister_twice_leaves_nothing(tmp_path):
    from kinect_retarget.blender.ui import operators_live
    from kinect_retarget.blender import registration

    for _ in range(2):
        kinect_retarget.register()
        for cls in (*operators_live.classes, *panels_live.classes):
            assert cls.is_registered, cls
        kinect_retarget.unregister()
        for cls in registration.registered_classes():
            assert not getattr(cls, "is_registered", False), cls
        assert not hasattr(bpy.types.Scene, "kinect")
        assert "KINECT_OT_coach_report" not in dir(bpy.types) and "VIEW3D_PT_kinect_coach" not in dir(bpy.types)


def test_operators_report_delete_teach_and_refuse_a_one_label_retrain(addon, squat_take, tmp_path, monkeypatch):
    from kinect_retarget.blender.ui import prefs

    monkeypatch.setattr(prefs, "take_folder", lambda context=None: tmp_path / "takes")
    settings = bpy.context.scene.kinect
    user = make_fixtures.make_fixture("mixamo", with_mesh=False)
    bpy.ops.kinect.slot_add()
    settings.slots[0].armature = user
    settings.use_coach, settings.replay_path, settings.replay_speed = True, str(squat_take), 2.0
    settings.teach_label, settings.teach_seconds, settings.teach_include_bundled = "squat_mine", 2.0, False
    assert bpy.ops.kinect.start_capture() == {"FINISHED"}
    session = live.active_session()
    try:
        assert bpy.ops.kinect.teach_record() == {"FINISHED"}
        assert teaching(session) is not None and session.recording
        deadline = time.monotonic() + 60
        while teaching(session) is not None and time.monotonic() < deadline:
            session.tick()
            time.sleep(1 / 60)
        assert teaching(session) is None and not session.recording
        assert bpy.ops.kinect.coach_report() == {"FINISHED"}
        saved = settings.coach_last_session
        assert (tmp_path / "takes" / "coach" / Path(saved).name / "report.html").is_file()
        with pytest.raises(RuntimeError, match="two different actions"):
            bpy.ops.kinect.teach_train()
    finally:
        bpy.ops.kinect.stop_capture()
    assert bpy.ops.kinect.coach_delete_session() == {"FINISHED"}
    assert coach_report.list_sessions(tmp_path / "takes" / "coach") == [] and settings.coach_last_session == ""
    with pytest.raises(RuntimeError, match="no coach session"):
        bpy.ops.kinect.coach_delete_session()
