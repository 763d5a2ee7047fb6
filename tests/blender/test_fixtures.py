"""The generated test rigs: faithful to the measured YBot, every variant as documented, skinned bodies."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import bpy
import numpy as np
import pytest
from mathutils import Quaternion

from test_blend.make_fixtures import FIXTURES, SAVED_FIXTURES, fixture_spec, make_fixture, make_mixamo
from test_blend.rigs import MIXAMO_END_BONES, PROPORTIONS, YBOT_JSON
from tests.conftest import REPO

YBOT = json.loads(YBOT_JSON.read_text())
PREFIX = "mixamorig:"


def body_of(arm):
    children = [o for o in arm.children if o.type == "MESH"]
    assert len(children) == 1, f"{arm.name} should have one body mesh"
    return children[0]


def evaluated_vertices(obj) -> np.ndarray:
    """World-space vertex positions of ``obj`` after modifiers, (N, 3)."""
    bpy.context.view_layer.update()
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    co = co.reshape(-1, 3)
    return np.c_[co, np.ones(len(co))] @ np.array(obj.matrix_world).T[:, :3]


def mesh_coordinates(obj) -> np.ndarray:
    """Rest vertex coordinates of a mesh object, (N, 3), in its own space."""
    co = np.empty(len(obj.data.vertices) * 3)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def edit_rolls(arm) -> dict[str, float]:
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    rolls = {eb.name: eb.roll for eb in arm.data.edit_bones}
    bpy.ops.object.mode_set(mode="OBJECT")
    return rolls


def bone_lengths(arm) -> dict[str, float]:
    return {b.name: b.length for b in arm.data.bones}


@pytest.mark.parametrize("name", list(FIXTURES))
def test_every_fixture_builds_as_specified_with_a_skinned_body(name):
    spec = fixture_spec(name)
    arm = make_fixture(name)
    bones = arm.data.bones
    assert sorted(b.name for b in bones) == sorted(b.name for b in spec.bones)
    seen = set()
    for b in bones:  # Blender lists parents first
        assert b.parent is None or b.parent.name in seen
        seen.add(b.name)
    for b in spec.bones:
        actual = bones[b.name]
        assert (actual.parent.name if actual.parent else None) == b.parent, b.name
        assert actual.use_deform == b.use_deform, b.name
    np.testing.assert_allclose(arm.scale, spec.scale, rtol=1e-6)
    np.testing.assert_allclose(arm.rotation_euler, spec.rotation_euler, atol=1e-6)
    assert all(pb.rotation_mode == "QUATERNION" for pb in arm.pose.bones)

    body = body_of(arm)
    assert body.parent == arm
    modifiers = [m for m in body.modifiers if m.type == "ARMATURE"]
    assert len(modifiers) == 1 and modifiers[0].object == arm
    mesh = body.data
    assert len(mesh.vertices) > 0 and len(mesh.polygons) > 0
    group_names = {g.index: g.name for g in body.vertex_groups}
    assert set(group_names.values()) == {b.name for b in spec.bones if b.radius > 0}
    for v in mesh.vertices:
        assert len(v.groups) == 1 and v.groups[0].weight == 1.0
        assert bones[group_names[v.groups[0].group]].use_deform


def test_mixamo_fixture_is_the_measured_ybot():
    arm = make_fixture("mixamo")
    assert arm.name == YBOT["object"]["name"]
    bones = arm.data.bones
    assert [b.name for b in bones] == [b["name"] for b in YBOT["bones"]]
    assert len(bones) == 65 and all(b.name.startswith(PREFIX) for b in bones)
    rolls = edit_rolls(arm)
    for b in YBOT["bones"]:
        actual = bones[b["name"]]
        assert (actual.parent.name if actual.parent else None) == b["parent"]
        assert actual.use_connect == b["use_connect"], b["name"]
        np.testing.assert_allclose(actual.head_local, b["head"], atol=1e-4, err_msg=b["name"])
        np.testing.assert_allclose(actual.tail_local, b["tail"], atol=1e-4, err_msg=b["name"])
        np.testing.assert_allclose(np.array(actual.matrix_local), b["matrix_local"], atol=2e-5, err_msg=b["name"])
        wrapped = math.remainder(rolls[b["name"]] - b["roll"], 2 * math.pi)
        assert abs(wrapped) < 1e-5, b["name"]
    obj = YBOT["object"]
    np.testing.assert_allclose(arm.location, obj["location"], atol=1e-7)
    np.testing.assert_allclose(arm.rotation_euler, obj["rotation_euler"], atol=1e-7)
    np.testing.assert_allclose(arm.scale, obj["scale"], rtol=1e-6)
    np.testing.assert_allclose(np.array(arm.matrix_world), obj["matrix_world"], atol=1e-7)
    assert obj["rotation_euler"][0] == pytest.approx(math.pi / 2, abs=1e-6) and obj["scale"][0] == pytest.approx(0.01)


def test_body_mesh_has_ybot_stature():
    """The home-made body is about as tall and as wide as the measured character (a figure, not a stick)."""
    body = body_of(make_fixture("mixamo"))
    verts = evaluated_vertices(body)
    measured = YBOT["body"]
    assert verts[:, 2].max() == pytest.approx(measured["crown_height"] / 100.0, rel=0.03)
    assert verts[:, 0].max() - verts[:, 0].min() == pytest.approx(measured["arm_span"] / 100.0, rel=0.06)
    assert verts[:, 2].min() > -0.03


def test_body_mesh_follows_its_bones():
    arm = make_fixture("mixamo")
    body = body_of(arm)
    groups = {g.name: g.index for g in body.vertex_groups}
    owner = np.array([v.groups[0].group for v in body.data.vertices])
    rest = evaluated_vertices(body)
    arm.pose.bones[PREFIX + "LeftForeArm"].rotation_quaternion = Quaternion((1.0, 0.0, 0.0), math.radians(80))
    posed = evaluated_vertices(body)
    moved = np.linalg.norm(posed - rest, axis=1)
    assert moved[owner == groups[PREFIX + "LeftHand"]].min() > 0.05      # metres: the hand swings away
    assert moved[owner == groups[PREFIX + "RightHand"]].max() < 1e-6
    assert moved[owner == groups[PREFIX + "LeftArm"]].max() < 1e-6


@pytest.mark.parametrize("variant", ["short", "tall", "long_arms"])
def test_other_proportions_keep_names_rest_directions_and_the_floor(variant):
    base = make_fixture("mixamo", with_mesh=False)
    other = make_fixture(f"mixamo_{variant}", with_mesh=False)
    factors = PROPORTIONS[variant]
    assert [b.name for b in other.data.bones] == [b.name for b in base.data.bones]
    base_len, other_len = bone_lengths(base), bone_lengths(other)
    for b in base.data.bones:
        o = other.data.bones[b.name]
        assert (o.parent.name if o.parent else None) == (b.parent.name if b.parent else None)
        np.testing.assert_allclose(np.array(o.matrix_local)[:3, :3], np.array(b.matrix_local)[:3, :3], atol=2e-5,
                                   err_msg=b.name)
    for name, region in (("LeftForeArm", "arms"), ("RightUpLeg", "legs"), ("Spine1", "torso"), ("Head", "head")):
        assert other_len[PREFIX + name] / base_len[PREFIX + name] == pytest.approx(factors[region], rel=1e-4)
    sole = min(b.tail_local[1] for b in base.data.bones)
    assert min(b.tail_local[1] for b in other.data.bones) == pytest.approx(sole, abs=1e-4)
    top = PREFIX + "HeadTop_End"
    crown = other.data.bones[top].tail_local[1] / base.data.bones[top].tail_local[1]
    assert (crown < 0.9) if variant == "short" else (crown > 1.1) if variant == "tall" else crown == pytest.approx(1)


@pytest.mark.parametrize("name, prefix", [("mixamo_prefix1", "mixamorig1:"), ("mixamo_prefix9", "mixamorig9:"),
                                          ("mixamo_noprefix", ""), ("mixamo_underscore", "mixamorig_"),
                                          ("mixamo_nocolon", "mixamorig")])
def test_prefix_variants_rename_every_bone_and_nothing_else(name, prefix):
    arm = make_fixture(name, with_mesh=False)
    bases = [b["name"][len(PREFIX):] for b in YBOT["bones"]]
    assert [b.name for b in arm.data.bones] == [prefix + base for base in bases]
    for b in YBOT["bones"]:
        np.testing.assert_allclose(np.array(arm.data.bones[prefix + b["name"][len(PREFIX):]].matrix_local),
                                   b["matrix_local"], atol=2e-5)


def test_partial_prefix_leaves_the_listed_bones_bare_and_any_prefix_can_be_made():
    arm = make_fixture("mixamo_partial_prefix", with_mesh=False)
    bare = {b.name for b in arm.data.bones if not b.name.startswith(PREFIX)}
    assert bare == set(MIXAMO_END_BONES) | {"Neck"}
    assert arm.data.bones[PREFIX + "Head"].parent.name == "Neck"   # a prefixed bone under a bare one
    custom = make_mixamo("mixamorig2:", unprefixed=("Hips",))
    assert custom.data.bones["Hips"].parent is None
    assert custom.data.bones["mixamorig2:Spine"].parent.name == "Hips"


def test_rolled_variant_keeps_heads_and_tails_but_turns_every_frame():
    base = make_fixture("mixamo", with_mesh=False).data.bones
    rolled = make_fixture("mixamo_rolled", with_mesh=False).data.bones
    turned = 0
    for b in base:
        r = rolled[b.name]
        np.testing.assert_allclose(r.head_local, b.head_local, atol=1e-5)
        np.testing.assert_allclose(r.tail_local, b.tail_local, atol=1e-5)
        cos_z = float(np.dot(np.array(r.matrix_local)[:3, 2], np.array(b.matrix_local)[:3, 2]))
        turned += cos_z < math.cos(math.radians(10))
    assert turned > 55


def test_gltf_style_import_has_scale_0_01_without_the_rotation_and_eyes_variant():
    arm = make_fixture("mixamo_gltf", with_mesh=False)
    np.testing.assert_allclose(arm.rotation_euler, (0.0, 0.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(arm.scale, (0.01, 0.01, 0.01), rtol=1e-6)
    hips = arm.data.bones[PREFIX + "Hips"]
    assert hips.head_local[2] == pytest.approx(99.79, abs=0.01)   # armature space is Z up here
    assert abs(hips.head_local[1]) < 0.01
    eyes = make_fixture("mixamo_eyes", with_mesh=False)
    assert len(eyes.data.bones) == 67
    for side, sign in (("Left", 1), ("Right", -1)):
        eye = eyes.data.bones[f"{PREFIX}{side}Eye"]
        assert eye.parent.name == PREFIX + "Head"
        world = eyes.matrix_world @ eye.head_local
        assert sign * world.x > 0.02 and 1.6 < world.z < 1.75 and world.y < -0.05  # in front of the face


RIGIFY_CONTROLS = ["root", "torso", "hips", "chest", "neck", "head", "spine_fk", "spine_fk.001", "spine_fk.002",
                   "spine_fk.003"] + [f"{n}.{s}" for s in "LR" for n in (
                       "shoulder", "upper_arm_fk", "forearm_fk", "hand_fk", "thigh_fk", "shin_fk", "foot_fk",
                       "toe_fk", "upper_arm_ik", "hand_ik", "thigh_ik", "foot_ik", "upper_arm_ik_target",
                       "thigh_ik_target", "f_index.01", "thumb.01")]
METARIG = ["spine"] + [f"spine.00{k}" for k in range(1, 7)] + [f"{n}.{s}" for s in "LR" for n in (
    "shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe", "heel.02", "palm.01",
    "f_index.01", "f_middle.03", "thumb.03")]


def test_rigify_generated_names_and_the_fk_controls_drive_the_deform_bones():
    arm = make_fixture("rigify")
    names = {b.name for b in arm.data.bones}
    assert set(RIGIFY_CONTROLS) <= names
    assert {f"ORG-{n}" for n in METARIG} <= names
    assert {"DEF-upper_arm.L", "DEF-upper_arm.L.001", "DEF-forearm.L", "DEF-thigh.R.001", "DEF-spine.003"} <= names
    deforming = {b.name for b in arm.data.bones if b.use_deform}
    assert deforming and all(n.startswith("DEF-") for n in deforming)
    assert {g.name for g in body_of(arm).vertex_groups} <= deforming

    pb = arm.pose.bones
    pb["upper_arm_fk.L"].rotation_quaternion = Quaternion((0.0, 0.0, 1.0), math.radians(60))
    pb["thigh_fk.R"].rotation_quaternion = Quaternion((1.0, 0.0, 0.0), math.radians(-40))
    bpy.context.view_layer.update()
    for control, org in (("upper_arm_fk.L", "ORG-upper_arm.L"), ("forearm_fk.L", "ORG-forearm.L"),
                         ("thigh_fk.R", "ORG-thigh.R")):
        np.testing.assert_allclose(np.array(pb[org].matrix), np.array(pb[control].matrix), atol=1e-5)
    rest_hand = arm.matrix_world @ arm.data.bones["DEF-hand.L"].head_local
    posed_hand = arm.matrix_world @ pb["DEF-hand.L"].head
    assert (posed_hand - rest_hand).length > 0.2


def test_rigify_metarig_unreal_names_and_hierarchy():
    meta = make_fixture("rigify_metarig", with_mesh=False).data.bones
    assert set(METARIG) <= {b.name for b in meta}
    assert meta["spine"].parent is None and meta["spine.001"].parent.name == "spine"
    assert meta["upper_arm.L"].parent.name == "shoulder.L" and meta["thigh.R"].parent.name == "spine"
    ue = make_fixture("unreal", with_mesh=False)
    chain = ["root", "pelvis", "spine_01", "spine_02", "spine_03", "clavicle_l", "upperarm_l", "lowerarm_l", "hand_l"]
    for parent, child in zip(chain, chain[1:]):
        assert ue.data.bones[child].parent.name == parent
    for child, parent in (("neck_01", "spine_03"), ("head", "neck_01"), ("thigh_r", "pelvis"), ("calf_r", "thigh_r"),
                          ("foot_r", "calf_r"), ("ball_r", "foot_r"), ("ik_foot_l", "ik_foot_root")):
        assert ue.data.bones[child].parent.name == parent
    assert ue.scale[0] == pytest.approx(0.01) and tuple(ue.rotation_euler) == (0.0, 0.0, 0.0)
    left = ue.matrix_world @ ue.data.bones["hand_l"].head_local
    assert left.x > 0.5 and left.z > 1.3   # anatomical left is +X for a character facing -Y


def leg_chain(bones, top):
    chain = [bones[top]]
    while chain[-1].children:
        chain.append(chain[-1].children[0])
    return chain


def test_non_humanoids_have_the_documented_limbs():
    deer = make_fixture("deer", with_mesh=False)
    for leg in ("thigh_front.L", "thigh_front.R", "thigh_hind.L", "thigh_hind.R"):
        chain = leg_chain(deer.data.bones, leg)
        assert len(chain) == 4 and chain[0].parent.name in ("chest", "pelvis")
        assert chain[-1].tail_local[2] == pytest.approx(0.0, abs=1e-6)  # hooves on the floor
    assert deer.data.bones["head"].parent.name == "neck.001" and deer.data.bones["tail"].parent.name == "pelvis"

    fly = make_fixture("butterfly", with_mesh=False)
    for s, sign in (("L", 1), ("R", -1)):
        wings = [b for b in fly.data.bones if b.name.startswith("wing") and b.name.endswith(s)]
        assert sorted(b.name for b in wings) == [f"wing.{s}", f"wing_hind.{s}"]
        assert all(sign * b.tail_local[0] > 0.5 for b in wings)
    plant = make_fixture("plant", with_mesh=False)
    stem = leg_chain(plant.data.bones, "stem")
    assert [b.name for b in stem] == ["stem", "stem.001", "stem.002", "stem.003", "stem.004", "flower",
                                      "petal.01"][:len(stem)]
    assert {"leaf.L", "leaf.R", "flower"} <= {b.name for b in plant.data.bones}


@pytest.mark.parametrize("fixture, preset, strip", [("mixamo", "mixamo", PREFIX), ("rigify", "rigify", ""),
                                                    ("rigify_metarig", "rigify_metarig", ""),
                                                    ("unreal", "unreal_mannequin", ""), ("deer", "deer", ""),
                                                    ("generic_humanoid", "generic_humanoid", ""),
                                                    ("butterfly", "butterfly", ""), ("plant", "plant", "")])
def test_the_presets_find_their_bones_on_the_fixtures(fixture, preset, strip):
    """Cross-check with presets/*.json (engineer F): every bone a preset names exists on its fixture."""
    path = REPO / "kinect_retarget" / "presets" / f"{preset}.json"
    if not path.is_file():
        pytest.skip(f"{path} not written yet")
    data = json.loads(path.read_text())
    names = {n[len(strip):] if n.startswith(strip) else n for n in (b.name for b in fixture_spec(fixture).bones)}
    wanted = [data["root_bone"]] if data.get("root_bone") else []
    wanted += list(data.get("foot_bones", {}).values())
    missing = [w for w in wanted if w not in names]
    for bone, entry in data["bones"].items():
        if entry.get("required", True) and bone not in names:
            missing.append(bone)
        lead = entry.get("lead_bone")
        if bone in names and lead is not None:
            options = [lead] if isinstance(lead, str) else lead
            if not any(o in names for o in options):
                missing.append(f"lead_bone of {bone}: {lead}")
    assert not missing, f"{preset}.json names bones the {fixture} fixture lacks: {missing}"


def test_make_fixtures_script_writes_blend_files_that_open(tmp_path):
    result = subprocess.run([sys.executable, str(REPO / "test_blend" / "make_fixtures.py"), "--out", str(tmp_path),
                             "mixamo", "deer"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    for name, bones in (("mixamo", 65), ("deer", len(fixture_spec("deer").bones))):
        path = tmp_path / f"{name}.blend"
        assert path.stat().st_size < 1_000_000
        bpy.ops.wm.open_mainfile(filepath=str(path))
        armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
        assert len(armatures) == 1 and len(armatures[0].data.bones) == bones
    bad = subprocess.run([sys.executable, str(REPO / "test_blend" / "make_fixtures.py"), "--out", str(tmp_path),
                          "no_such_rig"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "no_such_rig" in bad.stderr


def test_committed_blend_files_match_the_generator():
    """The .blend files in test_blend/ are what make_fixtures.py makes now (regenerate them if this fails)."""
    from test_blend.rigs import fixture_rest

    present = [n for n in SAVED_FIXTURES if (REPO / "test_blend" / f"{n}.blend").is_file()]
    if not present:
        pytest.skip("no fixture .blend files generated (run make fixtures)")
    for name in present:
        bpy.ops.wm.open_mainfile(filepath=str(REPO / "test_blend" / f"{name}.blend"))
        saved = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        assert saved.get("kinect_retarget_fixture") == name
        expected = fixture_rest(name)
        bones = saved.data.bones
        assert sorted(b.name for b in bones) == sorted(expected.bone_names), name
        for i, bone_name in enumerate(expected.bone_names):
            np.testing.assert_allclose(np.array(bones[bone_name].matrix_local), expected.rest_matrices[i], atol=1e-4,
                                       err_msg=f"{name}: {bone_name}")
        saved_mesh = mesh_coordinates(body_of(saved))
        bpy.ops.wm.read_factory_settings(use_empty=True)
        fresh_mesh = mesh_coordinates(body_of(make_fixture(name)))
        assert fresh_mesh.shape == saved_mesh.shape, f"{name}: body mesh changed"
        np.testing.assert_allclose(fresh_mesh, saved_mesh, atol=1e-4, err_msg=f"{name}: body mesh changed")


def test_numpy_rest_frames_match_blender():
    """``rigs.fixture_rest`` (numpy, for plain-pytest tests) against rest_data of the built rig, every fixture."""
    from kinect_retarget.blender.rig.rest import rest_data
    from test_blend.rigs import fixture_rest

    for name in FIXTURES:
        blender = rest_data(make_fixture(name, with_mesh=False))
        numpy_only = fixture_rest(name)
        assert numpy_only.bone_names == blender.bone_names, name
        np.testing.assert_array_equal(numpy_only.parents, blender.parents, err_msg=name)
        np.testing.assert_allclose(numpy_only.rest_matrices[:, :3, :3], blender.rest_matrices[:, :3, :3],
                                   atol=1e-4, err_msg=name)
        np.testing.assert_allclose(numpy_only.heads, blender.heads, atol=1e-4, err_msg=name)
        np.testing.assert_allclose(numpy_only.tails, blender.tails, atol=1e-4, err_msg=name)
        np.testing.assert_allclose(numpy_only.object_matrix, blender.object_matrix, atol=1e-7, err_msg=name)


def test_rig_definitions_import_without_bpy():
    code = ("import sys; from test_blend.rigs import fixture_rest, FIXTURES; "
            "[fixture_rest(n) for n in FIXTURES]; assert 'bpy' not in sys.modules and 'mathutils' not in sys.modules")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_fixtures_build_while_another_rig_is_in_pose_mode():
    first = make_fixture("deer", with_mesh=False)
    bpy.context.view_layer.objects.active = first
    bpy.ops.object.mode_set(mode="POSE")
    second = make_fixture("plant")
    assert second.mode == "OBJECT" and len(second.data.bones) == len(fixture_spec("plant").bones)
    assert bpy.context.view_layer.objects.active == second


def test_specs_list_parents_first():
    for name in FIXTURES:
        seen = set()
        for b in fixture_spec(name).bones:
            assert b.parent is None or b.parent in seen, f"{name}: {b.name} before its parent {b.parent}"
            seen.add(b.name)
