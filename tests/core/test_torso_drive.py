"""The torso drive: the chest yaw places the shoulders, the spine chain shares the twist (docs/DESIGN.md#torso-drive).

Fast numpy tests on YBot's measured rest skeleton (Mixamo preset); the Rigify fixture's chain is checked in
real Blender in tests/blender/test_retarget.py.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.core import retarget as R
from kinect_retarget.core.chest_yaw import ChestYawEstimator, place_shoulders
from kinect_retarget.core.coords import line_yaw_deg
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings
from kinect_retarget.core.skeleton import J, NUM_JOINTS, TRACKED
from kinect_retarget.errors import ConfigError
from tests.core._retarget_rigs import rest_body, world_heads, ybot_rest

UPPER = [J[n] for n in J if not n.startswith(("Hip", "Knee", "Ankle", "Foot")) and n not in ("SpineBase", "SpineMid")]


@pytest.fixture(scope="module")
def mixamo():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


def _turn(points, deg, centre):
    a = np.radians(deg)
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return (points - centre) @ rot.T + centre


def _yaw_of(rest, heads, left, right):
    return float(line_yaw_deg(heads[..., rest.index(left), :], heads[..., rest.index(right), :]))


def test_the_mixamo_spine_chain_shares_the_chest_twist_in_spine_proportions(mixamo):
    rest = mixamo.rest
    assert [rest.bone_names[b] for b in mixamo.spine_chain] == ["mixamorig:Spine", "mixamorig:Spine1",
                                                                 "mixamorig:Spine2"]
    assert np.all(np.diff(mixamo.spine_share) > 0) and mixamo.spine_share[-1] == 1.0
    assert 0.1 < mixamo.spine_share[0] < 0.25  # the lumbar bone turns little
    assert "mixamorig:Spine" in mixamo.driven_names and "mixamorig:Spine2" in mixamo.driven_names
    body = rest_body(mixamo)
    twisted = body.copy()
    twisted[UPPER] = _turn(body[UPPER], 40.0, body[J["SpineMid"]])
    res = R.retarget_frames(mixamo, twisted)
    heads = world_heads(rest, res.local)
    rest_heads = world_heads(rest, R.retarget_frames(mixamo, body).local)
    shoulder = _yaw_of(rest, heads, "mixamorig:LeftArm", "mixamorig:RightArm")
    assert shoulder - _yaw_of(rest, rest_heads, "mixamorig:LeftArm", "mixamorig:RightArm") == pytest.approx(40.0, abs=0.1)
    # Each spine bone carries its share: the yaw of its own frame (its X axis) relative to rest.
    pose = R.forward_kinematics(rest, res.local)
    rest_pose = R.forward_kinematics(rest, np.tile([1.0, 0, 0, 0], (len(rest.bone_names), 1)))
    om = rest.object_matrix[:3, :3]
    turned = []
    for b in mixamo.spine_chain:
        x, x0 = om @ pose[b, :3, 0], om @ rest_pose[b, :3, 0]
        turned.append(np.degrees(np.arctan2(x0[0] * x[1] - x0[1] * x[0], x0[0] * x[0] + x0[1] * x[1])))
    assert np.allclose(turned, 40.0 * mixamo.spine_share, atol=1.0), turned
    # Without the spread (the chain emptied), everything above the chain's top is exactly where it was.
    bare = copy.copy(mixamo)
    bare.spine_chain, bare.spine_share, bare.spine_ends = np.zeros(0, dtype=np.intp), np.zeros(0), (-1, -1)
    bare_heads = world_heads(rest, R.retarget_frames(bare, twisted).local)
    assert np.abs(bare_heads - heads).max() < 1e-3  # metres: heads stay put, only the spine bones turn


def test_place_shoulders_puts_the_line_at_the_yaw_and_keeps_midpoint_and_heights(mixamo):
    body = rest_body(mixamo)
    body[J["ShoulderLeft"], 2] += 0.02
    out = place_shoulders(body, 30.0, 0.36, leaned=False, centred=False)
    left, right = out[J["ShoulderLeft"]], out[J["ShoulderRight"]]
    assert float(line_yaw_deg(left, right)) == pytest.approx(30.0, abs=1e-9)
    assert np.allclose(0.5 * (left + right), 0.5 * (body[J["ShoulderLeft"]] + body[J["ShoulderRight"]]))
    assert np.hypot(*(left - right)[:2]) == pytest.approx(0.36)
    assert left[2] - right[2] == pytest.approx(body[J["ShoulderLeft"], 2] - body[J["ShoulderRight"], 2])
    # Each arm moves with its shoulder: its segments keep the measured directions and lengths.
    for side in ("Left", "Right"):
        arm = [J[f"{n}{side}"] for n in ("Elbow", "Wrist", "Hand", "HandTip", "Thumb")]
        step = out[J[f"Shoulder{side}"]] - body[J[f"Shoulder{side}"]]
        assert np.linalg.norm(step) > 0.01
        assert np.allclose(out[arm] - body[arm], step)
    moved = {J[f"{n}{side}"] for n in ("Shoulder", "Elbow", "Wrist", "Hand", "HandTip", "Thumb")
             for side in ("Left", "Right")}
    others = [j for j in range(NUM_JOINTS) if j not in moved]
    assert np.array_equal(out[others], body[others])
    uncarried = place_shoulders(body, 30.0, 0.36, leaned=False, centred=False, carry_arms=False)
    assert np.array_equal(uncarried[J["ElbowLeft"]], body[J["ElbowLeft"]])
    body[J["ShoulderRight"]] = np.nan
    assert np.array_equal(place_shoulders(body, 30.0, 0.36), body, equal_nan=True)


def test_a_side_on_midpoint_is_centred_so_the_upper_arm_heads_land_on_the_yaw(mixamo):
    """Side-on, the far shoulder's depth error moves the measured midpoint across the body: uncentred, the
    two clavicles get unequal lengths and the character's upper-arm heads turn off the placed yaw; centred on
    SpineShoulder they land on it. Facing, the measured midpoint is kept."""
    rest = mixamo.rest
    body = rest_body(mixamo)
    centre = body[J["SpineBase"]]
    side_on = _turn(body, 80.0, centre)
    side_on[J["ShoulderLeft"], 1] += 0.16  # the far shoulder 16 cm off in depth (simulator, camera 45°)
    rest_yaw = float(line_yaw_deg(body[J["ShoulderLeft"]], body[J["ShoulderRight"]]))
    target = rest_yaw + 80.0

    def arm_line_yaw(p):
        heads = world_heads(rest, R.retarget_frames(mixamo, p).local)
        return _yaw_of(rest, heads, "mixamorig:LeftArm", "mixamorig:RightArm") - rest_yaw

    centred = place_shoulders(side_on, target, 0.36)
    plain = place_shoulders(side_on, target, 0.36, centred=False)
    assert arm_line_yaw(centred) == pytest.approx(80.0, abs=0.5)
    assert abs(arm_line_yaw(plain) - 80.0) > 2.5
    facing = body.copy()
    facing[J["ShoulderLeft"], 0] += 0.03
    kept = place_shoulders(facing, rest_yaw, 0.36)
    mid = lambda p: 0.5 * (p[J["ShoulderLeft"]] + p[J["ShoulderRight"]])  # noqa: E731
    assert np.allclose(mid(kept), mid(facing), atol=1e-3)


def test_a_leaning_chest_gets_its_twist_at_the_placed_yaw(mixamo):
    """Leaned forward 20° and tilted: the chest bone's frame (the retarget twists it by the shoulder line
    square to SpineMid → SpineShoulder) turns to the placed yaw; without the lean correction it misses."""
    rest = mixamo.rest
    body = rest_body(mixamo)
    upper = [j for j in UPPER if j != J["SpineMid"]]
    a = np.radians(20.0)
    pitch = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    centre = body[J["SpineMid"]]
    leaning = body.copy()
    leaning[upper] = (body[upper] - centre) @ pitch.T + centre
    leaning[J["ShoulderLeft"], 2] += 0.05  # a tilted shoulder line, as a real Kinect gives
    rest_pose = R.forward_kinematics(rest, R.retarget_frames(mixamo, body).local)
    om = rest.object_matrix[:3, :3]
    chest = rest.index("mixamorig:Spine2")
    x0 = om @ rest_pose[chest, :3, 0]

    def frame_yaw(p):
        x = om @ R.forward_kinematics(rest, R.retarget_frames(mixamo, p).local)[chest, :3, 0]
        return float(np.degrees(np.arctan2(x0[0] * x[1] - x0[1] * x[0], x0[0] * x[0] + x0[1] * x[1])))

    rest_yaw = float(line_yaw_deg(body[J["ShoulderLeft"]], body[J["ShoulderRight"]]))
    for target in (-35.0, 35.0):
        placed = place_shoulders(leaning, rest_yaw + target, 0.36)
        assert frame_yaw(placed) == pytest.approx(target, abs=0.05)
    plain = place_shoulders(leaning, rest_yaw + 35.0, 0.36, leaned=False)
    assert abs(frame_yaw(plain) - 35.0) > 0.5


def _turning_take(rig, yaws_deg, rate=30.0, depth_noise=0.0, seed=0):
    """The rest body standing 2.5 m in front of the sensor, the whole body turned to ``yaws_deg`` per frame."""
    rng = np.random.default_rng(seed)
    body = rest_body(rig)
    body = body - np.array([body[J["SpineBase"], 0], body[J["SpineBase"], 1], 0.0]) + np.array([0.0, 2.5, 0.0])
    frames = np.stack([_turn(body, y, body[J["SpineBase"]]) for y in yaws_deg])
    frames[..., 1] += rng.normal(0.0, depth_noise, size=frames.shape[:-1])
    times = np.arange(len(yaws_deg)) / rate
    return times, frames, np.full(frames.shape[:-1], TRACKED, dtype=np.int8)


def test_the_character_shoulders_follow_the_chest_yaw_through_side_on_without_a_flip(mixamo):
    yaws = np.concatenate([np.zeros(60), np.linspace(0.0, 120.0, 120), np.full(30, 120.0)])
    t, p, s = _turning_take(mixamo, yaws, depth_noise=0.01)
    pipe = PerformerPipeline(mixamo, PipelineSettings(use_root=False, swaps_when_back_facing=False))
    res = pipe.run(t, p, s)
    heads = world_heads(mixamo.rest, res.quats)
    rest = mixamo.rest
    shoulder = np.degrees(np.unwrap(np.radians(line_yaw_deg(heads[:, rest.index("mixamorig:LeftArm")],
                                                                 heads[:, rest.index("mixamorig:RightArm")]))))
    # The character's shoulder line is where the chest drive put it ...
    ok = np.isfinite(res.chest_yaw_deg)
    assert ok[30:].all()
    assert np.abs(shoulder[ok] - res.chest_yaw_deg[ok]).max() < 1.5
    # ... and it turns with the performer through side-on (90°) without a jump or a flip.
    offset = np.median(shoulder[:60] - yaws[:60])
    err = np.abs(shoulder - offset - yaws)
    assert np.percentile(err[30:], 95) < 12.0, np.percentile(err[30:], 95)
    assert np.abs(np.diff(shoulder)).max() < 10.0


def test_a_still_performer_s_chest_does_not_drift(mixamo):
    t, p, s = _turning_take(mixamo, np.full(300, 20.0), depth_noise=0.01, seed=3)  # 10 s, 1 cm depth noise
    res = PerformerPipeline(mixamo, PipelineSettings(use_root=False, swaps_when_back_facing=False)).run(t, p, s)
    chest = res.chest_yaw_deg[60:]
    assert np.isfinite(chest).all()
    assert np.std(chest) < 2.0 and abs(np.mean(chest[-30:]) - np.mean(chest[:30])) < 1.5
    assert abs(np.median(chest) - 20.0) < 6.0  # the width's calibration bias, constant


def test_live_steps_give_the_bake_result_and_the_drive_setting_is_checked(mixamo):
    yaws = np.concatenate([np.zeros(40), np.linspace(0.0, 60.0, 60)])
    t, p, s = _turning_take(mixamo, yaws, depth_noise=0.01, seed=1)
    settings = PipelineSettings(use_root=False, swaps_when_back_facing=False)
    baked = PerformerPipeline(mixamo, settings).run(t, p, s)
    live = PerformerPipeline(mixamo, settings)
    for f in range(len(t)):
        one = live.step(t[f], p[f], s[f])
        assert np.allclose(np.abs((one.quats * baked.quats[f]).sum(-1)), 1.0, atol=1e-9)
        assert one.chest_yaw_deg == pytest.approx(baked.chest_yaw_deg[f])
    before = PerformerPipeline(mixamo, PipelineSettings(use_root=False, torso_drive="pelvis")).run(t, p, s)
    assert np.isnan(before.chest_yaw_deg).all()
    with pytest.raises(ConfigError, match="torso drive"):
        PipelineSettings(torso_drive="shoulders")
    assert isinstance(live.chest, ChestYawEstimator)
