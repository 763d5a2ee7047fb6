"""The sidebar's operators, headless: Start Capture's modal() with stand-in TIMER/ESC events, record, bake, the rest."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import kinect_retarget  # noqa: E402
from kinect_retarget.blender.rig import anim  # noqa: E402
from kinect_retarget.blender.ui import operators  # noqa: E402
from kinect_retarget.blender.capture import session as live  # noqa: E402
from kinect_retarget.blender.ui import settings as ui_settings  # noqa: E402
from kinect_retarget.core.ik import SEGMENTS  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import read_krec, write_krec  # noqa: E402
from kinect_retarget.io import krec  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")


class StandInOperator:
    """Start Capture's own methods on a plain object (an Operator cannot be made outside an operator call)."""

    modal = operators.KINECT_OT_start_capture.modal
    cancel = operators.KINECT_OT_start_capture.cancel
    _finish = operators.KINECT_OT_start_capture._finish
    _remove_timer = operators.KINECT_OT_start_capture._remove_timer
    _timer = None

    def __init__(self):
        self.reports = []

    def report(self, level, message):
        self.reports.append((set(level), message))


@pytest.fixture
def scene(tmp_path):
    kinect_retarget.register()
    take = tmp_path / "two.krec"
    write_krec(take, read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton"))
    settings = bpy.context.scene.kinect
    settings.replay_path = str(take)
    settings.replay_loop = True
    for name in ("mixamo", "mixamo_short"):
        slot = settings.slots.add()
        slot.armature = make_fixtures.make_fixture(name, with_mesh=False)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    prefs_take_folder = tmp_path / "takes"
    original = operators.prefs.take_folder
    operators.prefs.take_folder = lambda context=None: prefs_take_folder
    yield scene
    operators.prefs.take_folder = original
    live.stop_active("test ended")
    kinect_retarget.unregister()


def _event(kind):
    return SimpleNamespace(type=kind, value="PRESS")


def _quats(obj):
    buf = np.empty(4 * len(obj.pose.bones), dtype=np.float32)
    obj.pose.bones.foreach_get("rotation_quaternion", buf)
    return buf.reshape(-1, 4)


def test_modal_ticks_on_timer_and_ends_on_esc(scene):
    assert bpy.ops.kinect.start_capture() == {"FINISHED"}  # background: no window, so no modal handler
    session = live.active_session()
    assert session is not None and session.running
    op = StandInOperator()
    rig = scene.kinect.slots[0].armature
    rest = _quats(rig).copy()
    # A mouse move does not tick; TIMER events do.
    assert op.modal(bpy.context, _event("MOUSEMOVE")) == {"PASS_THROUGH"}
    assert session.stats.frames_received == 0
    deadline = time.monotonic() + 60
    while session.stats.frames_received < 20 and time.monotonic() < deadline:
        assert op.modal(bpy.context, _event("TIMER")) == {"PASS_THROUGH"}
        time.sleep(1 / 30)
    assert session.stats.frames_received >= 20
    assert np.abs(_quats(rig) - rest).max() > 0.05
    client = session.client
    assert op.modal(bpy.context, _event("ESC")) == {"FINISHED"}
    assert live.active_session() is None and not session.running
    assert client.status == "closed" and client.pid is None
    assert any("ESC" in m for _, m in op.reports)


def test_modal_ends_when_stopped_elsewhere(scene):
    bpy.ops.kinect.start_capture()
    op = StandInOperator()
    assert bpy.ops.kinect.stop_capture() == {"FINISHED"}
    assert op.modal(bpy.context, _event("TIMER")) == {"FINISHED"}


def test_modal_ends_and_says_why_when_the_reader_fails_for_good(scene):
    bpy.ops.kinect.start_capture()
    session = live.active_session()
    session.client.restart_enabled = False
    import os
    import signal

    os.kill(session.client.pid, signal.SIGKILL)
    op = StandInOperator()
    deadline = time.monotonic() + 60
    result = {"PASS_THROUGH"}
    while result == {"PASS_THROUGH"} and time.monotonic() < deadline:
        result = op.modal(bpy.context, _event("TIMER"))
        time.sleep(0.02)
    assert result == {"FINISHED"}
    assert live.active_session() is None
    assert any("SIGKILL" in m for _, m in op.reports), op.reports


def test_record_stop_bake_through_the_operators(scene):
    bpy.ops.kinect.start_capture()
    session = live.active_session()
    bpy.ops.kinect.record()
    assert session.recording
    deadline = time.monotonic() + 60
    while session.stats.frames_recorded < 45 and time.monotonic() < deadline:
        session.tick()
        time.sleep(1 / 30)
    bpy.ops.kinect.record()  # stops recording, lists the take
    assert not session.recording
    settings = scene.kinect
    assert len(settings.takes) == 1 and settings.takes[0].frames == session.stats.frames_recorded
    bpy.ops.kinect.calibrate(mode="tpose")
    assert settings.slots[0].shoulder_width > 0.1 and settings.slots[0].performer_hip_height > 0.3
    lengths = {name: getattr(settings.slots[0], name) for name in SEGMENTS}
    assert all(0.1 < v < 0.7 for v in lengths.values()), lengths  # limb lengths of a person, metres
    assert abs(lengths["thigh_l"] - lengths["thigh_r"]) < 0.08
    config = ui_settings.slot_config(settings.slots[0])
    assert config.calibration["forearm_r"] == lengths["forearm_r"]
    from kinect_retarget.blender.rig.driver import pipeline_settings

    turning = pipeline_settings(config, session.header).turning  # the T-pose widths seed the turning filter
    assert turning.frontal_widths == pytest.approx((settings.slots[0].shoulder_width, settings.slots[0].hip_width))
    bpy.ops.kinect.stop_capture()
    settings.bake_push_nla = True
    assert bpy.ops.kinect.bake() == {"FINISHED"}
    for slot in settings.slots:
        obj = slot.armature
        assert obj.animation_data.action is None  # pushed down to the NLA
        strips = obj.animation_data.nla_tracks["Kinect"].strips
        assert len(strips) == 1 and strips[0].action.name.startswith(obj.name)
    bpy.ops.kinect.calibrate(mode="turn")
    assert settings.slots[0].turn_high > settings.slots[0].turn_low > 0
    bpy.ops.kinect.reset_rest()
    q = _quats(settings.slots[0].armature)
    np.testing.assert_allclose(q, np.tile([1, 0, 0, 0], (len(q), 1)))
    assert bpy.ops.kinect.remove_ik() == {"FINISHED"}


def test_visual_bake_after_live_ik_leaves_no_constraints_to_apply_twice(scene):
    from kinect_retarget.blender.rig import ik

    bpy.ops.kinect.start_capture()
    session = live.active_session()
    deadline = time.monotonic() + 60
    while session.stats.frames_received < 20 and time.monotonic() < deadline:
        session.tick()
        time.sleep(1 / 30)
    rig = scene.kinect.slots[0].armature
    assert ik.has_ik(rig)  # IK is on by default during live capture
    bpy.ops.kinect.stop_capture()
    scene.kinect.bake_mode = "visual"
    assert bpy.ops.kinect.bake(filepath=scene.kinect.replay_path) == {"FINISHED"}
    # The keys hold the IK result: constraints left behind would pull the limbs a second time.
    assert not ik.has_ik(rig)
    assert not any(c.name.startswith(ik.CONSTRAINT_NAME) for pb in rig.pose.bones for c in pb.constraints)


def test_visual_bake_leaves_the_rig_as_it_was_and_keep_ik_bakes_the_targets(scene):
    from kinect_retarget.blender.rig import ik

    settings = scene.kinect
    rig = settings.slots[0].armature
    objects_before = set(bpy.data.objects.keys())
    settings.bake_mode = "visual"
    assert bpy.ops.kinect.bake(filepath=settings.replay_path) == {"FINISHED"}
    action, slot = anim.active(rig)
    frames = {len(fc.keyframe_points) for fc in anim.fcurves(action, slot)}
    assert len(frames) == 1 and frames.pop() > 50
    assert not ik.has_ik(rig) and set(bpy.data.objects.keys()) == objects_before
    settings.bake_mode = "keep_ik"
    assert bpy.ops.kinect.bake(filepath=settings.replay_path) == {"FINISHED"}
    assert ik.has_ik(rig)  # the constraints stay, driven by keyed targets
    moved = {}
    for chain in ("arm.L", "arm.R", "leg.L"):
        target = bpy.data.objects[f"KR {rig.name} {chain} target"]
        t_action, t_slot = anim.active(target)
        curves = sorted(anim.fcurves(t_action, t_slot), key=lambda fc: fc.array_index)
        assert [(fc.data_path, fc.array_index) for fc in curves] == [("location", 0), ("location", 1),
                                                                      ("location", 2)]
        keyed = [anim.read_keys(fc) for fc in curves]
        assert all(len(frames) > 50 for frames, _ in keyed)
        moved[chain] = max(np.ptp(values) for _, values in keyed)
    # The performers wave and beckon: the hand targets travel; a planted foot's target is held.
    assert max(moved["arm.L"], moved["arm.R"]) > 0.05
    assert bpy.ops.kinect.remove_ik() == {"FINISHED"}
    assert not ik.has_ik(rig)


def test_start_without_armature_or_take_is_refused(scene):
    settings = scene.kinect
    settings.slots[0].armature = None
    with pytest.raises(RuntimeError, match="no armature"):
        bpy.ops.kinect.start_capture()
    settings.slots[0].armature = settings.slots[1].armature
    settings.replay_path = ""
    with pytest.raises(RuntimeError, match="no take to replay.*Try the Sample"):
        bpy.ops.kinect.start_capture()
    assert live.active_session() is None


def test_recover_take_after_a_crash(scene, tmp_path):
    folder = tmp_path / "takes"
    folder.mkdir()
    src = read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton")
    crashed = folder / "crashed.krec"
    write_krec(crashed, src)
    with open(crashed, "ab") as fh:
        fh.write(b'{"t": 9.0, "seq": 99, "bod')  # the line being written when Blender died
    (folder / ("crashed.krec" + krec.RECORDING_MARKER)).touch()
    assert bpy.ops.kinect.recover_take() == {"FINISHED"}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        take = read_krec(crashed)
    assert len(take.frames) == len(src.frames)
    assert not (folder / ("crashed.krec" + krec.RECORDING_MARKER)).exists()
    assert [t.name for t in scene.kinect.takes] == ["crashed"]
    bpy.ops.kinect.refresh_takes()
    assert len(scene.kinect.takes) == 1


def test_slot_add_remove_and_devices(scene):
    settings = scene.kinect
    n = len(settings.slots)
    bpy.ops.kinect.slot_add()
    assert len(settings.slots) == n + 1 and settings.active_slot == n
    bpy.ops.kinect.slot_remove()
    assert len(settings.slots) == n
    assert bpy.ops.kinect.refresh_devices() == {"FINISHED"}
    assert isinstance(operators.DEVICE_CACHE, list)
    for device in operators.DEVICE_CACHE:
        assert {"name", "missing"} <= set(device)
