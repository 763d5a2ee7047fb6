"""Takes after capture: resampling to 29.97, latency offset, key reduction, trim, scrub; hands-free and feedback."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import kinect_retarget  # noqa: E402
from kinect_retarget.blender.rig import anim  # noqa: E402
from kinect_retarget.blender.takes import bake as takebake  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.core.skeleton import HAND_LASSO, HAND_OPEN, J, Take  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import read_krec, write_krec  # noqa: E402
from kinect_retarget.core import takeplan  # noqa: E402
from kinect_retarget.core import quat  # noqa: E402
from kinect_retarget.core import framing  # noqa: E402
from kinect_retarget.blender.ui import settings as ui_settings  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from kinect_retarget.blender import config as bconfig  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")
NTU = SAMPLES / "ntu" / "synthetic_two_body.skeleton"


def test_resample_plan_at_2997_and_with_a_latency_offset():
    times = np.arange(90) / 30.0  # 3 s at 30 fps
    present = np.ones(90, dtype=bool)
    fps = 30000 / 1001
    frames, lo, hi, alpha = takeplan.resample_plan(times, present, fps=fps, frame_start=1)
    assert frames[0] == 1 and frames[-1] == 1 + np.floor(times[-1] * fps)
    np.testing.assert_array_equal(np.diff(frames), 1)
    # Each key samples the take at (frame - 1) / 29.97 s.
    sampled = times[lo] * (1 - alpha) + times[hi] * alpha
    np.testing.assert_allclose(sampled, (frames - 1) / fps, atol=1e-9)
    late, *_ = takeplan.resample_plan(times, present, fps=fps, frame_start=1, offset_s=0.1)
    assert late[0] == 1 + np.ceil(0.1 * fps) and late[-1] == 1 + np.floor((times[-1] + 0.1) * fps)


def test_resample_holds_across_a_gap():
    times = np.arange(40) / 30.0
    present = np.ones(40, dtype=bool)
    present[10:30] = False  # 0.7 s away
    frames, lo, hi, alpha = takeplan.resample_plan(times, present, fps=30, frame_start=0)
    assert len(frames) == 40
    gap = (frames > 9) & (frames < 30)
    assert np.all(lo[gap] == 9) and np.all(alpha[gap] == 0)


def test_quaternions_stay_in_one_hemisphere(rng):
    q = rng.normal(size=(50, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    out = quat.hemisphere_continuous(q * np.where(rng.random((50, 3, 1)) < 0.5, -1, 1), axis=0)
    assert np.all((out[1:] * out[:-1]).sum(-1) >= 0)
    smooth = np.stack([np.cos(np.linspace(0, 3, 60)), np.sin(np.linspace(0, 3, 60)), 0 * np.ones(60),
                       np.zeros(60)], -1)[:, None]
    flipped = smooth * np.where(np.arange(60) % 7 == 3, -1.0, 1.0)[:, None, None]
    fixed = quat.hemisphere_continuous(flipped, axis=0)
    assert np.all((fixed[1:] * fixed[:-1]).sum(-1) > 0)
    np.testing.assert_allclose(np.abs(fixed), np.abs(smooth))


def test_reduce_keys_within_tolerance(rng):
    frames = np.arange(200, dtype=float)
    line = np.c_[frames * 0.01, -frames * 0.02]
    assert list(takeplan.reduce_keys(frames, line, 1e-6)) == [0, 199]
    wave = np.c_[np.sin(frames / 15.0), np.cos(frames / 9.0)]
    keep = takeplan.reduce_keys(frames, wave, 0.01)
    assert 5 < len(keep) < 150
    rebuilt = np.stack([np.interp(frames, frames[keep], wave[keep, c]) for c in range(2)], -1)
    assert np.linalg.norm(rebuilt - wave, axis=1).max() <= 0.01 + 1e-12


def test_gesture_trigger_fires_once_per_hold():
    trig = framing.GestureTrigger(hold_s=1.0)
    fired = [trig.update(i / 30, (HAND_LASSO, HAND_OPEN)) for i in range(60)]
    assert sum(fired) == 1 and fired.index(True) == 30
    assert not trig.update(2.1, None)
    assert not any(trig.update(2.2 + i / 30, (HAND_OPEN, HAND_LASSO)) for i in range(29))
    assert trig.update(2.2 + 30 / 30, (HAND_OPEN, HAND_LASSO))


def test_framing_feedback():
    p = np.zeros((25, 3))
    s = np.full(25, 2, dtype=np.int8)
    p[J["SpineBase"], 2] = 2.5
    assert framing.framing_feedback(p, s) is None
    assert "left edge" in framing.framing_feedback(p, s, clipped=framing.EDGE_LEFT)
    assert "feet" in framing.framing_feedback(p, s, clipped=framing.EDGE_BOTTOM)
    p[J["SpineBase"], 2] = 0.7
    assert "too near" in framing.framing_feedback(p, s)
    p[J["SpineBase"], 2] = 4.6
    assert "too far" in framing.framing_feedback(p, s)
    assert framing.framing_feedback(p, s, space="blender_world") is None
    s[:12] = 0
    assert "out of frame" in framing.framing_feedback(p, s)


@pytest.fixture
def rig():
    return make_fixtures.make_fixture("mixamo", with_mesh=False)


def test_bake_at_2997_with_reduction_trim_and_progress(rig, tmp_path):
    take = read_take(NTU)
    path = tmp_path / "t.krec"
    write_krec(path, take)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.001
    scene.frame_start = 1
    full = takebake.bake_take(scene, path, [SlotConfig(rig.name)])[rig.name]
    slot = anim.slot_for(full, rig)
    fc_full = {(fc.data_path, fc.array_index): fc for fc in anim.fcurves(full, slot)}
    some = next(iter(fc_full.values()))
    frames, _ = anim.read_keys(some)
    t_last = take.frames[-1].t - take.frames[0].t
    assert frames[0] == 1 and frames[-1] == 1 + np.floor(t_last * 30 / 1.001)

    options = bconfig.BakeOptions(tolerance_deg=0.5)
    reduced = takebake.bake_take(scene, path, [SlotConfig(rig.name)], options,
                                 window_manager=bpy.context.window_manager)[rig.name]
    fc_red = {(fc.data_path, fc.array_index): fc for fc in anim.fcurves(reduced, slot)}
    assert set(fc_red) == set(fc_full)
    total_full = sum(len(fc.keyframe_points) for fc in fc_full.values())
    total_red = sum(len(fc.keyframe_points) for fc in fc_red.values())
    assert total_red < 0.8 * total_full
    # Within the tolerance: each reduced rotation curve matches the full bake at every frame
    # (per bone the 4-vector error is at most radians(0.5)/2, so each component is too).
    for key, fc in fc_red.items():
        if key[0].endswith("rotation_quaternion"):
            for f in frames:
                assert abs(fc.evaluate(f) - fc_full[key].evaluate(f)) <= np.radians(0.5) / 2 + 1e-5

    trimmed = takebake.bake_take(scene, path, [SlotConfig(rig.name)],
                                 bconfig.BakeOptions(trim_start=0.5, trim_end=0.2))[rig.name]
    trim_frames, _ = anim.read_keys(anim.fcurves(trimmed, slot)[0])
    # The trimmed take starts 0.5 s later on the same first scene frame and ends 0.7 s sooner.
    assert trim_frames[0] == 1
    assert abs(trim_frames[-1] - (1 + (t_last - 0.7) * 30 / 1.001)) <= 1.0


def test_scrub_poses_the_rig_from_the_take_without_baking(rig, tmp_path):
    kinect_retarget.register()
    try:
        path = tmp_path / "t.krec"
        write_krec(path, read_take(NTU))
        settings = bpy.context.scene.kinect
        settings.slots.add().armature = rig
        ui_settings.add_take_to_browser(settings, path)
        assert settings.takes[0].frames == 60 and settings.takes[0].bodies == 2
        buf = np.empty(4 * len(rig.pose.bones), dtype=np.float32)
        settings.scrub_time = 0.2
        rig.pose.bones.foreach_get("rotation_quaternion", buf)
        first = buf.copy()
        settings.scrub_time = 1.5
        rig.pose.bones.foreach_get("rotation_quaternion", buf)
        assert np.abs(buf - first).max() > 1e-3
        assert rig.animation_data is None or rig.animation_data.action is None  # nothing was baked
    finally:
        kinect_retarget.unregister()


def test_hands_free_gesture_and_countdown_start_recording(rig, tmp_path):
    take = read_take(NTU)
    frames = []
    for f in take.frames:
        bodies = [dataclasses.replace(b, hands=(HAND_LASSO if f.t < 1.5 else HAND_OPEN, HAND_OPEN))
                  for b in f.bodies]
        frames.append(dataclasses.replace(f, bodies=bodies))
    path = tmp_path / "lasso.krec"
    write_krec(path, Take(take.header, frames))
    session = live_session([SlotConfig(rig.name)], reader_args=["--source", "replay", "--input", str(path)],
                             take_dir=tmp_path / "takes", hands_free=True)
    session.start()
    try:
        deadline = time.monotonic() + 60
        while not session.recording and time.monotonic() < deadline:
            session.tick()
            time.sleep(1 / 30)
        assert session.recording
        assert any("gesture" in m for m in session.take_events())
        session.stop_recording()
        session.schedule_recording(0.2)
        assert session.countdown_active and not session.recording
        deadline = time.monotonic() + 60
        while not session.recording and time.monotonic() < deadline:
            session.tick()
            time.sleep(0.02)
        assert session.recording and not session.countdown_active
    finally:
        session.stop()
    assert read_krec(session.take_path).header.meta["recorded_by"] == "kinect_retarget"


def test_rename_take_renames_the_file_safely(rig, tmp_path):
    kinect_retarget.register()
    try:
        settings = bpy.context.scene.kinect
        first, second = tmp_path / "first.krec", tmp_path / "second.krec"
        write_krec(first, read_take(NTU))
        write_krec(second, read_take(NTU))
        (tmp_path / "first.truth.npz").write_bytes(b"sidecar")
        ui_settings.add_take_to_browser(settings, first)
        ui_settings.add_take_to_browser(settings, second)
        settings.active_take = 0
        entry = settings.takes[0]
        entry.name = "jump take.krec"  # typed with the extension: not doubled
        assert bpy.ops.kinect.rename_take() == {"FINISHED"}
        renamed = tmp_path / "jump take.krec"
        assert renamed.is_file() and not first.exists()
        assert (tmp_path / "jump take.truth.npz").read_bytes() == b"sidecar"
        assert entry.filepath == str(renamed) and entry.name == "jump take"
        assert len(read_krec(renamed).frames) == entry.frames
        # Never over another take; nothing changes on a refusal.
        before = sorted(p.name for p in tmp_path.iterdir())
        entry.name = "second"
        with pytest.raises(RuntimeError, match="already exists"):
            bpy.ops.kinect.rename_take()
        for bad in ("", "../up", "a/b"):
            with pytest.raises(kinect_retarget.errors.ConfigError):
                ui_settings.rename_take(entry, bad)
        assert sorted(p.name for p in tmp_path.iterdir()) == before
        assert read_krec(second).frames and entry.filepath == str(renamed)
        # A take still being recorded keeps its name.
        marker = tmp_path / "jump take.krec.recording"
        marker.write_text("")
        with pytest.raises(kinect_retarget.errors.ConfigError, match="being recorded"):
            ui_settings.rename_take(entry, "later")
        marker.unlink()
        assert ui_settings.rename_take(entry, "later") == tmp_path / "later.krec"
    finally:
        kinect_retarget.unregister()
