"""IK on the five chains in real Blender: set-up and removal, foot locking on squats, jumps, reach, limits."""

from __future__ import annotations

import json
import pickle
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
from kinect_retarget.core import metrics, presets  # noqa: E402
from kinect_retarget.core.coords import pose_from_floor  # noqa: E402
from kinect_retarget.core.limits import violations  # noqa: E402
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings  # noqa: E402
from kinect_retarget.core.retarget import bind, forward_kinematics  # noqa: E402
from kinect_retarget.io.bvh import simulate_bvh  # noqa: E402
from kinect_retarget.core.skeleton import HAND_CLOSED, J  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")


def _rig(name="mixamo"):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = make_fixtures.make_fixture(name, with_mesh=False)
    rest = rest_data(obj)
    preset, bone_map, _ = presets.auto_detect(rest.bone_names)
    return obj, rest, bind(rest, preset, bone_map), bone_map


def _world_points(rest, local, root, bone_map, names, *, tails=False):
    ri = rest.bone_names.index(bone_map["Hips"])
    pose = forward_kinematics(rest, local, root, ri)
    om = rest.object_matrix
    out = {}
    ylen = np.linalg.norm(rest.tails - rest.heads, axis=-1)
    for n in names:
        b = rest.bone_names.index(bone_map.get(n, n))
        p = pose[:, b, :3, 3] + (pose[:, b, :3, 1] * ylen[b] if tails else 0.0)
        out[n] = p @ om[:3, :3].T + om[:3, 3]
    return out


@pytest.fixture(scope="module")
def cmu_run():
    """The CMU squats/jumps clip seen by the simulated Kinect, retargeted with and without IK (numbers only)."""
    obj, rest, rig, bone_map = _rig()
    take, truth = simulate_bvh(SAMPLES / "bvh" / "CMU_13_29.bvh", camera_yaw_deg=20.0, seed=4)
    t, p, s = take.arrays()
    pipe = PerformerPipeline(rig, PipelineSettings(swaps_when_back_facing=True), camera=pose_from_floor(take.header.floor))
    res = pipe.run(t, p, s)
    writer = PoseWriter(obj, rest.bone_names, driven=rig.driven_names, root_bone=bone_map["Hips"])
    ikr = IK.IKRig(obj, rig)
    ikr.setup()
    local, roots, contacts = IK.run_take(ikr, writer, res)
    feet = ("LeftFoot", "RightFoot")
    toes = ("LeftToeBase", "RightToeBase")
    fk = _world_points(rest, res.quats, res.root_location, bone_map, feet)
    ikp = _world_points(rest, local, roots, bone_map, feet)
    low = _world_points(rest, local, roots, bone_map, feet + toes, tails=True)
    lowest = np.min([v[:, 2] for v in low.values()], axis=0)
    return {"t": t, "truth": truth, "fk": fk, "ik": ikp, "lowest": lowest, "contacts": contacts,
            "floor": float(min(rest.world_heads()[:, 2].min(), ikr.floor_z)), "local": local,
            "bones": rest.bone_names, "limits": ikr.anatomy, "standing": ikr.floor_z + ikr.ankle_height}


def test_setup_and_removal_leave_the_rig_as_it_was():
    obj, rest, rig, _ = _rig()
    def snapshot():
        pb = obj.pose.bones
        return (len(bpy.data.objects), len(bpy.data.collections), sorted(obj.keys()),
                [(b.name, len(b.constraints), b.use_ik_limit_x, b.use_ik_limit_z, round(b.ik_min_x, 6),
                  round(b.ik_max_z, 6), b.lock_ik_x, b.lock_ik_z) for b in pb])
    before = snapshot()
    ikr = IK.IKRig(obj, rig)
    assert set(ikr.setup()) == {"spine", "arm.L", "arm.R", "leg.L", "leg.R"}
    assert IK.has_ik(obj)
    assert snapshot() != before
    assert bpy.data.collections.get(IK.collection_name(obj)) is not None
    assert IK.remove_ik(obj) is True
    assert snapshot() == before
    assert IK.remove_ik(obj) is False  # nothing left to remove
    # A fresh set-up changes nothing visible at rest.
    IK.IKRig(obj, rig).setup()
    bpy.context.view_layer.update()
    heads = np.array([obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).pose.bones[n].head for n in
                      ("mixamorig:LeftHand", "mixamorig:LeftFoot")])
    assert np.allclose(heads, [rest.heads[rest.bone_names.index(n)] for n in ("mixamorig:LeftHand", "mixamorig:LeftFoot")],
                       atol=0.5)  # centimetres: the armature's own units
    # Removed without an update (as after a bake's last performer): the next evaluation has none of it.
    empties = set(json.loads(obj[IK.STATE_KEY])["objects"])
    assert empties and IK.remove_ik(obj, update=False) is True
    assert snapshot() == before
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert not empties & {o.name for o in bpy.context.view_layer.objects}
    assert not empties & {inst.object.name for inst in depsgraph.object_instances}
    assert not any(pb.constraints for pb in obj.evaluated_get(depsgraph).pose.bones)


def test_squats_feet_stay_planted(cmu_run):
    r = cmu_run
    sq = (r["t"] >= 31.5) & (r["t"] <= 38.2)
    contacts_truth = r["truth"]["contacts"]
    for k, side in enumerate(("LeftFoot", "RightFoot")):
        fk = metrics.foot_skate(r["t"][sq], r["fk"][side][sq], contacts_truth[sq, k])
        ik = metrics.foot_skate(r["t"][sq], r["ik"][side][sq], contacts_truth[sq, k])
        assert ik <= 0.3 * fk, (side, fk, ik)
        scores = metrics.contact_scores(r["contacts"][sq, k], contacts_truth[sq, k])
        assert scores["precision"] >= 0.9 and scores["recall"] >= 0.9, scores
    assert r["lowest"][sq].min() >= r["floor"] - 0.01, (r["lowest"][sq].min(), np.nonzero(r["lowest"] < r["floor"] - 0.01)[0][:20])


def test_jumps_leave_the_floor(cmu_run):
    r = cmu_run
    truth = r["truth"]
    airborne = ~truth["contacts"].any(axis=1) & (r["t"] < 4.3)
    airborne &= truth["joints"][:, J["SpineBase"], 2] > np.percentile(truth["joints"][:, J["SpineBase"], 2], 90)
    assert airborne.sum() >= 3
    both = np.minimum(r["ik"]["LeftFoot"][:, 2], r["ik"]["RightFoot"][:, 2])
    assert np.median(both[airborne]) > r["standing"] + 0.02


def test_knees_and_elbows_stay_within_their_limits(cmu_run):
    r = cmu_run
    hinge = {k: v for k, v in r["limits"].items() if k.endswith(("Leg", "ForeArm")) and "Up" not in k}
    assert len(hinge) == 4
    assert violations(r["local"], r["bones"], hinge, tolerance_deg=2.0) == {}


def test_reachable_hand_is_reached_and_the_elbow_follows_the_pole():
    obj, rest, rig, bone_map = _rig()
    ikr = IK.IKRig(obj, rig)
    ikr.setup()
    quats = np.tile([1.0, 0, 0, 0], (len(rest.bone_names), 1))
    # Blender's solver starts from the current pose, which at run time is the retargeted FK pose: a bent arm.
    fore_name = bone_map["LeftForeArm"]
    lo, hi = ikr.limits[fore_name]
    axis = int(np.argmax(np.abs(np.r_[hi[0] - lo[0], 0.0, hi[2] - lo[2]])))
    half = np.radians(30.0) / 2 * (1.0 if hi[axis] > -lo[axis] else -1.0)
    q = np.array([np.cos(half), 0.0, 0.0, 0.0])
    q[1 + axis] = np.sin(half)
    quats[rest.bone_names.index(fore_name)] = q
    obj.pose.bones[fore_name].rotation_quaternion = q
    bases = ikr.character_bases(quats, None)
    body = np.zeros((25, 3))
    sh = bases["arm.L"]
    body[J["ShoulderLeft"]] = sh
    body[J["ElbowLeft"]] = sh + (0.15, -0.2, -0.05)
    body[J["WristLeft"]] = sh + (0.35, -0.25, 0.1)
    body[J["SpineBase"]], body[J["SpineShoulder"]] = bases["pelvis"], bases["spine"]
    states = np.full(25, 2, np.int8)
    tg = ikr.compute(0.0, body, states, 0.0, bases)
    ikr.apply(tg)
    bpy.context.view_layer.update()
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mw = np.array(ev.matrix_world)
    w = lambda v: (mw @ np.r_[np.array(v), 1.0])[:3]
    fore = ev.pose.bones[bone_map["LeftForeArm"]]
    wrist, elbow = w(fore.tail), w(fore.head)
    assert np.linalg.norm(wrist - tg["arm.L"].target) < 0.02
    # The elbow's bend plane within 15° of the captured one.
    def normal(a, b, c):
        n = np.cross(b - a, c - a)
        return n / np.linalg.norm(n)
    n_char = normal(sh, elbow, wrist)
    n_capt = normal(body[J["ShoulderLeft"]], body[J["ElbowLeft"]], body[J["WristLeft"]])
    assert np.degrees(np.arccos(np.clip(abs(np.dot(n_char, n_capt)), -1, 1))) < 15.0
    # Out of reach: the arm goes straight toward the target.
    far = body.copy()
    far[J["ElbowLeft"]] = sh + (0.3, 0, 0.02)
    far[J["WristLeft"]] = sh + (0.61, 0, 0.0)
    ikr.targets.reset()
    tg = ikr.compute(0.0, far, states, 0.0, bases)
    tg["arm.L"].target = sh + np.array([2.0, 0.0, 0.0])
    ikr.apply(tg)
    bpy.context.view_layer.update()
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    up = ev.pose.bones[bone_map["LeftArm"]]
    fore = ev.pose.bones[bone_map["LeftForeArm"]]
    d1 = w(up.tail) - w(up.head)
    d2 = w(fore.tail) - w(fore.head)
    bend = np.degrees(np.arccos(np.dot(d1, d2) / np.linalg.norm(d1) / np.linalg.norm(d2)))
    assert bend < 8.0
    toward = (sh + np.array([2.0, 0, 0])) - w(up.head)
    assert np.degrees(np.arccos(np.dot(d1 + d2, toward) / np.linalg.norm(d1 + d2) / np.linalg.norm(toward))) < 8.0


def test_closed_hand_curls_the_fingers():
    obj, rest, rig, _ = _rig()
    ikr = IK.IKRig(obj, rig)
    ikr.setup()
    assert set(ikr.fingers["left"]) == {"thumb", "index", "middle", "ring", "pinky"}
    quats = np.tile([1.0, 0, 0, 0], (len(rest.bone_names), 1))
    bases = ikr.character_bases(quats, None)
    body = np.zeros((25, 3))
    states = np.zeros(25, np.int8)
    for k in range(10):
        ikr.apply(ikr.compute(k / 30, body, states, 0.0, bases, hands=(HAND_CLOSED, 2)))
    index = obj.pose.bones[ikr.fingers["left"]["index"][0]]
    assert 2 * np.degrees(np.arccos(min(1.0, index.rotation_quaternion[0]))) > 60.0
    right = obj.pose.bones[ikr.fingers["right"]["index"][0]]
    assert 2 * np.degrees(np.arccos(min(1.0, right.rotation_quaternion[0]))) < 1.0  # open hand: straight


def test_state_survives_a_save_and_reload(tmp_path):
    obj, rest, rig, _ = _rig()
    IK.IKRig(obj, rig).setup()
    name = obj.name
    path = tmp_path / "ik.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects[name]
    assert json.loads(obj[IK.STATE_KEY])["constraints"]
    assert IK.remove_ik(obj)
    assert not any(c.name.startswith(IK.CONSTRAINT_NAME) for pb in obj.pose.bones for c in pb.constraints)


REAL_TAKES = sorted((SAMPLES / "labanotation").glob("Ges0*.csv")) + sorted((SAMPLES / "keraal").glob("*Kinect*.txt"))


@pytest.mark.parametrize("path", REAL_TAKES, ids=lambda p: p.stem)
def test_real_takes_never_bend_knees_or_elbows_past_their_limits(path):
    from kinect_retarget.core.coords import take_camera_pose as camera_pose_for
    from kinect_retarget.io import read_take

    obj, rest, rig, bone_map = _rig()
    take = read_take(path)
    t, p, s = take.arrays()
    res = PerformerPipeline(rig, PipelineSettings(smoothing="one_euro"), camera=camera_pose_for(take)).run(t, p, s)
    ikr = IK.IKRig(obj, rig)
    ikr.setup()
    writer = PoseWriter(obj, rest.bone_names, driven=rig.driven_names, root_bone=bone_map["Hips"])
    local, _roots, _ = IK.run_take(ikr, writer, res)
    hinge = {k: v for k, v in ikr.limits.items() if k.endswith(("Leg", "ForeArm")) and "Up" not in k}
    assert violations(local, rest.bone_names, hinge, tolerance_deg=2.0) == {}


def test_knees_are_hinges_so_planted_feet_reach_the_floor_not_below_it():
    """Kinect v2 reads a standing performer's straight knees 1–2 cm off the hip–ankle line, sideways (Labanotation
    Ges02): Blender's IK bent the knee about its side axis into the limit instead of flexing it, and the
    ankle stopped up to 3 cm past its target, the toes under the floor. The knees' side axis is locked
    in the IK (``hinge_side_axis``): the feet reach their targets, no foot point under the floor."""
    from kinect_retarget.cli.eval_root import score_bake

    obj, _rest, rig, _ = _rig()
    ikr = IK.IKRig(obj, rig)
    ikr.setup()
    knees = [obj.pose.bones[n] for n in ("mixamorig:LeftLeg", "mixamorig:RightLeg")]
    assert all(b.lock_ik_z and not b.lock_ik_x for b in knees)  # the fixture's knees flex about X
    assert not any(b.lock_ik_x or b.lock_ik_z for b in (obj.pose.bones["mixamorig:LeftUpLeg"],))
    IK.remove_ik(obj)
    assert not any(b.lock_ik_z for b in knees)
    result = score_bake(REPO / "test_blend" / "mixamo.blend", SAMPLES / "labanotation" / "Ges02_balancinghands.csv",
                        use_ik=True)
    assert result["bad_frames"] == 0, result
    assert result["sink"] <= 0.005, result  # was 2.6 cm


def test_ik_rigs_of_one_rig_key_each_get_the_rig_facts_as_worked_out_afresh():
    # A batch worker's IKRig of take N+1 reuses what take N's worked out of the same bound rig, not what
    # take N's IKRig did to its copy.
    obj, rest, rig, _ = _rig()
    IK._RIG_FACTS.clear()
    fresh = IK.IKRig(obj, rig)
    for _take in range(2):  # the IKRig that works them out, then one that reuses them: neither leaks its edits
        mine = IK.IKRig(obj, rig, rig_key="one rig")
        mine.limits[next(iter(mine.limits))][0][:] = 99.0
        mine.feet[next(iter(mine.feet))][1][:] = 0.0
        mine.chains.clear()
        mine.warnings.append("take N's note")
    again = IK.IKRig(obj, rig, rig_key="one rig")
    assert len(IK._RIG_FACTS) == 1 and again.chains and again.limits and again.feet
    for name in IK._RIG_FACT_NAMES:
        assert pickle.dumps(getattr(again, name)) == pickle.dumps(getattr(fresh, name)), name
    assert again.effectors == fresh.effectors and again.analytic == fresh.analytic
    IK._RIG_FACTS.clear()


def test_a_set_up_that_knows_its_pole_angles_leaves_the_rig_as_the_search_does():
    # The second set-up of one rig state (a batch worker's next take) sets the angles, targets and poles
    # the first one's search found, without evaluating the search's end state again.
    obj, rest, rig, _ = _rig()
    IK._POLE_ANGLES.clear()

    def set_up():
        ikr = IK.IKRig(obj, rig)
        ikr.setup()
        bpy.context.view_layer.update()
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        n = len(ev.pose.bones)
        matrices = np.empty(16 * n, dtype=np.float32)
        ev.pose.bones.foreach_get("matrix", matrices)
        cons = {c.name: (c.pole_angle, tuple(c.target.location), tuple(c.pole_target.location))
                for pb in obj.pose.bones for c in pb.constraints if c.type == "IK" and c.pole_target}
        IK.remove_ik(obj)
        return matrices, cons

    searched, cons = set_up()
    assert len(IK._POLE_ANGLES) == 1 and len(cons) == 4  # the arms and legs have poles
    known, cons_known = set_up()
    assert cons_known == cons
    assert np.array_equal(known, searched)
    IK._POLE_ANGLES.clear()
    again, cons_again = set_up()  # searched again from the same state: the same
    assert cons_again == cons and np.array_equal(again, searched)


def test_the_pole_chains_searched_together_find_what_each_one_searched_alone_finds(monkeypatch):
    # ``setup`` searches the four pole chains in one depsgraph update per angle tried; each chain must find
    # the angle, target and pole of the one-chain-at-a-time search to the last bit, and leave the same rig.
    # From the rest pose and from a pose with Euler and quaternion bones (a second performer's set-up).
    obj, rest, rig, _ = _rig()
    calls = []
    for name in ("_calibrate_pole_angle", "_calibrate_pole_angles"):
        real = getattr(IK.IKRig, name)
        monkeypatch.setattr(IK.IKRig, name, lambda self, *a, _real=real, _name=name, **k: (
            calls.append(_name), _real(self, *a, **k))[1])
    searchable = IK.IKRig._searchable_together

    def set_up(together, start):
        for pb, (mode, quat, euler) in zip(obj.pose.bones, start):
            pb.rotation_mode, pb.rotation_quaternion, pb.rotation_euler = mode, quat, euler
        IK._POLE_ANGLES.clear()
        calls.clear()
        monkeypatch.setattr(IK.IKRig, "_searchable_together",
                            lambda self, poled: searchable(self, poled) and together)
        ikr = IK.IKRig(obj, rig)
        ikr.setup()
        (found,) = IK._POLE_ANGLES.values()
        pose = obj.pose.bones
        data = {p: np.empty(len(pose) * w, np.float32) for p, w in (("rotation_quaternion", 4),
                                                                      ("rotation_euler", 3))}
        for p, a in data.items():
            pose.foreach_get(p, a)
        cons = [(c.name, c.influence, c.pole_angle, tuple(c.target.location),
                 tuple(c.pole_target.location) if c.pole_target else None)
                for pb in pose for c in pb.constraints if c.type == "IK"]
        bpy.context.view_layer.update()
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        matrices = np.empty(16 * len(pose), dtype=np.float32)
        ev.pose.bones.foreach_get("matrix", matrices)
        IK.remove_ik(obj)
        return found, data, cons, matrices, list(calls)

    rng = np.random.default_rng(5)
    for posed in (False, True):
        if posed:
            for i, pb in enumerate(obj.pose.bones):
                pb.rotation_mode = ("XYZ", "QUATERNION", "ZXY")[i % 3]
                pb.rotation_euler = rng.normal(0.0, 0.3, 3)
                q = rng.normal(0.0, 0.2, 4) + (1.0, 0.0, 0.0, 0.0)
                pb.rotation_quaternion = q / np.linalg.norm(q)
        # (the search leaves an Euler chain bone the Euler of its stale quaternion: each starts from one pose)
        start = [(pb.rotation_mode, tuple(pb.rotation_quaternion), tuple(pb.rotation_euler)) for pb in obj.pose.bones]
        alone = set_up(False, start)
        together = set_up(True, start)
        assert alone[4] == ["_calibrate_pole_angle"] * 4 and together[4] == ["_calibrate_pole_angles"]
        assert len(together[0]) == 4 and together[0] == alone[0]  # ``_PoleFound`` values exactly equal
        for a, b in zip(alone[1].values(), together[1].values()):
            assert np.array_equal(a, b)
        assert together[2] == alone[2] and np.array_equal(together[3], alone[3])
    # What could couple two chains' solutions sends the search back to one chain at a time.
    ikr = IK.IKRig(obj, rig)
    poled = [c for c in ikr.chains.values() if c.name != "spine"]
    assert searchable(ikr, poled)
    obj.pose.ik_solver = "ITASC"
    assert not searchable(ikr, poled)
    obj.pose.ik_solver = "LEGACY"
    extra = obj.pose.bones[poled[0].bones[-1]].constraints.new("COPY_LOCATION")
    assert not searchable(ikr, poled)
    obj.pose.bones[poled[0].bones[-1]].constraints.remove(extra)
    ikr.chains["spine"].bones.append(poled[0].bones[0])  # a bone in two chains
    assert not searchable(ikr, poled)
    IK._POLE_ANGLES.clear()
