"""Measure the real Mixamo YBot's rest skeleton into test_blend/data/ybot_rest.json.

Run once, with either bpy venv, where ../shared/data is present:

    .venv/bpy45/bin/python test_blend/measure_ybot.py [--fbx PATH] [--out PATH]

It imports ``YBot.fbx`` with Blender's own FBX importer (default options), then
writes, in armature space and armature units (centimetres):

* every bone in hierarchy order: name, parent, head, tail, roll (radians, as
  the edit bone reports it), ``use_connect``, ``use_deform`` and
  ``matrix_local`` (4x4, row-major) so tests can compare the fixture exactly;
* the armature object's transform as the importer leaves it (scale 0.01,
  90 degrees about X) and its world matrix;
* a few body measurements, no mesh data: for each bone, the median distance of
  the skin vertices it dominates from the bone's segment (a capsule radius for
  the home-made body mesh of ``make_fixtures.py``), and landmark heights
  (crown, sole, widest reach).  Only these statistics leave the FBX: the mesh
  itself stays under Adobe's Mixamo terms and is never copied.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import bpy
import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_FBX = HERE.parents[1] / "shared" / "data" / "mixamo" / "YBot.fbx"
DEFAULT_OUT = HERE / "data" / "ybot_rest.json"
SKIN_MESH = "Alpha_Surface"


def rounded(values, digits: int = 6) -> list:
    """Nested lists of floats rounded for a stable, diff-friendly JSON file."""
    return np.round(np.asarray(values, dtype=np.float64), digits).tolist()


def import_ybot(fbx_path: Path) -> bpy.types.Object:
    """Import the FBX into an empty file and return its armature object."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_scene.fbx(filepath=str(fbx_path))
    if result != {"FINISHED"}:
        raise SystemExit(f"{fbx_path}: the FBX importer returned {result}")
    armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    if len(armatures) != 1:
        raise SystemExit(f"{fbx_path}: expected one armature, found {len(armatures)}")
    return armatures[0]


def measure_bones(arm: bpy.types.Object) -> list[dict]:
    """Bones in the armature's (hierarchy) order with their rest frames; reads rolls in edit mode."""
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    rolls = {eb.name: eb.roll for eb in arm.data.edit_bones}
    bpy.ops.object.mode_set(mode="OBJECT")
    bones = []
    seen = set()
    for bone in arm.data.bones:
        parent = bone.parent.name if bone.parent else None
        if parent is not None and parent not in seen:
            raise SystemExit(f"bone {bone.name!r} is listed before its parent {parent!r}")
        seen.add(bone.name)
        bones.append({
            "name": bone.name,
            "parent": parent,
            "head": rounded(bone.head_local),
            "tail": rounded(bone.tail_local),
            "roll": round(float(rolls[bone.name]), 7),
            "use_connect": bool(bone.use_connect),
            "use_deform": bool(bone.use_deform),
            "matrix_local": rounded([list(row) for row in bone.matrix_local], 7),
        })
    return bones


def segment_distance(points: np.ndarray, head: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """Distance of ``points (N, 3)`` from the segment head-tail, ``(N,)``."""
    axis = tail - head
    length2 = float(axis @ axis) or 1.0
    t = np.clip((points - head) @ axis / length2, 0.0, 1.0)
    return np.linalg.norm(points - (head + t[:, None] * axis), axis=1)


def measure_body(arm: bpy.types.Object, bones: list[dict]) -> dict:
    """Capsule radii per bone and landmark heights from the skin mesh (statistics only)."""
    skin = bpy.data.objects.get(SKIN_MESH)
    if skin is None:
        raise SystemExit(f"no mesh named {SKIN_MESH!r} in the import")
    to_armature = np.array(arm.matrix_world.inverted() @ skin.matrix_world)
    n = len(skin.data.vertices)
    co = np.empty(n * 3)
    skin.data.vertices.foreach_get("co", co)
    co = np.c_[co.reshape(n, 3), np.ones(n)] @ to_armature.T
    co = co[:, :3]
    group_names = [g.name for g in skin.vertex_groups]
    dominant = np.full(n, -1)
    best = np.zeros(n)
    for v in skin.data.vertices:
        for g in v.groups:
            if g.weight > best[v.index]:
                best[v.index] = g.weight
                dominant[v.index] = g.group
    by_name = {b["name"]: b for b in bones}
    radii = {}
    for gi, name in enumerate(group_names):
        mask = dominant == gi
        if name not in by_name or mask.sum() < 8:
            continue
        b = by_name[name]
        d = segment_distance(co[mask], np.array(b["head"]), np.array(b["tail"]))
        radii[name] = round(float(np.median(d)), 3)
    return {
        "source_mesh": SKIN_MESH,
        "radius_note": "median distance (armature units) of the skin vertices a bone dominates "
                       "from its head-tail segment",
        "radii": radii,
        "crown_height": round(float(co[:, 1].max()), 3),
        "sole_height": round(float(co[:, 1].min()), 3),
        "arm_span": round(float(co[:, 0].max() - co[:, 0].min()), 3),
        "depth_front": round(float(co[:, 2].max()), 3),
        "depth_back": round(float(co[:, 2].min()), 3),
        "up_axis": "+Y (armature space); the object's 90 degree X rotation makes it world +Z",
        "facing": "+Z (armature space) = world -Y",
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fbx", type=Path, default=DEFAULT_FBX)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if not args.fbx.is_file():
        print(f"{args.fbx}: not found; this script needs ../shared/data/mixamo/YBot.fbx", file=sys.stderr)
        return 2
    arm = import_ybot(args.fbx)
    bones = measure_bones(arm)
    data = {
        "format": "kinect_retarget.rest_skeleton",
        "version": 1,
        "source": "Mixamo Y Bot (YBot.fbx), imported with Blender's FBX importer, default options",
        "measured_with": f"Blender {bpy.app.version_string} (bpy module), test_blend/measure_ybot.py",
        "units": "armature units = centimetres; object scale 0.01 turns them into metres",
        "object": {
            "name": arm.name,
            "location": rounded(arm.location),
            "rotation_mode": arm.rotation_mode,
            "rotation_euler": rounded(arm.rotation_euler, 7),
            "scale": rounded(arm.scale, 7),
            "matrix_world": rounded([list(row) for row in arm.matrix_world], 7),
        },
        "armature": {"name": arm.data.name, "display_type": arm.data.display_type},
        "bones": bones,
        "body": measure_body(arm, bones),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    print(f"{args.out}: {len(bones)} bones")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]))
