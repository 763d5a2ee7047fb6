"""The root bounds checker and the rest-data facts it stands on (no bpy): it catches each way a root goes
wrong, lets through what a body really does, and rest data of a glTF-like rig has its invented lengths cut."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import rootbounds as RB
from kinect_retarget.core.rig import RestData, plausible_tails
from test_blend.rigs import FIXTURES, fixture_rest

FEET = ("mixamorig:LeftFoot", "mixamorig:RightFoot")


@pytest.fixture(scope="module")
def ybot():
    rest = fixture_rest("mixamo")
    frame = RB.RigFrame.from_rest(rest, "mixamorig:Hips", FEET)
    return rest, frame


def _standing(rest, frames=60):
    heads = np.repeat(rest.world_heads()[None], frames, axis=0)
    pelvis = np.tile([0.0, 0.0, 1.0], (frames, 1))
    return heads, pelvis


def test_rig_frame_of_ybot(ybot):
    rest, frame = ybot
    assert frame.hip_height == pytest.approx(0.97, abs=0.02)  # Hips 0.998 m, lowest foot point ~3 cm up
    assert len(frame.feet) == 6  # foot, toe base, toe end on each side
    np.testing.assert_allclose(frame.placement(rest.world_heads()[frame.root]), [0, 0, 1.0])


def test_a_standing_take_passes_and_each_fault_is_caught(ybot):
    rest, frame = ybot
    heads, pelvis = _standing(rest)
    ok = RB.check_root(frame, heads, pelvis, 1.0)
    assert ok.ok and ok.frames == 60 and ok.sink == pytest.approx(0.0, abs=1e-9)
    sunk = heads.copy()
    sunk[10:20] -= [0, 0, 0.05]  # the whole body 5 cm into the floor
    assert RB.check_root(frame, sunk, pelvis, 1.0).bad_frames == 10
    flying = heads.copy()
    flying[30:, :, 2] += 1.0  # Hips 2 m up: flying, and a 1 m jump in one frame
    r = RB.check_root(frame, flying, pelvis, 1.0)
    assert r.high > RB.HIGH and r.step == pytest.approx(1.0) and r.bad_frames == 30
    low = heads.copy()
    low[5, frame.root, 2] = 0.1  # Hips alone at 10 cm: far below a crouch, while the input stands
    r = RB.check_root(frame, low, pelvis, 1.0)
    assert r.low < RB.FULL_CROUCH and r.bad_frames == 2  # frame 5 too low; frames 5 and 6 jump 0.9 m


def test_a_low_or_fast_input_pelvis_allows_the_same_in_the_character(ybot):
    rest, frame = ybot
    heads, pelvis = _standing(rest)
    heads[20:, frame.root, 2] = 0.15  # down on the floor in one frame …
    pelvis[20:, 2] = 0.12              # … as the performer did (σ = 1.25: 0.88 m × 1.25 ≥ the 0.85 m drop)
    r = RB.check_root(frame, heads, pelvis, 1.25)
    assert r.low < RB.FULL_CROUCH and r.step > RB.STEP and r.ok
    pelvis[15:20, 2] = np.linspace(0.9, 0.2, 5)  # the performer went down over six frames: the 0.85 m
    assert RB.check_root(frame, heads, pelvis, 1.25).bad_frames == 1  # one-frame drop is the character's
    pelvis[20:, 2] = 0.5  # the performer only crouched: lying on the floor is the character's doing
    assert RB.check_root(frame, heads, pelvis, 1.25).bad_frames == 40  # frames 20-59 (20 also jumps)


def test_absent_frames_are_not_scored(ybot):
    rest, frame = ybot
    heads, pelvis = _standing(rest)
    heads[10:20] = np.nan
    heads[20:] += [3.0, 0.0, 0.0]  # the body comes back elsewhere: not a step between consecutive frames
    r = RB.check_root(frame, heads, pelvis, 1.0)
    assert r.ok and r.frames == 50


def test_plausible_tails_leaves_every_fixture_alone():
    for name in FIXTURES:
        rest = fixture_rest(name)
        np.testing.assert_array_equal(plausible_tails(rest.heads, rest.tails, rest.parents), rest.tails)


def test_plausible_tails_cuts_a_gltf_length_back_along_the_bone():
    rest = fixture_rest("mixamo")
    tails = rest.tails.copy()
    hips, leg = rest.index("mixamorig:Hips"), rest.index("mixamorig:LeftLeg")
    for b, factor in ((hips, 100.0), (leg, 10.0)):  # as Blender's glTF importer makes them
        tails[b] = rest.heads[b] + (tails[b] - rest.heads[b]) * factor
    cut = plausible_tails(rest.heads, tails, rest.parents)
    np.testing.assert_allclose(cut[leg], rest.tails[leg], atol=1e-6)  # the shin ends on the ankle again
    d = cut[hips] - rest.heads[hips]
    np.testing.assert_allclose(d / np.linalg.norm(d), (tails[hips] - rest.heads[hips]) /
                               np.linalg.norm(tails[hips] - rest.heads[hips]), atol=1e-9)
    assert np.linalg.norm(d) < 20.0  # centimetres: no farther than its farthest child
    broken = RestData(rest.bone_names, rest.parents, rest.rest_matrices, tails, rest.object_matrix)
    fixed = RestData(rest.bone_names, rest.parents, rest.rest_matrices, cut, rest.object_matrix)
    assert broken.floor_z(FEET) == pytest.approx(rest.floor_z(FEET))  # the feet were not touched
    assert fixed.floor_z() == pytest.approx(rest.floor_z(), abs=1e-9)
    assert broken.floor_z() < -0.3  # the 4 m shin pointed through the floor


def test_floor_is_under_the_feet_not_under_a_root_bone():
    rest = fixture_rest("unreal")
    feet = ("foot_l", "foot_r")
    assert rest.floor_z(feet) > rest.floor_z() - 1e-9
    assert rest.floor_z(feet) == pytest.approx(min(rest.world_heads()[rest.below(feet), 2].min(),
                                                   rest.world_tails()[rest.below(feet), 2].min()))


def test_feet_floating_over_a_planted_input_foot_are_counted_not_failed(ybot):
    """``hover``: the character's feet 0.3 m up while the performer's ankles stay on the floor (IK holding a
    stale target) are floating frames; a real step (an input ankle lifted) is not; no ankles given: 0."""
    rest, frame = ybot
    heads, pelvis = _standing(rest)
    ankles = np.full((60, 2), 0.08)
    feet = list(frame.feet)
    heads[10:30, feet, 2] += 0.3  # both feet 0.3 m up while the performer stands
    r = RB.check_root(frame, heads, pelvis, 1.0, ankles)
    assert r.hover == pytest.approx(0.3) and r.hover_frames == 20 and r.ok  # shown, not a bound
    stepping = ankles.copy()
    stepping[10:30] = 0.4  # the performer lifts both feet (a jump): the character's are up too
    r = RB.check_root(frame, heads, pelvis, 1.0, stepping)
    assert r.hover_frames == 0
    assert RB.check_root(frame, heads, pelvis, 1.0).hover_frames == 0
    assert RB.check_root(frame, heads, pelvis, 1.0).as_dict()["hover"] == 0.0
