"""Actions, slots and F-curves made the same way on Blender 4.5 and 5.0.

Blender 4.4 introduced slotted (layered) actions and 5.0 removed the legacy
``Action.fcurves``; everything in the project that writes animation goes
through this module, so no other code touches the difference. Keys are written
in bulk (``keyframe_points.add`` + ``foreach_set``), never one ``keyframe_insert``
at a time.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Iterable, Mapping

import bpy
import numpy as np

ChannelKey = tuple[str, int]  # (data_path, array index)


def new_action(name: str, obj: bpy.types.ID) -> tuple[bpy.types.Action, bpy.types.ActionSlot]:
    """A new action with one slot for ``obj``, one layer and one keyframe strip."""
    action = bpy.data.actions.new(name)
    slot = action.slots.new(id_type=obj.id_type, name=obj.name)
    layer = action.layers.new("Layer")
    strip = layer.strips.new(type="KEYFRAME")
    strip.channelbags.new(slot)
    return action, slot


def slot_for(action: bpy.types.Action, obj: bpy.types.ID) -> bpy.types.ActionSlot:
    """The action's slot for ``obj``: the one named after it, else the first of its type, else a new one."""
    for s in action.slots:
        if s.target_id_type == obj.id_type and s.name_display == obj.name:
            return s
    for s in action.slots:
        if s.target_id_type in (obj.id_type, "UNSPECIFIED"):
            return s
    return action.slots.new(id_type=obj.id_type, name=obj.name)


def channelbag(action: bpy.types.Action, slot: bpy.types.ActionSlot, *, create: bool = True):
    """The channel bag holding ``slot``'s F-curves in the action's first keyframe strip."""
    if not action.layers:
        if not create:
            return None
        action.layers.new("Layer").strips.new(type="KEYFRAME")
    layer = action.layers[0]
    if not layer.strips:
        if not create:
            return None
        layer.strips.new(type="KEYFRAME")
    strip = layer.strips[0]
    bag = strip.channelbag(slot)
    if bag is None and create:
        bag = strip.channelbags.new(slot)
    return bag


def fcurves(action: bpy.types.Action, slot: bpy.types.ActionSlot) -> list[bpy.types.FCurve]:
    """Every F-curve of ``slot`` in ``action`` (empty when it has none)."""
    bag = channelbag(action, slot, create=False)
    return [] if bag is None else list(bag.fcurves)


def ensure_fcurve(action, slot, data_path: str, index: int = 0, group: str | None = None) -> bpy.types.FCurve:
    """The F-curve for ``data_path[index]``, created (in ``group``) when missing."""
    return _fcurve_in(channelbag(action, slot), data_path, index, group)


def _fcurve_in(bag, data_path: str, index: int, group: str | None) -> bpy.types.FCurve:
    """``ensure_fcurve`` in the channel bag ``bag``."""
    fc = bag.fcurves.find(data_path, index=index)
    if fc is None:
        fc = bag.fcurves.new(data_path, index=index)
        if group:
            grp = bag.groups.get(group) or bag.groups.new(group)
            fc.group = grp
    return fc


def set_keys(fc: bpy.types.FCurve, frames: np.ndarray, values: np.ndarray, *, interpolation: str = "LINEAR"):
    """Replace ``fc``'s keys with ``(frames (N,), values (N,))`` in one bulk write."""
    frames = np.asarray(frames, dtype=np.float32)
    values = np.asarray(values, dtype=np.float32)
    fc.keyframe_points.clear()
    n = len(frames)
    if n == 0:
        return
    fc.keyframe_points.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    fc.keyframe_points.foreach_set("co", co)
    ip = _interpolation_value(interpolation)
    fc.keyframe_points.foreach_set("interpolation", np.full(n, ip, dtype=np.int32))
    fc.update()


@lru_cache(maxsize=None)
def _interpolation_value(name: str) -> int:
    """The integer ``Keyframe.interpolation`` stores for the enum item ``name``."""
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[name].value


def write_channels(action, slot, frames: np.ndarray, channels: Mapping[ChannelKey, np.ndarray],
                   groups: Mapping[str, str] | None = None) -> int:
    """Write many channels at once; ``groups`` maps a data path to its F-curve group name.

    Returns the number of keys written.
    """
    total = 0
    bag = channelbag(action, slot)
    frames = np.asarray(frames, dtype=np.float32)  # once for every channel (``set_keys`` writes float32)
    for (path, index), values in channels.items():
        fc = _fcurve_in(bag, path, index, (groups or {}).get(path))
        set_keys(fc, frames, values)
        total += len(frames)
    return total


def assign(obj: bpy.types.ID, action: bpy.types.Action, slot: bpy.types.ActionSlot | None = None) -> None:
    """Make ``action`` (through ``slot``) the active action of ``obj``."""
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = action
    ad.action_slot = slot or slot_for(action, obj)


def active(obj: bpy.types.ID) -> tuple[bpy.types.Action | None, bpy.types.ActionSlot | None]:
    """``(action, slot)`` currently assigned to ``obj``, or ``(None, None)``."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return None, None
    return ad.action, ad.action_slot


def push_to_nla(obj: bpy.types.ID, action: bpy.types.Action, slot: bpy.types.ActionSlot | None = None, *,
                track: str = "Kinect", start: float | None = None, blend_in: float = 0.0,
                blend_out: float = 0.0) -> bpy.types.NlaStrip:
    """Put ``action`` on a new strip of NLA track ``track`` (created when missing); its slot is set too."""
    ad = obj.animation_data or obj.animation_data_create()
    tr = ad.nla_tracks.get(track) or ad.nla_tracks.new()
    tr.name = track
    begin = int(action.frame_range[0]) if start is None else start
    # A new strip may not overlap another on the same track: start after the last one.
    if tr.strips:
        begin = max(begin, max(s.frame_end for s in tr.strips))
    strip = tr.strips.new(action.name, int(np.ceil(begin)), action)
    strip.action_slot = slot or slot_for(action, obj)
    strip.blend_in, strip.blend_out = blend_in, blend_out
    return strip


def keyed_frames(action, slot) -> set[float]:
    """Every frame that has a key on any of ``slot``'s F-curves (for tests and reports)."""
    out: set[float] = set()
    for fc in fcurves(action, slot):
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        out.update(co[0::2].tolist())
    return out


def read_keys(fc: bpy.types.FCurve) -> tuple[np.ndarray, np.ndarray]:
    """``(frames (N,), values (N,))`` of an F-curve, in bulk."""
    co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    return co[0::2].astype(np.float64), co[1::2].astype(np.float64)


def scene_fps(scene) -> float:
    """Frames per second of ``scene`` (29.97 for 30000/1001)."""
    return scene.render.fps / scene.render.fps_base


__all__: Iterable[str] = [
    "new_action", "slot_for", "channelbag", "fcurves", "ensure_fcurve", "set_keys", "write_channels",
    "assign", "active", "push_to_nla", "keyed_frames", "read_keys", "scene_fps",
]
