"""Read an armature object's rest pose into ``core.rig.RestData``, in bulk, without edit mode.

Works whatever the object transform (Mixamo FBX imports at scale 0.01 rotated
90 degrees about X, glTF imports at scale 0.01 without the rotation, plain
metre rigs) and whatever the bone rolls: everything is read from
``Bone.matrix_local`` / ``head_local`` / ``tail_local`` (armature space,
armature units) and the object's world matrix.
"""

from __future__ import annotations

import bpy
import numpy as np

from ...core.rig import RestData, plausible_tails
from ...errors import RigError


def _hierarchy_order(names: list[str], parent_names: list[str | None]) -> list[int]:
    """Indices of the bones so every parent precedes its children, keeping Blender's order otherwise."""
    index = {n: i for i, n in enumerate(names)}
    children: dict[int, list[int]] = {i: [] for i in range(len(names))}
    roots = []
    for i, p in enumerate(parent_names):
        if p is None:
            roots.append(i)
        else:
            children[index[p]].append(i)
    order: list[int] = []
    stack = list(reversed(roots))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    return order


def rest_data(obj: bpy.types.Object) -> RestData:
    """The rest pose of armature object ``obj``.

    Returns ``RestData`` with bones in hierarchy order (depth-first, parents
    first), ``rest_matrices (B, 4, 4)`` = each ``Bone.matrix_local`` (armature
    space, armature units), ``tails (B, 3)`` = ``Bone.tail_local`` (lengths a
    file never gave, such as a glTF import's 10 m Hips, cut back by
    ``core.rig.plausible_tails``; directions are Blender's) and
    ``object_matrix (4, 4)`` = ``obj.matrix_world`` (its translation in
    metres); ``unit_scale()`` is then 0.01 for a centimetre FBX import.
    Reads the bones' rest data, so the current pose does not matter; an
    armature in edit mode has its edits flushed first (``update_from_editmode``),
    so what is read is what the user sees. ``object_matrix`` includes any
    parent objects (glTF imports may hang the armature under an empty) and
    is the world matrix as last evaluated: after moving the object from a
    script, call ``view_layer.update()`` first.

    Raises ``RigError`` if ``obj`` is not an armature or has no bones.
    """
    if obj is None or getattr(obj, "type", None) != "ARMATURE":
        kind = "nothing" if obj is None else f"{obj.name!r} ({obj.type})"
        raise RigError(f"rest data needs an armature object, got {kind}; select the character's armature")
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    bones = obj.data.bones
    count = len(bones)
    if count == 0:
        raise RigError(f"armature {obj.name!r} has no bones; add a skeleton or pick another object")
    names = [b.name for b in bones]
    parent_names = [b.parent.name if b.parent else None for b in bones]

    matrices = np.empty(count * 16, dtype=np.float32)
    bones.foreach_get("matrix_local", matrices)
    # foreach_get gives Blender's column-major float[4][4]: transpose to row-major (mathutils order).
    matrices = matrices.reshape(count, 4, 4).transpose(0, 2, 1).astype(np.float64)
    tails = np.empty(count * 3, dtype=np.float32)
    bones.foreach_get("tail_local", tails)
    tails = tails.reshape(count, 3).astype(np.float64)

    order = _hierarchy_order(names, parent_names)
    position = {old: new for new, old in enumerate(order)}
    ordered_names = [names[i] for i in order]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([-1 if parent_names[i] is None else position[index[parent_names[i]]] for i in order],
                       dtype=np.intp)
    object_matrix = np.array(obj.matrix_world, dtype=np.float64)
    return RestData(
        bone_names=ordered_names,
        parents=parents,
        rest_matrices=matrices[order],
        tails=plausible_tails(matrices[order][:, :3, 3], tails[order], parents),
        object_matrix=object_matrix,
        name=obj.name,
    )


def find_armatures(context_or_scene=None) -> list[bpy.types.Object]:
    """Armature objects of a scene, most relevant first.

    Accepts a ``bpy.types.Context`` (its scene, active and selected objects
    are used), a ``bpy.types.Scene``, or nothing (``bpy.context``). Order: the
    active object if it is an armature, then selected armatures, then the rest,
    each group by name.
    """
    if context_or_scene is None:
        context_or_scene = bpy.context
    if isinstance(context_or_scene, bpy.types.Scene):
        scene, active, selected = context_or_scene, None, set()
    else:
        scene = context_or_scene.scene
        active = getattr(context_or_scene, "active_object", None)
        selected = {o.name for o in (getattr(context_or_scene, "selected_objects", None) or ())}
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]

    def rank(o):
        return (0 if active is not None and o == active else 1 if o.name in selected else 2, o.name)

    return sorted(armatures, key=rank)
