"""The face region drives the neck and head: the twist's share over the chain, the pipeline's face yaw
(clamped, held, faded), and no change at all without a face yaw (docs/DESIGN.md#torso-drive)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.core import retarget as R
from kinect_retarget.core.coords import default_pose
from kinect_retarget.core.face_drive import FACE_FADE_S, FACE_HOLD_S, NECK_RANGE_DEG, FaceDrive
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings, process_many, region_drives
from kinect_retarget.core.skeleton import J, TRACKED
from tests.core._retarget_rigs import rest_body, world_heads, ybot_rest

NECK, HEAD, CHEST = "mixamorig:Neck", "mixamorig:Head", "mixamorig:Spine2"


@pytest.fixture(scope="module")
def mixamo():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


def _frame_yaw(rig, local, bone):
    """Yaw (degrees) of ``bone``'s own X axis from its rest direction, per frame of ``local (..., B, 4)``."""
    rest = rig.rest
    b = rest.index(bone)
    om = rest.object_matrix[:3, :3]
    x = R.forward_kinematics(rest, local)[..., b, :3, 0] @ om.T
    x0 = om @ rest.rest_matrices[b, :3, 0]
    return np.degrees(np.arctan2(x0[0] * x[..., 1] - x0[1] * x[..., 0], x0[0] * x[..., 0] + x0[1] * x[..., 1]))


def _take(rig, n=90, rate=30.0):
    body = rest_body(rig)
    body = body - np.array([body[J["SpineBase"], 0], body[J["SpineBase"], 1], 0.0]) + np.array([0.0, 2.5, 0.0])
    p = np.repeat(body[None], n, axis=0)
    return np.arange(n) / rate, p, np.full(p.shape[:-1], TRACKED, dtype=np.int8)


def test_the_mixamo_neck_and_head_share_the_head_twist(mixamo):
    names = [mixamo.mapped_names[m] for m in mixamo.head_chain]
    assert names == [NECK, HEAD]
    assert mixamo.head_share[-1] == 1.0
    assert 0.3 < mixamo.head_share[0] < 0.6  # the lower cervical spine turns a little under half
    body = rest_body(mixamo)
    plain = R.retarget_frames(mixamo, body).local
    turned = R.retarget_frames(mixamo, body, head_twist=np.radians(30.0)).local
    head = _frame_yaw(mixamo, turned, HEAD) - _frame_yaw(mixamo, turned, CHEST)
    neck = _frame_yaw(mixamo, turned, NECK) - _frame_yaw(mixamo, turned, CHEST)
    assert head == pytest.approx(30.0, abs=1.0)
    assert neck == pytest.approx(30.0 * mixamo.head_share[0], abs=1.0)
    # Only the neck and head turn; the neck's base and every other bone head stay put.
    others = [b for b in range(len(mixamo.rest.bone_names)) if b not in mixamo.mapped[mixamo.head_chain]]
    assert np.array_equal(turned[others], plain[others])
    assert np.abs(world_heads(mixamo.rest, turned)[mixamo.rest.index(HEAD)]
                  - world_heads(mixamo.rest, plain)[mixamo.rest.index(HEAD)]).max() < 2e-3


def test_a_rig_without_a_neck_bone_puts_the_whole_twist_on_the_head(mixamo):
    rig = R.bind(ybot_rest(), dataclasses.replace(mixamo.preset, bones=[b for b in mixamo.preset.bones
                                                                          if b.bone != "Neck"]))
    assert [rig.mapped_names[m] for m in rig.head_chain] == [HEAD] and list(rig.head_share) == [1.0]
    turned = R.retarget_frames(rig, rest_body(rig), head_twist=np.radians(-25.0)).local
    assert _frame_yaw(rig, turned, HEAD) - _frame_yaw(rig, turned, CHEST) == pytest.approx(-25.0, abs=1.0)


def test_the_face_yaw_turns_the_head_relative_to_the_chest_through_the_pipeline(mixamo):
    t, p, s = _take(mixamo)
    settings = PipelineSettings(use_root=False, swaps_when_back_facing=False)
    base = PerformerPipeline(mixamo, settings).run(t, p, s)
    chest = base.chest_yaw_deg
    assert np.isfinite(chest[30:]).all()
    face = np.full(len(t), 40.0)  # a head turned 40° left of the sensor, the chest facing it
    res = PerformerPipeline(mixamo, settings).run(t, p, s, face_yaw=face)
    rel = _frame_yaw(mixamo, res.quats, HEAD) - _frame_yaw(mixamo, res.quats, CHEST)
    assert np.allclose(res.head_twist_deg[30:], 40.0 - chest[30:], atol=1e-9)
    assert np.allclose(rel[30:], res.head_twist_deg[30:], atol=1.0)
    assert np.abs(rel[30:] - 40.0).max() < 3.0  # the chest stays facing the sensor (its own estimate)
    # Everything but the neck and head is as without the face.
    others = [b for b in range(len(mixamo.rest.bone_names)) if b not in mixamo.mapped[mixamo.head_chain]]
    assert np.array_equal(res.quats[:, others], base.quats[:, others])
    # Past the neck's range the twist stops at it.
    far = PerformerPipeline(mixamo, settings).run(t, p, s, face_yaw=np.full(len(t), 150.0))
    assert np.allclose(far.head_twist_deg[30:], NECK_RANGE_DEG)


def test_without_a_face_yaw_nothing_changes(mixamo):
    t, p, s = _take(mixamo, n=60)
    settings = PipelineSettings(use_root=False, swaps_when_back_facing=False)
    base = PerformerPipeline(mixamo, settings).run(t, p, s)
    for face in (None, np.full(len(t), np.nan)):
        same = PerformerPipeline(mixamo, settings).run(t, p, s, face_yaw=face)
        assert np.array_equal(same.quats, base.quats) and not same.head_twist_deg.any()
    off = PerformerPipeline(mixamo, dataclasses.replace(settings, face_drive=False)).run(t, p, s,
                                                                                        face_yaw=np.full(len(t), 30.0))
    assert np.array_equal(off.quats, base.quats)


def test_a_lost_face_is_held_then_faded_and_a_found_one_faded_onto():
    drive = FaceDrive()
    rate = 30.0
    t = np.arange(120) / rate
    face = np.where((t >= 1.0) & (t < 2.0), np.nan, 30.0)  # lost for a second, then seen again
    out = np.array([drive.update(ti, fi, 0.0) for ti, fi in zip(t, face)])
    assert out[0] == 30.0  # the first frame starts on the face
    last = t[t < 1.0][-1]
    assert np.all(out[(t >= 1.0) & (t < last + FACE_HOLD_S - 1e-9)] == 30.0)  # held
    assert out[(t > last + FACE_HOLD_S + FACE_FADE_S + 1e-9) & (t < 2.0)] == pytest.approx(0.0)  # faded out
    assert np.abs(np.diff(out)).max() <= 30.0 / (FACE_FADE_S * rate) + 1e-9  # no snap either way
    assert out[-1] == 30.0 and out[int(2.0 * rate) + 1] < 30.0  # faded back onto the face


def test_live_steps_give_the_bake_result_with_a_face_and_the_camera_turns_it(mixamo):
    t, p, s = _take(mixamo, n=60)
    face = np.where(np.arange(len(t)) % 20 < 15, np.linspace(-50.0, 50.0, len(t)), np.nan)
    camera = default_pose(sensor_height=1.0, tilt_deg=12.0)
    cam_p = (p - camera.offset) @ camera.rotation  # the same body in the sensor's camera space
    settings = PipelineSettings(use_root=False, swaps_when_back_facing=False)
    baked = PerformerPipeline(mixamo, settings, camera=camera).run(t, cam_p, s, face_yaw=face)
    live = PerformerPipeline(mixamo, settings, camera=camera)
    many = PerformerPipeline(mixamo, settings, camera=camera)
    for f in range(len(t)):
        fy = None if np.isnan(face[f]) else float(face[f])
        one = live.step(t[f], cam_p[f], s[f], face_yaw=fy)
        two = process_many([many], t[f], cam_p[f][None], s[f][None], face_yaw=[fy])[0]
        for r in (one, two):
            assert np.allclose(np.abs((r.quats * baked.quats[f]).sum(-1)), 1.0, atol=1e-9)
            assert r.head_twist_deg == pytest.approx(baked.head_twist_deg[f])
    seen = np.isfinite(face) & (np.arange(len(t)) >= 30)
    # The tilted sensor foreshortens the ear line's depth: the world yaw is a little larger than the seen one.
    world = camera.world_yaw_deg(face[seen])
    assert np.all(np.abs(world) >= np.abs(face[seen]) - 1e-9)
    assert np.allclose(baked.head_twist_deg[seen], world - baked.chest_yaw_deg[seen], atol=1e-9)


def test_the_sidebar_says_which_region_drives_what():
    assert region_drives("chest", True) == ("pelvis: hips", "chest: spine",
                                            "face: neck + head (when the sensor gives it)")
    assert region_drives("pelvis", False)[0] == "pelvis: hips and spine"
    assert region_drives("pelvis", False)[-1].startswith("face: off")
