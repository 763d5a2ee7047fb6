"""The batched visual bake (several frames per depsgraph update on temporary rig copies) against the
frame-by-frame one: the same keys, and nothing of the copies left behind, also after an error."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from tests.conftest import REPO, SAMPLES  # noqa: E402

bpy = pytest.importorskip("bpy")
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from kinect_retarget.blender.rig import ik as IK  # noqa: E402
from kinect_retarget.blender.rig.pose import PoseWriter  # noqa: E402
from kinect_retarget.blender.rig.rest import rest_data  # noqa: E402
from kinect_retarget.blender.takes.headless import bake_batch  # noqa: E402
from kinect_retarget.core import presets  # noqa: E402
from kinect_retarget.core.coords import pose_from_floor  # noqa: E402
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings  # noqa: E402
from kinect_retarget.core.retarget import bind  # noqa: E402
from kinect_retarget.io.bvh import simulate_bvh  # noqa: E402
from kinect_retarget.core.skeleton import HAND_CLOSED, HAND_LASSO, HAND_OPEN, INFERRED, J  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")
AGREE_DEG = 0.01  #: the fast path's keys agree with the frame-by-frame ones within this


def _angle_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions ``(..., 4)`` (accurate for tiny angles)."""
    qb = qb * np.where((qa * qb).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    return np.degrees(4.0 * np.arctan2(np.linalg.norm(qa - qb, axis=-1), np.linalg.norm(qa + qb, axis=-1)))


def _scene(frames: int = 140):
    """A fixture rig with a skinned mesh, IK set up, and a take of the CMU squats/jumps clip with an
    inferred arm stretch, a lost knee and hand states (so holds, glides, locks and curls all happen)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = make_fixtures.make_fixture("mixamo", with_mesh=True)
    rest = rest_data(obj)
    preset, bone_map, _ = presets.auto_detect(rest.bone_names)
    rig = bind(rest, preset, bone_map)
    take, _truth = simulate_bvh(SAMPLES / "bvh" / "CMU_13_29.bvh", camera_yaw_deg=20.0, seed=4)
    t, p, s = take.arrays()
    t, p, s = t[:frames], p[:frames].copy(), s[:frames].copy()
    s[30:50, J["WristLeft"]] = INFERRED
    p[70:74, J["KneeRight"]] = np.nan
    pipe = PerformerPipeline(rig, PipelineSettings(swaps_when_back_facing=True),
                             camera=pose_from_floor(take.header.floor))
    result = pipe.run(t, p, s)
    hands = np.full((len(t), 2), HAND_OPEN)
    hands[20:60] = (HAND_CLOSED, HAND_LASSO)
    writer = PoseWriter(obj, rest.bone_names, driven=rig.driven_names, root_bone=bone_map["Hips"])
    ikr = IK.IKRig(obj, rig)
    ikr.setup()
    return obj, ikr, writer, result, hands


def _inventory():
    return (sorted(o.name for o in bpy.data.objects), sorted(c.name for c in bpy.data.collections),
            len(bpy.data.armatures))


def test_batched_bake_gives_the_frame_by_frame_keys_and_leaves_nothing_behind():
    obj, ikr, writer, result, hands = _scene()
    before = _inventory()
    modifiers = [(m.name, m.show_viewport) for o in bpy.data.objects for m in o.modifiers]
    assert any(m.type == "ARMATURE" for o in bpy.data.objects for m in o.modifiers)
    ref_local, ref_roots, ref_contacts = IK.run_take_frames(ikr, writer, result, hands=hands)
    seen = []
    local, roots, contacts = IK.run_take(ikr, writer, result, hands=hands, batch=8,
                                         progress=lambda f, n: seen.append((f, n, len(bpy.data.objects))))
    assert _angle_deg(ref_local, local).max() < AGREE_DEG
    np.testing.assert_allclose(roots, ref_roots, atol=1e-9)
    assert (contacts == ref_contacts).all() and contacts.any()
    # The copies existed while baking (8 copies, each with its own target, pole and foot empties)…
    assert seen and seen[-1][0] == len(result.time) - 1
    assert seen[0][2] >= len(before[0]) + 8
    # …and are gone, with the meshes' deformation switched back on.
    assert _inventory() == before
    assert [(m.name, m.show_viewport) for o in bpy.data.objects for m in o.modifiers] == modifiers
    # The curled fingers made it into the keys (the closed left hand).
    finger = ikr.rest.bone_names.index(ikr.fingers["left"]["index"][0])
    assert _angle_deg(local[40, finger], np.array([1.0, 0, 0, 0])) > 20.0


def test_an_error_mid_bake_removes_the_copies():
    obj, ikr, writer, result, hands = _scene(frames=60)
    before = _inventory()

    def fail(f, n):
        if f >= 20:
            raise KeyboardInterrupt("stand-in for ESC mid-bake")

    with pytest.raises(KeyboardInterrupt):
        IK.run_take(ikr, writer, result, hands=hands, batch=8, progress=fail)
    assert _inventory() == before
    assert all(m.show_viewport for o in bpy.data.objects for m in o.modifiers)
    assert not [o for o in bpy.data.objects if o.name.startswith("KR bake")]


def test_an_itasc_rig_takes_the_frame_by_frame_path():
    obj, ikr, writer, result, hands = _scene(frames=12)
    obj.pose.ik_solver = "ITASC"
    seen = []
    IK.run_take(ikr, writer, result, progress=lambda f, n: seen.append(len(bpy.data.objects)))
    assert len(seen) == 12 and max(seen) == len(bpy.data.objects)  # one call per frame, no copies


def test_outside_object_mode_the_copies_evaluate_the_whole_rig_and_the_mode_stays():
    obj, ikr, writer, result, hands = _scene(frames=40)
    ref_local = IK.run_take_frames(ikr, writer, result, hands=hands)[0]
    bones_evaluated = []
    real = IK._EvaluationCopies.__enter__

    def spy(self):
        out = real(self)
        bones_evaluated.append(len(self.bones))
        # Built without a depsgraph update: each copy's pose already holds just the bones evaluated, and
        # every constraint of the rig (the trimmed bones carry none).
        for copy in self.objects:
            assert [pb.name for pb in copy.pose.bones] == [obj.pose.bones[i].name for i in self.bones]
            assert sum(len(pb.constraints) for pb in copy.pose.bones) == sum(len(pb.constraints)
                                                                           for pb in obj.pose.bones)
        return out

    IK._EvaluationCopies.__enter__ = spy
    try:
        bpy.context.view_layer.objects.active = obj
        IK.run_take(ikr, writer, result, hands=hands, batch=8)  # object mode: trimmed copies
        assert bpy.context.view_layer.objects.active == obj
        bpy.ops.object.mode_set(mode="POSE")
        local = IK.run_take(ikr, writer, result, hands=hands, batch=8)[0]
        assert bpy.context.mode == "POSE" and bpy.context.view_layer.objects.active == obj
    finally:
        IK._EvaluationCopies.__enter__ = real
        bpy.ops.object.mode_set(mode="OBJECT")
    assert bones_evaluated[0] < len(obj.pose.bones) == bones_evaluated[1]
    assert _angle_deg(ref_local, local).max() < AGREE_DEG


def test_the_number_of_frames_per_update_changes_no_bit_of_the_keys():
    """A bake picks its frames per update by the take's length (``headless.bake_batch``): every copy is
    evaluated on its own, so the keys are the same to the last bit whatever the batch."""
    assert [bake_batch(f) for f in (2, 6, 75, 1000)] == [2, 2, 5, 8]
    keys = []
    for batch in (8, 5, 2):
        obj, ikr, writer, result, hands = _scene(frames=37)
        keys.append(IK.run_take(ikr, writer, result, hands=hands, batch=batch, leave=False))
    for local, roots, contacts in keys[1:]:
        assert np.array_equal(local, keys[0][0]) and np.array_equal(roots, keys[0][1])
        assert np.array_equal(contacts, keys[0][2])
