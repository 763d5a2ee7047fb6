"""Live capture with the chest torso drive, and with a face yaw, gives what ``bake`` gives (docs/DESIGN.md#torso-drive).

The real reader subprocess replays a real KERAAL torso-rotation take (RTK, C-0) onto the Mixamo fixture
after Blender's FBX export, glTF export and glTF import; the session poses every frame in order
(``live_drive``: deterministic, however busy the machine). The character's shoulder line (the world
heads of the two upper-arm bones) and every bone head agree with the bake's frame by frame, and the
shoulder line follows the chest yaw the drive placed, which turns through the exercise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.takes.headless import bake_results  # noqa: E402
from kinect_retarget.cli.eval_root import baked_heads  # noqa: E402
from kinect_retarget.core.coords import CAMERA_TO_BLENDER, line_yaw_deg  # noqa: E402
from kinect_retarget.core.retarget import forward_kinematics  # noqa: E402
from kinect_retarget.core.rootmotion import root_rig_for  # noqa: E402
from kinect_retarget.core.skeleton import J, Take  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from tests.blender.live_drive import capture, first_frames  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402


TAKE = SAMPLES / "keraal" / "G3-Kinect-RTK-P1T1-Unknown-C-0.txt"
FRAMES = 120  # 4 s: the trunk turns one way and back
SAME_M = 1e-4
"""Live and baked bone heads: the same chain on the same frames, so only the float32 of Blender's evaluated
heads separates them (test_root_live measures under 1e-7 m on the Hips)."""


def _unwrap(deg):
    return np.degrees(np.unwrap(np.radians(np.asarray(deg, dtype=np.float64))))


def test_live_capture_with_the_chest_drive_gives_the_bake_s_shoulder_line(gltf_rig, tmp_path):
    if not TAKE.is_file():
        pytest.skip(f"{TAKE} not in samples/")
    krec = first_frames(TAKE, FRAMES, tmp_path / "rtk.krec")
    baked = bake_results(krec, gltf_rig, use_ik=False, report=lambda _m: None)
    res = baked.results[0]
    assert np.isfinite(res.chest_yaw_deg[10:]).all()  # the chest drive placed the shoulders (the default)
    bake_heads = baked_heads(baked)[0]
    hip = root_rig_for(baked.rig).hip_height / baked.sigmas[0]  # as test_root_live: the same measurement
    bpy.ops.wm.open_mainfile(filepath=str(gltf_rig))
    name = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE").name
    run = capture([SlotConfig(name, use_ik=False, calibration={"performer_hip_height": hip})], krec)
    assert run.frames == FRAMES
    assert run.session.performers[0].driver.pipeline.chest is not None  # live runs the chest drive too
    live_heads = run.heads[0]
    rest = baked.rig.rest
    driven = [rest.index(n) for n in baked.rig.driven_names]
    gap = np.linalg.norm(live_heads[:, driven] - bake_heads[:, driven], axis=-1)
    assert np.isfinite(gap).all() and gap.max() <= SAME_M, (gap.max(), np.unravel_index(int(gap.argmax()), gap.shape))
    arms = [rest.index(baked.rig.bone_map[n]) for n in ("LeftArm", "RightArm")]
    live = _unwrap(line_yaw_deg(live_heads[:, arms[0]], live_heads[:, arms[1]]))
    bake = _unwrap(line_yaw_deg(bake_heads[:, arms[0]], bake_heads[:, arms[1]]))
    assert np.abs(live - bake).max() < 0.01
    # The trunk rotation is really there, and the character's shoulder line is where the drive put it
    # (character space: the placed chest yaw plus nothing; the offset is the rig's rest line).
    placed = _unwrap(res.chest_yaw_deg[10:])
    assert np.ptp(placed) > 30.0, np.ptp(placed)
    diff = live[10:] - placed
    assert np.percentile(np.abs(diff - np.median(diff)), 95) < 6.0


def test_live_capture_with_a_face_yaw_turns_the_head_as_the_bake_does(gltf_rig, tmp_path):
    """A face yaw written into the real take (no recorded take here has one: the Azure source's face joints
    give it live) goes through the real reader: live, each bone's frame (its world X axis) is the bake's on
    every frame, and the head turns against the chest by the drive's twist, held and faded across a gap."""
    if not TAKE.is_file():
        pytest.skip(f"{TAKE} not in samples/")
    full = read_take(TAKE)
    frames = []
    for i, f in enumerate(full.frames[:FRAMES]):
        bodies = []
        for b in f.bodies:  # the head turns ±30° about the shoulder line as the sensor sees it, lost for 25 frames
            left, right = (b.positions[J["ShoulderLeft"]], b.positions[J["ShoulderRight"]]) @ CAMERA_TO_BLENDER.T
            face = float(line_yaw_deg(left, right)) + 30.0 * np.sin(2.0 * np.pi * f.t / 3.0)
            bodies.append(dataclasses.replace(b, face_yaw=None if 50 <= i < 75 or not np.isfinite(face) else face))
        frames.append(dataclasses.replace(f, bodies=bodies))
    krec = tmp_path / "rtk_face.krec"
    write_krec(krec, Take(full.header, frames))
    krec_plain = first_frames(TAKE, FRAMES, tmp_path / "rtk.krec")
    baked = bake_results(krec, gltf_rig, use_ik=False, report=lambda _m: None)
    res = baked.results[0]
    twist = res.head_twist_deg
    assert np.abs(twist).max() > 20.0 and np.abs(twist).max() < 80.0  # turned, within the neck's range
    rest = baked.rig.rest
    pose = forward_kinematics(rest, res.quats)
    bake_x = pose[..., :3, 0] @ rest.object_matrix[:3, :3].T
    bpy.ops.wm.open_mainfile(filepath=str(gltf_rig))
    name = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE").name
    hip = root_rig_for(baked.rig).hip_height / baked.sigmas[0]
    run = capture([SlotConfig(name, use_ik=False, calibration={"performer_hip_height": hip})], krec)
    assert run.frames == FRAMES
    live_x = run.x_axes[0]
    driven = [rest.index(n) for n in baked.rig.driven_names]
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    gap = np.degrees(np.arccos(np.clip((unit(live_x[:, driven]) * unit(bake_x[:, driven])).sum(-1), -1.0, 1.0)))
    assert np.isfinite(gap).all() and gap.max() < 0.05, gap.max()
    # The head's ear line against the chest's turns by the twist the drive gave, against the same take without
    # a face yaw (whose head follows the chest and the Kinect's Head joint).
    plain = bake_results(krec_plain, gltf_rig, use_ik=False, report=lambda _m: None).results[0]
    plain_x = forward_kinematics(rest, plain.quats)[..., :3, 0] @ rest.object_matrix[:3, :3].T
    head, chest = rest.index(baked.rig.bone_map["Head"]), rest.index(baked.rig.bone_map["Spine2"])
    yaw = lambda x: np.degrees(np.arctan2(x[..., 1], x[..., 0]))  # noqa: E731
    rel = lambda x: yaw(x[:, head]) - yaw(x[:, chest])  # noqa: E731
    turned = (rel(live_x) - rel(plain_x) + 180.0) % 360.0 - 180.0
    # Near the twist, not on it: each bone turns about its own axis, compensated for its lean from the vertical,
    # but the chest it is measured against leans and rolls with the trunk rotation (RTK). Measured on this
    # take: 4 % of the twist at the median, 17 % at worst (docs/EVALUATION.md §2a).
    share = np.abs(turned - twist) / (np.abs(twist) + 1.0)
    assert np.median(share) < 0.06 and share.max() < 0.2, (np.median(share), share.max())
