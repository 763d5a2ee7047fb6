"""One character as Blender's own importers and ordinary scene edits leave it: the rig variants root motion
must work on (docs/EVALUATION.md, "Root motion on real rigs").

Every variant is made by Blender's real FBX and glTF exporters and importers from a real file (the
Mixamo ``YBot.fbx`` in ``../shared``) or from a generated fixture of this folder, and saved as a
``.blend`` that ``bake --rig`` opens:

=====================  ====================================================================
``fbx``                FBX import, default options (scale 0.01, 90° about X, Y-up bone data)
``fbx_apply``          FBX import with *Apply Transform*
``fbx_auto_bones``     FBX import with *Automatic Bone Orientation*
``fbx_apply_auto``     both (on YBot.fbx and on Blender's own FBX exports Blender 4.5 and 5.0 leave
                       exactly the plain import's bones and object transform with these options:
                       the bones already point at their children; kept so a change would show)
``gltf``               FBX import → glTF export → glTF import (defaults: scale 0.01, Y-up
                       bone data, invented bone lengths: a Hips 10 m long)
``gltf_no_bind``       the same glTF imported without *Guess Original Bind Pose*
``gltf_temperance``    the same glTF with the *Temperance* bone heuristic (other lengths, axes)
``gltf_empty``         the armature parented to an empty rotated 90° about X before the glTF
                       export, so the import hangs it under a rotated empty
``extra_root``         FBX import plus a root bone on the floor above the Hips (Unreal style)
``scale_1``            FBX import with its transform applied: object scale 1, bone data in metres
``scale_100``          object scale 100, bone data in hundredths of a metre (no mesh)
``moved``              FBX import moved 1.5 m across, 2 m back and turned 30° about Z
=====================  ====================================================================

Needs bpy. ``build_variant(name, out_dir, source=...)`` returns the ``.blend`` path (cached: an
existing file is reused); ``VARIANTS`` lists the names.
"""

from __future__ import annotations

import math
from pathlib import Path

import bpy
from mathutils import Matrix

VARIANTS = ("fbx", "fbx_apply", "fbx_auto_bones", "fbx_apply_auto", "gltf", "gltf_no_bind", "gltf_temperance",
            "gltf_empty", "extra_root", "scale_1", "scale_100", "moved")
FBX_OPTIONS = {"fbx": {}, "fbx_apply": {"bake_space_transform": True},
               "fbx_auto_bones": {"automatic_bone_orientation": True},
               "fbx_apply_auto": {"bake_space_transform": True, "automatic_bone_orientation": True}}
GLTF_OPTIONS = {"gltf": {}, "gltf_no_bind": {"guess_original_bind_pose": False},
                "gltf_temperance": {"bone_heuristic": "TEMPERANCE"}, "gltf_empty": {}}


def _empty_file() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _armature() -> bpy.types.Object:
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise RuntimeError(f"expected one armature after the import, found {len(arms)}")
    return arms[0]


def _finished(result, what: str) -> None:
    if "FINISHED" not in result:
        raise RuntimeError(f"{what} returned {result}")


def _source_fbx(source: str | Path, work: Path) -> Path:
    """An FBX of the source: the file itself, or a fixture through Blender's FBX exporter."""
    if str(source).lower().endswith(".fbx"):
        return Path(source)
    path = work / f"{source}.fbx"
    if not path.is_file():
        from test_blend.make_fixtures import make_fixture

        _empty_file()
        make_fixture(str(source))
        _finished(bpy.ops.export_scene.fbx(filepath=str(path)), "FBX export")
    return path


def _import_fbx(path: Path, **options) -> bpy.types.Object:
    _empty_file()
    _finished(bpy.ops.import_scene.fbx(filepath=str(path), **options), f"FBX import of {path}")
    bpy.context.view_layer.update()
    return _armature()


def _gltf_round_trip(fbx: Path, work: Path, name: str, *, under_empty: bool) -> Path:
    path = work / f"{fbx.stem}_{'empty' if under_empty else 'plain'}.glb"
    if path.is_file():
        return path
    arm = _import_fbx(fbx)
    if under_empty:
        # A rotated empty above the armature, the armature turned back so the character still stands:
        # what files from other tools (Sketchfab's "Sketchfab_model" node, for one) look like.
        empty = bpy.data.objects.new(f"{name} root", None)
        bpy.context.scene.collection.objects.link(empty)
        empty.rotation_euler = (math.radians(90.0), 0.0, 0.0)
        bpy.context.view_layer.update()
        world = arm.matrix_world.copy()
        arm.parent = empty
        arm.matrix_world = world
    _finished(bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB"), "glTF export")
    return path


def _add_root_bone(arm: bpy.types.Object) -> None:
    """A ``Root`` bone on the floor under the Hips, parent of every former root bone."""
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    bones = arm.data.edit_bones
    roots = [b for b in bones if b.parent is None]
    hips = max(roots, key=lambda b: len(b.children_recursive))
    root = bones.new("Root")
    inv = arm.matrix_world.inverted()
    floor_world = arm.matrix_world @ hips.head
    floor_world.z = 0.0
    up_world = floor_world.copy()
    up_world.z = 0.25
    root.head = inv @ floor_world
    root.tail = inv @ up_world
    for b in roots:
        b.parent = root
    bpy.ops.object.mode_set(mode="OBJECT")


def build_variant(name: str, out_dir: str | Path, *, source: str | Path = "mixamo") -> Path:
    """The ``.blend`` of variant ``name`` of ``source`` (an ``.fbx`` path or a fixture name) in ``out_dir``."""
    if name not in VARIANTS:
        raise ValueError(f"unknown rig variant {name!r}; choose from {', '.join(VARIANTS)}")
    work = Path(out_dir)
    work.mkdir(parents=True, exist_ok=True)
    stem = Path(str(source)).stem if str(source).lower().endswith(".fbx") else str(source)
    out = work / f"{stem}_{name}.blend"
    if out.is_file():
        return out
    fbx = _source_fbx(source, work)
    if name in FBX_OPTIONS:
        _import_fbx(fbx, **FBX_OPTIONS[name])
    elif name in GLTF_OPTIONS:
        glb = _gltf_round_trip(fbx, work, stem, under_empty=name == "gltf_empty")
        _empty_file()
        _finished(bpy.ops.import_scene.gltf(filepath=str(glb), **GLTF_OPTIONS[name]), f"glTF import of {glb}")
    else:
        arm = _import_fbx(fbx)
        if name == "extra_root":
            _add_root_bone(arm)
        elif name in ("scale_1", "scale_100"):
            for o in bpy.context.view_layer.objects:
                o.select_set(o == arm)
            bpy.context.view_layer.objects.active = arm
            bpy.ops.object.transform_apply(location=False, rotation=True, scale=True)
            if name == "scale_100":
                for child in list(arm.children):
                    bpy.data.objects.remove(child, do_unlink=True)
                arm.data.transform(Matrix.Scale(0.01, 4))
                arm.scale = (100.0, 100.0, 100.0)
        elif name == "moved":
            arm.matrix_world = (Matrix.Translation((1.5, 2.0, 0.0)) @ Matrix.Rotation(math.radians(30.0), 4, "Z")
                                @ arm.matrix_world)
    bpy.context.view_layer.update()
    bpy.ops.wm.save_as_mainfile(filepath=str(out.resolve()), check_existing=False)
    return out


__all__ = ["VARIANTS", "build_variant"]
