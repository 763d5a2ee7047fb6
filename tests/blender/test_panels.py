"""Every sidebar panel draws headless, and every property, operator and UI list it names exists."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

bpy = pytest.importorskip("bpy")

import kinect_retarget  # noqa: E402
from kinect_retarget.blender.ui import operators  # noqa: E402
from kinect_retarget.blender.ui import panels  # noqa: E402
from kinect_retarget.blender.ui import prefs  # noqa: E402
from kinect_retarget.blender.capture import session as live  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from tests.blender.layout_recorder import OperatorCall, RecordingLayout, check_log  # noqa: E402


def _armature(name):
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _draw_all(context) -> list:
    log = []
    for cls in panels.classes:
        if issubclass(cls, bpy.types.Panel):
            cls.draw(SimpleNamespace(layout=RecordingLayout(log)), context)
    settings = context.scene.kinect
    for i, item in enumerate(settings.slots):
        panels.KINECT_UL_slots.draw_item(None, context, RecordingLayout(log), settings, item, 0, settings,
                                         "active_slot", i)
    for i, item in enumerate(settings.takes):
        panels.KINECT_UL_takes.draw_item(None, context, RecordingLayout(log), settings, item, 0, settings,
                                         "active_take", i)
    return log


def _names(log, kind):
    return {e[2] if kind == "prop" else e[1] for e in log if e[0] == kind}


def test_empty_scene_panels_draw_and_name_only_real_things(addon):
    log = _draw_all(bpy.context)
    assert check_log(log) == []
    assert "kinect.start_capture" in _names(log, "operator")
    assert "kinect.slot_add" in _names(log, "operator")


def test_every_branch_draws_with_slots_takes_devices_and_a_session(addon, tmp_path):
    settings = bpy.context.scene.kinect
    for name in ("A", "B"):
        slot = settings.slots.add()
        slot.armature = _armature(name)
    take = settings.takes.add()
    take.name, take.filepath, take.frames = "t1", str(tmp_path / "t1.krec"), 10
    operators.DEVICE_CACHE[:] = [{"name": "Kinect v2", "source": "kinect2", "missing": ["the Kinect SDK 2.0"]},
                                 {"name": "Kinect v1", "source": "kinect1", "missing": []}]
    logs = []
    for source in ("replay", "tcp", "osc", "kinect2"):
        settings.source = source
        logs += _draw_all(bpy.context)
    session = live_session([SlotConfig("A"), SlotConfig("B")], reader_args=["--source", "replay"])
    session.stats.last_error = "reader died"
    session.feedback[0] = "performer 1: too near"
    # what the reader's source found reaches the sidebar through the client's stats
    session.client = SimpleNamespace(stats=lambda: {"status": "running", "source_status":
                                                    "OSC sender: OSCeleton-KinectSDK2 (recognised from /osceleton2/joint)"})
    session._watch_reader()
    session.client = None
    live.set_active(session)
    logs += _draw_all(bpy.context)
    assert check_log(logs) == []
    props = _names(logs, "prop")
    for expected in ("armature", "preset", "mirror", "use_smoothing", "use_turning", "use_root", "use_ik",
                     "ik_influence", "show_overlay", "network_address", "replay_path", "bake_mode",
                     "bake_push_nla", "bake_reduce", "latency_offset_ms", "trim_start", "scrub_time",
                     "shoulder_width", "turn_low", "torso_drive", "face_drive"):
        assert expected in props, expected
    ops = _names(logs, "operator")
    for expected in ("kinect.stop_capture", "kinect.record", "kinect.bake", "kinect.calibrate", "kinect.reset_rest",
                     "kinect.remove_ik", "kinect.recover_take", "kinect.refresh_devices", "kinect.refresh_takes"):
        assert expected in ops, expected
    labels = [e[1] for e in logs if e[0] == "label"]
    assert "    needs the Kinect SDK 2.0" in labels
    assert "performer 1: too near" in labels
    assert "face: neck + head (when the sensor gives it)" in labels and "chest: spine" in labels  # who drives what
    assert "OSC sender: OSCeleton-KinectSDK2 (recognised from /osceleton2/joint)" in labels
    assert any(e[0] == "operator_prop" and e[2] == "mode" for e in logs)


def test_the_recorder_catches_a_typo(addon):
    log = []
    layout = RecordingLayout(log)
    layout.prop(bpy.context.scene.kinect, "sourse")
    layout.operator("kinect.start_captur")
    layout.operator("kinect.calibrate").mood = "tpose"
    problems = check_log(log)
    assert len(problems) == 3, problems
    with pytest.raises(AttributeError):
        layout.proop(bpy.context.scene.kinect, "source")  # a misspelt layout method fails too


def test_preferences_draw(addon):
    log = []
    stand_in = SimpleNamespace(layout=RecordingLayout(log), **prefs.DEFAULTS)
    prefs.KinectRetargetPreferences.draw(stand_in, bpy.context)
    names = [e[2] for e in log if e[0] == "prop"]
    assert names == ["reader_python", "take_folder", "osc_port", "tcp_port", "default_preset", "default_smoothing",
                     "network_token", "reader_silence_restart"]
    for name in names:
        assert prefs.KinectRetargetPreferences.bl_rna.properties.get(name) is not None, name
    assert prefs.take_folder().is_dir()


def test_operator_call_records_properties():
    log = []
    OperatorCall(log, "kinect.bake").filepath = "x"
    assert log == [("operator_prop", "kinect.bake", "filepath", "x")]


def test_outline_figure_of_the_sidebar(addon):
    from tests.blender.layout_recorder import outline_text

    outline = []
    panels.VIEW3D_PT_kinect_capture.draw(SimpleNamespace(layout=RecordingLayout(outline=outline)), bpy.context)
    text = outline_text(outline)
    assert "Source: [replay]" in text and "(Start Capture)" in text
    assert text.splitlines()[0] == "Source: [replay]"
