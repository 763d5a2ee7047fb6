"""Action-driven rigs through the real reader and session: a known gesture plays the deer's Action, stillness waits."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.actions import player as actions_live  # noqa: E402
from kinect_retarget.blender.capture import extensions as live_extras  # noqa: E402
from kinect_retarget.blender.takes import bake as takebake  # noqa: E402
from kinect_retarget.blender.actions.player import Stretch  # noqa: E402
from kinect_retarget.blender.config import ActionBinding  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.core.skeleton import Body, Frame, Take  # noqa: E402
from kinect_retarget.errors import ConfigError, RigError  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from kinect_retarget.blender.capture.extensions import teaching  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from kinect_retarget.blender.capture.extensions import action_players  # noqa: E402
from kinect_retarget.blender.actions import teach as actions_teach  # noqa: E402
from kinect_retarget.blender.actions import bake as actions_bake  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

WAVE = SAMPLES / "labanotation" / "Ges01_wavehand.csv"
NECK = 'pose.bones["neck"].rotation_quaternion'
SPEED = 2.0  # replay twice as fast: the recognizer runs on take time and sees every frame


@pytest.fixture
def deer():
    obj = make_fixtures.make_fixture("deer", with_mesh=False)
    return obj


def _nod_action(obj, name="deer_nod"):
    """An Action bowing the deer's neck 90° about X over 20 frames and back."""
    from kinect_retarget.blender.rig import anim

    action, slot = anim.new_action(name, obj)
    frames = np.array([1.0, 11.0, 21.0])
    anim.write_channels(action, slot, frames, {(NECK, 0): np.array([1.0, 0.7071, 1.0]),
                                               (NECK, 1): np.array([0.0, 0.7071, 0.0]),
                                               (NECK, 2): np.zeros(3), (NECK, 3): np.zeros(3)})
    action.use_fake_user = True  # unassigned, like an Action of a rig library
    return action


@pytest.fixture
def wave_take(tmp_path):
    path = tmp_path / "wave.krec"
    write_krec(path, read_take(WAVE))
    return path


@pytest.fixture
def still_take(tmp_path):
    """The wave take's first pose held for 5 s: a performer who does nothing."""
    take = read_take(WAVE)
    body = take.frames[0].bodies[0]
    frames = [Frame(t=k / 30.0, seq=k, bodies=[Body(body.id, body.positions.copy(), body.states.copy())])
              for k in range(150)]
    path = tmp_path / "still.krec"
    write_krec(path, Take(take.header, frames))
    return path


def _session(obj, take, tmp_path, **slot_kw):
    config = SlotConfig(obj.name, mode="actions", **slot_kw)
    return live_session([config], reader_args=["--source", "replay", "--input", str(take), "--loop",
                                                 "--speed", f"{SPEED:g}"], take_dir=tmp_path / "takes")


def _tick_until(session, predicate, timeout=60.0):  # an upper bound for a loaded machine
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        session.tick()
        if predicate():
            return True
        time.sleep(1 / 60)
    return False


def _evaluated_neck(obj) -> np.ndarray:
    bpy.context.view_layer.update()
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return np.array(ev.pose.bones["neck"].rotation_quaternion)


def test_a_wave_replayed_live_plays_the_mapped_action_and_stop_cleans_up(deer, wave_take, tmp_path):
    nod = _nod_action(deer)
    legs_rest = np.array(deer.pose.bones["thigh_front.L"].rotation_quaternion)
    session = _session(deer, wave_take, tmp_path, actions=(ActionBinding("wave_hand", nod.name, blend_in=0.2),))
    session.start()
    try:
        player = action_players(session)[0]
        track = deer.animation_data.nla_tracks.get(actions_live.LIVE_TRACK_PREFIX + "wave_hand")
        assert track is not None and track.strips[0].action == nod
        assert np.allclose(_evaluated_neck(deer), [1, 0, 0, 0], atol=1e-4)  # waiting at rest
        assert _tick_until(session, lambda: player.playing == "wave_hand")
        started = player.stretches[-1].start
        # Within the first window plus the two agreeing decisions (1.5 s + 2 × 0.25 s, and the fill margin).
        assert started < 2.5
        assert _tick_until(session, lambda: track.strips[0].influence > 0.99)
        assert action_players(session)[0].status().startswith("wave_hand")
        assert np.abs(_evaluated_neck(deer) - [1, 0, 0, 0]).max() > 0.05  # the nod plays
        # The slot is not posed joint by joint: the legs stay where they were.
        assert np.allclose(deer.pose.bones["thigh_front.L"].rotation_quaternion, legs_rest)
        # It loops: the strip time wraps inside the Action's range.
        times = set()
        for _ in range(40):
            session.tick()
            times.add(round(track.strips[0].strip_time, 1))
            time.sleep(1 / 60)
        assert len(times) > 3 and min(times) >= 1.0 and max(times) <= 21.0
    finally:
        session.stop()
    assert deer.animation_data.nla_tracks.get(actions_live.LIVE_TRACK_PREFIX + "wave_hand") is None
    assert action_players(session) == {}


def test_a_still_performer_leaves_the_rig_waiting(deer, still_take, tmp_path):
    nod = _nod_action(deer)
    session = _session(deer, still_take, tmp_path, actions=(ActionBinding("wave_hand", nod.name),))
    session.start()
    try:
        player = action_players(session)[0]
        # Long enough for several full windows of take time (1.5 s each, decided every 0.25 s).
        assert _tick_until(session, lambda: player.now is not None and player.now > 3.0)
        assert player.label is None and player.playing is None
        assert "waiting" in player.status()
        strip = deer.animation_data.nla_tracks[actions_live.LIVE_TRACK_PREFIX + "wave_hand"].strips[0]
        assert strip.influence == 0.0
        assert np.allclose(_evaluated_neck(deer), [1, 0, 0, 0], atol=1e-4)
    finally:
        session.stop()


def test_an_idle_action_plays_while_waiting(deer, still_take, tmp_path):
    nod = _nod_action(deer)
    idle = _nod_action(deer, "deer_idle")
    session = _session(deer, still_take, tmp_path, actions=(ActionBinding("wave_hand", nod.name),),
                       idle_action=idle.name)
    session.start()
    try:
        assert _tick_until(session, lambda: action_players(session)[0].now is not None
                           and action_players(session)[0].now > 0.4)
        strip = deer.animation_data.nla_tracks[actions_live.IDLE_TRACK].strips[0]
        assert strip.influence == 1.0 and strip.strip_time > 1.0
    finally:
        session.stop()
    assert deer.animation_data.nla_tracks.get(actions_live.IDLE_TRACK) is None


def test_bad_mappings_are_refused_by_name_at_start(deer, wave_take, tmp_path):
    nod = _nod_action(deer)
    session = _session(deer, wave_take, tmp_path, actions=(ActionBinding("moonwalk", nod.name),))
    with pytest.raises(ConfigError, match="moonwalk"):
        session.start()
    assert session.client is None and not session.running
    session = _session(deer, wave_take, tmp_path, actions=(ActionBinding("wave_hand", "no such action"),))
    with pytest.raises(RigError, match="no such action"):
        session.start()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    session = _session(deer, wave_take, tmp_path, action_model=str(bad),
                       actions=(ActionBinding("wave_hand", nod.name),))
    with pytest.raises(Exception, match="not an action model"):
        session.start()


def test_bake_places_strips_at_the_recognised_times(deer, wave_take):
    nod = _nod_action(deer)
    scene = bpy.context.scene
    scene.render.fps, scene.frame_start = 30, 1
    config = SlotConfig(deer.name, mode="actions",
                        actions=(ActionBinding("wave_hand", nod.name, blend_in=0.5, blend_out=0.5),))
    strips: dict = {}
    actions = takebake.bake_take(scene, wave_take, [config], strips_out=strips)
    assert deer.name not in actions  # no FK keys for an action slot
    (strip,) = strips[deer.name]
    assert strip.action == nod and strip.id_data == deer
    assert deer.animation_data.nla_tracks[actions_bake.BAKE_TRACKS[0]].strips[0] == strip
    # Recognised ~1.7 s into the take (see the live test): frame 1 + 1.7 × 30.
    assert 40 <= strip.frame_start <= 70
    assert strip.blend_in == pytest.approx(15.0)
    assert strip.frame_end >= 150  # loops to the end of the 5.2 s take
    scene.frame_set(int(strip.frame_start) + 25)
    assert np.abs(np.array(deer.pose.bones["neck"].rotation_quaternion) - [1, 0, 0, 0]).max() > 0.05
    scene.frame_set(2)
    assert np.allclose(deer.pose.bones["neck"].rotation_quaternion, [1, 0, 0, 0], atol=1e-4)
    # A re-bake, now with an idle Action underneath, replaces the first bake's strips.
    idle = _nod_action(deer, "deer_idle")
    config = SlotConfig(deer.name, mode="actions", idle_action=idle.name, actions=config.actions)
    strips = {}
    takebake.bake_take(scene, wave_take, [config], strips_out=strips)
    idle_strip, strip = strips[deer.name]
    tracks = deer.animation_data.nla_tracks
    assert len(tracks[actions_bake.BAKE_TRACKS[0]].strips) == 1 and tracks[0].name == actions_live.IDLE_TRACK
    assert idle_strip.action == idle and idle_strip.frame_end >= 150


def test_stretch_weights_cross_fade():
    s = Stretch("a", 1.0, 3.0)
    assert actions_live.stretch_weight(s, 0.5, 0.5, 0.5) == 0.0
    assert actions_live.stretch_weight(s, 1.25, 0.5, 0.5) == pytest.approx(0.5)
    assert actions_live.stretch_weight(s, 2.0, 0.5, 0.5) == 1.0
    assert actions_live.stretch_weight(s, 3.25, 0.5, 0.5) == pytest.approx(0.5)
    assert actions_live.stretch_weight(s, 4.0, 0.5, 0.5) == 0.0
    assert actions_live.stretch_weight(Stretch("a", 1.0), 9.0, 0.5, 0.5) == 1.0


def test_teach_records_a_labelled_take_and_retrains(deer, wave_take, tmp_path):
    nod = _nod_action(deer)
    session = _session(deer, wave_take, tmp_path, actions=(ActionBinding("wave_hand", nod.name),))
    session.start()
    try:
        with pytest.raises(ConfigError, match="label"):
            live_extras.start_teaching(session, "no spaces!", 3.0)
        take = live_extras.start_teaching(session, "my_wave", 2.5)
        assert _tick_until(session, lambda: teaching(session) is None, timeout=60)
        assert not session.recording
        manifest = tmp_path / "takes" / "teach" / "manifest.json"
        entries = json.loads(manifest.read_text())
        assert entries == [{"file": take.name, "label": "my_wave", "subject": "user"}]
        assert len(read_take(take).frames) > 30
        events = session.take_events()
        assert any("my_wave" in e for e in events)
        # A second, different action from the same performer: the still pose.
        still = tmp_path / "takes" / "teach" / "still.krec"
        t = read_take(take)
        first = t.frames[0]
        write_krec(still, Take(t.header, [Frame(k / 30.0, k, first.bodies) for k in range(90)]))
        actions_teach.teach_entry(manifest, still, "stand_still")
        model_path = tmp_path / "takes" / "teach" / "model.npz"
        model = actions_teach.train_model(manifest, model_path, include_bundled=False)
        assert set(model.classes.tolist()) == {"my_wave", "stand_still"}
        live_extras.reload_model(session, 0, str(model_path))
        assert set(action_players(session)[0].model.classes.tolist()) == {"my_wave", "stand_still"}
    finally:
        session.stop()


def test_stopping_the_capture_mid_teach_keeps_the_labelled_take(deer, wave_take, tmp_path):
    nod = _nod_action(deer)
    session = _session(deer, wave_take, tmp_path, actions=(ActionBinding("wave_hand", nod.name),))
    session.start()
    take = live_extras.start_teaching(session, "wave_again", 30.0)
    assert _tick_until(session, lambda: session.stats.frames_recorded > 20)
    assert session.stop() is None  # the labelled take is the teach manifest's, not the take browser's
    entries = json.loads((tmp_path / "takes" / "teach" / "manifest.json").read_text())
    assert entries == [{"file": take.name, "label": "wave_again", "subject": "user"}]
    assert len(read_take(take).frames) > 20
