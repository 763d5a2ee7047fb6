"""Baking an action slot: the recognised stretches of a take become NLA strips of the mapped Actions.

One strip per recognised stretch, alternating between two tracks so
neighbours can overlap for the cross-fade, with ``blend_in`` / ``blend_out``
in frames (docs/DESIGN.md#action-classifier).
"""

from __future__ import annotations

from typing import Sequence

import bpy
import numpy as np

from ..config import ActionBinding
from ..rig import anim
from .model import check_bindings, load_model
from .player import IDLE_TRACK, Stretch, recognise_take

BAKE_TRACKS = ("Kinect actions A", "Kinect actions B")


def bake_stretches(obj, stretches: Sequence[Stretch], bindings: Sequence[ActionBinding], *, fps: float,
                   frame_start: float, t0: float, idle_action: str = "", t_end: float | None = None) -> list:
    """Place one NLA strip per mapped stretch at the take's times; returns the strips.

    A stretch at ``start``–``end`` s lands on scene frames ``frame_start +
    (t − t0)·fps``, repeated (looping) or held to cover it, with the blends in
    frames. Neighbours alternate between two tracks so their blends overlap.
    The idle Action, when given, loops underneath from ``t0`` to ``t_end`` s.
    """
    by_label = {b.label: b for b in bindings}
    ad = obj.animation_data or obj.animation_data_create()
    ad.use_nla = True
    for name in (IDLE_TRACK, *BAKE_TRACKS):  # a re-bake replaces the previous one's tracks
        old = ad.nla_tracks.get(name)
        if old is not None:
            ad.nla_tracks.remove(old)
    strips = []
    if idle_action:
        idle = bpy.data.actions[idle_action]
        strip = anim.push_to_nla(obj, idle, anim.slot_for(idle, obj), track=IDLE_TRACK, start=frame_start)
        strip.extrapolation = "HOLD"
        if t_end is not None:
            i0, i1 = (float(x) for x in idle.frame_range)
            strip.repeat = max((t_end - t0) * fps / max(i1 - i0, 1e-6), 1.0)
        strips.append(strip)
    k = 0
    for s in stretches:
        b = by_label.get(s.label)
        if b is None:
            continue
        action = bpy.data.actions[b.action]
        a0, a1 = (float(x) for x in action.frame_range)
        begin = frame_start + (s.start - t0) * fps
        length = max((s.end - s.start) * fps + b.blend_out * fps, 1.0)
        track = BAKE_TRACKS[k % 2]
        strip = anim.push_to_nla(obj, action, anim.slot_for(action, obj), track=track, start=begin)
        strip.extrapolation = "NOTHING"
        if b.loop:
            strip.repeat = max(length / max(a1 - a0, 1e-6), 0.01)
        else:
            strip.frame_end = strip.frame_start + min(length, a1 - a0)
        strip.blend_in = min(b.blend_in * fps, (strip.frame_end - strip.frame_start) / 2)
        strip.blend_out = min(b.blend_out * fps, (strip.frame_end - strip.frame_start) / 2)
        strips.append(strip)
        k += 1
    return strips


def bake_action_slot(scene, obj, config, camera, take_times: np.ndarray, present: np.ndarray,
                     positions: np.ndarray, states: np.ndarray, *, offset_s: float = 0.0) -> list:
    """The bake of one action slot: recognise its body over the take, place the strips (see ``bake_stretches``)."""
    model = load_model(config.action_model)
    bindings = config.actions
    check_bindings(obj, model, bindings, config.idle_action)
    world, world_states = camera.apply(positions[present], states[present])
    stretches = recognise_take(model, take_times[present], world, world_states)
    return bake_stretches(obj, stretches, bindings, fps=anim.scene_fps(scene), frame_start=scene.frame_start,
                          t0=float(take_times[0]) - offset_s, idle_action=config.idle_action,
                          t_end=float(take_times[-1]) - offset_s)


__all__ = ["BAKE_TRACKS", "bake_stretches", "bake_action_slot"]
