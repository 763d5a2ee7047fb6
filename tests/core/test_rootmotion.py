"""Root motion: σ scaling, foot contact (squat vs jump), locks, armature units, a real squat from CMU 13_29."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.core import retarget as R
from kinect_retarget.core.rootmotion import (FootGround, RootMotion, RootMotionSettings, measure_performer,
                                             root_rig_for)
from kinect_retarget.core.skeleton import J
from kinect_retarget.errors import ConfigError
from tests.conftest import SAMPLES
from tests.core._retarget_rigs import world_heads, ybot_rest


@pytest.fixture(scope="module")
def rig():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


def _standing(n, *, hip=0.92, ankle=0.08, x=0.0, y=2.5):
    """A crude standing performer: pelvis ``hip`` m up, ankles ``ankle`` m up."""
    body = np.zeros((n, 25, 3))
    body[:, :, 0], body[:, :, 1] = x, y
    body[:, :, 2] = hip
    for name, dx, z in (("AnkleLeft", 0.1, ankle), ("AnkleRight", -0.1, ankle), ("FootLeft", 0.1, 0.03),
                        ("FootRight", -0.1, 0.03), ("HipLeft", 0.1, hip), ("HipRight", -0.1, hip)):
        body[:, J[name], 0] += dx
        body[:, J[name], 2] = z
    return body


def _hips_world_z(rig, motion, loc):
    local = np.zeros((len(loc), len(rig.rest.bone_names), 4))
    local[..., 0] = 1
    return world_heads(rig.rest, local, loc)[:, 0, 2]


def test_sigma_is_character_over_performer_hip_height(rig):
    root = root_rig_for(rig)
    assert root.name == "mixamorig:Hips"
    assert root.hip_height == pytest.approx(0.998 - 0.105, abs=0.01)  # YBot hips above its ankles, metres
    motion = RootMotion(root)
    motion.calibrate(_standing(30))
    assert motion.sigma == pytest.approx(root.hip_height / 0.84)
    assert RootMotion(root, RootMotionSettings(scale=2.0)).sigma == 2.0


def test_standing_still_keeps_the_rest_position_in_centimetres(rig):
    motion = RootMotion(root_rig_for(rig))
    body = _standing(10)
    motion.calibrate(body)
    loc = motion.locations(body)
    assert np.allclose(loc, 0.0, atol=1e-9)
    moved = body.copy()
    moved[:, :, 0] += 0.5  # the performer steps 0.5 m to their right (world +X)
    world = motion.world_targets(moved)
    assert np.allclose(world[:, 0], root_rig_for(rig).head_world[0] + 0.5 * motion.sigma)
    motion = RootMotion(root_rig_for(rig))  # a take of its own: the first call's root does not glide over
    motion.calibrate(body)
    loc = motion.locations(moved)
    # FBX import at scale 0.01: the bone's location is in centimetres; the Hips' local X is world X.
    assert np.allclose(np.abs(loc[:, 0]), 50.0 * motion.sigma, atol=1e-6)
    rest_z = world_heads(rig.rest, np.tile([1.0, 0, 0, 0], (1, 65, 1)))[0, 0, 2]
    assert np.allclose(_hips_world_z(rig, motion, loc), rest_z)


def test_squat_lowers_the_hips_and_a_jump_lifts_the_whole_body(rig):
    motion = RootMotion(root_rig_for(rig))
    standing = _standing(60)
    motion.calibrate(standing)
    rest_z = root_rig_for(rig).head_world[2]
    squat = _standing(5, hip=0.62)           # pelvis 0.30 m lower, feet planted
    jump = _standing(5, hip=1.12, ankle=0.28)  # everything 0.20 m higher: both feet off the floor
    z_squat = motion.world_targets(squat)[:, 2]
    z_jump = motion.world_targets(jump)[:, 2]
    assert np.allclose(z_squat, rest_z - 0.30 * motion.sigma)
    margin = motion.settings.contact_margin
    assert np.allclose(z_jump, rest_z + (0.20 - margin) * motion.sigma)
    # One foot still down (a hop on one leg starting): the body does not rise beyond the leg.
    hop = _standing(5, hip=0.92)
    hop[:, J["AnkleLeft"], 2] = 0.30
    assert np.allclose(motion.world_targets(hop)[:, 2], rest_z)


def test_axis_locks_and_lost_pelvis(rig):
    root = root_rig_for(rig)
    motion = RootMotion(root, RootMotionSettings(lock_x=True, lock_y=True))
    body = _standing(8)
    motion.calibrate(body)
    body[:, :, :2] += [0.7, -0.4]
    body[:, :, 2] -= 0.1
    body[:, J["AnkleLeft"], 2] += 0.1
    body[:, J["AnkleRight"], 2] += 0.1
    w = motion.world_targets(body)
    assert np.allclose(w[:, :2], root.head_world[:2])
    assert np.allclose(w[:, 2], root.head_world[2] - 0.1 * motion.sigma)
    states = np.full(body.shape[:-1], 2, dtype=np.int8)
    states[4:, J["SpineBase"]] = 0
    loc = motion.locations(body, states)
    assert np.isfinite(loc).all() and np.allclose(loc[4:], loc[3])


def test_uncalibrated_or_footless_takes_are_clear_errors(rig):
    body = _standing(5)
    body[:, [J["AnkleLeft"], J["AnkleRight"]]] = np.nan
    with pytest.raises(ConfigError, match="hip height"):
        measure_performer(body)
    with pytest.raises(ConfigError, match="positive"):
        RootMotionSettings(scale=0)


def test_real_squat_in_cmu_13_29_hips_follow_pelvis_times_sigma(rig):
    bvh_mod = pytest.importorskip("kinect_retarget.io.bvh")
    path = SAMPLES / "bvh" / "CMU_13_29.bvh"
    if not path.exists():
        pytest.skip("samples/bvh/CMU_13_29.bvh not committed yet")
    take = bvh_mod.bvh_to_take(path)
    _, joints, states = take.arrays()
    motion = RootMotion(root_rig_for(rig))
    motion.calibrate(joints, states)
    world = motion.world_targets(joints, states)
    pelvis = joints[:, J["SpineBase"], 2]
    ankles = joints[:, [J["AnkleLeft"], J["AnkleRight"]], 2].min(axis=1)
    planted = ankles - motion.standing_ankle_z < motion.settings.contact_margin
    # The squats: the pelvis at least 25 cm below its standing height with the feet on the floor.
    squat = planted & (pelvis - ankles < motion.performer_hip_height - 0.25)
    assert squat.sum() > 20, "expected squat frames in CMU 13_29"
    want = motion.root.ankle_z + motion.sigma * (pelvis - ankles)
    assert np.abs(world[squat, 2] - want[squat]).max() < 1e-9
    drop = motion.root.head_world[2] - world[squat, 2]
    assert drop.max() > 0.25 * motion.sigma  # the character really squats
    # Jumping jacks: frames with both feet up lift the root above its rest height.
    airborne = ankles - motion.standing_ankle_z > motion.settings.contact_margin + 0.03
    if airborne.any():
        assert np.median(world[airborne, 2]) > motion.root.head_world[2]


def test_root_location_puts_the_posed_hips_where_asked(rig, rng):
    """World target → bone location → numpy FK puts the Hips head back on the target (any rest frame)."""
    motion = RootMotion(root_rig_for(rig))
    body = _standing(20)
    body[:, :, 0] += rng.normal(0, 0.3, size=(20, 1))
    body[:, :, 2] += rng.normal(0, 0.05, size=(20, 1))
    motion.calibrate(_standing(10))
    world = motion.world_targets(body)
    loc = motion.locations_from_world(world)
    local = np.tile([1.0, 0, 0, 0], (20, 65, 1))
    assert np.allclose(world_heads(rig.rest, local, loc)[:, 0], world, atol=1e-9)


def _keraal_measure(exercise):
    from kinect_retarget.core.coords import take_camera_pose
    from kinect_retarget.core.rootmotion import measure_hip_height
    from kinect_retarget.io import read_take

    take = read_take(SAMPLES / "keraal" / f"G3-Kinect-{exercise}-P1T1-Unknown-C-0.txt")
    _t, p, s = take.arrays(take.body_ids[0])
    return measure_hip_height(*take_camera_pose(take).apply(p, s))


def test_seated_performer_is_measured_by_the_legs_not_the_pelvis_height():
    """KERAAL's exercises are done seated (thighs level, shins vertical): the pelvis 0.4–0.54 m above the
    ankles is the chair's height, not the legs'. The same performer's three takes get one hip height, from
    thigh + shin, and the user is told why in one line."""
    measures = {ex: _keraal_measure(ex) for ex in ("CTK", "ELK", "RTK")}
    for ex, m in measures.items():
        assert m.source == "bones", (ex, m)
        assert m.evidence["ankles"] < 0.6 and m.hip_height > 0.65, (ex, m)
        assert "seated or kneeling" in m.message and "\n" not in m.message
    hips = [m.hip_height for m in measures.values()]
    assert max(hips) <= 1.15 * min(hips), hips  # one performer: agreeing within AGREE


def test_standing_takes_keep_the_plain_measure():
    from kinect_retarget.core.coords import take_camera_pose
    from kinect_retarget.core.rootmotion import measure_hip_height
    from kinect_retarget.io import read_take

    for path in sorted((SAMPLES / "labanotation").glob("*.csv")):
        take = read_take(path)
        _t, p, s = take.arrays(take.body_ids[0])
        m = measure_hip_height(*take_camera_pose(take).apply(p, s))
        assert m.source == "ankles" and "seated" not in m.message, (path.name, m)


def _knees_bent(rig, frames: int, degrees: float) -> np.ndarray:
    """Local rotations ``(frames, B, 4)``: rest, both knees (Mixamo ``Leg``) bent ``degrees`` about local X."""
    names = rig.rest.bone_names
    quats = np.zeros((frames, len(names), 4))
    quats[..., 0] = 1.0
    half = np.radians(degrees) / 2
    for knee in ("mixamorig:LeftLeg", "mixamorig:RightLeg"):
        quats[:, names.index(knee)] = (np.cos(half), np.sin(half), 0.0, 0.0)
    return quats


def test_a_held_pelvis_still_keeps_the_feet_on_the_floor(rig):
    """The gate holds a pelvis (state 0, position kept) while the legs straighten: the held root is grounded
    too (it used to skip FootGround: MSR Action3D a13, feet 27 cm under the floor with IK off)."""
    root = root_rig_for(rig)
    ground = FootGround(rig, root)
    body = _standing(10, hip=0.55)  # a deep crouch on bent knees...
    states = np.full((10, 25), 2)
    states[3:6, J["SpineBase"]] = 0  # ...then the pelvis is held while the legs straighten
    quats = np.concatenate([_knees_bent(rig, 3, 90.0), _knees_bent(rig, 7, 0.0)])
    motion = RootMotion(root, ground=ground)
    motion.calibrate(_standing(30), np.full((30, 25), 2))
    loc = motion.locations(body, states, quats)
    assert np.isfinite(loc).all()
    assert (-ground.clearance(quats, loc)).max() <= 1e-6  # no foot under the floor
    unheld = RootMotion(root, ground=ground)  # the same frames without the hold: the same heights
    unheld.calibrate(_standing(30), np.full((30, 25), 2))
    assert np.allclose(_hips_world_z(rig, motion, loc)[3:], _hips_world_z(rig, unheld, unheld.locations(body, None, quats))[3:],
                       atol=1e-6)


def test_the_root_glides_where_the_pelvis_jumps_but_starts_afresh_after_the_body_left(rig):
    """A pelvis 0.7 m away from one frame to the next (Kinect v1 letting go of a bending body) moves the
    root at most σ × ROOT_STEP_M a frame; a body that left and came back elsewhere is placed at once."""
    from kinect_retarget.core.rootmotion import ROOT_STEP_M

    root = root_rig_for(rig)
    motion = RootMotion(root)
    body = _standing(12)
    body[6:, :, 1] += 0.7
    motion.calibrate(body)
    loc = motion.locations(body)
    heads = _hips_world(rig, loc)
    steps = np.linalg.norm(np.diff(heads, axis=0), axis=-1)
    assert steps.max() <= ROOT_STEP_M * motion.sigma + 1e-9
    assert heads[-1, 1] - heads[0, 1] == pytest.approx(0.7 * motion.sigma, abs=1e-6)  # it gets there
    again = RootMotion(root)
    away = body.copy()
    away[5] = np.nan  # the body leaves for a frame and comes back 0.7 m away
    again.calibrate(away)
    heads = _hips_world(rig, again.locations(away))
    assert heads[6, 1] - heads[4, 1] == pytest.approx(0.7 * again.sigma, abs=1e-6)


def _hips_world(rig, loc):
    local = np.zeros((len(loc), len(rig.rest.bone_names), 4))
    local[..., 0] = 1
    return world_heads(rig.rest, local, loc)[:, 0]


def test_legs_lost_then_found_under_a_low_root_lift_it_within_the_step_cap(rig):
    """Kinect v1 loses a bending body (MSR Action3D a13_s01_e03, a13_s08_e01): the pelvis drops to a deep
    crouch on folded legs and is held there, then the body is found again in one frame, standing 0.45 m
    away on straight legs. The root glides there at most σ × ROOT_STEP_M a frame and the feet never go under
    the floor: it starts rising ahead of the lift the straight legs need (the lift used to win over the cap,
    and the feet's floor was the target itself wherever they were clear of it: a 0.51–0.53 m step)."""
    from kinect_retarget.core.rootmotion import ROOT_STEP_M

    root = root_rig_for(rig)
    ground = FootGround(rig, root)
    body = np.concatenate([_standing(3), _standing(5, hip=0.3), _standing(8, hip=0.92, x=0.2, y=2.9)])
    states = np.full((16, 25), 2)
    states[5:8, J["SpineBase"]] = 0  # the gate holds the lost pelvis low...
    quats = np.concatenate([_knees_bent(rig, 3, 0.0), _knees_bent(rig, 5, 150.0), _knees_bent(rig, 8, 0.0)])
    motion = RootMotion(root, ground=ground)
    motion.calibrate(_standing(30), np.full((30, 25), 2))
    loc = motion.locations(body, states, quats)  # ...and the straight legs come back at frame 8
    heads = _hips_world(rig, loc)
    limit = ROOT_STEP_M * motion.sigma
    assert heads[8, 2] - heads[7, 2] > 0.1 * limit  # the legs do lift the root
    assert (heads[3:8, 2] < heads[0, 2] - 0.3).all()  # from a root that was low
    assert np.linalg.norm(np.diff(heads, axis=0), axis=-1).max() <= limit + 1e-6
    assert (-ground.clearance(quats, loc)).max() <= 1e-6  # no foot under the floor
    assert heads[-1] == pytest.approx(heads[0] + motion.sigma * np.array([0.2, 0.4, 0.0]), abs=1e-6)


def test_fk_legs_bent_under_a_planted_foot_settle_the_root_onto_them_by_a_bounded_amount(rig):
    """A performer standing on soft knees: the root height from the pelvis assumes straight legs, the FK legs
    bend, and the feet floated (131_03: 11 cm in every frame, IK off). While the performer's foot is planted
    the root sinks onto the character's own feet, at most SETTLE × the hip height and SETTLE_STEP × it a
    frame; a foot off the floor (a hop) does not pull it down."""
    from kinect_retarget.core.rootmotion import SETTLE, SETTLE_STEP

    root = root_rig_for(rig)
    ground = FootGround(rig, root)
    H = root.hip_height
    body = _standing(30)
    body[10:, [J["AnkleLeft"], J["AnkleRight"]], 2] = 0.35  # both feet up from frame 10: a hop
    quats = np.concatenate([_knees_bent(rig, 5, 30.0), _knees_bent(rig, 25, 60.0)])
    motion = RootMotion(root, ground=ground)
    motion.calibrate(_standing(30), np.full((30, 25), 2))
    loc = motion.locations(body, None, quats)
    clear = ground.clearance(quats, loc)
    target = motion.world_targets(body)[:, 2]
    z = _hips_world_z(rig, motion, loc)
    assert ground.clearance(quats[:1], motion.locations_from_world(motion.world_targets(body[:1])))[0] > 0.01
    assert np.abs(clear[:5]).max() < 1e-6  # the feet stand on the floor, not above it
    assert clear.min() > -1e-6 and (target - z).max() <= SETTLE * H + 1e-9
    assert np.abs(np.diff(target - z)).max() <= SETTLE_STEP * H + 1e-9
    assert z[-1] == pytest.approx(target[-1], abs=1e-9)  # in the hop the root follows the pelvis again
