"""The REAL generated Rigify rig (``rigify_generate`` on the human metarig, 706 bones): the skin follows the capture.

The rig is generated once per module (about 5 s, in a subprocess) and saved; each test opens the file. Direction
fidelity is measured on the DEF (deform) bones, the ones the mesh is skinned to: each bone's evaluated
head → the evaluated head of the DEF bone standing for the captured segment's lead joint, against that
captured segment, over the Labanotation take; twist from the limbs' hinge planes and the hip/shoulder lines.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig import rigify  # noqa: E402
from kinect_retarget.blender.rig.pose import evaluated_heads_tails, writer_for  # noqa: E402
from kinect_retarget.blender.rig.rest import rest_data  # noqa: E402
from kinect_retarget.core import presets as P  # noqa: E402
from kinect_retarget.core.coords import estimate_pose_from_feet  # noqa: E402
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings  # noqa: E402
from kinect_retarget.core.retarget import bind  # noqa: E402
from kinect_retarget.core.skeleton import J  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from kinect_retarget.blender import config as bconfig  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

TAKE = SAMPLES / "labanotation" / "Ges01_wavehand.csv"
STEP = 6  # every 6th frame of the take: fast, and still every phase of the wave

# (DEF bone, DEF bone whose head is the lead point or None for its own tail, base joint, lead joint)
SEGMENTS = [("DEF-spine", "DEF-spine.002", "SpineBase", "SpineMid"),
            ("DEF-spine.002", "DEF-spine.004", "SpineMid", "SpineShoulder"),
            ("DEF-spine.004", "DEF-spine.006", "SpineShoulder", "Neck"),
            ("DEF-spine.006", None, "Neck", "Head")]
for _side, _s in (("Left", "L"), ("Right", "R")):
    SEGMENTS += [(f"DEF-upper_arm.{_s}", f"DEF-forearm.{_s}", f"Shoulder{_side}", f"Elbow{_side}"),
                 (f"DEF-forearm.{_s}", f"DEF-hand.{_s}", f"Elbow{_side}", f"Wrist{_side}"),
                 (f"DEF-hand.{_s}", f"DEF-f_middle.01.{_s}", f"Wrist{_side}", f"HandTip{_side}"),
                 (f"DEF-thigh.{_s}", f"DEF-shin.{_s}", f"Hip{_side}", f"Knee{_side}"),
                 (f"DEF-shin.{_s}", f"DEF-foot.{_s}", f"Knee{_side}", f"Ankle{_side}")]
PELVIS_OFFSET_POINTS = (("torso", "spine_fk.002"), ("DEF-spine", "DEF-spine.002"))
"""The preset aims the torso control's pivot → spine_fk.002 (its rest direction); the pelvis DEF chord starts
lower, at DEF-spine's head: the two chords differ at rest by a fixed angle the pose cannot remove."""
GOVERNING = {"DEF-spine": "torso", "DEF-spine.001": "torso", "DEF-spine.002": "spine_fk.002",
             "DEF-spine.003": "spine_fk.002", "DEF-spine.004": "neck", "DEF-spine.005": "neck",
             "DEF-spine.006": "head"}
for _s in ("L", "R"):
    for _part in ("upper_arm", "forearm", "thigh", "shin"):
        GOVERNING[f"DEF-{_part}.{_s}"] = GOVERNING[f"DEF-{_part}.{_s}.001"] = f"{_part}_fk.{_s}"
    GOVERNING[f"DEF-hand.{_s}"] = f"hand_fk.{_s}"
    GOVERNING[f"DEF-foot.{_s}"] = f"foot_fk.{_s}"
"""Each DEF bone and the FK control whose rotation it must share (the retarget's rest-chain model)."""

# (name, DEF heads a → b → c of a hinge, or a → b of a line, and the joints they stand for)
TWISTS = [("pelvis line", ("DEF-thigh.R", "DEF-thigh.L"), ("HipRight", "HipLeft")),
          ("shoulder line", ("DEF-upper_arm.R", "DEF-upper_arm.L"), ("ShoulderRight", "ShoulderLeft"))]
for _side, _s in (("Left", "L"), ("Right", "R")):
    TWISTS += [(f"arm hinge {_s}", (f"DEF-upper_arm.{_s}", f"DEF-forearm.{_s}", f"DEF-hand.{_s}"),
                (f"Shoulder{_side}", f"Elbow{_side}", f"Wrist{_side}")),
               (f"leg hinge {_s}", (f"DEF-thigh.{_s}", f"DEF-shin.{_s}", f"DEF-foot.{_s}"),
                (f"Hip{_side}", f"Knee{_side}", f"Ankle{_side}"))]


GENERATE = """
import os, sys
import bpy
import addon_utils
if not any(m.__name__ == "rigify" for m in addon_utils.modules()):
    print("NO-RIGIFY"); sys.stdout.flush(); os._exit(3)
addon_utils.enable("rigify", default_set=True)
bpy.ops.wm.read_factory_settings(use_empty=True)
addon_utils.enable("rigify", default_set=True)
bpy.ops.object.armature_human_metarig_add()
bpy.ops.pose.rigify_generate()
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-1])
sys.stdout.flush()
os._exit(0)  # bpy 4.5 can hang at interpreter exit after rigify_generate: leave at once
"""


def generate_blend(path) -> bool:
    """Save the generated rig to ``path`` using this bpy in a subprocess; False if it has no rigify add-on.

    In a subprocess because bpy 4.5 sometimes hangs at interpreter exit once ``rigify_generate`` ran in
    it (a process that only opens the saved file does not).
    """
    done = subprocess.run([sys.executable, "-c", GENERATE, str(path)], capture_output=True, text=True, timeout=120)
    if done.returncode == 3 and "NO-RIGIFY" in done.stdout:
        return False
    assert done.returncode == 0 and path.exists(), done.stderr[-2000:]
    return True


@pytest.fixture(scope="module")
def rigify_blend(tmp_path_factory):
    """A .blend holding the generated rig, made once for the module."""
    path = tmp_path_factory.mktemp("rigify") / "rigify_generated.blend"
    if not generate_blend(path):
        pytest.skip(f"the rigify add-on is not part of this bpy ({bpy.app.version_string})")
    return path


@pytest.fixture
def rig_obj(rigify_blend):
    """The generated rig as the generator left it (limbs in IK), freshly opened."""
    bpy.ops.wm.open_mainfile(filepath=str(rigify_blend))
    return bpy.data.objects["rig"]


@pytest.fixture(scope="module")
def take():
    from kinect_retarget.io import read_take

    if not TAKE.exists():
        pytest.skip(f"{TAKE} not in samples/")
    t, p, s = read_take(TAKE).arrays()
    return t, p, s, estimate_pose_from_feet(p, s)


def _angle(a, b):
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b))))


def _perp(v, axis):
    axis = axis / np.linalg.norm(axis)
    return v - np.dot(v, axis) * axis


def _bind(obj, take):
    t, p, s, camera = take
    rest = rest_data(obj)
    preset, bone_map, _ = P.auto_detect(rest.bone_names)
    rig = bind(rest, preset, bone_map)
    pipe = PerformerPipeline(rig, PipelineSettings(use_filter=False), camera=camera)
    return rig, pipe.run(t, p, s), pipe.root.root.name


def measure_deform(obj, res, frames, rig=None):
    """Worst errors (degrees) over ``frames`` (``(take frame, pose())``: ``pose`` puts that frame on ``obj``).

    Returns ``(direction, twist, intended)``: each SEGMENTS chord against its captured segment, each
    hinge/line against the body's, and (with ``rig``, the bound ``RetargetRig``) each GOVERNING DEF bone's
    head → tail against its control's rotation from rest (the rest-chain model) applied to its rest direction.
    """
    from kinect_retarget.blender.rig.pose import EvaluatedCorrection
    from kinect_retarget.core.quat import quat_rotate

    direction: dict[str, float] = {}
    twist: dict[str, float] = {}
    intended: dict[str, float] = {}
    model = None if rig is None else EvaluatedCorrection(obj, rig)
    rest = rest_data(obj)
    to_world = rest.object_matrix[:3, :3]
    for f, pose in frames:
        pose()
        heads, tails, names = evaluated_heads_tails(obj)
        at = {n: i for i, n in enumerate(names)}
        if model is not None:
            world = model.mapped_world(np.asarray(res.quats[f], dtype=np.float64))
            for bone, control in GOVERNING.items():
                b = rest.index(bone)
                want = to_world @ quat_rotate(world[rig.mapped_names.index(control)], rest.tails[b] - rest.heads[b])
                intended[bone] = max(intended.get(bone, 0.0), _angle(tails[at[bone]] - heads[at[bone]], want))
        body = res.input_joints[f]
        ok = (res.input_states[f] >= 1) & np.isfinite(body).all(-1)
        for bone, lead, j0, j1 in SEGMENTS:
            if not (ok[J[j0]] and ok[J[j1]]):
                continue
            d = (heads[at[lead]] if lead else tails[at[bone]]) - heads[at[bone]]
            direction[bone] = max(direction.get(bone, 0.0), _angle(d, body[J[j1]] - body[J[j0]]))
        for name, bones, joints in TWISTS:
            if not ok[[J[j] for j in joints]].all():
                continue
            got_pts = [heads[at[b]] for b in bones]
            want_pts = [body[J[j]] for j in joints]
            if len(bones) == 2:  # a line, seen about the trunk
                axis = body[J["SpineShoulder"]] - body[J["SpineBase"]]
                got, want = got_pts[1] - got_pts[0], want_pts[1] - want_pts[0]
            else:  # a hinge plane, seen about the upper limb
                if _angle(want_pts[1] - want_pts[0], want_pts[2] - want_pts[1]) < 20.0:
                    continue  # a straight limb has no bend plane
                axis = want_pts[1] - want_pts[0]
                got = _perp(got_pts[2] - got_pts[1], got_pts[1] - got_pts[0])
                want = _perp(want_pts[2] - want_pts[1], axis)
            twist[name] = max(twist.get(name, 0.0), _angle(_perp(got, axis), _perp(want, axis)))
    return direction, twist, intended


def pelvis_offset_deg(obj) -> float:
    """The rest angle between the torso control's aimed chord and the pelvis DEF chord (PELVIS_OFFSET_POINTS)."""
    heads = {b.name: np.array(b.head_local) for b in obj.data.bones}
    (a0, a1), (b0, b1) = PELVIS_OFFSET_POINTS
    return _angle(heads[a1] - heads[a0], heads[b1] - heads[b0])


def check_deform(obj, direction, twist, intended) -> None:
    """The targets: every chord ≤ 1° (the pelvis chord ≤ its fixed rest offset + 0.05°), twist ≤ 5°,
    every DEF bone within 0.1° of the pose the retarget means."""
    assert set(direction) == {s[0] for s in SEGMENTS}, "every DEF segment must be measured"
    pelvis = direction.pop("DEF-spine")
    assert pelvis <= pelvis_offset_deg(obj) + 0.05, (pelvis, pelvis_offset_deg(obj))
    assert max(direction.values()) <= 1.0, direction
    assert len(twist) >= 4, twist  # the wave keeps the legs straight: arm hinges and the two lines
    assert max(twist.values()) <= 5.0, twist
    assert set(intended) == set(GOVERNING)
    assert max(intended.values()) <= 0.1, intended


def _live_frames(obj, writer, res, step=STEP):
    def poser(f):
        def pose():
            writer.write(res.quats[f], res.root_location[f])
            bpy.context.view_layer.update()
        return pose
    return [(f, poser(f)) for f in range(0, len(res.quats), step)]


def test_auto_detect_picks_rigify_and_the_capture_setup_switches_limbs_to_fk(rig_obj):
    obj = rig_obj
    assert len(obj.pose.bones) > 600
    preset, bone_map, _ = P.auto_detect(rest_data(obj).bone_names)
    assert preset.name == "rigify"
    before = {(b, k): v for b, k, v in rigify.capture_switches(obj)}
    assert before[("upper_arm_parent.L", "IK_FK")] == 0.0  # the generator leaves the limbs in IK
    changes = rigify.apply_capture_setup(obj)
    assert "limb(s) to FK" in rigify.setup_summary(changes)
    after = {(b, k): v for b, k, v in rigify.capture_switches(obj)}
    for limb in ("upper_arm_parent.L", "upper_arm_parent.R", "thigh_parent.L", "thigh_parent.R"):
        assert after[(limb, "IK_FK")] == 1.0
    assert after[("torso", "neck_follow")] == 1.0 and after[("torso", "head_follow")] == 1.0
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    for bone in ("MCH-ROT-neck", "MCH-ROT-head"):
        rot = [c for c in ev.pose.bones[bone].constraints if c.type == "COPY_ROTATION"]
        assert rot and all(c.influence < 1e-6 for c in rot), bone  # the drivers followed the switches
    assert rigify.apply_capture_setup(obj) == []  # already set up: nothing more to switch


def test_deform_bones_follow_the_capture_within_a_degree(rig_obj, take):
    obj = rig_obj
    rigify.apply_capture_setup(obj)
    rig, res, root = _bind(obj, take)
    writer = writer_for(obj, rig, root_bone=root)
    assert writer.correction is not None and "spine_fk.003" in writer.correction.followers
    check_deform(obj, *measure_deform(obj, res, _live_frames(obj, writer, res), rig))
    writer.write(res.quats[-1], res.root_location[-1])
    assert writer.correction.residual_deg(res.quats[-1]) < 0.05
    assert writer.correction.updates <= 1 + len(writer.correction.stages)


def test_without_the_correction_the_chest_and_arms_drift(rig_obj, take):
    """The measurement can fail: the plain rest-chain write on the same set-up rig misses by degrees."""
    from kinect_retarget.blender.rig.pose import PoseWriter

    obj = rig_obj
    rigify.apply_capture_setup(obj)
    rig, res, root = _bind(obj, take)
    plain = PoseWriter(obj, rig.bone_names, driven=rig.driven_names, root_bone=root)
    direction, _, intended = measure_deform(obj, res, _live_frames(obj, plain, res, step=STEP * 3), rig)
    assert max(direction.values()) > 3.0, direction
    assert max(intended.values()) > 3.0, intended


def test_a_live_session_tick_moves_the_deform_bones(rig_obj, take, tmp_path):
    from kinect_retarget.blender.rig import driver as backends
    from kinect_retarget.blender.config import SlotConfig
    from kinect_retarget.io import read_take
    from kinect_retarget.io.krec import write_krec

    obj = rig_obj
    before = {(b, k): v for b, k, v in rigify.capture_switches(obj)}
    path = tmp_path / "wave.krec"
    write_krec(path, read_take(TAKE))
    session = live_session([SlotConfig(obj.name, use_ik=False)],
                             reader_args=["--source", "replay", "--input", str(path), "--loop"],
                             take_dir=tmp_path / "takes")
    heads0, _, names = evaluated_heads_tails(obj)
    at = {n: i for i, n in enumerate(names)}
    try:
        session.start()
        driver = session.performers[0].driver
        assert driver.writer.correction is not None and "Rigify capture set-up" in driver.setup_note
        assert any("limb(s) to FK" in e for e in session.take_events())  # what was switched, for the status
        posed, deadline = 0, time.monotonic() + 60
        while posed < 5 and time.monotonic() < deadline:
            posed += session.tick()
            time.sleep(0.02)
        assert posed >= 1
    finally:
        session.stop()
    heads1, _, _ = evaluated_heads_tails(obj)
    moved = [np.linalg.norm(heads1[at[b]] - heads0[at[b]]) for b in ("DEF-hand.L", "DEF-hand.R", "DEF-spine.006")]
    assert max(moved) > 0.02, moved
    # Removal (the sidebar's Remove IK Set-up) puts Rigify's switches back.
    backends.remove_ik([obj])
    assert {(b, k): v for b, k, v in rigify.capture_switches(obj)} == before
    assert not rigify.has_capture_setup(obj)


def test_fk_bake_played_back_with_the_constraints_reproduces_the_directions(rig_obj, take):
    from kinect_retarget.blender.rig import driver as backends
    from kinect_retarget.blender.rig.pose import bake_fk

    obj = rig_obj
    rigify.apply_capture_setup(obj)
    rig, res, root = _bind(obj, take)
    frames = np.arange(0, len(res.quats), STEP * 2)
    writer = writer_for(obj, rig, root_bone=root)
    keyed = backends.evaluated_take(writer, res.quats[frames], res.root_location[frames])
    bake_fk(obj, frames.astype(float) + 1.0, keyed, res.root_location[frames], rig.bone_names,
            bones=rig.mapped_names + writer.correction.followers, root_bone=root)

    def player(k, f):
        def pose():
            bpy.context.scene.frame_set(int(k) + 1)
        return pose

    check_deform(obj, *measure_deform(obj, res, [(f, player(f, f)) for f in frames], rig))


def test_removal_restores_the_rigs_own_switches(rig_obj):
    obj = rig_obj
    obj.pose.bones["torso"]["neck_follow"] = 0.25  # a user's own setting
    before = {(b, k): v for b, k, v in rigify.capture_switches(obj)}
    changes = rigify.apply_capture_setup(obj)
    assert "torso neck_follow 0.25 → 1" in changes
    assert rigify.apply_capture_setup(obj) == []  # a second slot or bake: the first values stay remembered
    assert rigify.has_capture_setup(obj)
    assert rigify.remove_capture_setup(obj)
    assert {(b, k): v for b, k, v in rigify.capture_switches(obj)} == before
    assert not rigify.remove_capture_setup(obj)


@pytest.mark.parametrize("fixture", ["mixamo", "rigify", "unreal"])
def test_rigs_without_constraint_driven_paths_keep_the_single_write(fixture):
    make_fixtures = pytest.importorskip("test_blend.make_fixtures")
    obj = make_fixtures.make_fixture(fixture, with_mesh=False)
    rest = rest_data(obj)
    preset, bone_map, _ = P.auto_detect(rest.bone_names)
    writer = writer_for(obj, bind(rest, preset, bone_map))
    assert writer.correction is None  # the hand-built Rigify fixture's ORG constraints sit off the mapped paths


def test_the_sidebar_bake_keys_the_followers_and_plays_back_rigid(rig_obj, tmp_path):
    """``takebake.bake_take`` (FK) on the real rig keys the corrected locals and the chest follower
    (spine_fk.003, under MCH-spine.003's local-space copy of the chest control), and played back WITH the
    constraints spine_fk.003 turns rigidly with spine_fk.002."""
    from kinect_retarget.blender.takes import bake as takebake
    from kinect_retarget.blender.config import SlotConfig
    from kinect_retarget.core.quat import quat_conjugate, quat_from_matrix, quat_multiply
    from kinect_retarget.io import read_take
    from kinect_retarget.io.krec import write_krec

    obj = rig_obj
    path = tmp_path / "wave.krec"
    write_krec(path, read_take(TAKE))
    actions = takebake.bake_take(bpy.context.scene, path, [SlotConfig(obj.name, use_ik=False)])
    action = actions[obj.name]
    from kinect_retarget.blender.rig import anim

    act, slot = anim.active(obj)
    assert act == action
    keyed = {fc.data_path for fc in anim.fcurves(action, slot)}
    assert 'pose.bones["spine_fk.003"].rotation_quaternion' in keyed
    rest = {n: quat_from_matrix(np.array(obj.data.bones[n].matrix_local)[:3, :3]) for n in ("spine_fk.002",
                                                                                             "spine_fk.003")}
    rest_rel = quat_multiply(quat_conjugate(rest["spine_fk.002"]), rest["spine_fk.003"])
    worst = 0.0
    scene = bpy.context.scene
    for frame in range(scene.frame_start, scene.frame_end + 1, 10):
        scene.frame_set(frame)
        pose = {n: quat_from_matrix(np.array(obj.pose.bones[n].matrix)[:3, :3]) for n in rest}
        rel = quat_multiply(quat_conjugate(pose["spine_fk.002"]), pose["spine_fk.003"])
        worst = max(worst, float(np.degrees(2 * np.arccos(min(1.0, abs(np.dot(rel, rest_rel)))))))
    assert worst < 0.1, worst



def test_ik_is_refused_with_a_clear_message_rather_than_baked_wrong(rig_obj, tmp_path):
    """The add-on's IK converts poses through the rest chain, which this rig does not follow: live capture
    drives it FK only and says so, and the IK bakes refuse with what to do instead (no wrong keys)."""
    from kinect_retarget.blender.rig import driver as backends
    from kinect_retarget.blender.takes import bake as takebake
    from kinect_retarget.blender.config import SlotConfig
    from kinect_retarget.core.coords import camera_pose_for
    from kinect_retarget.errors import ConfigError
    from kinect_retarget.io import read_take
    from kinect_retarget.io.krec import write_krec

    obj = rig_obj
    take = read_take(TAKE)
    config = SlotConfig(obj.name)  # IK on, as the sidebar's default
    driver = backends.make_driver(obj, config, take.header, camera_pose_for(take.header))
    assert backends.make_live_ik(obj, driver, config) is None
    assert "IK is not supported" in driver.setup_note and "FK" in driver.setup_note
    assert not any(c.name.startswith("KR") for pb in obj.pose.bones for c in pb.constraints)
    path = tmp_path / "wave.krec"
    write_krec(path, take)
    for mode in ("visual", "keep_ik"):
        with pytest.raises(ConfigError, match="FK mode"):
            takebake.bake_take(bpy.context.scene, path, [config], bconfig.BakeOptions(mode=mode))
    assert not any(c.name.startswith("KR") for pb in obj.pose.bones for c in pb.constraints)


def main() -> None:
    """Print the before/after table and the costs: ``.venv/bpy45/bin/python tests/blender/test_rigify_generated.py``."""
    import tempfile
    from pathlib import Path

    from kinect_retarget.blender.rig.driver import evaluated_take
    from kinect_retarget.blender.rig.pose import PoseWriter, bake_fk
    from kinect_retarget.io import read_take

    path = Path(tempfile.mkdtemp()) / "rigify_generated.blend"
    if not generate_blend(path):
        raise SystemExit(f"no rigify add-on in bpy {bpy.app.version_string}")
    t, p, s = read_take(TAKE).arrays()
    take = (t, p, s, estimate_pose_from_feet(p, s))
    print(f"bpy {bpy.app.version_string}, {TAKE.name}, every 3rd frame; worst degrees")
    for mode in ("as generated", "capture set-up only", "set-up + correction"):
        bpy.ops.wm.open_mainfile(filepath=str(path))
        obj = bpy.data.objects["rig"]
        if mode != "as generated":
            rigify.apply_capture_setup(obj)
        rig, res, root = _bind(obj, take)
        if mode == "set-up + correction":
            writer = writer_for(obj, rig, root_bone=root)
        else:
            writer = PoseWriter(obj, rig.bone_names, driven=rig.driven_names, root_bone=root)
        direction, twist, intended = measure_deform(obj, res, _live_frames(obj, writer, res, step=3), rig)
        print(f"{mode}:\n  chords  " + " ".join(f"{k[4:]}={v:.4f}" for k, v in direction.items()))
        print("  twist   " + " ".join(f"{k}={v:.4f}" for k, v in twist.items()))
        print(f"  worst DEF bone against the intended pose {max(intended.values()):.4f}")
    print(f"pelvis chord rest offset {pelvis_offset_deg(obj):.4f}")
    n = len(res.quats)
    start = time.perf_counter()
    for f in range(n):
        writer.write(res.quats[f], res.root_location[f])
        bpy.context.view_layer.update()
    corrected = (time.perf_counter() - start) / n
    plain = PoseWriter(obj, rig.bone_names, driven=rig.driven_names, root_bone=root)
    start = time.perf_counter()
    for f in range(n):
        plain.write(res.quats[f], res.root_location[f])
        bpy.context.view_layer.update()
    single = (time.perf_counter() - start) / n
    print(f"live tick: corrected {corrected * 1e3:.2f} ms, single write {single * 1e3:.2f} ms "
          f"({len(writer.correction.stages)} stages, {writer.correction.updates} updates on the last frame)")
    frames = np.arange(n) + 1.0
    start = time.perf_counter()
    keyed = evaluated_take(writer, res.quats, res.root_location)
    bake_fk(obj, frames, keyed, res.root_location, rig.bone_names,
            bones=rig.mapped_names + writer.correction.followers, root_bone=root)
    bake = time.perf_counter() - start
    start = time.perf_counter()
    bake_fk(obj, frames, res.quats, res.root_location, rig.bone_names, bones=rig.mapped_names, root_bone=root)
    print(f"FK bake of {n} frames: {bake:.2f} s with the evaluated correction, "
          f"{time.perf_counter() - start:.3f} s plain keys")


if __name__ == "__main__":
    main()
