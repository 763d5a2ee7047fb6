"""Turn a ``rigs.RigSpec`` into a Blender armature object with a simple skinned body mesh.

The body is one mesh of tubes (8-sided prisms) or flat panels, one piece per
bone with a radius, each piece in a vertex group named after its bone and
weighted 1, deformed by an Armature modifier: enough for renders to show a
figure and for skinning tests, and nothing copied from any character's mesh.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from test_blend.rigs import RigSpec

TUBE_SIDES = 8
TUBE_OVERLAP = 0.6


def build_rig(spec: RigSpec, *, collection: bpy.types.Collection | None = None,
              with_mesh: bool = True) -> bpy.types.Object:
    """Create ``spec`` in the current file (linked to ``collection``, default the scene's); returns the armature.

    The armature is left active and in object mode; its world matrix is up to date.
    """
    collection = collection or bpy.context.scene.collection
    data = bpy.data.armatures.new(spec.armature_name)
    arm = bpy.data.objects.new(spec.object_name, data)
    collection.objects.link(arm)
    arm.rotation_mode = "XYZ"
    arm.location = spec.location
    arm.rotation_euler = spec.rotation_euler
    arm.scale = spec.scale
    _build_bones(arm, spec)
    for pose_bone in arm.pose.bones:
        pose_bone.rotation_mode = "QUATERNION"
    _add_constraints(arm, spec)
    arm["kinect_retarget_fixture"] = spec.name
    if with_mesh:
        add_body_mesh(arm, spec, collection)
    bpy.context.view_layer.update()
    return arm


def _build_bones(arm: bpy.types.Object, spec: RigSpec) -> None:
    """Edit-mode pass: create bones and frames, apply ``spec.edit_transform``, then parent them."""
    view_layer = bpy.context.view_layer
    previous = view_layer.objects.active
    if previous is not None and previous.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")  # another object in edit/pose mode would block the switch
    view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        edit_bones = arm.data.edit_bones
        for b in spec.bones:
            eb = edit_bones.new(b.name)
            eb.head = b.head
            eb.tail = b.tail
            if b.align_z is not None:
                eb.align_roll(b.align_z)
            else:
                eb.roll = b.roll
            eb.use_deform = b.use_deform
        # Transform before parenting: a connected child shares its parent's tail, so it would move twice.
        if spec.edit_transform is not None:
            m = Matrix(np.asarray(spec.edit_transform).tolist())
            for eb in edit_bones:
                eb.transform(m, scale=True, roll=True)
        for b in spec.bones:
            if b.parent is not None:
                eb = edit_bones[b.name]
                if b.parent not in edit_bones:
                    raise KeyError(f"rig {spec.name!r}: bone {b.name!r} has unknown parent {b.parent!r}")
                eb.parent = edit_bones[b.parent]
                eb.use_connect = b.use_connect
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def _add_constraints(arm: bpy.types.Object, spec: RigSpec) -> None:
    """COPY_TRANSFORMS from ``copy_from`` bones (world space), as Rigify's ORG bones follow their controls."""
    for b in spec.bones:
        if b.copy_from:
            c = arm.pose.bones[b.name].constraints.new("COPY_TRANSFORMS")
            c.name = f"Copy {b.copy_from}"
            c.target = arm
            c.subtarget = b.copy_from


def _unit_factor(spec: RigSpec) -> float:
    """Armature units per build unit (radii are given in build units)."""
    if spec.edit_transform is None:
        return 1.0
    return float(np.cbrt(abs(np.linalg.det(np.asarray(spec.edit_transform)[:3, :3]))))


def _tube(head, tail, x_axis, z_axis, radius, *, extend_tail=True):
    """An 8-sided capped prism around head-tail.

    It reaches ``TUBE_OVERLAP`` radii past the head, and past the tail when
    a skinned child continues there, so joints look closed; a last piece
    (head, toes, finger tips) ends at its tail.
    """
    axis = (tail - head) / max(np.linalg.norm(tail - head), 1e-9)
    head = head - TUBE_OVERLAP * radius * axis
    if extend_tail:
        tail = tail + TUBE_OVERLAP * radius * axis
    angles = np.linspace(0.0, 2.0 * np.pi, TUBE_SIDES, endpoint=False)
    ring = np.cos(angles)[:, None] * x_axis + np.sin(angles)[:, None] * z_axis
    verts = np.vstack([head + radius * ring, tail + radius * ring, head, tail])
    n = TUBE_SIDES
    faces = [(k, (k + 1) % n, n + (k + 1) % n, n + k) for k in range(n)]
    faces += [(2 * n, (k + 1) % n, k) for k in range(n)]
    faces += [(2 * n + 1, n + k, n + (k + 1) % n) for k in range(n)]
    return verts, faces


def _panel(head, tail, x_axis, z_axis, radius, *, extend_tail=False):
    w, t = radius * x_axis, 0.08 * radius * z_axis
    corners = [head - w, head + w, tail + w, tail - w]
    verts = np.array([c - t for c in corners] + [c + t for c in corners])
    faces = [(0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
    return verts, faces


def add_body_mesh(arm: bpy.types.Object, spec: RigSpec,
                  collection: bpy.types.Collection | None = None) -> bpy.types.Object:
    """A mesh object ``<fixture>_body`` parented to ``arm``, one skinned piece per bone with a radius."""
    collection = collection or bpy.context.scene.collection
    bones = arm.data.bones
    unit = _unit_factor(spec)
    all_verts, all_faces, groups = [], [], []
    offset = 0
    skinned_children = {b.parent for b in spec.bones if b.radius > 0.0}
    for b in spec.bones:
        if b.radius <= 0.0:
            continue
        bone = bones[b.name]
        frame = np.array(bone.matrix_local)
        head, tail = np.array(bone.head_local), np.array(bone.tail_local)
        make = _panel if b.shape == "panel" else _tube
        verts, faces = make(head, tail, frame[:3, 0], frame[:3, 2], b.radius * unit,
                            extend_tail=b.name in skinned_children)
        all_verts.append(verts)
        all_faces += [tuple(i + offset for i in f) for f in faces]
        groups.append((b.name, range(offset, offset + len(verts))))
        offset += len(verts)
    mesh = bpy.data.meshes.new(f"{spec.name}_body")
    if all_verts:
        mesh.from_pydata(np.vstack(all_verts).tolist(), [], all_faces)
    mesh.update()
    body = bpy.data.objects.new(f"{spec.name}_body", mesh)
    collection.objects.link(body)
    body.parent = arm
    for name, indices in groups:
        body.vertex_groups.new(name=name).add(list(indices), 1.0, "REPLACE")
    modifier = body.modifiers.new("Armature", "ARMATURE")
    modifier.object = arm
    return body
