"""Action-driven rigs live (docs/DESIGN.md#action-classifier): a recognised action plays its mapped Action through the NLA.

A performer slot in mode ``"actions"`` is not posed joint by joint: its
``ActionRecognizer`` is fed the slot's world body every frame, and the label
it reports picks one of the rig's stored Actions. Live, each mapped Action
sits on its own NLA track (one strip, ``use_animated_influence`` and
``use_animated_time`` on, their control F-curves muted), and every tick sets
each strip's influence (the cross-fade: ``blend_in`` / ``blend_out`` seconds)
and its strip time (looping while the label lasts). Nothing depends on the
scene's current frame, so the timeline stays where the user left it. While
no action is recognised the rig waits: at rest, or playing the idle Action.

Baking an action slot places the strips at the take's times instead
(``actions.bake``); teaching a label lives in ``actions.teach``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import bpy
import numpy as np

from ...core.actions import ActionModel, ActionRecognizer
from ..config import ActionBinding
from ..rig import anim
from ..rig.pose import reset_to_rest
from .model import check_bindings

LIVE_TRACK_PREFIX = "Kinect action: "
IDLE_TRACK = "Kinect idle"


# ---------------------------------------------------------------- cross-fade timing (pure)


@dataclass
class Stretch:
    """One recognised stretch of a label: ``start`` s, ``end`` s (None while it lasts)."""

    label: str
    start: float
    end: float | None = None


def stretch_weight(stretch: Stretch, now: float, blend_in: float, blend_out: float) -> float:
    """Influence 0–1 of a stretch at ``now`` seconds: ramps up over ``blend_in``, down over ``blend_out``."""
    up = 1.0 if blend_in <= 0 else min(max((now - stretch.start) / blend_in, 0.0), 1.0)
    if stretch.end is None:
        return up
    down = 0.0 if blend_out <= 0 else 1.0 - min(max((now - stretch.end) / blend_out, 0.0), 1.0)
    return up * down if now >= stretch.end else up


def action_local_frame(action, elapsed_s: float, fps: float, loop: bool) -> float:
    """The Action's own frame ``elapsed_s`` seconds after it started (wrapped when looping, else held at the end)."""
    a0, a1 = (float(x) for x in action.frame_range)
    length = max(a1 - a0, 1e-6)
    offset = max(elapsed_s, 0.0) * fps
    return a0 + (math.fmod(offset, length) if loop else min(offset, length))


# ---------------------------------------------------------------- live NLA player


class _LiveStrip:
    """One NLA track with one strip whose influence and time the player sets each tick."""

    def __init__(self, obj, action, track: str):
        self.action = action
        self.strip = anim.push_to_nla(obj, action, anim.slot_for(action, obj), track=track,
                                      start=float(action.frame_range[0]))
        self.track = track
        self.strip.extrapolation = "HOLD"  # the only strip of its track: it may evaluate at any scene frame
        self.strip.use_animated_influence = True
        self.strip.use_animated_time = True
        for fc in self.strip.fcurves:  # the values we set each tick win over the control curves
            fc.mute = True
        self.set(0.0, float(action.frame_range[0]))

    def set(self, influence: float, frame: float) -> None:
        self.strip.influence = float(influence)
        self.strip.strip_time = float(frame)


class ActionRigPlayer:
    """One action-driven slot live: recognise from the world body, cross-fade the mapped Actions.

    ``feed(t, positions (25, 3) world metres, states (25,))`` once per received
    frame; ``update()`` once per tick writes the strips. ``label`` and
    ``confidence`` are what the sidebar shows; ``stretches`` every label seen.
    """

    def __init__(self, obj, model: ActionModel, bindings: Sequence[ActionBinding], *, idle_action: str = "",
                 fps: float = 30.0):
        check_bindings(obj, model, bindings, idle_action)
        self.object_name = obj.name
        self.model = model
        self.recognizer = ActionRecognizer(model)
        self.bindings = {b.label: b for b in bindings}
        self.fps = fps
        self.stretches: list[Stretch] = []
        self.now: float | None = None
        self._started_at: float | None = None
        ad = obj.animation_data or obj.animation_data_create()
        ad.use_nla = True
        reset_to_rest(obj)  # channels no Action keys stay at rest, not at the last live pose
        self.idle = _LiveStrip(obj, bpy.data.actions[idle_action], IDLE_TRACK) if idle_action else None
        self.strips = {b.label: _LiveStrip(obj, bpy.data.actions[b.action], LIVE_TRACK_PREFIX + b.label)
                       for b in bindings}

    @property
    def label(self) -> str | None:
        return self.recognizer.label

    @property
    def confidence(self) -> float:
        return self.recognizer.confidence

    @property
    def playing(self) -> str | None:
        """The label whose Action is playing now (None: the rig waits)."""
        s = self.stretches[-1] if self.stretches else None
        return s.label if s is not None and s.end is None and s.label in self.bindings else None

    def feed(self, t: float, positions: np.ndarray, states: np.ndarray | None = None) -> str | None:
        if self._started_at is None:
            self._started_at = t
        before = self.recognizer.label
        label = self.recognizer.push(t, positions, states)
        if label != before:
            if self.stretches and self.stretches[-1].end is None:
                self.stretches[-1].end = t
            if label is not None:
                self.stretches.append(Stretch(label, t))
        self.now = t
        return label

    def weights(self, now: float) -> dict[str, tuple[float, float]]:
        """``{label: (influence, seconds since its newest stretch started)}`` at ``now``."""
        out: dict[str, tuple[float, float]] = {}
        for s in reversed(self.stretches):
            b = self.bindings.get(s.label)
            if b is None or s.label in out:
                continue
            w = stretch_weight(s, now, b.blend_in, b.blend_out)
            out[s.label] = (w, now - s.start)
        return out

    def update(self) -> None:
        """Write every strip's influence and time for the newest fed frame, and tag the rig for evaluation."""
        obj = bpy.data.objects.get(self.object_name)
        if obj is None or self.now is None:
            return
        weights = self.weights(self.now)
        for label, live in self.strips.items():
            w, elapsed = weights.get(label, (0.0, 0.0))
            live.set(w, action_local_frame(live.action, elapsed, self.fps, self.bindings[label].loop))
        if self.idle is not None:
            since = self.now - (self._started_at if self._started_at is not None else self.now)
            self.idle.set(1.0, action_local_frame(self.idle.action, since, self.fps, True))
        obj.update_tag(refresh={"TIME"})

    def status(self) -> str:
        if self.label is None:
            return "waiting (no known action)"
        mapped = "" if self.label in self.bindings else " — not mapped to an Action"
        return f"{self.label} ({self.confidence:.2f}){mapped}"

    def close(self) -> None:
        """Remove the live tracks (the rig's own NLA tracks are left alone)."""
        obj = bpy.data.objects.get(self.object_name)
        if obj is None or obj.animation_data is None:
            return
        tracks = obj.animation_data.nla_tracks
        for name in [IDLE_TRACK, *(LIVE_TRACK_PREFIX + label for label in self.strips)]:
            track = tracks.get(name)
            if track is not None:
                tracks.remove(track)


# ---------------------------------------------------------------- a whole take


def recognise_take(model: ActionModel, times: np.ndarray, positions: np.ndarray,
                   states: np.ndarray | None = None) -> list[Stretch]:
    """Every recognised stretch of world ``positions (F, 25, 3)`` at ``times (F,)`` s, as live would see it."""
    recognizer = ActionRecognizer(model)
    stretches: list[Stretch] = []
    for k in range(len(times)):
        before = recognizer.label
        label = recognizer.push(float(times[k]), positions[k], None if states is None else states[k])
        if label != before:
            if stretches and stretches[-1].end is None:
                stretches[-1].end = float(times[k])
            if label is not None:
                stretches.append(Stretch(label, float(times[k])))
    if stretches and stretches[-1].end is None:
        stretches[-1].end = float(times[-1])
    return stretches


__all__ = ["Stretch", "stretch_weight", "action_local_frame", "ActionRigPlayer", "recognise_take",
           "LIVE_TRACK_PREFIX", "IDLE_TRACK"]
