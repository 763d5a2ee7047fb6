"""Write retargeted poses onto a Blender armature in bulk, reset it to rest, and bake whole takes to Actions.

The rotations come from ``core.retarget`` as ``(B, 4)`` w-x-y-z arrays in the
bone order of ``core.rig.RestData`` (hierarchy order); this module maps them
onto ``obj.pose.bones`` order once and moves them with ``foreach_set``.
Keyframes go through ``blender.anim`` (bulk ``keyframe_points.add`` +
``foreach_set``), never ``keyframe_insert``.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import bpy
import numpy as np

from ...core.quat import quat_conjugate, quat_from_matrix, quat_multiply
from ...core.retarget import mapped_world
from ...core.takeplan import reduce_keys
from ...errors import RigError
from . import anim


def _pose_order(obj: bpy.types.Object, bone_names: Sequence[str]) -> np.ndarray:
    """For each pose bone of ``obj`` (in its own order) the index into ``bone_names``, −1 if absent."""
    index = {n: i for i, n in enumerate(bone_names)}
    return np.array([index.get(pb.name, -1) for pb in obj.pose.bones], dtype=np.intp)


def set_quaternion_mode(obj: bpy.types.Object, bone_names: Iterable[str]) -> dict[str, str]:
    """Switch the named pose bones to ``QUATERNION`` rotation; returns ``{bone: previous mode}``.

    Give the returned dict to ``restore_rotation_modes`` to put a user's modes back.
    """
    saved: dict[str, str] = {}
    bones = obj.pose.bones
    for name in bone_names:
        pb = bones.get(name)
        if pb is None:
            raise RigError(f"armature {obj.name!r} has no bone {name!r}")
        if pb.rotation_mode != "QUATERNION":
            saved[name] = pb.rotation_mode
            pb.rotation_mode = "QUATERNION"
    return saved


def restore_rotation_modes(obj: bpy.types.Object, saved: dict[str, str]) -> None:
    """Put back the rotation modes ``set_quaternion_mode`` changed (the pose itself is kept:
    Blender converts the current rotation into the restored mode)."""
    for name, mode in saved.items():
        pb = obj.pose.bones.get(name)
        if pb is not None:
            pb.rotation_mode = mode


class PoseWriter:
    """Writes ``(B, 4)`` quaternions (``bone_names`` order) onto ``obj`` with one ``foreach_set``.

    Only ``driven`` bones change (default: all of ``bone_names`` present on
    the rig); every other pose bone keeps its current rotation. The driven
    bones are switched to quaternion mode on creation (``saved_modes``
    remembers what they were). With a ``correction`` (``EvaluatedCorrection``,
    rigs whose mapped bones hang off constraint-driven bones) ``write`` also
    evaluates the rig and rewrites the corrected bones; ``last_quats (B, 4)``
    is then what was finally written (what a bake must key).
    """

    def __init__(self, obj: bpy.types.Object, bone_names: Sequence[str], *, driven: Iterable[str] | None = None,
                 root_bone: str | None = None, correction: "EvaluatedCorrection | None" = None):
        if obj is None or obj.type != "ARMATURE":
            raise RigError("poses can only be written onto an armature object")
        self.obj = obj
        self.bone_names = list(bone_names)
        order = _pose_order(obj, self.bone_names)
        driven_set = set(self.bone_names if driven is None else driven)
        self.correction = correction
        self.last_quats: np.ndarray | None = None
        if correction is not None:
            driven_set |= set(correction.names)
        self._rows = np.array([k for k, i in enumerate(order) if i >= 0 and self.bone_names[i] in driven_set],
                              dtype=np.intp)
        self._source = order[self._rows]
        self._n = len(obj.pose.bones)
        self._buffer = np.empty(self._n * 4, dtype=np.float32)
        self.saved_modes = set_quaternion_mode(obj, [obj.pose.bones[int(r)].name for r in self._rows])
        self.root = None if root_bone is None else obj.pose.bones.get(root_bone)
        if root_bone is not None and self.root is None:
            raise RigError(f"armature {obj.name!r} has no root bone {root_bone!r}")

    @property
    def driven_names(self) -> list[str]:
        """The pose bones ``write`` sets, in ``obj.pose.bones`` order."""
        bones = self.obj.pose.bones
        return [bones[int(r)].name for r in self._rows]

    def write(self, quats: np.ndarray, root_location: np.ndarray | None = None) -> None:
        """Pose the rig: ``quats (B, 4)`` local rotation_quaternion; ``root_location (3,)`` armature units."""
        bones = self.obj.pose.bones
        bones.foreach_get("rotation_quaternion", self._buffer)
        buf = self._buffer.reshape(self._n, 4)
        buf[self._rows] = np.asarray(quats)[self._source]
        bones.foreach_set("rotation_quaternion", self._buffer)
        if root_location is not None and self.root is not None:
            self.root.location = tuple(float(v) for v in root_location)
        self.obj.update_tag()  # foreach_set does not tag the depsgraph: without this the pose is not re-evaluated
        if self.correction is not None:
            self.last_quats = self.correction.correct(self, np.asarray(quats, dtype=np.float64))

    def rewrite_rows(self, rows: np.ndarray, quats: np.ndarray) -> None:
        """Write ``quats (K, 4)`` onto the pose bones at ``rows (K,)`` (``obj.pose.bones`` order); the others keep
        what was last written."""
        bones = self.obj.pose.bones
        buf = self._buffer.reshape(self._n, 4)
        buf[rows] = quats
        bones.foreach_set("rotation_quaternion", self._buffer)
        self.obj.update_tag()

    def restore_modes(self) -> None:
        restore_rotation_modes(self.obj, self.saved_modes)
        self.saved_modes = {}


IK_CONSTRAINT_PREFIX = "KR IK"
"""The add-on's own IK constraints (``blender.ik``): aimed on purpose, never corrected away."""
CORRECTION_TOLERANCE_DEG = 0.01
"""A stage whose corrections all move less than this is not written again."""


def _active_constraints(pb: bpy.types.PoseBone) -> list:
    """Constraints of an (evaluated) pose bone that change its matrix: not muted, valid, influence > 0,
    not the add-on's IK."""
    return [c for c in pb.constraints if not c.mute and c.is_valid and c.influence > 0.0
            and not c.name.startswith(IK_CONSTRAINT_PREFIX)]


def _constraint_sources(obj: bpy.types.Object, pb: bpy.types.PoseBone) -> list[str]:
    """Bones of ``obj`` that ``pb``'s active constraints read (``subtarget``, Armature constraint targets)."""
    out = []
    for c in _active_constraints(pb):
        if getattr(getattr(c, "target", None), "name", None) == obj.name and getattr(c, "subtarget", ""):
            out.append(c.subtarget)
        for t in getattr(c, "targets", ()) or ():
            if getattr(t.target, "name", None) == obj.name and getattr(t, "subtarget", ""):
                out.append(t.subtarget)
    return out


def _correction_stages(parent: dict, sources: dict, corrected: set[str]) -> dict[str, int]:
    """For every bone, after which correction stage its evaluated matrix is final (0: after the plain write).

    A bone depends on its parent and on its active constraints' target bones (``sources``); a corrected
    bone is final one stage after everything it depends on, any other bone as soon as they are.
    """
    ready: dict[str, int] = {}

    def visit(bone: str, path: frozenset) -> int:
        if bone in ready:
            return ready[bone]
        if bone in path:
            return 0  # a dependency cycle: Blender cannot evaluate it consistently either
        deps = [parent[bone]] if parent.get(bone) is not None else []
        deps += [s for s in sources.get(bone, ()) if s in parent]
        before = max((visit(d, path | {bone}) for d in deps), default=0)
        ready[bone] = before + 1 if bone in corrected else before
        return ready[bone]

    for bone in parent:
        visit(bone, frozenset())
    return ready


def _governing_bones(rig, parent: dict, constrained: set[str]) -> dict[str, int]:
    """The bones to correct, each with the mapped bone (index into ``rig.mapped``) whose rotation it takes.

    Mapped bones whose chain up to the nearest mapped ancestor crosses a constrained bone; and followers:
    unmapped, unconstrained bones with a constrained parent on the chain from a mapped bone down to its
    lead bone or its mapped children.
    """
    names = rig.rest.bone_names
    mapped = list(rig.mapped_names)
    mapped_set = set(mapped)
    governing: dict[str, int] = {}
    for m, name in enumerate(mapped):
        p = parent[name]
        while p is not None and p not in mapped_set:
            if p in constrained:
                governing[name] = m
                break
            p = parent[p]
    for m, name in enumerate(mapped):
        ends = [mapped[k] for k in range(len(mapped)) if rig.mapped_parent[k] == m]
        if rig.lead_bones[m] >= 0:
            ends.append(names[rig.lead_bones[m]])
        for end in ends:
            chain, p = [], parent[end]
            while p is not None and p != name:
                chain.append(p)
                p = parent[p]
            if p != name:
                continue  # not below this bone (Rigify's shoulder → upper arm): nothing rigid to keep
            for u in chain:
                if u not in constrained and u not in mapped_set and parent[u] in constrained:
                    governing.setdefault(u, m)
    return governing


class EvaluatedCorrection:
    """Exact poses on rigs whose mapped bones hang off constraint-driven bones (a generated Rigify rig).

    ``core.retarget`` computes each mapped bone's local rotation from the
    REST chain: every unmapped bone between two mapped ones is assumed to stay
    at rest. A constrained intermediate (Rigify's ``MCH-spine.003`` following
    the chest control at half influence, ``ORG-shoulder`` copying the shoulder
    control) breaks that. This class finds, once per bound rig:

    * corrected mapped bones: those whose parent chain up to the nearest
      mapped ancestor crosses a bone with an active constraint;
    * followers: unmapped, unconstrained bones on the chain from a mapped bone
      to its lead bone or its mapped children whose parent is constrained
      (Rigify's ``spine_fk.003``); they must turn rigidly with that mapped bone.

    Each gets a target armature-space rotation ``D = Q_m ⊗ r`` (``Q_m`` the
    governing mapped bone's rotation from rest by the rest-chain model, ``r``
    the bone's rest orientation) and, after the rig is evaluated, the local
    ``basis = (P_e ⊗ r_parent⁻¹ ⊗ r)⁻¹ ⊗ D`` from its EVALUATED parent ``P_e``.
    Bones are solved in stages: a bone's stage is one more than the latest
    stage any bone its parent chain or its constraints' targets depend on, so
    one depsgraph update per stage gives the exact pose (a stage whose change
    is below ``CORRECTION_TOLERANCE_DEG`` is not rewritten). ``needed`` is
    False for rigs with nothing to correct (Mixamo, Unreal, the hand-built
    fixtures): ``writer_for`` then gives a plain ``PoseWriter``.

    Not corrected (listed in ``skipped``): bones that carry active constraints
    themselves or do not inherit their parent's rotation.
    """

    def __init__(self, obj: bpy.types.Object, rig):
        self.obj = obj
        self.rig = rig
        rest = rig.rest
        names = rest.bone_names
        index = {n: i for i, n in enumerate(names)}
        depsgraph = bpy.context.evaluated_depsgraph_get()
        ev = obj.evaluated_get(depsgraph)
        constrained = {pb.name for pb in ev.pose.bones if _active_constraints(pb)}
        sources = {pb.name: _constraint_sources(ev, pb) for pb in ev.pose.bones if pb.name in constrained}
        parent = {n: (names[p] if p >= 0 else None) for n, p in zip(names, rest.parents)}
        mapped_set = set(rig.mapped_names)
        governing = _governing_bones(rig, parent, constrained)
        self.skipped: list[str] = []
        data_bones = obj.data.bones
        for n in list(governing):
            if n in constrained or not data_bones[n].use_inherit_rotation:
                self.skipped.append(n)
                del governing[n]
        self.needed = bool(governing)
        self.names = sorted(governing, key=index.__getitem__)
        self.followers = [n for n in self.names if n not in mapped_set]
        stage_of = _correction_stages(parent, sources, set(self.names))
        pose_index = {pb.name: k for k, pb in enumerate(obj.pose.bones)}
        self._bones = np.array([index[n] for n in self.names], dtype=np.intp)
        self._rows = np.array([pose_index[n] for n in self.names], dtype=np.intp)
        self._parent_rows = np.array([pose_index[parent[n]] for n in self.names], dtype=np.intp)
        self._governing = np.array([governing[n] for n in self.names], dtype=np.intp)
        r = rig.rest_quat
        self._rest = r[self._bones]
        parents = np.array([index[parent[n]] for n in self.names], dtype=np.intp)
        self._rest_relative = quat_multiply(quat_conjugate(r[parents]), self._rest)
        stages = sorted({stage_of[n] for n in self.names})
        self.stages = [np.array([k for k, n in enumerate(self.names) if stage_of[n] == s], dtype=np.intp)
                       for s in stages]
        self._n_pose = len(obj.pose.bones)
        self._matrices = np.empty(self._n_pose * 16, dtype=np.float32)
        self.updates = 0  # depsgraph updates made by the last correct() call (a measure of its cost)

    def desired(self, quats: np.ndarray) -> np.ndarray:
        """Target armature-space rotations ``(C, 4)`` of the corrected bones for locals ``quats (B, 4)``."""
        return quat_multiply(self.mapped_world(quats)[self._governing], self._rest)

    def mapped_world(self, quats: np.ndarray) -> np.ndarray:
        """Each mapped bone's rotation from rest in armature space ``(M, 4)``, by the rest-chain model, for
        locals ``quats (B, 4)``: what the retarget means the pose to be (``core.retarget.mapped_world``)."""
        return mapped_world(self.rig, quats)

    def _evaluated_parents(self, ks: np.ndarray) -> np.ndarray:
        """Evaluated armature-space rotations ``(K, 4)`` of the parents of corrected bones ``ks``."""
        ev = self.obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        ev.pose.bones.foreach_get("matrix", self._matrices)
        m = self._matrices.reshape(self._n_pose, 4, 4)[self._parent_rows[ks]].transpose(0, 2, 1)[:, :3, :3]
        m = m.astype(np.float64) / np.linalg.norm(m, axis=1, keepdims=True)  # drop scale (columns are axes)
        return quat_from_matrix(m)

    def _basis(self, ks: np.ndarray, target: np.ndarray) -> np.ndarray:
        frame = quat_multiply(self._evaluated_parents(ks), self._rest_relative[ks])
        return quat_multiply(quat_conjugate(frame), target)

    def correct(self, writer: PoseWriter, quats: np.ndarray) -> np.ndarray:
        """After ``writer`` wrote ``quats (B, 4)``: evaluate, rewrite the corrected bones stage by stage.

        Returns the locals finally on the rig ``(B, 4)`` (``bone_names`` order), sign-continuous with the
        previous call's so keys interpolate.
        """
        out = np.array(quats, dtype=np.float64, copy=True)
        target = self.desired(out)
        view_layer = bpy.context.view_layer
        view_layer.update()
        self.updates = 1
        previous = writer.last_quats
        tol = np.cos(np.radians(CORRECTION_TOLERANCE_DEG) / 2.0)
        for ks in self.stages:
            basis = self._basis(ks, target[ks])
            ref = out[self._bones[ks]] if previous is None else previous[self._bones[ks]]
            basis = np.where(((basis * ref).sum(-1) < 0)[:, None], -basis, basis)
            moved = np.abs((basis * out[self._bones[ks]]).sum(-1)) < tol
            out[self._bones[ks]] = basis
            if moved.any():
                writer.rewrite_rows(self._rows[ks], basis)
                view_layer.update()
                self.updates += 1
        return out

    def residual_deg(self, quats: np.ndarray) -> float:
        """Worst angle (degrees) between a corrected bone's evaluated rotation and its target, for the pose
        written from locals ``quats (B, 4)`` (a check for tests and benchmarks; reads the evaluated rig)."""
        ev = self.obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        ev.pose.bones.foreach_get("matrix", self._matrices)
        m = self._matrices.reshape(self._n_pose, 4, 4)[self._rows].transpose(0, 2, 1)[:, :3, :3].astype(np.float64)
        got = quat_from_matrix(m / np.linalg.norm(m, axis=1, keepdims=True))
        dots = np.clip(np.abs((got * self.desired(np.asarray(quats, dtype=np.float64))).sum(-1)), 0.0, 1.0)
        return float(np.degrees(2.0 * np.arccos(dots)).max()) if len(dots) else 0.0


def writer_for(obj: bpy.types.Object, rig, *, root_bone: str | None = None) -> PoseWriter:
    """The ``PoseWriter`` for a bound rig (``core.retarget.RetargetRig``): with an ``EvaluatedCorrection``
    only when some mapped bone hangs off a constraint-driven bone, else today's single write."""
    correction = EvaluatedCorrection(obj, rig)
    return PoseWriter(obj, rig.bone_names, driven=rig.driven_names, root_bone=root_bone,
                      correction=correction if correction.needed else None)


def reset_to_rest(obj: bpy.types.Object) -> None:
    """Clear every pose bone's location, rotation (all modes) and scale: the rig stands in its rest pose."""
    bones = obj.pose.bones
    n = len(bones)
    if n == 0:
        return
    q = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), n)
    bones.foreach_set("rotation_quaternion", q)
    bones.foreach_set("rotation_euler", np.zeros(3 * n, dtype=np.float32))
    bones.foreach_set("rotation_axis_angle", np.tile(np.array([0.0, 0.0, 1.0, 0.0], dtype=np.float32), n))
    bones.foreach_set("location", np.zeros(3 * n, dtype=np.float32))
    bones.foreach_set("scale", np.ones(3 * n, dtype=np.float32))
    obj.update_tag()


def bake_fk(obj: bpy.types.Object, frames: np.ndarray, quats: np.ndarray, root_loc: np.ndarray | None,
            bone_names: Sequence[str], *, bones: Iterable[str] | None = None, root_bone: str | None = None,
            action_name: str | None = None, tolerance_deg: float | None = None,
            unit_scale: float = 1.0) -> bpy.types.Action:
    """The one keyer: bake a whole take to a new Action on ``obj`` and make it active.

    ``frames (F,)`` scene frames (may be fractional), ``quats (F, B, 4)`` in
    ``bone_names`` order, ``root_loc (F, 3)`` the root bone's location
    (armature units) or None. Keys ``rotation_quaternion`` of ``bones``
    (default: every bone that is not at identity in some frame) and
    ``location`` of ``root_bone``; rotation modes of keyed bones become
    quaternion. With ``tolerance_deg`` each bone keeps only the keys linear
    interpolation needs (``core.takeplan.reduce_keys``; an angle error ≈ 2·|Δq|
    radians, the root within ``tolerance_deg`` mm over ``unit_scale`` metres per unit).
    """
    frames = np.asarray(frames, dtype=np.float64)
    quats = np.asarray(quats, dtype=np.float64)
    if quats.shape != (len(frames), len(bone_names), 4):
        raise RigError(f"bake: quaternions {quats.shape} do not match {len(frames)} frames × {len(bone_names)} bones")
    present = {pb.name for pb in obj.pose.bones}
    if bones is None:
        moving = np.abs(quats - np.array([1.0, 0, 0, 0])).max(axis=(0, 2)) > 1e-7
        bones = [n for n, m in zip(bone_names, moving) if m]
    keyed = [n for n in bones if n in present]
    set_quaternion_mode(obj, keyed)
    index = {n: i for i, n in enumerate(bone_names)}
    action, slot = anim.new_action(action_name or f"{obj.name}_kinect", obj)
    tol_q = None if tolerance_deg is None else math.radians(tolerance_deg) / 2.0
    for name in keyed:
        b = index[name]
        keep = slice(None) if tol_q is None else reduce_keys(frames, quats[:, b], tol_q)
        path = f'pose.bones["{bpy.utils.escape_identifier(name)}"].rotation_quaternion'
        anim.write_channels(action, slot, frames[keep], {(path, c): quats[keep, b, c] for c in range(4)},
                            groups={path: name})
    if root_loc is not None and root_bone is not None:
        if root_bone not in present:
            raise RigError(f"bake: armature {obj.name!r} has no root bone {root_bone!r}")
        root_loc = np.asarray(root_loc)
        tol_loc = None if tolerance_deg is None else tolerance_deg * 1e-3 / max(unit_scale, 1e-9)
        keep = slice(None) if tol_loc is None else reduce_keys(frames, root_loc, tol_loc)
        path = f'pose.bones["{bpy.utils.escape_identifier(root_bone)}"].location'
        anim.write_channels(action, slot, frames[keep], {(path, c): root_loc[keep, c] for c in range(3)},
                            groups={path: root_bone})
    anim.assign(obj, action, slot)
    return action


def evaluated_heads_tails(obj: bpy.types.Object, depsgraph=None, *, names: bool = True
                          ) -> tuple[np.ndarray, np.ndarray, list[str] | None]:
    """Every pose bone's head and tail in world metres as evaluated (after constraints): ``(B, 3)`` each.

    Returns ``(heads, tails, names)`` in ``obj.pose.bones`` order (``names=False``: None, for a caller
    reading every frame of a take).
    """
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    bones = ev.pose.bones
    n = len(bones)
    h = np.empty(3 * n, dtype=np.float32)
    t = np.empty(3 * n, dtype=np.float32)
    bones.foreach_get("head", h)
    bones.foreach_get("tail", t)
    m = np.array(ev.matrix_world, dtype=np.float64)
    h = h.reshape(n, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    t = t.reshape(n, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    return h, t, [pb.name for pb in bones] if names else None


__all__ = ["PoseWriter", "EvaluatedCorrection", "writer_for", "set_quaternion_mode",
           "restore_rotation_modes", "reset_to_rest", "bake_fk",
           "evaluated_heads_tails"]
