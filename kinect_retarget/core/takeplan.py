"""Planning a bake from a take, numpy only: which body drives which slot, which scene frames get keys.

docs/FORMATS.md#slot-bindings-in-a-take says how the bindings are recorded;
docs/DESIGN.md#baking says how take time maps onto scene frames and how keys are reduced.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .skeleton import Take, TakeHeader, canonical_from_joint_set
from .slots import DEFAULT_RELEASE_AFTER, SlotBinder

GAP_SECONDS = 0.25  # a body unseen for longer than this is held, not interpolated across


def lateral_position(body, header: TakeHeader) -> float:
    """The body's left-to-right position (world +X, metres): the mean of its joints."""
    p = np.asarray(body.positions)
    ok = np.isfinite(p).all(axis=1)
    if not ok.any():
        return 0.0
    x = float(p[ok, 0].mean())
    return x if header.space == "blender_world" else -x  # camera +x is the viewer's left


def slot_tracks(take: Take, n_slots: int, *, release_after: float = DEFAULT_RELEASE_AFTER, faces: bool = False):
    """Per slot: ``(present (F,) bool, positions (F, 25, 3), states (F, 25))`` canonical camera-space arrays;
    with ``faces=True`` a fourth, ``face_yaw (F,)`` degrees (NaN where none), or None when the slot's bodies
    never have one (``Body.face_yaw``).

    Uses the bindings recorded in the frames' ``meta["slots"]`` when the take has
    them (so a re-bake matches what was seen live), else re-runs the slot rules.
    """
    n = len(take.frames)
    present = np.zeros((n_slots, n), dtype=bool)
    positions = np.full((n_slots, n, 25, 3), np.nan)
    states = np.zeros((n_slots, n, 25), dtype=np.int8)
    face = np.full((n_slots, n), np.nan)
    recorded = any(f.meta and isinstance(f.meta.get("slots"), dict) for f in take.frames)
    binder = SlotBinder(n_slots, release_after=release_after)
    bindings: dict[int, str] = {}
    js = take.header.joint_set
    for i, frame in enumerate(take.frames):
        by_id = {b.id: b for b in frame.bodies}
        if recorded:
            if frame.meta and isinstance(frame.meta.get("slots"), dict):
                bindings = {int(k): str(v) for k, v in frame.meta["slots"].items() if str(k).isdigit()}
            live = {s: b for s, b in bindings.items() if b in by_id and s < n_slots}
        else:
            live = binder.update(frame.t, [(b.id, lateral_position(b, take.header)) for b in frame.bodies]).live
        for slot, body_id in live.items():
            body = by_id[body_id]
            positions[slot, i], states[slot, i] = canonical_from_joint_set(body.positions, body.states, js)
            present[slot, i] = True
            if body.face_yaw is not None:
                face[slot, i] = body.face_yaw
    if faces:
        return [(present[s], positions[s], states[s], None if np.isnan(face[s]).all() else face[s])
                for s in range(n_slots)]
    return [(present[s], positions[s], states[s]) for s in range(n_slots)]


def resample_plan(times: np.ndarray, present: np.ndarray, *, fps: float, frame_start: float,
                  offset_s: float = 0.0, t0: float | None = None):
    """Which scene frames to key and where each samples the take.

    ``times (F,)`` take seconds, ``present (F,)`` where the body was seen.
    Scene frame ``frame_start + (t − t0 + offset_s)·fps`` shows take time ``t``;
    every integer frame between the first and the last sighting is keyed.
    Returns ``(frames (K,), lo (K,), hi (K,), alpha (K,))``: each key blends
    sample ``lo`` and ``hi`` (indices into ``times``) by ``alpha``; across a gap
    longer than ``GAP_SECONDS`` the last pose is held.
    """
    idx = np.flatnonzero(present)
    if len(idx) == 0:
        return np.empty(0), np.empty(0, np.intp), np.empty(0, np.intp), np.empty(0)
    if not math.isfinite(fps) or fps <= 0:
        raise ConfigError(f"the scene's frame rate must be positive, got {fps}")
    t0 = float(times[0]) if t0 is None else t0
    ts = times[idx]
    first = frame_start + (ts[0] - t0 + offset_s) * fps
    last = frame_start + (ts[-1] - t0 + offset_s) * fps
    frames = np.arange(math.ceil(first - 1e-6), math.floor(last + 1e-6) + 1, dtype=np.float64)
    sample_t = (frames - frame_start) / fps - offset_s + t0
    k = np.clip(np.searchsorted(ts, sample_t, side="right") - 1, 0, len(ts) - 1)
    k1 = np.minimum(k + 1, len(ts) - 1)
    span = ts[k1] - ts[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = np.where(span > 0, (sample_t - ts[k]) / span, 0.0)
    alpha = np.clip(alpha, 0.0, 1.0)
    alpha[span > GAP_SECONDS] = 0.0  # hold across a gap
    return frames, idx[k], idx[k1], alpha


def reduce_keys(frames: np.ndarray, values: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the keys to keep so linear interpolation stays within ``tolerance`` of ``values``.

    ``values (K, C)``: the C channels of one bone share their keys; the error
    is the Euclidean norm over the channels. Ramer–Douglas–Peucker, iterative.
    """
    n = len(frames)
    if n <= 2 or tolerance <= 0:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        t = (frames[i + 1:j] - frames[i]) / (frames[j] - frames[i])
        line = values[i] + t[:, None] * (values[j] - values[i])
        err = np.linalg.norm(values[i + 1:j] - line, axis=1)
        m = int(np.argmax(err))
        if err[m] > tolerance:
            k = i + 1 + m
            keep[k] = True
            stack.extend(((i, k), (k, j)))
    return np.flatnonzero(keep)


def trimmed(take: Take, start: float, end: float) -> Take:
    """The take without its first ``start`` and last ``end`` seconds."""
    if not take.frames or (start <= 0 and end <= 0):
        return take
    t0, t1 = take.frames[0].t + max(start, 0.0), take.frames[-1].t - max(end, 0.0)
    frames = [f for f in take.frames if t0 - 1e-9 <= f.t <= t1 + 1e-9]
    if not frames:
        raise ConfigError(f"trimming {start:.2f} s and {end:.2f} s leaves nothing of the take; trim less")
    return Take(take.header, frames)


__all__ = ["GAP_SECONDS", "lateral_position", "slot_tracks", "resample_plan", "reduce_keys", "trimmed"]
