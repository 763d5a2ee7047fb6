"""Root motion on rigs as Blender's real importers leave them (docs/EVALUATION.md, "Root motion on real rigs").

Each variant of ``test_blend/variants.py`` (FBX import with and without Apply Transform and Automatic Bone
Orientation, glTF import with and without Guess Original Bind Pose and with another bone heuristic, an
armature under a rotated empty, an extra root bone, object scales 1 and 100, a rig moved and turned in
the scene) is made from the generated ``mixamo`` fixture through Blender's own exporters and importers,
and, when ``../shared`` is present, from the real ``YBot.fbx``. One real take is baked on each, as
``bake`` does: the Hips trajectory in the rig's placement frame agrees with the plain import's within 1 %
of the standing hip height, the bounds of ``core.rootbounds`` hold with IK on and off, and the bone
directions still follow the take within 1°.
"""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig.rest import rest_data  # noqa: E402
from kinect_retarget.cli.eval_root import baked_heads, score_bake  # noqa: E402
from kinect_retarget.core.rootbounds import RigFrame  # noqa: E402
from tests.conftest import REPO, SAMPLES, SHARED_DATA, needs_shared  # noqa: E402

variants = pytest.importorskip("test_blend.variants")

TAKE = SAMPLES / "labanotation" / "Ges01_wavehand.csv"
"""A standing take. The seated KERAAL takes put the feet at the floor, where the root's foot grounding
(``core.rootmotion.FootGround``) depends on each import's own foot-bone tails: there the fixture's
variants differ from the plain fixture by up to 3 % of the hip height (docs/EVALUATION.md §8)."""
YBOT = SHARED_DATA / "mixamo" / "YBot.fbx"


@pytest.fixture(scope="module")
def rig_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("rig_variants")


def _placed_hips(rig_path, *, use_ik: bool):
    """``(Hips heads (F, 3) in the rig's placement frame ÷ standing hip height, hip height m)``."""
    from kinect_retarget.blender.takes.headless import bake_results

    baked = bake_results(TAKE, rig_path, use_ik=use_ik, report=lambda _m: None)
    feet = tuple(baked.rig.bone_map.get(b, b) for b in baked.preset.foot_bones.values())
    frame = RigFrame.from_rest(baked.rig.rest, baked.root_name, feet)
    heads = baked_heads(baked)[0]
    return frame.placement(heads[:, frame.root]), frame.hip_height


def _check_variant(name, source, rig_dir, reference):
    path = variants.build_variant(name, rig_dir, source=source)
    placed, hip = _placed_hips(path, use_ik=True)
    ref_placed, ref_hip = reference
    assert hip == pytest.approx(ref_hip, rel=0.01)
    err = np.nanmax(np.linalg.norm(placed - ref_placed, axis=-1))
    assert err <= 0.01, f"{name}: Hips trajectory {err * 100:.2f} % of the hip height off the plain import's"
    for ik in (False, True):
        result = score_bake(path, TAKE, use_ik=ik)
        assert result["bad_frames"] == 0, (name, ik, result)
        assert result["frames"] == 154
    return path


def _fidelity(path, limit_deg: float = 1.0):
    from tests.blender.test_retarget import _drive_and_measure, _take

    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    rig, direction, _twist = _drive_and_measure(obj, _take("keraal"), step=6)
    assert len(direction) == 18
    assert max(direction.values()) <= limit_deg, direction


def _fidelity_of_keys(path):
    """Bone directions of the retargeted rotations by numpy FK (what the keys say), against the take."""
    from kinect_retarget.cli.eval_ablation import _angle_deg, _bone_directions, _segment_directions
    from kinect_retarget.blender.takes.headless import bake_results

    baked = bake_results(TAKE, path, use_ik=False, use_filter=False, smoothing="none", report=lambda _m: None)
    res = baked.results[0]
    dirs, _ = _bone_directions(baked.rig, res.quats, res.root_location)
    seg = _segment_directions(baked.rig, res.input_joints)
    worst = np.nanmax(np.where(res.valid, _angle_deg(dirs, seg), np.nan))
    assert worst <= 1.0


@pytest.fixture(scope="module")
def fixture_reference(rig_dir):
    if not TAKE.is_file():
        pytest.skip(f"{TAKE} not in samples/")
    from test_blend.make_fixtures import make_fixture

    bpy.ops.wm.read_factory_settings(use_empty=True)
    make_fixture("mixamo")
    path = rig_dir / "mixamo_reference.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return _placed_hips(path, use_ik=True)


@pytest.mark.parametrize("name", variants.VARIANTS)
def test_fixture_through_real_importers_keeps_its_root_and_bounds(name, rig_dir, fixture_reference):
    path = _check_variant(name, "mixamo", rig_dir, fixture_reference)
    if name == "scale_100":
        # Bone data in hundredths of a metre: Blender's float32 pose evaluation drifts up to 6 mm at the
        # fingertips (1.35° on a hand); the keys themselves are exact.
        _fidelity_of_keys(path)
        _fidelity(path, limit_deg=2.0)
    elif name.startswith("gltf") or name == "fbx_auto_bones":
        _fidelity(path)


@pytest.fixture(scope="module")
def ybot_reference(rig_dir):
    if not YBOT.is_file():
        pytest.skip("YBot.fbx not present")
    if not TAKE.is_file():
        pytest.skip(f"{TAKE} not in samples/")
    return _placed_hips(variants.build_variant("fbx", rig_dir, source=YBOT), use_ik=True)


@needs_shared
@pytest.mark.parametrize("name", [v for v in variants.VARIANTS if v != "fbx"])
def test_real_ybot_through_every_importer_variant_agrees_with_its_fbx_import(name, rig_dir, ybot_reference):
    path = _check_variant(name, YBOT, rig_dir, ybot_reference)
    if name in ("gltf", "gltf_empty"):
        _fidelity(path)


def test_gltf_import_invents_bone_lengths_and_rest_data_cuts_them_to_the_joints(rig_dir):
    """The glTF importer's Hips is metres long; the rest data the add-on reads is not, directions kept."""
    path = variants.build_variant("gltf", rig_dir, source="mixamo")
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    hips = next(b for b in obj.data.bones if b.name.endswith("Hips"))
    raw = np.linalg.norm(np.array(hips.tail_local) - np.array(hips.head_local)) * 0.01
    rest = rest_data(obj)
    i = rest.index(hips.name)
    cut = rest.tails[i] - rest.heads[i]
    assert raw > 1.0  # what the importer made of a 10 cm bone
    assert np.linalg.norm(cut) * rest.unit_scale() < 0.2
    direction = (np.array(hips.tail_local) - np.array(hips.head_local)) / (raw / 0.01)
    np.testing.assert_allclose(cut / np.linalg.norm(cut), direction, atol=1e-6)
    assert abs(rest.floor_z(["mixamorig:LeftFoot", "mixamorig:RightFoot"])) < 0.05


FOLDED_LEGS = SAMPLES / "labanotation" / "KinectReader_Data_joints.csv"
"""A real take whose first frames have 'tracked' ankles up at the pelvis and whose legs are inferred after."""


@pytest.mark.parametrize("rig", ["fixture", "ybot"])
def test_folded_legs_take_keeps_the_hips_up_and_the_feet_on_the_floor(rig, rig_dir):
    """The floor of a take with folded tracked legs comes from the plausible feet: no crouch, no sunk foot."""
    from kinect_retarget.core.rootbounds import FULL_CROUCH

    if rig == "ybot":
        if not YBOT.is_file():
            pytest.skip("YBot.fbx not present")
        path = variants.build_variant("fbx", rig_dir, source=YBOT)
    else:
        path = REPO / "test_blend" / "mixamo.blend"
    for ik in (False, True):
        result = score_bake(path, FOLDED_LEGS, use_ik=ik)
        assert result["bad_frames"] == 0, (ik, result)
        assert result["low"] >= FULL_CROUCH * 2, (ik, result)  # she stands all take: no crouch at all
        assert result["sink"] <= 0.02, (ik, result)


SEATED = SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt"
"""A seated take: the feet at the floor, where each import's own foot bones decide the root's grounding."""


@pytest.mark.parametrize("name", ["fbx", "gltf"])
def test_a_seated_take_agrees_on_the_fixtures_round_trips(name, rig_dir):
    """Blender's FBX exporter adds a leaf bone past each end bone (``Toe_End_end``, a phantom toe 10 cm past
    the toes): the feet's joints leave it out (``core.rootbounds.foot_joints``), so the round trips stand
    where the plain fixture stands (they were 3.1 % of the hip height higher)."""
    from kinect_retarget.blender.takes.headless import bake_results
    from test_blend.make_fixtures import make_fixture

    if not SEATED.is_file():
        pytest.skip(f"{SEATED} not in samples/")
    reference = rig_dir / "mixamo_seated_reference.blend"
    if not reference.is_file():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        make_fixture("mixamo")
        bpy.ops.wm.save_as_mainfile(filepath=str(reference), check_existing=False)
    path = variants.build_variant(name, rig_dir, source="mixamo")
    for ik in (False, True):
        placed = []
        for rig in (reference, path):
            baked = bake_results(SEATED, rig, use_ik=ik, report=lambda _m: None)
            feet = tuple(baked.rig.bone_map.get(b, b) for b in baked.preset.foot_bones.values())
            frame = RigFrame.from_rest(baked.rig.rest, baked.root_name, feet)
            placed.append(frame.placement(baked_heads(baked)[0][:, frame.root]))
        err = np.nanmax(np.linalg.norm(placed[1] - placed[0], axis=-1))
        assert err <= 0.01, f"{name} IK {ik}: Hips {err * 100:.2f} % of the hip height off the plain fixture's"
