"""Baking: bulk FK actions, and ``python -m kinect_retarget bake`` as a real subprocess (docs/DESIGN.md#command-line dump)."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig import anim  # noqa: E402
from kinect_retarget.blender.rig.pose import bake_fk, evaluated_heads_tails  # noqa: E402
from kinect_retarget.blender.rig.rest import rest_data  # noqa: E402
from kinect_retarget.blender.takes import headless  # noqa: E402
from tests.conftest import REPO, SAMPLES, SHARED_DATA, needs_shared  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

TAKE = SAMPLES / "labanotation" / "Ges01_wavehand.csv"
DUMP_KEYS = {"time", "bone_names", "heads", "tails", "yaw_deg", "input_joints", "input_states", "joint_names"}


def _bake(*args, timeout=300):
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "bake", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)
    return proc


@pytest.fixture(scope="module")
def rig_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("rigs")
    paths = {name: make_fixtures.save_fixture(name, out) for name in ("mixamo", "plant")}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return paths


@pytest.fixture(scope="module")
def two_body_take(tmp_path_factory):
    """A real Labanotation take with a second performer 1 m to the side, for half of the frames."""
    from kinect_retarget.core.skeleton import Body
    from kinect_retarget.io import read_take
    from kinect_retarget.io.krec import write_krec

    if not TAKE.exists():
        pytest.skip("samples/labanotation not committed yet")
    take = read_take(TAKE)
    for i, frame in enumerate(take.frames):
        first = frame.bodies[0]
        if i % 2 == 0 or i > len(take.frames) // 2:
            frame.bodies.append(Body(id="second", positions=first.positions + [1.0, 0.0, 0.3],
                                     states=first.states.copy()))
    path = tmp_path_factory.mktemp("takes") / "two.krec"
    write_krec(path, take)
    return path


def test_bake_fk_writes_every_key_in_bulk_and_plays_back():
    obj = make_fixtures.make_fixture("mixamo", with_mesh=False)
    rest = rest_data(obj)
    F, B = 40, len(rest.bone_names)
    quats = np.tile([1.0, 0, 0, 0], (F, B, 1))
    arm = rest.index("mixamorig:LeftForeArm")
    angle = np.linspace(0, 1.2, F)
    quats[:, arm] = np.stack([np.cos(angle / 2), np.sin(angle / 2), 0 * angle, 0 * angle], -1)
    root = np.zeros((F, 3))
    root[:, 1] = np.linspace(0, -20, F)
    frames = 1.0 + np.arange(F)
    action = bake_fk(obj, frames, quats, root, rest.bone_names, root_bone="mixamorig:Hips")
    act, slot = anim.active(obj)
    assert act == action
    curves = anim.fcurves(action, slot)
    assert len(curves) == 4 + 3  # only the bone that moves, plus the root location
    assert all(len(fc.keyframe_points) == F for fc in curves)
    bpy.context.scene.frame_set(30)
    q = obj.pose.bones["mixamorig:LeftForeArm"].rotation_quaternion
    assert np.allclose(tuple(q), quats[29, arm], atol=1e-5)
    assert abs(obj.pose.bones["mixamorig:Hips"].location[1] - root[29, 1]) < 1e-4


def test_bake_command_writes_blend_and_dump(tmp_path, rig_files):
    if not TAKE.exists():
        pytest.skip("samples/labanotation not committed yet")
    out, dump = tmp_path / "out.blend", tmp_path / "out.npz"
    proc = _bake(TAKE, "--rig", rig_files["mixamo"], "--out", out, "--dump", dump, "--no-filter", "--no-ik",
                 "--smoothing", "none")  # pure retargeting: what direction fidelity measures
    assert proc.returncode == 0, proc.stderr
    assert "preset 'mixamo'" in proc.stdout and out.exists()
    d = np.load(dump)
    assert set(d.files) == DUMP_KEYS
    P, F, B, J = 1, len(d["time"]), len(d["bone_names"]), len(d["joint_names"])
    assert F == 154 and B == 65 and J == 25
    assert d["heads"].shape == d["tails"].shape == (P, F, B, 3)
    assert d["yaw_deg"].shape == (P, F) and d["input_joints"].shape == (P, F, J, 3)
    assert d["input_states"].shape == (P, F, J) and d["input_states"].dtype == np.int8
    assert d["time"][0] == 0.0 and np.all(np.diff(d["time"]) > 0)
    # The dump's evaluated pose follows the input (no filter: character space = world).
    names = list(d["bone_names"])
    joints = list(d["joint_names"])
    heads, body = d["heads"][0], d["input_joints"][0]
    for bone, lead_bone, base, lead in (("LeftArm", "LeftForeArm", "ShoulderLeft", "ElbowLeft"),
                                        ("RightForeArm", "RightHand", "ElbowRight", "WristRight"),
                                        ("LeftUpLeg", "LeftLeg", "HipLeft", "KneeLeft")):
        dv = heads[:, names.index("mixamorig:" + lead_bone)] - heads[:, names.index("mixamorig:" + bone)]
        tv = body[:, joints.index(lead)] - body[:, joints.index(base)]
        cos = (dv * tv).sum(-1) / np.linalg.norm(dv, axis=-1) / np.linalg.norm(tv, axis=-1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0, bone
    # The saved file holds the baked action.
    bpy.ops.wm.open_mainfile(filepath=str(out))
    arm = bpy.data.objects["Armature"]
    action, slot = anim.active(arm)
    # 18 mapped bones and the two unmapped spine bones that share the chest twist (Spine, Spine2), + root location.
    assert action is not None and len(anim.fcurves(action, slot)) == 20 * 4 + 3


def test_every_performer_gets_a_rig_copy_or_one_body_alone(tmp_path, rig_files, two_body_take):
    dump = tmp_path / "two.npz"
    proc = _bake(two_body_take, "--rig", rig_files["mixamo"], "--out", tmp_path / "two.blend", "--dump", dump)
    assert proc.returncode == 0, proc.stderr
    d = np.load(dump)
    assert d["heads"].shape[0] == 2 and d["input_joints"].shape[0] == 2
    absent = ~(d["input_states"][1] > 0).any(-1)
    assert absent.any() and np.isnan(d["heads"][1][absent]).all() and np.isnan(d["yaw_deg"][1][absent]).all()
    present = ~absent
    # The second performer stands 1 m along camera +X (the sensor's left = world −X): so does its rig
    # (scaled by σ), not on top of the first.
    hips = list(d["bone_names"]).index("mixamorig:Hips")
    gap = d["heads"][1, present, hips, 0] - d["heads"][0, present, hips, 0]
    assert np.all(gap < -0.5)
    proc = _bake(two_body_take, "--rig", rig_files["mixamo"], "--out", tmp_path / "one.blend", "--body", "1",
                 "--dump", tmp_path / "one.npz", "--no-root")
    assert proc.returncode == 0, proc.stderr
    one = np.load(tmp_path / "one.npz")
    assert one["heads"].shape[0] == 1
    assert np.allclose(one["input_joints"][0][present], d["input_joints"][1][present], equal_nan=True)


def test_ik_is_on_by_default_and_no_ik_bakes_fk_only(tmp_path, rig_files):
    runs = {}
    for label, extra in (("ik", []), ("fk", ["--no-ik", "--smoothing", "none"])):
        dump = tmp_path / f"{label}.npz"
        proc = _bake(TAKE, "--rig", rig_files["mixamo"], "--out", tmp_path / f"{label}.blend", "--dump", dump, *extra)
        assert proc.returncode == 0, proc.stderr
        runs[label] = np.load(dump)
    names = list(runs["ik"]["bone_names"])
    feet = [names.index("mixamorig:LeftFoot"), names.index("mixamorig:RightFoot")]
    # Same take, same rig: IK moves the feet (planted, grounded) where FK alone leaves them elsewhere.
    assert np.nanmax(np.abs(runs["ik"]["heads"][0][:, feet] - runs["fk"]["heads"][0][:, feet])) > 0.01
    assert runs["ik"]["heads"].shape == runs["fk"]["heads"].shape


@pytest.mark.parametrize("extra, message", [
    (["--smoothing", "wobbly"], "invalid choice"),
    (["--preset", "mixamo", "--rig-is-plant"], None),
])
def test_refused_flags_and_bad_usage_exit_2(tmp_path, rig_files, extra, message):
    if "--rig-is-plant" in extra:
        proc = _bake(TAKE, "--rig", rig_files["plant"], "--out", tmp_path / "x.blend", "--preset", "mixamo")
        assert proc.returncode == 2
        assert "does not fit" in proc.stderr and "LeftArm" in proc.stderr
        return
    proc = _bake(TAKE, "--rig", rig_files["mixamo"], "--out", tmp_path / "x.blend", *extra)
    assert proc.returncode == 2 and message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.blend").exists()


def test_bad_inputs_exit_2_with_one_clear_line(tmp_path, rig_files):
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n", encoding="utf-8")
    for args, needle in (
        ([bad, "--rig", rig_files["mixamo"], "--out", tmp_path / "a.blend"], "bad.csv"),
        ([tmp_path / "missing.krec", "--rig", rig_files["mixamo"], "--out", tmp_path / "a.blend"], "missing.krec"),
        ([TAKE, "--rig", tmp_path / "rig.obj", "--out", tmp_path / "a.blend"], "rig"),
        ([TAKE, "--rig", rig_files["mixamo"], "--out", tmp_path / "a.blend", "--body", "7"], "--body 7"),
        ([TAKE, "--rig", rig_files["mixamo"], "--out", tmp_path / "a.blend", "--armature", "Nope"], "Nope"),
    ):
        if str(args[0]).endswith("Ges01_wavehand.csv") and not TAKE.exists():
            continue
        if "rig.obj" in map(str, args):
            (tmp_path / "rig.obj").write_text("o x\n", encoding="utf-8")
        proc = _bake(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = [ln for ln in proc.stderr.strip().splitlines() if ln.startswith("error:")]
        assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_a_file_with_several_armatures_drives_the_right_one(tmp_path):
    if not TAKE.exists():
        pytest.skip("samples/labanotation not committed yet")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    make_fixtures.make_fixture("rigify_metarig", with_mesh=False)
    make_fixtures.make_fixture("rigify", with_mesh=False)
    rigify = tmp_path / "rigify_file.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rigify))
    proc = _bake(TAKE, "--rig", rigify, "--out", tmp_path / "r.blend")
    assert proc.returncode == 0, proc.stderr
    assert "onto rig with preset 'rigify'" in proc.stdout  # the generated rig, not the metarig
    bpy.ops.wm.read_factory_settings(use_empty=True)
    make_fixtures.make_fixture("mixamo", with_mesh=False)
    make_fixtures.make_fixture("mixamo_short", with_mesh=False)
    twins = tmp_path / "twins.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(twins))
    proc = _bake(TAKE, "--rig", twins, "--out", tmp_path / "t.blend")
    assert proc.returncode == 2 and "--armature NAME" in proc.stderr


@needs_shared
def test_bake_onto_the_real_ybot_fbx_with_bvh_and_fbx_exports(tmp_path):
    fbx = SHARED_DATA / "mixamo" / "YBot.fbx"
    keraal = SAMPLES / "keraal" / "G3-Kinect-RTK-P1T1-Unknown-C-0.txt"
    if not fbx.exists() or not keraal.exists():
        pytest.skip("YBot.fbx or the KERAAL sample missing")
    proc = _bake(keraal, "--rig", fbx, "--out", tmp_path / "y.blend", "--bvh", tmp_path / "y.bvh",
                 "--fbx", tmp_path / "y.fbx", "--dump", tmp_path / "y.npz")
    assert proc.returncode == 0, proc.stderr
    assert "prefix 'mixamorig:'" in proc.stdout
    assert (tmp_path / "y.bvh").read_text(encoding="utf-8").startswith("HIERARCHY")
    assert (tmp_path / "y.fbx").stat().st_size > 10_000
    d = np.load(tmp_path / "y.npz")
    assert d["heads"].shape[2] == 65 and np.isfinite(d["heads"]).all()


def test_a_bound_rig_is_each_callers_own_and_an_edited_preset_file_is_bound_again(tmp_path):
    import json

    from kinect_retarget.blender.takes.headless import bound_rig, load_rig_file, pick_armature
    from kinect_retarget.core.presets import PRESET_DIR
    from kinect_retarget.core.retarget import bind_preset

    load_rig_file(REPO / "test_blend" / "mixamo.blend")
    rest = rest_data(pick_armature(None))
    fresh, _ = bind_preset(rest, "auto")
    mine, _ = bound_rig(rest, "auto")
    mine.warnings.append("take N's note")
    mine.mapped[:] = -1
    mine.bone_map.clear()
    again, match = bound_rig(rest, "auto")  # take N+1 gets the binding, not what take N did to its copy
    assert again.warnings == fresh.warnings and np.array_equal(again.mapped, fresh.mapped)
    assert again.bone_map == fresh.bone_map and again.preset.name == fresh.preset.name == "mixamo"
    # Laid out as the binding's own arrays are (a transposed view comes back strided the same way).
    assert again.rest.rest_matrices.strides == fresh.rest.rest_matrices.strides
    assert not again.rest.rest_matrices.flags.c_contiguous and again.rest.rest_matrices.flags.writeable
    for cache in ("_parent_relative", "_inverse_object"):  # each copy carries the rest inverses: none per take
        assert again.rest.__dict__[cache][0] is getattr(again.rest, "rest_matrices" if cache == "_parent_relative"
                                                        else "object_matrix")
    preset = tmp_path / "mine.json"
    data = json.loads((PRESET_DIR / "mixamo.json").read_text())
    preset.write_text(json.dumps({**data, "name": "mine"}))
    assert bound_rig(rest, str(preset))[0].preset.name == "mine"
    preset.write_text(json.dumps({**data, "name": "mine, edited"}))  # another size: another version of the file
    assert bound_rig(rest, str(preset))[0].preset.name == "mine, edited"
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_the_dump_reads_the_bones_as_evaluated_with_the_skin_and_gives_the_meshes_back(tmp_path):
    """The dump takes the meshes the rig deforms out of the depsgraph while it changes frames: the bones it
    reads are those of the scene with every mesh deforming, and each mesh comes back as it was."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = make_fixtures.make_fixture("mixamo", with_mesh=True)
    skin = next(o for o in bpy.data.objects if o.type == "MESH")
    other = skin.copy()  # a second skin, hidden by the user: it stays hidden
    bpy.context.scene.collection.objects.link(other)
    other.hide_viewport = True
    rest = rest_data(obj)
    F, B = 12, len(rest.bone_names)
    quats = np.tile([1.0, 0, 0, 0], (F, B, 1))
    angle = np.linspace(0, 1.5, F)
    for name in ("mixamorig:LeftForeArm", "mixamorig:RightUpLeg", "mixamorig:Spine1"):
        quats[:, rest.index(name)] = np.stack([np.cos(angle / 2), np.sin(angle / 2), 0 * angle, 0 * angle], -1)
    root = np.zeros((F, 3))
    root[:, 2] = np.linspace(0, 30, F)
    frames = 1.0 + np.arange(F) * 1.25  # fractional frames: subframes too
    bake_fk(obj, frames, quats, root, rest.bone_names, root_bone="mixamorig:Hips")
    times = (frames - 1.0) / 30.0
    result = SimpleNamespace(input_states=np.full((F, 25), 2, dtype=np.int8), yaw_deg=np.zeros(F),
                             input_joints=np.zeros((F, 25, 3)))
    headless._write_dump(tmp_path / "d.npz", times, frames, [obj], [result])
    assert not skin.hide_viewport and other.hide_viewport
    assert all(m.show_viewport for m in skin.modifiers)
    d = np.load(tmp_path / "d.npz")
    scene = bpy.context.scene
    moved = []
    for f in range(F):  # the reference: every frame evaluated with the skin in the depsgraph and deforming
        whole = int(np.floor(frames[f]))
        scene.frame_set(whole, subframe=float(frames[f] - whole))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        heads, tails, _ = evaluated_heads_tails(obj, depsgraph)
        np.testing.assert_allclose(d["heads"][0, f], heads, rtol=0, atol=1e-9)
        np.testing.assert_allclose(d["tails"][0, f], tails, rtol=0, atol=1e-9)
        mesh = skin.evaluated_get(depsgraph).data
        co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        moved.append(co)
    assert np.abs(moved[-1] - moved[0]).max() > 0.01  # the skin really deformed in the reference
