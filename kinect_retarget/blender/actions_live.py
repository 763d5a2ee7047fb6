"""Action-driven rigs (SPEC §10, issue 9): a recognised action plays its mapped Action through the NLA.

A performer slot in mode ``"actions"`` is not posed joint by joint: its
``ActionRecognizer`` is fed the slot's world body every frame, and the label
it reports picks one of the rig's stored Actions. Live, each mapped Action
sits on its own NLA track (one strip, ``use_animated_influence`` and
``use_animated_time`` on, their control F-curves muted), and every tick sets
each strip's influence (the cross-fade: ``blend_in`` / ``blend_out`` seconds)
and its strip time (looping while the label lasts). Nothing depends on the
scene's current frame, so the timeline stays where the user left it. While
no action is recognised the rig waits: at rest, or playing the idle Action.

Baking an action slot places the strips at the take's times instead: one
strip per recognised stretch, alternating between two tracks so neighbours
can overlap for the cross-fade, with ``blend_in`` / ``blend_out`` in frames.

Teaching: ``teach_entry`` adds a labelled take to the user's manifest and
``train_model`` retrains a model from it (plus, optionally, the bundled
manifest) — the same manifest interchange as ``classify train``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import bpy
import numpy as np

from ..core.actions import ActionModel, ActionRecognizer, WindowConfig
from ..errors import ConfigError, KinectRetargetError, ModelError, RigError
from . import anim

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "actions_default.npz"
BUNDLED_MANIFEST = Path(__file__).resolve().parents[2] / "samples" / "actions" / "manifest.json"
LIVE_TRACK_PREFIX = "Kinect action: "
IDLE_TRACK = "Kinect idle"
BAKE_TRACKS = ("Kinect actions A", "Kinect actions B")
TEACH_MANIFEST = "manifest.json"


@dataclass(frozen=True)
class ActionBinding:
    """One label → Action of the rig; ``blend_in``/``blend_out`` in seconds, ``loop`` while the label lasts."""

    label: str
    action: str
    loop: bool = True
    blend_in: float = 0.3
    blend_out: float = 0.3


def bindings_from_props(items) -> tuple[ActionBinding, ...]:
    """From a slot's ``action_map`` collection (``props.KinectActionMap`` items); empty rows are skipped."""
    out = []
    for item in items:
        if not item.label or item.action is None:
            continue
        out.append(ActionBinding(item.label, item.action.name, item.loop, item.blend_in, item.blend_out))
    return tuple(out)


def load_model(path: str | Path | None) -> ActionModel:
    """The slot's model: ``path`` (a ``.npz`` of ``classify train``), or the bundled one when empty."""
    path = Path(bpy.path.abspath(str(path))) if path else DEFAULT_MODEL
    if not path.is_file():
        raise ConfigError(f"action model {path} not found; pick a model file or leave it empty for the bundled one")
    return ActionModel.load(path)


@lru_cache(maxsize=1)
def bundled_labels() -> tuple[str, ...]:
    """The labels the bundled model knows (empty, with a console note, when it cannot be read)."""
    try:
        return tuple(str(c) for c in ActionModel.load(DEFAULT_MODEL).classes)
    except (KinectRetargetError, OSError) as e:  # a search field cannot report: say it once on the console
        print(f"Kinect Retarget: cannot read the bundled action model: {e}")
        return ()


def check_bindings(obj, model: ActionModel, bindings: Sequence[ActionBinding], idle: str = "") -> None:
    """``ConfigError``/``RigError`` naming the row when a label is not in the model or an Action is missing."""
    known = {str(c) for c in model.classes}
    for b in bindings:
        if b.label not in known:
            raise ConfigError(f"{obj.name}: action label {b.label!r} is not one the model knows "
                              f"({', '.join(sorted(known))}); pick one of those or retrain with it")
        if bpy.data.actions.get(b.action) is None:
            raise RigError(f"{obj.name}: Action {b.action!r} mapped to {b.label!r} is not in this file")
    if idle and bpy.data.actions.get(idle) is None:
        raise RigError(f"{obj.name}: idle Action {idle!r} is not in this file")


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
        from . import capture_backends as backends

        backends.reset_to_rest(obj)  # channels no Action keys stay at rest, not at the last live pose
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


# ---------------------------------------------------------------- bake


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
    from .takebake import scene_fps

    model = load_model(config.action_model)
    bindings = config.actions
    check_bindings(obj, model, bindings, config.idle_action)
    world, world_states = camera.apply(positions[present], states[present])
    stretches = recognise_take(model, take_times[present], world, world_states)
    return bake_stretches(obj, stretches, bindings, fps=scene_fps(scene), frame_start=scene.frame_start,
                          t0=float(take_times[0]) - offset_s, idle_action=config.idle_action,
                          t_end=float(take_times[-1]) - offset_s)


# ---------------------------------------------------------------- teaching


def check_label(label: str) -> str:
    """``ConfigError`` unless ``label`` is a usable action name (letters, digits, ``_``, ``-``)."""
    if not label or not label.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"action label {label!r}: use letters, digits, '_' or '-' (for example 'wave')")
    return label


def teach_entry(manifest: Path, take: Path, label: str, *, subject: str = "user", start: float | None = None,
                end: float | None = None) -> list[dict]:
    """Append ``{"file", "label", "subject"[, "start", "end"]}`` for ``take`` to the user's manifest (created)."""
    check_label(label)
    manifest = Path(manifest)
    entries = []
    if manifest.is_file():
        try:
            entries = json.loads(manifest.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ConfigError(f"{manifest} is not a JSON manifest ({e}); fix or delete it") from None
        if not isinstance(entries, list):
            raise ConfigError(f"{manifest} is not a manifest list; fix or delete it")
    try:
        rel = Path(take).resolve().relative_to(manifest.parent.resolve()).as_posix()
    except ValueError:
        rel = str(Path(take).resolve())
    entry = {"file": rel, "label": label, "subject": subject}
    if start is not None:
        entry["start"] = float(start)
    if end is not None:
        entry["end"] = float(end)
    entries.append(entry)
    manifest.parent.mkdir(parents=True, exist_ok=True)
    tmp = manifest.with_name(manifest.name + ".part")
    tmp.write_text(json.dumps(entries, indent=1), encoding="utf-8")
    tmp.replace(manifest)
    return entries


def train_model(manifest: Path, out: Path, *, include_bundled: bool = True,
                config: WindowConfig = WindowConfig()) -> ActionModel:
    """Train from the user's manifest (plus the bundled one when asked and present) and save it to ``out``."""
    from ..core.actions import train
    from ..io.manifest import build_dataset, read_manifest

    entries = read_manifest(manifest)
    if include_bundled and BUNDLED_MANIFEST.is_file():
        entries = entries + read_manifest(BUNDLED_MANIFEST)
    ds = build_dataset(entries, config)
    if len(set(ds.labels.tolist())) < 2:
        raise ModelError(f"{manifest}: training needs at least two different actions; record another label "
                         "or include the bundled samples")
    model = train(ds.features, ds.labels, config=config,
                  meta={"trained_from": str(manifest), "bundled": bool(include_bundled)})
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    return model


__all__ = ["ActionBinding", "bundled_labels", "bindings_from_props", "load_model", "check_bindings", "Stretch", "stretch_weight",
           "action_local_frame", "ActionRigPlayer", "recognise_take", "bake_stretches", "bake_action_slot",
           "check_label", "teach_entry", "train_model", "DEFAULT_MODEL", "BUNDLED_MANIFEST"]
