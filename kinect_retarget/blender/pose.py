"""Write retargeted poses onto a Blender armature in bulk, reset it to rest, and bake whole takes to Actions.

The rotations come from ``core.retarget`` as ``(B, 4)`` w-x-y-z arrays in the
bone order of ``core.rig.RestData`` (hierarchy order); this module maps them
onto ``obj.pose.bones`` order once and moves them with ``foreach_set``.
Keyframes go through ``blender.anim`` (bulk ``keyframe_points.add`` +
``foreach_set``), never ``keyframe_insert``.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import bpy
import numpy as np

from ..errors import RigError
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
    remembers what they were).
    """

    def __init__(self, obj: bpy.types.Object, bone_names: Sequence[str], *, driven: Iterable[str] | None = None,
                 root_bone: str | None = None):
        if obj is None or obj.type != "ARMATURE":
            raise RigError("poses can only be written onto an armature object")
        self.obj = obj
        self.bone_names = list(bone_names)
        order = _pose_order(obj, self.bone_names)
        driven_set = set(self.bone_names if driven is None else driven)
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

    def restore_modes(self) -> None:
        restore_rotation_modes(self.obj, self.saved_modes)
        self.saved_modes = {}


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
            action_name: str | None = None) -> bpy.types.Action:
    """Bake a whole take to a new Action on ``obj`` and make it active.

    ``frames (F,)`` scene frames (may be fractional), ``quats (F, B, 4)`` in
    ``bone_names`` order, ``root_loc (F, 3)`` the root bone's location
    (armature units) or None. Keys ``rotation_quaternion`` of ``bones``
    (default: every bone that is not at identity in some frame) and
    ``location`` of ``root_bone``; rotation modes of keyed bones become
    quaternion.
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
    channels = {}
    groups = {}
    for name in keyed:
        path = f'pose.bones["{name}"].rotation_quaternion'
        for c in range(4):
            channels[(path, c)] = quats[:, index[name], c]
        groups[path] = name
    if root_loc is not None and root_bone is not None:
        if root_bone not in present:
            raise RigError(f"bake: armature {obj.name!r} has no root bone {root_bone!r}")
        path = f'pose.bones["{root_bone}"].location'
        for c in range(3):
            channels[(path, c)] = np.asarray(root_loc)[:, c]
        groups[path] = root_bone
    anim.write_channels(action, slot, frames, channels, groups)
    anim.assign(obj, action, slot)
    return action


def evaluated_heads_tails(obj: bpy.types.Object, depsgraph=None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Every pose bone's head and tail in world metres as evaluated (after constraints): ``(B, 3)`` each.

    Returns ``(heads, tails, names)`` in ``obj.pose.bones`` order.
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
    return h, t, [pb.name for pb in bones]


def bench_blender(n_performers: int = 1, n_frames: int = 300, *, make_rig=None) -> float:
    """Frames per second of the live chain with pose writing: filter → retarget → ``PoseWriter`` → depsgraph.

    ``make_rig()`` builds one armature object (default: the generated Mixamo
    fixture of ``test_blend/``, repository only); one rig per performer.
    Starts from an empty factory file. FK only (no IK constraints yet).
    """
    import time

    from ..core.pipeline import PerformerPipeline, PipelineSettings, process_many, synthetic_bodies
    from ..core.presets import auto_detect
    from ..core.retarget import bind
    from .rest import rest_data

    if make_rig is None:
        import sys
        from pathlib import Path

        repo = str(Path(__file__).resolve().parents[2])
        if repo not in sys.path:
            sys.path.insert(0, repo)
        from test_blend.make_fixtures import make_fixture

        def make_rig():
            return make_fixture("mixamo")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    objs = [make_rig() for _ in range(n_performers)]
    rest = rest_data(objs[0])
    preset, bone_map, _ = auto_detect(rest.bone_names)
    rig = bind(rest, preset, bone_map)
    root = bone_map.get(preset.root_bone) if preset.root_bone else None
    writers = [PoseWriter(o, rest.bone_names, driven=rig.mapped_names, root_bone=root) for o in objs]
    pipes = [PerformerPipeline(rig, PipelineSettings(swaps_when_back_facing=False)) for _ in objs]
    bodies = synthetic_bodies(n_performers, n_frames)
    view_layer = bpy.context.view_layer

    def one(f):
        for w, r in zip(writers, process_many(pipes, f / 30.0, bodies[:, f])):
            w.write(r.quats, r.root_location)
        view_layer.update()

    one(0)
    start = time.perf_counter()
    for f in range(1, n_frames):
        one(f)
    return (n_frames - 1) / (time.perf_counter() - start)


__all__ = ["bench_blender", "PoseWriter", "set_quaternion_mode", "restore_rotation_modes", "reset_to_rest", "bake_fk",
           "evaluated_heads_tails"]
