"""Bake a take onto the slots' armatures: one Action per armature (docs/DESIGN.md#baking).

Baking resamples the take's own timestamps onto the scene's frame rate
(``render.fps / render.fps_base``, so 29.97 works), shifted by the latency
offset, and writes every mapped bone's rotation and the root's location in
bulk through the one keyer (``rig.pose.bake_fk``). Which body drives which
slot comes from the take's recorded slot bindings (``meta``), or from the same
``SlotBinder`` rules when the take has none (``core.takeplan.slot_tracks``).
The camera pose is the one policy of ``core.coords.camera_pose_for``.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ...core.coords import take_camera_pose
from ...core.quat import blend_quaternions
from ...core.skeleton import Take
from ...core.slots import DEFAULT_RELEASE_AFTER
from ...core.steps import drain
from ...core.takeplan import resample_plan, slot_tracks, trimmed
from ...errors import ConfigError, FormatError, RigError
from ...io.krec import read_krec
from ..actions.bake import bake_action_slot
from ..config import BakeOptions
from ..rig import anim
from ..rig import driver as backends
from ..rig.ik import BATCH_FRAMES
from ..rig.pose import bake_fk


def compute_take(take: Take, slots, *, release_after: float = DEFAULT_RELEASE_AFTER, mode: str = "fk"):
    """``compute_take_steps`` run to its end."""
    return drain(compute_take_steps(take, slots, release_after=release_after, mode=mode))


def compute_take_steps(take: Take, slots, *, release_after: float = DEFAULT_RELEASE_AFTER, mode: str = "fk",
                       chunk: int = BATCH_FRAMES):
    """Run every slot's pipeline over the whole take, batched over frames.

    ``slots``: ``config.SlotConfig`` per slot. ``mode``: ``"fk"``; ``"visual"``
    through the IK constraints, as plain FK (one depsgraph update per frame);
    ``"keep_ik"`` FK plus the IK targets' tracks. Returns, per slot, None (no
    body ever bound) or ``(driver, times (F,), present (F,), quats (N, B, 4),
    root (N, 3) or None, tracks {empty name: (N, 3)})`` with N the frames
    where the slot's body was seen.

    A generator: the frame-by-frame Blender work (visual: the depsgraph updates; a rig with
    constraints: the evaluated writes) goes ``chunk`` frames per step, each step yielding
    ``(frames done, frames)`` of the slot at hand; "keep_ik" is one step.
    """
    if not take.frames:
        raise FormatError("the take has no frames; nothing to bake")
    camera = take_camera_pose(take)  # the one camera policy: floor, sensor height, else the feet
    tracks = slot_tracks(take, len(slots), release_after=release_after, faces=True)
    times = np.array([f.t for f in take.frames])
    out = []
    for config, (present, positions, states, face) in zip(slots, tracks):
        if not present.any() or getattr(config, "mode", "pose") == "actions":  # action slots: bake_take places strips
            out.append(None)
            continue
        obj = bpy.data.objects.get(config.armature)
        if obj is None or obj.type != "ARMATURE":
            raise RigError(f"armature {config.armature!r} is not in this file; pick it again in the Kinect sidebar")
        driver = backends.make_driver(obj, config, take.header, camera)
        args = (times[present], positions[present], states[present])
        face_yaw = None if face is None else face[present]
        tracks = {}
        if mode == "visual":
            quats, root = yield from backends.run_take_visual_steps(obj, driver, config, *args, chunk=chunk,
                                                                    face_yaw=face_yaw)
        elif mode == "keep_ik":
            quats, root, tracks = backends.run_take_targets(obj, driver, config, *args, face_yaw=face_yaw)
        else:
            quats, root = yield from backends.run_take_steps(driver, *args, chunk=chunk, face_yaw=face_yaw)
        out.append((driver, times, present, quats, root, tracks))
    return out


def bake_take(scene, take: Take | str | os.PathLike, slots, options: BakeOptions | None = None,
              *, window_manager=None, strips_out: dict | None = None) -> dict[str, bpy.types.Action]:
    """``bake_take_steps`` run to its end: ``{armature name: Action}``."""
    return drain(bake_take_steps(scene, take, slots, options, window_manager=window_manager, strips_out=strips_out))


def bake_take_steps(scene, take: Take | str | os.PathLike, slots, options: BakeOptions | None = None,
                    *, window_manager=None, strips_out: dict | None = None, chunk: int = BATCH_FRAMES):
    """Bake ``take`` onto each slot's armature: ``{armature name: Action}``.

    Every mapped bone gets ``rotation_quaternion`` keys (and the root bone
    ``location`` keys when root motion is on) on every scene frame the body
    was seen, in bulk. ``window_manager`` shows a progress bar when given.
    A slot in mode "actions" gets NLA strips of its mapped Actions at the
    times its actions were recognised instead (``actions.bake.bake_action_slot``);
    they are listed in ``strips_out[armature name]`` when a dict is given.

    A generator returning that dict: it yields ``(frames done, frames)`` after each ``chunk``
    frames of frame-by-frame Blender work (``compute_take_steps``; the keys are written in bulk),
    so a modal job (Check Installation) never blocks for the whole bake.
    """
    options = options or BakeOptions()
    if options.mode not in ("fk", "visual", "keep_ik"):
        raise ConfigError(f"unknown bake mode {options.mode!r}; use 'fk', 'visual' or 'keep_ik'")
    if not isinstance(take, Take):
        take_name = Path(take).stem
        take = read_krec(take)
    else:
        take_name = "take"
    take = trimmed(take, options.trim_start, options.trim_end)
    results = yield from compute_take_steps(take, slots, mode=options.mode, chunk=chunk)
    if any(getattr(c, "mode", "pose") == "actions" for c in slots):
        _bake_action_slots(scene, take, slots, options, strips_out if strips_out is not None else {})
    fps = anim.scene_fps(scene)
    wm = window_manager
    if wm is not None:
        wm.progress_begin(0, max(1, len(results)))
    actions: dict[str, bpy.types.Action] = {}
    try:
        for k, (config, result) in enumerate(zip(slots, results)):
            if result is None:
                continue
            driver, times, present, quats, root, tracks = result
            frames, lo, hi, alpha = resample_plan(times, present, fps=fps, frame_start=scene.frame_start,
                                                  offset_s=options.latency_offset_s, t0=times[0])
            # lo/hi index the full take; quats/root only its present frames.
            rank = np.cumsum(present) - 1
            lo, hi = rank[lo], rank[hi]
            q = blend_quaternions(quats, lo, hi, alpha)
            loc = None if root is None else root[lo] * (1 - alpha)[:, None] + root[hi] * alpha[:, None]
            obj = bpy.data.objects[config.armature]
            action = write_action(obj, f"{obj.name}|{take_name}", frames, driver.bone_names, q,
                                  driver.mapped_names, driver.root_bone, loc, options, driver.unit_scale)
            actions[obj.name] = action
            for empty_name, track in tracks.items():
                empty = bpy.data.objects[empty_name]
                located = track[lo] * (1 - alpha)[:, None] + track[hi] * alpha[:, None]
                actions[empty.name] = write_locations(empty, f"{empty.name}|{take_name}", frames, located)
            if wm is not None:
                wm.progress_update(k + 1)
    finally:
        if wm is not None:
            wm.progress_end()
    return actions


def _bake_action_slots(scene, take: Take, slots, options: BakeOptions, strips_out: dict) -> None:
    camera = take_camera_pose(take)
    times = np.array([f.t for f in take.frames])
    for config, (present, positions, states) in zip(slots, slot_tracks(take, len(slots))):
        if getattr(config, "mode", "pose") != "actions" or not present.any():
            continue
        obj = bpy.data.objects.get(config.armature)
        if obj is None or obj.type != "ARMATURE":
            raise RigError(f"armature {config.armature!r} is not in this file; pick it again in the Kinect sidebar")
        strips_out[obj.name] = bake_action_slot(scene, obj, config, camera, times, present, positions, states,
                                                offset_s=options.latency_offset_s)


def write_action(obj, name: str, frames: np.ndarray, bone_names, quats: np.ndarray, keyed, root_bone: str | None,
                 root_loc: np.ndarray | None, options: BakeOptions, unit_scale: float = 1.0) -> bpy.types.Action:
    """A new Action on ``obj`` through the one keyer (``rig.pose.bake_fk``), pushed to the NLA when asked."""
    action = bake_fk(obj, frames, quats, root_loc, bone_names, bones=keyed, root_bone=root_bone, action_name=name,
                     tolerance_deg=options.tolerance_deg, unit_scale=unit_scale)
    if options.push_nla:
        slot = anim.active(obj)[1]
        anim.push_to_nla(obj, action, slot)
        obj.animation_data.action = None
    return action


def write_locations(obj, name: str, frames: np.ndarray, locations: np.ndarray) -> bpy.types.Action:
    """A new Action moving object ``obj`` through world ``locations (K, 3)`` at ``frames (K,)``."""
    action, slot = anim.new_action(name, obj)
    anim.write_channels(action, slot, frames, {("location", c): locations[:, c] for c in range(3)})
    anim.assign(obj, action, slot)
    return action


__all__ = ["compute_take", "compute_take_steps", "bake_take", "bake_take_steps", "write_action", "write_locations"]
