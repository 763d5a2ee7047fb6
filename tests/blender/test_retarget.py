"""Retargeting in real Blender: evaluated bone directions follow real takes on the test rigs (docs/EVALUATION.md).

Direction fidelity: the evaluated world direction of each mapped bone (its head → the head of the bone
carrying its lead joint) against the captured segment, ≤ 1° on every frame of a whole real take; twist
(line or hinge plane) within 5°. Also: auto-detection on built rigs, Rigify FK controls, non-humanoids,
pose writing, rest reset, and the real YBot.fbx when ../shared is present.
"""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig.pose import PoseWriter, evaluated_heads_tails, reset_to_rest  # noqa: E402
from kinect_retarget.blender.rig.rest import rest_data  # noqa: E402
from kinect_retarget.core import presets as P  # noqa: E402
from kinect_retarget.core.coords import estimate_pose_from_feet  # noqa: E402
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings  # noqa: E402
from kinect_retarget.core.retarget import bind  # noqa: E402
from kinect_retarget.core.skeleton import J  # noqa: E402
from tests.conftest import SAMPLES, SHARED_DATA, needs_shared  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

TAKES = {
    "labanotation": SAMPLES / "labanotation" / "Ges01_wavehand.csv",
    "keraal": SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt",
}


def _take(name):
    from kinect_retarget.io import read_take

    path = TAKES[name]
    if not path.exists():
        pytest.skip(f"{path} not in samples/")
    take = read_take(path)
    t, p, s = take.arrays()
    return t, p, s, estimate_pose_from_feet(p, s)


def _angle(a, b):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1)))


def _perp(v, axis):
    axis = axis / np.linalg.norm(axis)
    return v - np.dot(v, axis) * axis


def _drive_and_measure(obj, take, *, step=1, use_root=True):
    """Retarget a whole take onto ``obj`` frame by frame; worst direction and twist errors (degrees) per bone."""
    t, p, s, camera = take
    rest = rest_data(obj)
    preset, bone_map, _ = P.auto_detect(rest.bone_names)
    rig = bind(rest, preset, bone_map)
    pipe = PerformerPipeline(rig, PipelineSettings(use_filter=False, use_root=use_root), camera=camera)
    res = pipe.run(t, p, s)
    root = pipe.root.root.name if pipe.root is not None else None
    writer = PoseWriter(obj, rest.bone_names, driven=rig.driven_names, root_bone=root)
    direction: dict[str, float] = {}
    twist: dict[str, float] = {}
    for f in range(0, len(t), step):
        writer.write(res.quats[f], None if res.root_location is None else res.root_location[f])
        bpy.context.view_layer.update()
        heads, tails, names = evaluated_heads_tails(obj)
        at = {n: i for i, n in enumerate(names)}
        body = res.input_joints[f]
        usable = (res.input_states[f] >= 1) & np.isfinite(body).all(-1)
        for m, e in enumerate(rig.entries):
            bone = rig.mapped_names[m]
            base, lead = J[e.base[0]], J[e.lead[0]]
            if not (res.valid[f, m] and usable[base] and usable[lead]):
                continue
            lb = rig.lead_bone_name(bone)
            d = (heads[at[lb]] if lb else tails[at[bone]]) - heads[at[bone]]
            seg = body[lead] - body[base]
            direction[bone] = max(direction.get(bone, 0.0), float(_angle(d, seg)))
            tw = e.twist
            if tw is None or rig.twist_kind[m] == 0 or not usable[[J[j] for j in tw.joints]].all():
                continue
            if tw.kind == "line":
                a, b = (rig.bone_map[n] for n in tw.bones)
                got = heads[at[b]] - heads[at[a]]
                want = body[J[tw.joints[1]]] - body[J[tw.joints[0]]]
                if np.linalg.norm(_perp(want, seg)) < 0.4 * np.linalg.norm(want):
                    continue  # the line is nearly along the bone: no twist to follow
            else:
                b0, b1, b2 = (body[J[j]] for j in tw.joints)
                if _angle(b1 - b0, b2 - b1) < 20.0:
                    continue  # a straight limb has no bend plane
                child = rig.lead_bone_name(bone)
                grand = rig.lead_bone_name(child)
                got = _perp(heads[at[grand]] - heads[at[child]], heads[at[child]] - heads[at[bone]])
                want = _perp(b2 - b1, b1 - b0)
            twist[bone] = max(twist.get(bone, 0.0), float(_angle(_perp(got, seg), _perp(want, seg))))
    return rig, direction, twist


@pytest.mark.parametrize("fixture", ["mixamo", "mixamo_short", "mixamo_tall", "mixamo_long_arms", "mixamo_gltf"])
@pytest.mark.parametrize("take_name", ["labanotation", "keraal"])
def test_direction_fidelity_on_mixamo_fixtures_over_a_whole_real_take(fixture, take_name):
    take = _take(take_name)
    obj = make_fixtures.make_fixture(fixture, with_mesh=False)
    rig, direction, twist = _drive_and_measure(obj, take)
    assert set(direction) == set(rig.mapped_names), "every mapped bone must be measured"
    worst = max(direction, key=direction.get)
    assert direction[worst] <= 1.0, (worst, direction[worst])
    assert len(twist) >= 6, twist
    worst_t = max(twist, key=twist.get)
    assert twist[worst_t] <= 5.0, (worst_t, twist[worst_t])


@pytest.mark.parametrize("fixture, preset", [("rigify", "rigify"), ("rigify_metarig", "rigify_metarig"),
                                             ("unreal", "unreal_mannequin")])
def test_direction_fidelity_on_rigify_and_unreal_rigs(fixture, preset):
    take = _take("labanotation")
    obj = make_fixtures.make_fixture(fixture, with_mesh=False)
    rig, direction, twist = _drive_and_measure(obj, take, step=2)
    assert rig.preset.name == preset
    assert max(direction.values()) <= 1.0, direction
    assert max(twist.values()) <= 5.0, twist


def test_rigify_preset_drives_fk_controls_and_the_deform_bones_follow():
    take = _take("labanotation")
    obj = make_fixtures.make_fixture("rigify", with_mesh=False)
    rest = rest_data(obj)
    preset, bone_map, _ = P.auto_detect(rest.bone_names)
    rig = bind(rest, preset, bone_map)
    assert "upper_arm_fk.L" in rig.mapped_names and not any(n.startswith(("DEF-", "ORG-")) for n in rig.mapped_names)
    t, p, s, camera = take
    res = PerformerPipeline(rig, PipelineSettings(use_filter=False), camera=camera).run(t, p, s)
    writer = PoseWriter(obj, rest.bone_names, driven=rig.driven_names, root_bone="torso")
    f = int(np.argmax(np.abs(res.input_joints[:, J["WristRight"], 2] - res.input_joints[0, J["WristRight"], 2])))
    writer.write(res.quats[f], res.root_location[f])
    bpy.context.view_layer.update()
    heads, _, names = evaluated_heads_tails(obj)
    at = {n: i for i, n in enumerate(names)}
    body = res.input_joints[f]
    for side, s_ in (("Right", "R"), ("Left", "L")):
        d = heads[at[f"DEF-forearm.{s_}"]] - heads[at[f"DEF-upper_arm.{s_}"]]
        assert _angle(d, body[J[f"Elbow{side}"]] - body[J[f"Shoulder{side}"]]) < 1.0
    pb = obj.pose.bones["upper_arm_fk.R"]
    assert abs(pb.rotation_quaternion[0]) < 0.9999  # the FK control itself carries the rotation
    assert tuple(obj.pose.bones["DEF-upper_arm.R"].rotation_quaternion) == (1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("fixture, preset, prefix", [
    ("mixamo", "mixamo", "mixamorig:"), ("mixamo_prefix1", "mixamo", "mixamorig1:"),
    ("mixamo_prefix9", "mixamo", "mixamorig9:"), ("mixamo_noprefix", "mixamo", ""),
    ("mixamo_nocolon", "mixamo", "mixamorig"), ("mixamo_partial_prefix", "mixamo", "mixamorig:"),
    ("mixamo_eyes", "mixamo", "mixamorig:"), ("rigify", "rigify", ""), ("rigify_metarig", "rigify_metarig", ""),
    ("unreal", "unreal_mannequin", ""), ("deer", "deer", ""), ("butterfly", "butterfly", ""), ("plant", "plant", ""),
])
def test_auto_detect_on_built_rigs(fixture, preset, prefix):
    obj = make_fixtures.make_fixture(fixture, with_mesh=False)
    found, bone_map, report = P.auto_detect(rest_data(obj).bone_names)
    assert found.name == preset and report.prefix == prefix, str(report)
    bind(rest_data(obj), found, bone_map)


def test_butterfly_wings_follow_the_arms():
    obj = make_fixtures.make_fixture("butterfly", with_mesh=False)
    rest = rest_data(obj)
    preset, bone_map, _ = P.auto_detect(rest.bone_names)
    rig = bind(rest, preset, bone_map)
    body = np.zeros((2, 25, 3))
    for k, arm_z in enumerate((1.40, 1.80)):  # arms out sideways, then raised
        body[k, J["SpineBase"]] = (0, 0.03, 0.95)  # not exactly planar: an exactly flat body is malformed
        body[k, J["ShoulderLeft"]] = (0.18, 0, 1.40)
        body[k, J["ShoulderRight"]] = (-0.18, 0, 1.40)
        body[k, J["WristLeft"]] = (0.70, 0, arm_z)
        body[k, J["WristRight"]] = (-0.70, 0, arm_z)
    pipe = PerformerPipeline(rig, PipelineSettings(use_filter=False, use_root=False))
    res = pipe.run(np.array([0.0, 1 / 30]), body, np.where(np.isfinite(body).all(-1), 2, 0))
    writer = PoseWriter(obj, rest.bone_names, driven=rig.driven_names)
    tips = []
    for f in range(2):
        writer.write(res.quats[f])
        bpy.context.view_layer.update()
        _, tails, names = evaluated_heads_tails(obj)
        tips.append(tails[names.index("wing.L")])
    assert tips[1][2] > tips[0][2] + 0.01  # raising the arms raises the wing tip


def test_pose_writer_keeps_undriven_bones_restores_modes_and_reset_to_rest():
    obj = make_fixtures.make_fixture("mixamo", with_mesh=False)
    rest = rest_data(obj)
    arm = obj.pose.bones["mixamorig:LeftArm"]
    arm.rotation_mode = "XYZ"
    finger = obj.pose.bones["mixamorig:LeftHandIndex1"]
    finger.rotation_quaternion = (0.9, 0.1, 0.0, 0.0)
    quats = np.tile([1.0, 0, 0, 0], (len(rest.bone_names), 1))
    quats[rest.index("mixamorig:LeftArm")] = (np.cos(0.3), np.sin(0.3), 0, 0)
    writer = PoseWriter(obj, rest.bone_names, driven=["mixamorig:LeftArm"], root_bone="mixamorig:Hips")
    assert arm.rotation_mode == "QUATERNION" and writer.saved_modes == {"mixamorig:LeftArm": "XYZ"}
    writer.write(quats, np.array([1.0, 2.0, 3.0]))
    assert np.allclose(arm.rotation_quaternion, (np.cos(0.3), np.sin(0.3), 0, 0), atol=1e-6)
    assert np.allclose(finger.rotation_quaternion, (0.9, 0.1, 0.0, 0.0), atol=1e-6)
    assert tuple(obj.pose.bones["mixamorig:Hips"].location) == (1.0, 2.0, 3.0)
    writer.restore_modes()
    assert arm.rotation_mode == "XYZ"
    assert abs(arm.rotation_euler[0] - 0.6) < 1e-5  # the pose survives the mode change
    reset_to_rest(obj)
    bpy.context.view_layer.update()
    heads, _, names = evaluated_heads_tails(obj)
    assert np.allclose(heads, rest.world_heads()[[rest.index(n) for n in names]], atol=1e-5)


@needs_shared
def test_direction_fidelity_on_the_real_ybot_fbx():
    path = SHARED_DATA / "mixamo" / "YBot.fbx"
    if not path.exists():
        pytest.skip("YBot.fbx not present")
    assert "FINISHED" in bpy.ops.import_scene.fbx(filepath=str(path))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    assert abs(obj.matrix_world[0][0] - 0.01) < 1e-6  # imported at scale 0.01 rotated 90° about X
    rig, direction, twist = _drive_and_measure(obj, _take("keraal"), step=2)
    assert rig.preset.name == "mixamo" and len(direction) == 18
    assert max(direction.values()) <= 1.0, direction
    assert max(twist.values()) <= 5.0, twist


def test_direction_fidelity_after_a_real_gltf_import(tmp_path):
    """The Mixamo fixture through Blender's own glTF exporter and importer (other rolls, other transform)."""
    make_fixtures.make_fixture("mixamo")
    path = tmp_path / "mixamo.glb"
    assert "FINISHED" in bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert "FINISHED" in bpy.ops.import_scene.gltf(filepath=str(path))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    rig, direction, twist = _drive_and_measure(obj, _take("keraal"), step=3)
    assert rig.preset.name == "mixamo" and len(direction) == 18
    assert max(direction.values()) <= 1.0, direction
    assert max(twist.values()) <= 5.0, twist


def _bound_fixture(fixture):
    """A test rig built in Blender, its rest data and the auto-detected preset bound to it."""
    obj = make_fixtures.make_fixture(fixture, with_mesh=False)
    rest = rest_data(obj)
    preset, bone_map, _ = P.auto_detect(rest.bone_names)
    return obj, rest, bind(rest, preset, bone_map)


@pytest.mark.parametrize("fixture, chain, arms", [
    ("mixamo", ["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"], ("mixamorig:LeftArm", "mixamorig:RightArm")),
    ("rigify", ["spine_fk.001", "spine_fk.002", "spine_fk.003"], ("upper_arm_fk.L", "upper_arm_fk.R")),
])
def test_the_spine_chain_shares_the_chest_twist_in_blender(fixture, chain, arms):
    """A real take's frame with the upper body turned 40° about the spine: in the evaluated rig the shoulder
    line turns 40° and each spine bone its growing share (docs/DESIGN.md#torso-drive)."""
    from kinect_retarget.blender.rig.pose import writer_for
    from kinect_retarget.core.coords import line_yaw_deg

    t, p, s, camera = _take("labanotation")
    obj, rest, rig = _bound_fixture(fixture)
    assert [rest.bone_names[b] for b in rig.spine_chain] == chain
    body, st = camera.apply(p[:1], s[:1])
    body, st = body[0], st[0]
    upper = [J[n] for n in J if not n.startswith(("Hip", "Knee", "Ankle", "Foot")) and n not in ("SpineBase", "SpineMid")]
    a = np.radians(40.0)
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    twisted = body.copy()
    centre = body[J["SpineMid"]]
    twisted[upper] = (body[upper] - centre) @ rot.T + centre
    writer = writer_for(obj, rig)
    yaws = []
    for b in (body, twisted):
        res = PerformerPipeline(rig, PipelineSettings(use_filter=False, use_root=False)).run(np.zeros(1), b[None],
                                                                                              st[None])
        writer.write(res.quats[0], None)
        bpy.context.view_layer.update()
        heads, tails, names = evaluated_heads_tails(obj)
        at = {n: i for i, n in enumerate(names)}
        shoulder = float(line_yaw_deg(heads[at[arms[0]]], heads[at[arms[1]]]))
        om = obj.matrix_world.to_3x3()
        xs = [(om @ obj.pose.bones[n].matrix.to_3x3()).col[0] for n in chain]  # each bone's X axis in world
        bones = [float(np.degrees(np.arctan2(x[1], x[0]))) for x in xs]
        yaws.append((shoulder, bones))
    turned = [(b1 - b0 + 180.0) % 360.0 - 180.0 for b0, b1 in zip(yaws[0][1], yaws[1][1])]
    assert yaws[1][0] - yaws[0][0] == pytest.approx(40.0, abs=1.5)
    assert turned == pytest.approx(list(40.0 * rig.spine_share), abs=3.0), turned
    assert 0.0 < turned[0] < turned[1] < turned[2]


@pytest.mark.parametrize("fixture, neck_head, chest", [
    ("mixamo", ["mixamorig:Neck", "mixamorig:Head"], "mixamorig:Spine2"),
    ("rigify", ["neck", "head"], "spine_fk.003"),
])
def test_the_face_yaw_turns_neck_and_head_relative_to_the_chest_in_blender(fixture, neck_head, chest):
    """A real take's frame with a face yaw 35° left of the chest: in the evaluated rig the head's ear line
    (its X axis) turns 35° further than the chest's and the neck its share; no face yaw, no turn
    (docs/DESIGN.md#torso-drive)."""
    from kinect_retarget.blender.rig.pose import writer_for
    from kinect_retarget.core.coords import line_yaw_deg

    t, p, s, camera = _take("labanotation")
    obj, rest, rig = _bound_fixture(fixture)
    assert [rig.mapped_names[m] for m in rig.head_chain] == neck_head
    body, st = camera.apply(p[:1], s[:1])
    chest_yaw = float(line_yaw_deg(body[0, J["ShoulderLeft"]], body[0, J["ShoulderRight"]]))
    writer = writer_for(obj, rig)
    om = obj.matrix_world.to_3x3()
    yaws = []
    for face in (None, np.array([chest_yaw + 35.0])):
        res = PerformerPipeline(rig, PipelineSettings(use_filter=False, use_root=False)).run(
            np.zeros(1), body, st, face_yaw=face)
        writer.write(res.quats[0], None)
        bpy.context.view_layer.update()
        xs = [(om @ obj.pose.bones[n].matrix.to_3x3()).col[0] for n in [chest] + neck_head]
        yaws.append([float(np.degrees(np.arctan2(x[1], x[0]))) for x in xs])
    (c0, n0, h0), (c1, n1, h1) = yaws
    wrap = lambda a: (a + 180.0) % 360.0 - 180.0  # noqa: E731
    assert wrap(c1 - c0) == pytest.approx(0.0, abs=0.01)  # the chest does not move
    assert wrap((h1 - c1) - (h0 - c0)) == pytest.approx(35.0, abs=1.5)
    assert wrap((n1 - c1) - (n0 - c0)) == pytest.approx(35.0 * rig.head_share[0], abs=2.0)
