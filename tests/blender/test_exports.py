"""The demo's exports, imported back with Blender's own importers: bone names, scale, no added bones, frame count."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from demo import run as demo  # noqa: E402  (after the bpy skip)
from kinect_retarget.blender.rig.pose import evaluated_heads_tails  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from kinect_retarget.core.skeleton import Take  # noqa: E402

from tests.conftest import SAMPLES  # noqa: E402

TAKE_SECONDS = 1.2
HEIGHT_TOLERANCE_M = 0.005


def _world_heads(obj) -> dict[str, np.ndarray]:
    heads, _, names = evaluated_heads_tails(obj, bpy.context.evaluated_depsgraph_get())
    return dict(zip(names, heads))


def _only_armature():
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    assert len(arms) == 1, f"expected one armature after the import, found {[a.name for a in arms]}"
    return arms[0]


def _sample_heads(obj, frames) -> list[dict[str, np.ndarray]]:
    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        out.append(_world_heads(obj))
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A short real take baked onto the demo character and exported; what the original looked like."""
    out = tmp_path_factory.mktemp("exports")
    take = read_take(SAMPLES / "labanotation" / "Ges04_comehere.csv")
    t0 = take.frames[0].t
    short = Take(take.header, [f for f in take.frames if f.t - t0 <= TAKE_SECONDS])
    take_path = write_krec(out / "short.krec", short)
    obj = demo.build_character()
    action, n_frames = demo.bake_recorded(bpy.context.scene, Path(take_path), obj.name, "export_check")
    scene = bpy.context.scene
    start, end = (int(round(v)) for v in action.frame_range)
    scene.frame_start, scene.frame_end = start, end
    paths = demo.export_all(obj, out)
    check_frames = (start, (start + end) // 2, end)
    info = {
        "paths": paths,
        "bones": [b.name for b in obj.data.bones],
        "frames": n_frames,
        "range": (start, end),
        "heads": _sample_heads(obj, check_frames),
        "rest_top": max(h[2] for h in _sample_heads(obj, [start])[0].values()),
    }
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return info


def _fresh_scene_at_30fps():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = demo.FPS, 1.0
    return scene


def _imported_range(obj) -> tuple[int, int]:
    action = obj.animation_data.action if obj.animation_data else None
    assert action is not None, f"{obj.name} came back without an animation"
    start, end = action.frame_range
    return int(round(start)), int(round(end))


def _check_heights(obj, exported, imported_start: int) -> None:
    start = exported["range"][0]
    frames = [imported_start + (f - start) for f in (start, (start + exported["range"][1]) // 2, exported["range"][1])]
    for want, got in zip(exported["heads"], _sample_heads(obj, frames)):
        worst = max(float(np.abs(want[name] - got[name]).max()) for name in want)
        assert worst < HEIGHT_TOLERANCE_M, f"bone heads moved by up to {worst * 100:.1f} cm after the round trip"


def test_character_is_human_sized(exported):
    assert 1.6 < exported["rest_top"] < 2.0, f"the demo character's top is at {exported['rest_top']:.2f} m"
    assert exported["frames"] == exported["range"][1] - exported["range"][0] + 1 >= 30


def test_fbx_round_trip(exported):
    _fresh_scene_at_30fps()
    assert "FINISHED" in bpy.ops.import_scene.fbx(filepath=str(exported["paths"]["fbx"]))
    arm = _only_armature()
    names = [b.name for b in arm.data.bones]
    assert sorted(names) == sorted(exported["bones"]), (
        f"added: {sorted(set(names) - set(exported['bones']))}, lost: {sorted(set(exported['bones']) - set(names))}")
    assert not [n for n in names if n.endswith("_end")], "the FBX carries leaf bones"
    start, end = _imported_range(arm)
    assert end - start + 1 == exported["frames"]
    _check_heights(arm, exported, start)


def test_gltf_round_trip(exported):
    _fresh_scene_at_30fps()
    assert "FINISHED" in bpy.ops.import_scene.gltf(filepath=str(exported["paths"]["glb"]))
    arm = _only_armature()
    names = [b.name for b in arm.data.bones]
    assert sorted(names) == sorted(exported["bones"]), (
        f"added: {sorted(set(names) - set(exported['bones']))}, lost: {sorted(set(exported['bones']) - set(names))}")
    start, end = _imported_range(arm)
    assert end - start + 1 == exported["frames"]
    _check_heights(arm, exported, start)


def test_bvh_round_trip(exported):
    path = exported["paths"]["bvh"]
    text = path.read_text(encoding="utf-8")
    assert f"Frames: {exported['frames']}" in text
    _fresh_scene_at_30fps()
    assert "FINISHED" in bpy.ops.import_anim.bvh(filepath=str(path), use_fps_scale=False)
    arm = _only_armature()
    assert len(arm.data.bones) == len(exported["bones"]) == text.count("JOINT") + text.count("ROOT")
    start, end = _imported_range(arm)
    assert end - start + 1 == exported["frames"]
    _check_heights(arm, exported, start)
