"""CaptureSession against the real reader subprocess: two performers live, recording, SIGKILL, bake."""

from __future__ import annotations

import os
import signal
import time
import warnings

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig import anim  # noqa: E402
from kinect_retarget.blender.takes import bake as takebake  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import read_krec, write_krec  # noqa: E402
from kinect_retarget.io import krec  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

NTU_TWO_BODIES = SAMPLES / "ntu" / "synthetic_two_body.skeleton"
TICK = 1.0 / 30.0


@pytest.fixture
def two_body_take(tmp_path):
    """The committed synthetic two-body NTU-layout take (60 frames, 30 fps) as a .krec."""
    path = tmp_path / "two.krec"
    write_krec(path, read_take(NTU_TWO_BODIES))
    return path


@pytest.fixture
def two_rigs():
    a = make_fixtures.make_fixture("mixamo", with_mesh=False)
    b = make_fixtures.make_fixture("mixamo_tall", with_mesh=False)
    return a, b


def _quats(obj) -> np.ndarray:
    buf = np.empty(4 * len(obj.pose.bones), dtype=np.float32)
    obj.pose.bones.foreach_get("rotation_quaternion", buf)
    return buf.reshape(-1, 4)


def _tick_until(session, predicate, timeout=60.0):  # an upper bound for a loaded machine, not a speed check
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        session.tick()
        if predicate():
            return True
        time.sleep(TICK)
    return False


def _session(rigs, take, tmp_path, **kw):
    return live_session([SlotConfig(r.name) for r in rigs],
                          reader_args=["--source", "replay", "--input", str(take), "--loop"],
                          take_dir=tmp_path / "takes", **kw)


def test_two_performers_move_live_and_bake_keys_every_frame(two_body_take, two_rigs, tmp_path):
    a, b = two_rigs
    rest_a, rest_b = _quats(a).copy(), _quats(b).copy()
    session = _session(two_rigs, two_body_take, tmp_path)
    session.start()
    try:
        take_path = session.start_recording()
        moved = []
        seen = set()  # bodies in the newest frame of each tick (the take has stretches of 1 and 0 bodies)

        def enough():
            seen.add(session.stats.bodies)
            return session.stats.frames_received >= 75

        assert _tick_until(session, enough)
        # Both rigs moved away from rest, each in its own way.
        for obj, rest in ((a, rest_a), (b, rest_b)):
            moved.append(np.abs(_quats(obj) - rest).max())
        assert min(moved) > 0.05
        # Left to right: the NTU body further to the camera's +x is further left on screen → slot 0.
        ids = session.binder.body_ids()
        assert ids == ["72057594037931901", "72057594037931648"]
        # Which frame is newest when the count is reached depends on the machine's load: frames 20–34 of
        # the take hold one body. Every tick saw at most the take's two, and the two-body frames were seen.
        assert session.stats.fps_in > 5 and max(seen) == 2, seen
        lat = session.latency_percentiles()
        assert 0 <= lat["latency_ms_p50"] <= lat["latency_ms_p95"]
        received = session.stats.frames_received
    finally:
        session.stop()
    assert session.client is None
    take = read_krec(take_path)
    assert len(take.frames) == received
    assert take.header.meta["slots"][0]["armature"] == a.name
    assert take.frames[0].meta["slots"] == {"0": ids[0], "1": ids[1]}
    assert not os.path.exists(str(take_path) + krec.RECORDING_MARKER)

    scene = bpy.context.scene
    scene.frame_start = 1
    scene.render.fps, scene.render.fps_base = 30, 1.0
    actions = takebake.bake_take(scene, take_path, [SlotConfig(a.name), SlotConfig(b.name)])
    assert set(actions) == {a.name, b.name}
    duration = take.frames[-1].t - take.frames[0].t
    for obj in (a, b):
        action, slot = anim.active(obj)
        assert action is actions[obj.name]
        curves = {(fc.data_path, fc.array_index): fc for fc in anim.fcurves(action, slot)}
        from kinect_retarget.blender.rig.driver import Driver

        driver = Driver(obj, SlotConfig(obj.name), take.header, session.camera)
        expected_frames = np.arange(1, 1 + int(np.floor(duration * 30 + 1e-6)) + 1)
        for bone in driver.mapped_names:
            for c in range(4):
                fc = curves[(f'pose.bones["{bone}"].rotation_quaternion', c)]
                frames, _ = anim.read_keys(fc)
                np.testing.assert_array_equal(frames, expected_frames)
        assert (f'pose.bones["{driver.root_bone}"].location', 2) in curves


def test_reader_killed_mid_capture_is_restarted_and_the_take_keeps_every_frame(two_body_take, two_rigs, tmp_path):
    session = _session(two_rigs, two_body_take, tmp_path)
    session.start()
    seen: list[tuple[int, float]] = []
    drain = session.client.drain

    def recording_drain():  # remember every frame the session received, in order
        frames = drain()
        seen.extend((f.seq, f.t) for f in frames)
        return frames

    session.client.drain = recording_drain
    try:
        take_path = session.start_recording()
        assert _tick_until(session, lambda: len(seen) >= 20)
        first_pid = session.client.pid
        os.kill(first_pid, signal.SIGKILL)
        received_before_kill = len(seen)
        assert _tick_until(session, lambda: session.stats.restarts >= 1)
        messages = session.take_events()
        assert any("restarted" in m and "SIGKILL" in m for m in messages), messages
        # Frames the killed reader left in the pipe arrive first: wait for the new reader's own.
        assert _tick_until(session, lambda: session.client.generation >= 2 and len(seen) >= received_before_kill + 10)
        assert session.client.pid not in (None, first_pid)
    finally:
        session.stop()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the take ends cleanly: no truncated line
        take = read_krec(take_path)
    assert [(f.seq, f.t) for f in take.frames] == seen
    assert len(take.frames) > received_before_kill


def test_rig_with_an_action_is_muted_during_capture_and_restored(two_body_take, two_rigs, tmp_path):
    a, b = two_rigs
    action, slot = anim.new_action("walk", a)
    anim.assign(a, action, slot)
    from kinect_retarget.reader.client import ReaderClient

    client = ReaderClient(["--source", "replay", "--input", str(two_body_take), "--loop"])  # handed in unstarted
    session = live_session([SlotConfig(r.name) for r in two_rigs], client=client)
    session.start()
    assert client.status == "running"
    try:
        assert a.animation_data.action is None
    finally:
        session.stop()
    assert anim.active(a)[0] is action


def test_a_reader_that_cannot_start_says_why(two_rigs, tmp_path):
    session = live_session([SlotConfig(two_rigs[0].name)],
                             reader_args=["--source", "replay", "--input", str(tmp_path / "missing.krec")])
    from kinect_retarget.errors import ReaderError

    with pytest.raises(ReaderError, match="missing.krec"):
        session.start()
    assert not session.running and session.client is None


def test_slot_with_a_missing_armature_is_refused_by_name(two_body_take, tmp_path):
    from kinect_retarget.errors import RigError

    session = live_session([SlotConfig("NoSuchRig")],
                             reader_args=["--source", "replay", "--input", str(two_body_take)])
    with pytest.raises(RigError, match="NoSuchRig"):
        session.start()
    assert session.client is None


def test_ik_slot_moves_its_targets_live_and_remove_ik_cleans_up(two_body_take, tmp_path):
    from kinect_retarget.blender.rig import driver as capture_backends
    from kinect_retarget.blender.rig import ik

    rig = make_fixtures.make_fixture("mixamo", with_mesh=False)
    objects_before = set(bpy.data.objects.keys())
    session = live_session([SlotConfig(rig.name, use_ik=True, ik_spine=False)],
                             reader_args=["--source", "replay", "--input", str(two_body_take), "--loop"])
    session.start()
    try:
        live_ik = session.performers[0].ik
        assert live_ik is not None and "leg.L" in live_ik.chains
        target = bpy.data.objects[f"KR {rig.name} leg.L target"]
        start = np.array(target.location)
        assert _tick_until(session, lambda: session.stats.frames_received >= 30)
        assert np.linalg.norm(np.array(target.location) - start) > 0.01
        constraint = rig.pose.bones[live_ik.rig.chains["leg.L"].bones[-1]].constraints[f"{ik.CONSTRAINT_NAME} leg.L"]
        assert constraint.influence > 0
    finally:
        session.stop()
    assert ik.has_ik(rig)  # the set-up stays after capture …
    assert capture_backends.remove_ik([rig]) == 1  # … until Remove IK Set-up
    assert not ik.has_ik(rig)
    assert set(bpy.data.objects.keys()) == objects_before


def test_non_blocking_start_finishes_in_the_ticks(two_body_take, two_rigs, tmp_path):
    session = _session(two_rigs, two_body_take, tmp_path)
    session.start(wait=False)
    assert session.running and not session.ready  # returned before the reader's hello
    try:
        assert _tick_until(session, lambda: session.ready and session.stats.frames_received > 0)
        assert len(session.performers) == 2
    finally:
        session.stop()


def test_non_blocking_start_of_a_reader_that_cannot_start_fails_in_a_tick(two_rigs, tmp_path):
    from kinect_retarget.errors import ReaderError

    session = live_session([SlotConfig(two_rigs[0].name)],
                             reader_args=["--source", "replay", "--input", str(tmp_path / "gone.krec")])
    session.start(wait=False)
    with pytest.raises(ReaderError, match="gone.krec"):
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            session.tick()
            time.sleep(0.02)
    assert not session.running and session.client is None
