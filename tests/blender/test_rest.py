"""rest_data() against Blender's own bone data, on fixtures with every kind of object transform and roll."""

from __future__ import annotations

import json
import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix, Quaternion

from kinect_retarget.blender.rig.rest import _hierarchy_order, find_armatures, rest_data
from kinect_retarget.errors import RigError
from test_blend.make_fixtures import make_fixture
from test_blend.rigs import YBOT_JSON
from tests.conftest import SHARED_DATA, needs_shared

YBOT_FBX = SHARED_DATA / "mixamo" / "YBot.fbx"


def blender_bones(obj):
    """Bone name -> (matrix_local (4,4), tail_local (3,), parent name) read one by one through mathutils."""
    return {b.name: (np.array(b.matrix_local), np.array(b.tail_local), b.parent.name if b.parent else None)
            for b in obj.data.bones}


def world_frames(rd):
    """Each bone's rest frame in world space with the scale divided out, (B, 3, 3), and heads in metres (B, 3)."""
    rot = rd.object_matrix[:3, :3] / rd.unit_scale()
    return rot @ rd.rest_matrices[:, :3, :3], rd.world_heads()


@pytest.mark.parametrize("fixture", ["mixamo", "mixamo_gltf", "rigify", "unreal", "deer"])
def test_rest_data_matches_matrix_local_bone_by_bone(fixture):
    arm = make_fixture(fixture)
    rd = rest_data(arm)
    expected = blender_bones(arm)
    assert sorted(rd.bone_names) == sorted(expected)
    for i, name in enumerate(rd.bone_names):
        matrix, tail, parent = expected[name]
        np.testing.assert_allclose(rd.rest_matrices[i], matrix, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(rd.tails[i], tail, atol=1e-4, err_msg=name)
        assert (rd.parents[i] == -1) == (parent is None)
        if parent is not None:
            assert rd.bone_names[rd.parents[i]] == parent
            assert rd.parents[i] < i
    np.testing.assert_allclose(rd.object_matrix, np.array(arm.matrix_world), atol=1e-7)


def test_world_heads_are_the_object_matrix_times_the_heads():
    arm = make_fixture("mixamo")
    rd = rest_data(arm)
    for i, name in enumerate(rd.bone_names):
        expected = arm.matrix_world @ arm.data.bones[name].head_local
        np.testing.assert_allclose(rd.world_heads()[i], np.array(expected), atol=1e-6, err_msg=name)
    hips = rd.world_heads()[rd.index("mixamorig:Hips")]
    assert hips[2] == pytest.approx(0.998, abs=0.001)  # YBot's Hips head is ~1 m above the floor, world Z up


def test_fbx_transform_gives_unit_scale_0_01_and_metre_rigs_1():
    assert rest_data(make_fixture("mixamo")).unit_scale() == pytest.approx(0.01, rel=1e-6)
    assert rest_data(make_fixture("mixamo_gltf")).unit_scale() == pytest.approx(0.01, rel=1e-6)
    assert rest_data(make_fixture("rigify")).unit_scale() == pytest.approx(1.0, rel=1e-6)


def test_fbx_and_gltf_style_imports_give_the_same_world_skeleton():
    fbx = rest_data(make_fixture("mixamo"))
    gltf = rest_data(make_fixture("mixamo_gltf"))
    assert fbx.bone_names == gltf.bone_names
    assert not np.allclose(fbx.rest_matrices, gltf.rest_matrices, atol=1e-3)  # armature spaces differ …
    f_frames, f_heads = world_frames(fbx)
    g_frames, g_heads = world_frames(gltf)
    np.testing.assert_allclose(g_heads, f_heads, atol=1e-6)                  # … the world skeleton does not
    np.testing.assert_allclose(g_frames, f_frames, atol=1e-5)


def test_rest_data_ignores_the_current_pose_and_object_motion_is_seen():
    arm = make_fixture("mixamo")
    before = rest_data(arm)
    pb = arm.pose.bones["mixamorig:LeftArm"]
    pb.rotation_quaternion = Quaternion((0.0, 0.0, 1.0), math.radians(70))
    bpy.context.view_layer.update()
    after = rest_data(arm)
    np.testing.assert_array_equal(after.rest_matrices, before.rest_matrices)
    arm.location = (1.0, 2.0, 0.5)
    bpy.context.view_layer.update()
    moved = rest_data(arm)
    np.testing.assert_allclose(moved.world_heads() - before.world_heads(), np.tile([1.0, 2.0, 0.5], (65, 1)),
                               atol=1e-6)


def test_arbitrary_rolls_are_read(rng):
    arm = make_fixture("mixamo", with_mesh=False)
    before = rest_data(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    rolls = rng.uniform(-math.pi, math.pi, len(arm.data.edit_bones))
    for eb, roll in zip(arm.data.edit_bones, rolls):
        eb.roll = roll
    bpy.ops.object.mode_set(mode="OBJECT")
    rd = rest_data(arm)
    expected = blender_bones(arm)
    changed = 0
    for i, name in enumerate(rd.bone_names):
        np.testing.assert_allclose(rd.rest_matrices[i], expected[name][0], atol=1e-5, err_msg=name)
        changed += not np.allclose(rd.rest_matrices[i], before.rest_matrices[i], atol=1e-3)
        # Roll turns the frame about the bone: its Y axis (the bone direction) stays.
        np.testing.assert_allclose(rd.rest_matrices[i][:3, 1], before.rest_matrices[i][:3, 1], atol=1e-5)
    assert changed > 60


def test_an_armature_under_a_parent_object_and_one_in_edit_mode():
    arm = make_fixture("mixamo_gltf", with_mesh=False)
    alone = rest_data(arm)
    holder = bpy.data.objects.new("glTF_root", None)
    bpy.context.scene.collection.objects.link(holder)
    holder.rotation_euler = (0.0, 0.0, math.radians(90))
    holder.scale = (2.0, 2.0, 2.0)
    arm.parent = holder
    bpy.context.view_layer.update()
    held = rest_data(arm)
    np.testing.assert_allclose(held.object_matrix, np.array(holder.matrix_world) @ alone.object_matrix, atol=1e-7)
    assert held.unit_scale() == pytest.approx(0.02, rel=1e-6)
    turned = alone.world_heads() @ np.array([[0.0, -2.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0]]).T  # Rz(90°)·2
    np.testing.assert_allclose(held.world_heads(), turned, atol=1e-6)

    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones["mixamorig:LeftHand"].tail.z += 5.0
    try:
        edited = rest_data(arm)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    i = edited.index("mixamorig:LeftHand")
    assert edited.tails[i][2] == pytest.approx(alone.tails[i][2] + 5.0, abs=1e-4)


def test_bones_come_in_hierarchy_order_even_when_listed_otherwise():
    names = ["hand", "root", "forearm", "upper_arm", "leg"]
    parents = ["forearm", None, "upper_arm", "root", "root"]
    order = _hierarchy_order(names, parents)
    placed = [names[i] for i in order]
    assert sorted(placed) == sorted(names)
    for name, parent in zip(names, parents):
        if parent is not None:
            assert placed.index(parent) < placed.index(name)


def test_not_an_armature_is_a_rig_error_naming_the_object():
    mesh = bpy.data.objects.new("Cube", bpy.data.meshes.new("Cube"))
    bpy.context.scene.collection.objects.link(mesh)
    with pytest.raises(RigError, match="'Cube'"):
        rest_data(mesh)
    with pytest.raises(RigError, match="armature"):
        rest_data(None)
    empty_arm = bpy.data.objects.new("Bare", bpy.data.armatures.new("Bare"))
    bpy.context.scene.collection.objects.link(empty_arm)
    with pytest.raises(RigError, match="'Bare' has no bones"):
        rest_data(empty_arm)


def test_find_armatures_puts_the_active_one_first():
    deer = make_fixture("deer")
    mixamo = make_fixture("mixamo")
    assert {o.name for o in find_armatures(bpy.context.scene)} == {deer.name, mixamo.name}
    bpy.context.view_layer.objects.active = deer
    found = find_armatures(bpy.context)
    assert [o.name for o in found] == [deer.name, mixamo.name]
    assert all(o.type == "ARMATURE" for o in find_armatures())
    bpy.context.view_layer.objects.active = mixamo
    assert find_armatures(bpy.context)[0] == mixamo


@needs_shared
@pytest.mark.skipif(not YBOT_FBX.is_file(), reason="YBot.fbx is not in ../shared/data/mixamo")
def test_real_ybot_import_matches_the_measured_file_and_the_fixture():
    """The committed measurements are the real character's, and the generated fixture is faithful to them."""
    measured = json.loads(YBOT_JSON.read_text())
    assert bpy.ops.import_scene.fbx(filepath=str(YBOT_FBX)) == {"FINISHED"}
    real_arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    real = rest_data(real_arm)
    assert real.bone_names == [b["name"] for b in measured["bones"]]
    assert len(real.bone_names) == 65
    for i, b in enumerate(measured["bones"]):
        parent = real.bone_names[real.parents[i]] if real.parents[i] >= 0 else None
        assert parent == b["parent"]
        np.testing.assert_allclose(real.rest_matrices[i], b["matrix_local"], atol=2e-5, err_msg=b["name"])
        np.testing.assert_allclose(real.heads[i], b["head"], atol=2e-5, err_msg=b["name"])
        np.testing.assert_allclose(real.tails[i], b["tail"], atol=2e-5, err_msg=b["name"])
    np.testing.assert_allclose(real.object_matrix, measured["object"]["matrix_world"], atol=1e-7)
    assert real.unit_scale() == pytest.approx(0.01, rel=1e-6)

    fixture = rest_data(make_fixture("mixamo"))
    assert fixture.bone_names == real.bone_names
    np.testing.assert_array_equal(fixture.parents, real.parents)
    np.testing.assert_allclose(fixture.rest_matrices, real.rest_matrices, atol=5e-5)
    np.testing.assert_allclose(fixture.tails, real.tails, atol=5e-5)
    np.testing.assert_allclose(fixture.object_matrix, real.object_matrix, atol=1e-7)
    np.testing.assert_allclose(Matrix(fixture.object_matrix.tolist()).to_euler(), real_arm.rotation_euler,
                               atol=1e-6)
