"""Bone-mapping presets: bundled files validate, errors name what is wrong, auto-detection and user maps."""

from __future__ import annotations

import json
import os

import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.errors import ConfigError, RigError
from tests.core._retarget_rigs import ybot_rest

MIXAMO_NAMES = [n.split(":", 1)[1] for n in ybot_rest().bone_names]


def _rig_names(fixture: str) -> list[str]:
    rigs = pytest.importorskip("test_blend.rigs")
    return [b.name for b in rigs.fixture_spec(fixture).bones]


def test_every_bundled_preset_loads_and_round_trips(tmp_path):
    names = P.bundled_names()
    for want in ("mixamo", "rigify", "rigify_metarig", "unreal_mannequin", "generic_humanoid", "deer", "butterfly",
                 "plant"):
        assert want in names
    for preset in P.bundled_presets():
        again = P.preset_from_dict(json.loads(json.dumps(P.preset_to_dict(preset))))
        assert again.bone_names() == preset.bone_names()
        assert [b.twist for b in again.bones] == [b.twist for b in preset.bones]
        if preset.kind == "humanoid":
            assert set(preset.ik_chains) == set(P.IK_CHAIN_NAMES)
            assert preset.limits and preset.root_bone and set(preset.foot_bones) == {"left", "right"}


def _minimal(**bone):
    entry = {"base": "ShoulderLeft", "lead": "ElbowLeft", **bone}
    return {"format": P.FORMAT, "version": 1, "name": "mine", "bones": {"arm": entry}}


@pytest.mark.parametrize("change, message", [
    ({"lead": "Elbow_Left"}, "unknown joint 'Elbow_Left'"),
    ({"lead": None}, "lead is empty"),
    ({"twist": {"line": ["HipRight"], "bones": ["a", "b"]}}, "two joints"),
    ({"twist": {"line": ["HipRight", "HipLeft"]}}, "twist.bones"),
    ({"twist": {"hinge": ["ShoulderLeft", "ElbowLeft", "WristLeft"]}}, "rest_bend"),
    ({"gain": -1}, "gain"),
    ({"remap": [[1, 0], [0, 1]]}, "3×3"),
    ({"speling": 1}, "unknown key"),
])
def test_validation_names_the_bone_and_the_problem(change, message):
    d = _minimal(**change)
    with pytest.raises(ConfigError, match=message) as info:
        P.preset_from_dict(d, source="mine.json")
    assert "bone 'arm'" in str(info.value) and "mine.json" in str(info.value)


def test_bad_files_are_config_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid JSON"):
        P.load_preset(bad)
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        P.load_preset("nope")
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({**_minimal(), "version": 99}), encoding="utf-8")
    with pytest.raises(ConfigError, match="version 99"):
        P.load_preset(wrong)


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig1:", "mixamorig9:", "", "mixamorig", "mixamorig_"])
def test_auto_detect_finds_mixamo_and_its_prefix(prefix):
    preset, bone_map, report = P.auto_detect([prefix + n for n in MIXAMO_NAMES])
    assert preset.name == "mixamo"
    assert report.prefix == prefix
    assert bone_map["LeftArm"] == prefix + "LeftArm"
    assert not report.missing_required and not report.missing_optional


def test_auto_detect_copes_with_a_few_unprefixed_bones_and_extra_bones():
    names = ["mixamorig:" + n for n in MIXAMO_NAMES]
    names = [n.split(":")[1] if n.endswith(("HeadTop_End", "Neck", "Toe_End")) else n for n in names]
    names += ["mixamorig:LeftEye", "mixamorig:RightEye"]
    preset, bone_map, report = P.auto_detect(names)
    assert preset.name == "mixamo" and report.prefix == "mixamorig:"
    assert bone_map["Neck"] == "Neck" and bone_map["HeadTop_End"] == "HeadTop_End"
    assert bone_map["Spine1"] == "mixamorig:Spine1"


@pytest.mark.parametrize("fixture, preset", [
    ("mixamo", "mixamo"), ("mixamo_gltf", "mixamo"), ("rigify", "rigify"), ("rigify_metarig", "rigify_metarig"),
    ("unreal", "unreal_mannequin"), ("deer", "deer"), ("butterfly", "butterfly"), ("plant", "plant"),
])
def test_auto_detect_names_the_right_preset_for_each_fixture(fixture, preset):
    found, bone_map, report = P.auto_detect(_rig_names(fixture))
    assert found.name == preset, str(report)
    if preset == "rigify":
        # The generated rig also has ORG-/DEF- bones: the FK controls must be the ones driven.
        assert bone_map["upper_arm_fk.L"] == "upper_arm_fk.L"
        assert not any(v.startswith(("ORG-", "DEF-", "MCH-")) for v in bone_map.values())


def test_generic_humanoid_matches_other_naming_styles():
    names = ["Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "LeftUpperArm", "LeftLowerArm", "LeftHand",
             "RightShoulder", "RightUpperArm", "RightLowerArm", "RightHand", "LeftUpperLeg", "LeftLowerLeg",
             "LeftFoot", "RightUpperLeg", "RightLowerLeg", "RightFoot"]
    preset, bone_map, _ = P.auto_detect(names)
    assert preset.name == "generic_humanoid"
    assert bone_map["UpperArm.L"] == "LeftUpperArm" and bone_map["LowerLeg.R"] == "RightLowerLeg"


def test_a_rig_that_matches_nothing_gets_a_clear_message():
    with pytest.raises(RigError) as info:
        P.auto_detect(["Bone", "Bone.001", "Bone.002"])
    msg = str(info.value)
    assert "no bone-mapping preset fits" in msg and "--preset" in msg and "lacks" in msg


def test_named_preset_on_the_wrong_rig_names_missing_bones():
    with pytest.raises(RigError, match="LeftArm"):
        P.resolve(P.load_preset("mixamo"), ["Bone", "Hips"])


def test_save_and_load_a_users_own_map(tmp_path):
    names = ["rig_" + n for n in MIXAMO_NAMES]
    _, bone_map, _ = P.auto_detect(names)
    mine = P.user_preset(P.load_preset("mixamo"), bone_map, name="my_character")
    path = P.save_preset(mine, tmp_path / "my_character.json")
    loaded = P.load_preset(path)
    assert loaded.name == "my_character" and "rig_LeftArm" in loaded.bone_names()
    found, again, report = P.auto_detect(names, [loaded])
    assert report.prefix == "" and again["rig_LeftForeArm"] == "rig_LeftForeArm"
    assert loaded.entry("rig_LeftArm").twist.kind == "hinge"


def test_a_loaded_preset_is_the_callers_own_and_an_edited_file_is_read_again(tmp_path):
    # load_preset parses a file once per version of it (a batch worker binds a preset every take).
    path = tmp_path / "mine.json"
    path.write_text((P.PRESET_DIR / "mixamo.json").read_text())
    loaded = P.load_preset(path)
    loaded.bones.clear()
    loaded.limits.clear()
    loaded.ik_chains.clear()
    loaded.foot_bones["left"] = "nothing"
    again = P.load_preset(path)
    assert again.bones and again.limits and again.ik_chains and again.foot_bones["left"] != "nothing"
    assert again.name == "mixamo" and again.source == str(path)
    stamp = path.stat().st_mtime_ns
    text = json.loads(path.read_text())
    text["name"] = "second"
    path.write_text(json.dumps(text))
    os.utime(path, ns=(stamp + 10**9, stamp + 10**9))
    assert P.load_preset(path).name == "second"
