"""Takes after capture: bake a take to one Action per armature, scrub it, browse, recover; hands-free recording.

Baking resamples the take's own timestamps onto the scene's frame rate
(``render.fps / render.fps_base``, so 29.97 works), shifted by the latency
offset, and writes every mapped bone's rotation and the root's location in
bulk through ``blender.anim`` (the Blender 4.5/5.0 difference lives there).
Which body drives which slot comes from the take's recorded slot bindings
(``meta``), or from the same ``SlotBinder`` rules when the take has none.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import bpy
import numpy as np

from ..core.ik import SEGMENTS, calibrate_lengths
from ..core.skeleton import HAND_LASSO, J, NOT_TRACKED, Take, canonical_from_joint_set
from ..core.slots import DEFAULT_RELEASE_AFTER, SlotBinder
from ..errors import ConfigError, FormatError, KinectRetargetError, NotImplementedYet, RigError
from ..io.krec import read_krec, write_krec
from . import anim
from . import capture_backends as backends
from .props import active_take

RECORDING_MARKER = ".recording"
"""Beside a take being recorded sits ``NAME.krec.recording``; one left behind marks a take a crash cut off."""

GAP_SECONDS = 0.25  # a body unseen for longer than this is held, not interpolated across


# ---------------------------------------------------------------- which body drives which slot


def slot_tracks(take: Take, n_slots: int, *, release_after: float = DEFAULT_RELEASE_AFTER):
    """Per slot: ``(present (F,) bool, positions (F, 25, 3), states (F, 25))`` canonical camera-space arrays.

    Uses the bindings recorded in the frames' ``meta["slots"]`` when the take has
    them (so a re-bake matches what was seen live), else re-runs the slot rules.
    """
    n = len(take.frames)
    present = np.zeros((n_slots, n), dtype=bool)
    positions = np.full((n_slots, n, 25, 3), np.nan)
    states = np.zeros((n_slots, n, 25), dtype=np.int8)
    from .session import lateral_position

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
    return [(present[s], positions[s], states[s]) for s in range(n_slots)]


# ---------------------------------------------------------------- resampling


def scene_fps(scene) -> float:
    """Frames per second of ``scene`` (29.97 for 30000/1001)."""
    return scene.render.fps / scene.render.fps_base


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


def blend_quaternions(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Normalised lerp of ``q (F, B, 4)`` between samples, shortest arc, then sign-continuous in time: ``(K, B, 4)``."""
    a, b = q[lo], q[hi]
    sign = np.where((a * b).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    out = a * (1 - alpha)[:, None, None] + b * sign * alpha[:, None, None]
    out /= np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12)
    return make_continuous(out)


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions ``(K, B, 4)`` so neighbours in time are in the same hemisphere (no q/−q jumps in keys)."""
    if len(q) < 2:
        return q
    dots = (q[1:] * q[:-1]).sum(-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q = q.copy()
    q[1:] *= flips[..., None]
    return q


# ---------------------------------------------------------------- key reduction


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


# ---------------------------------------------------------------- baking


@dataclass
class BakeOptions:
    """``latency_offset_s`` seconds added to take time; ``tolerance_deg`` for key reduction (None = off)."""

    latency_offset_s: float = 0.0
    push_nla: bool = False
    tolerance_deg: float | None = None
    mode: str = "fk"
    trim_start: float = 0.0
    trim_end: float = 0.0


def trimmed(take: Take, start: float, end: float) -> Take:
    """The take without its first ``start`` and last ``end`` seconds."""
    if not take.frames or (start <= 0 and end <= 0):
        return take
    t0, t1 = take.frames[0].t + max(start, 0.0), take.frames[-1].t - max(end, 0.0)
    frames = [f for f in take.frames if t0 - 1e-9 <= f.t <= t1 + 1e-9]
    if not frames:
        raise ConfigError(f"trimming {start:.2f} s and {end:.2f} s leaves nothing of the take; trim less")
    return Take(take.header, frames)


def compute_take(take: Take, slots, *, release_after: float = DEFAULT_RELEASE_AFTER, mode: str = "fk"):
    """Run every slot's pipeline over the whole take, batched over frames.

    ``slots``: ``session.SlotConfig`` per slot. ``mode``: ``"fk"``; ``"visual"``
    through the IK constraints, as plain FK (one depsgraph update per frame);
    ``"keep_ik"`` FK plus the IK targets' tracks. Returns, per slot, None (no
    body ever bound) or ``(driver, times (F,), present (F,), quats (N, B, 4),
    root (N, 3) or None, tracks {empty name: (N, 3)})`` with N the frames
    where the slot's body was seen.
    """
    from .session import camera_pose_for

    if not take.frames:
        raise FormatError("the take has no frames; nothing to bake")
    camera = camera_pose_for(take.header)
    tracks = slot_tracks(take, len(slots), release_after=release_after)
    times = np.array([f.t for f in take.frames])
    out = []
    for config, (present, positions, states) in zip(slots, tracks):
        if not present.any() or getattr(config, "mode", "pose") == "actions":  # action slots: bake_take places strips
            out.append(None)
            continue
        obj = bpy.data.objects.get(config.armature)
        if obj is None or obj.type != "ARMATURE":
            raise RigError(f"armature {config.armature!r} is not in this file; pick it again in the Kinect sidebar")
        driver = backends.make_driver(obj, config, take.header, camera)
        args = (times[present], positions[present], states[present])
        tracks = {}
        if mode == "visual":
            quats, root = backends.run_take_visual(obj, driver, config, *args)
        elif mode == "keep_ik":
            quats, root, tracks = backends.run_take_targets(obj, driver, config, *args)
        else:
            quats, root = backends.run_take(driver, *args)
        out.append((driver, times, present, quats, root, tracks))
    return out


def bake_take(scene, take: Take | str | os.PathLike, slots, options: BakeOptions | None = None,
              *, window_manager=None, strips_out: dict | None = None) -> dict[str, bpy.types.Action]:
    """Bake ``take`` onto each slot's armature: ``{armature name: Action}``.

    Every mapped bone gets ``rotation_quaternion`` keys (and the root bone
    ``location`` keys when root motion is on) on every scene frame the body
    was seen, in bulk. ``window_manager`` shows a progress bar when given.
    A slot in mode "actions" gets NLA strips of its mapped Actions at the
    times its actions were recognised instead (``actions_live.bake_action_slot``);
    they are listed in ``strips_out[armature name]`` when a dict is given.
    """
    options = options or BakeOptions()
    if options.mode not in ("fk", "visual", "keep_ik"):
        raise ConfigError(f"unknown bake mode {options.mode!r}; use 'fk', 'visual' or 'keep_ik'")
    if options.mode != "fk" and not backends.has_ik():
        raise NotImplementedYet(f"bake mode {options.mode!r} needs the IK module, which is not in this build")
    if not isinstance(take, Take):
        take_name = Path(take).stem
        take = read_krec(take)
    else:
        take_name = "take"
    take = trimmed(take, options.trim_start, options.trim_end)
    results = compute_take(take, slots, mode=options.mode)
    if any(getattr(c, "mode", "pose") == "actions" for c in slots):
        _bake_action_slots(scene, take, slots, options, strips_out if strips_out is not None else {})
    fps = scene_fps(scene)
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
            action = write_action(obj, f"{obj.name}|{take_name}", frames, backends.driver_bones(driver), q,
                                  driver.mapped_names, backends.driver_root_bone(driver), loc, options,
                                  backends.unit_scale(driver))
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
    from .actions_live import bake_action_slot
    from .session import camera_pose_for

    camera = camera_pose_for(take.header)
    times = np.array([f.t for f in take.frames])
    for config, (present, positions, states) in zip(slots, slot_tracks(take, len(slots))):
        if getattr(config, "mode", "pose") != "actions" or not present.any():
            continue
        obj = bpy.data.objects.get(config.armature)
        if obj is None or obj.type != "ARMATURE":
            raise RigError(f"armature {config.armature!r} is not in this file; pick it again in the Kinect sidebar")
        strips_out[obj.name] = bake_action_slot(scene, obj, config, camera, times, present, positions, states,
                                                offset_s=options.latency_offset_s)


def write_action(obj, name: str, frames: np.ndarray, bone_names: Sequence[str], quats: np.ndarray,
                 keyed: Sequence[str], root_bone: str | None, root_loc: np.ndarray | None, options: BakeOptions,
                 unit_scale: float = 1.0) -> bpy.types.Action:
    """A new Action on ``obj``: ``rotation_quaternion`` keys of the ``keyed`` bones, ``location`` of ``root_bone``.

    ``quats (K, B, 4)`` in ``bone_names`` order at scene ``frames (K,)``,
    ``root_loc (K, 3)`` armature units. With a tolerance, each bone keeps only
    the keys linear interpolation needs (an angle error ≈ 2·|Δq| radians).
    """
    action, slot = anim.new_action(name, obj)
    tol_q = None if options.tolerance_deg is None else math.radians(options.tolerance_deg) / 2.0
    index = {n: i for i, n in enumerate(bone_names)}
    for bone in keyed:
        b = index[bone]
        pbone = obj.pose.bones.get(bone)
        if pbone is None:
            raise RigError(f"bone {bone!r} is not in armature {obj.name!r}; re-detect the preset")
        pbone.rotation_mode = "QUATERNION"
        keep = slice(None) if tol_q is None else reduce_keys(frames, quats[:, b], tol_q)
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].rotation_quaternion'
        anim.write_channels(action, slot, frames[keep], {(path, c): quats[keep, b, c] for c in range(4)},
                            groups={path: bone})
    if root_bone is not None and root_loc is not None:
        tol_loc = None if options.tolerance_deg is None else options.tolerance_deg * 1e-3 / max(unit_scale, 1e-9)
        keep = slice(None) if tol_loc is None else reduce_keys(frames, root_loc, tol_loc)
        path = f'pose.bones["{bpy.utils.escape_identifier(root_bone)}"].location'
        anim.write_channels(action, slot, frames[keep], {(path, c): root_loc[keep, c] for c in range(3)},
                            groups={path: root_bone})
    anim.assign(obj, action, slot)
    if options.push_nla:
        anim.push_to_nla(obj, action, slot)
        obj.animation_data.action = None
    return action


def write_locations(obj, name: str, frames: np.ndarray, locations: np.ndarray) -> bpy.types.Action:
    """A new Action moving object ``obj`` through world ``locations (K, 3)`` at ``frames (K,)``."""
    action, slot = anim.new_action(name, obj)
    anim.write_channels(action, slot, frames, {("location", c): locations[:, c] for c in range(3)})
    anim.assign(obj, action, slot)
    return action


def bake_from_settings(context, path: Path, *, strips_out: dict | None = None) -> dict[str, bpy.types.Action]:
    """The Bake operator's work: the sidebar's slots and bake options applied to the take at ``path``."""
    from .session import SlotConfig

    settings = context.scene.kinect
    slots = [SlotConfig.from_props(s) for s in settings.slots]
    if not slots:
        raise ConfigError("no performers: add a performer slot with an armature before baking")
    entry = next((t for t in settings.takes if bpy.path.abspath(t.filepath) == str(path)), None)
    options = BakeOptions(latency_offset_s=settings.latency_offset_ms / 1000.0, push_nla=settings.bake_push_nla,
                          tolerance_deg=settings.bake_tolerance_deg if settings.bake_reduce else None,
                          mode=settings.bake_mode,
                          trim_start=entry.trim_start if entry else 0.0, trim_end=entry.trim_end if entry else 0.0)
    return bake_take(context.scene, path, slots, options, window_manager=context.window_manager,
                     strips_out=strips_out)


# ---------------------------------------------------------------- take browser, scrub, recovery


def add_take_to_browser(settings, path: str | os.PathLike) -> None:
    """List (or refresh) the take at ``path`` in the sidebar's take browser, and make it active."""
    path = Path(path)
    try:
        take = read_krec(path)
    except (KinectRetargetError, OSError) as e:
        raise FormatError(f"cannot list the take: {e}", path=path) from None
    entry = next((t for t in settings.takes if Path(bpy.path.abspath(t.filepath)) == path), None)
    if entry is None:
        entry = settings.takes.add()
        entry.name = path.stem
        entry.filepath = str(path)
    entry.frames = len(take.frames)
    entry.duration = take.frames[-1].t - take.frames[0].t if take.frames else 0.0
    entry.bodies = len(take.body_ids)
    settings.active_take = list(settings.takes).index(entry)


def rename_take(entry, new_name: str) -> Path:
    """Rename the take file of browser ``entry`` (a ``props.KinectTake``) to ``new_name`` + ``.krec``.

    The take stays in its folder and keeps the ``.krec`` extension (a ``.krec``
    typed in the name is not doubled); its ``NAME.truth.npz`` sidecar (SPEC §12)
    moves with it. Refused, with nothing changed, when the name is empty or holds a
    path separator, when a file of the new name exists, or while the take is being
    recorded. The entry's file path (blend-relative if it was) and name follow.
    Returns the new path.
    """
    stem = new_name.strip()
    if stem.lower().endswith(".krec"):
        stem = stem[: -len(".krec")].rstrip()
    if not stem or any(c in stem for c in "/\\:") or stem in (".", ".."):
        raise ConfigError(f"{new_name!r} cannot name a take file; use a plain name without / \\ or :")
    old = Path(bpy.path.abspath(entry.filepath))
    new = old.with_name(stem + ".krec")
    if new == old:
        return old
    if not old.is_file():
        raise FormatError("the take file is not there any more; refresh the take list", path=old)
    if Path(str(old) + RECORDING_MARKER).exists():
        raise ConfigError(f"{old.name} is being recorded (or was cut off by a crash: recover it first); "
                          "rename it afterwards")
    moves = [(old, new)]
    truth_old, truth_new = old.with_name(old.stem + ".truth.npz"), new.with_name(stem + ".truth.npz")
    if truth_old.is_file():
        moves.append((truth_old, truth_new))
    for _src, dst in moves:
        if dst.exists():
            raise ConfigError(f"{dst} already exists; pick another name (takes are never overwritten)")
    done = []
    try:
        for src, dst in moves:
            _move_without_overwriting(src, dst)
            done.append((src, dst))
    except OSError as e:
        for src, dst in reversed(done):
            os.replace(dst, src)
        raise ConfigError(f"cannot rename {old.name} to {new.name}: {e}") from None
    relative = entry.filepath.startswith("//")
    entry.filepath = bpy.path.relpath(str(new)) if relative else str(new)
    entry.name = stem
    return new


def _move_without_overwriting(src: Path, dst: Path) -> None:
    """``src`` → ``dst`` on the same volume; ``FileExistsError`` if ``dst`` appeared meanwhile."""
    try:
        os.link(src, dst)  # fails if dst exists: no window for an overwrite
    except FileExistsError:
        raise
    except OSError:  # no hard links here (FAT, some network shares): check, then rename
        if dst.exists():
            raise FileExistsError(f"{dst} exists") from None
        os.rename(src, dst)
        return
    os.unlink(src)


def active_take_path(settings) -> str | None:
    entry = active_take(settings)
    return None if entry is None else entry.filepath


def scan_take_folder(settings, folder: Path) -> int:
    """Add every ``.krec`` in ``folder`` to the take browser; returns how many are listed."""
    for path in sorted(Path(folder).glob("*.krec")):
        try:
            add_take_to_browser(settings, path)
        except FormatError:
            continue  # a file that is not a take is not listed; recover_take reports its problem
    return len(settings.takes)


def recover_takes(folder: Path, paths: Sequence[Path] | None = None) -> list[tuple[Path, int]]:
    """Rewrite takes a crash cut off so they end cleanly; returns ``(path, frames kept)`` for each.

    Without ``paths``: every take in ``folder`` whose ``.recording`` marker was
    left behind. The complete frames are kept, a truncated last line is dropped,
    and the file is replaced atomically.
    """
    import warnings

    if paths is None:
        paths = [Path(str(m)[: -len(RECORDING_MARKER)]) for m in Path(folder).glob("*.krec" + RECORDING_MARKER)]
    out = []
    for path in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            take = read_krec(path)
        write_krec(path, take)
        marker = Path(str(path) + RECORDING_MARKER)
        if marker.exists():
            marker.unlink()
        out.append((path, len(take.frames)))
    return out


_scrub_cache: dict = {}


def scrub_active_take(scene, time_s: float) -> None:
    """Pose every slot's armature from the active take at ``time_s`` seconds (after trim), without baking."""
    from .session import SlotConfig, active_session

    settings = scene.kinect
    path = active_take_path(settings)
    if not path or active_session() is not None:
        return  # live capture owns the rigs
    path = Path(bpy.path.abspath(path))
    if not path.is_file():
        return
    entry = active_take(settings)
    slots = [SlotConfig.from_props(s) for s in settings.slots if s.armature is not None]
    key = (str(path), path.stat().st_mtime, entry.trim_start, entry.trim_end,
           tuple((c.armature, c.preset, c.mirror, c.use_root) for c in slots))
    if _scrub_cache.get("key") != key:
        take = trimmed(read_krec(path), entry.trim_start, entry.trim_end)
        _scrub_cache.clear()
        _scrub_cache.update(key=key, results=compute_take(take, slots))
    for config, result in zip(slots, _scrub_cache["results"]):
        if result is None:
            continue
        driver, times, present, quats, root, _tracks = result
        shown = times[present]
        i = int(np.clip(np.searchsorted(shown, shown[0] + time_s), 0, len(shown) - 1))
        backends.write_pose_arrays(bpy.data.objects[config.armature], driver, quats[i],
                                   None if root is None else root[i])


# ---------------------------------------------------------------- calibration


def calibrate(scene, mode: str, session) -> int:
    """Calibrate every slot with a live body (``tpose``) or from the active take (``turn``); returns the count.

    T-pose: from the slot's recent history (``session.HISTORY_FRAMES``), the frontal shoulder and
    hip widths (they become the turning filter's ``d_max``), the pelvis height (σ) and the limb
    lengths of ``core.ik.SEGMENTS`` (median over the frames where both joints are tracked).
    Turn: the turning thresholds from the active take's width curve (two-threshold Otsu).
    """
    from ..core.turning import image_width, otsu_two_thresholds

    settings = scene.kinect
    shoulders = (J["ShoulderLeft"], J["ShoulderRight"])
    hips = (J["HipLeft"], J["HipRight"])
    done = 0
    if mode == "tpose":
        if session is None:
            raise ConfigError("start the capture and stand in a T-pose facing the sensor, then calibrate")
        for perf in session.performers:
            history = perf.history_arrays()
            if history is None or perf.index >= len(settings.slots):
                continue
            positions, states = history
            slot = settings.slots[perf.index]
            slot.shoulder_width = float(np.nanmedian([image_width(p, shoulders) for p in positions]))
            slot.hip_width = float(np.nanmedian([image_width(p, hips) for p in positions]))
            world = session.camera.apply(positions)
            slot.performer_hip_height = float(np.nanmedian(world[:, J["SpineBase"], 2]))
            lengths = calibrate_lengths(world, states)
            for name in SEGMENTS:  # a segment never tracked in the T-pose is left uncalibrated (0)
                setattr(slot, name, lengths.get(name, 0.0))
            done += 1
        if not done:
            raise ConfigError("nobody is in view: stand facing the sensor in a T-pose and calibrate again")
        return done
    path = active_take_path(settings)
    if not path:
        raise ConfigError("record a slow turn on the spot first (it becomes the active take), then calibrate")
    take = read_krec(bpy.path.abspath(path))
    for slot_index, (present, positions, _states) in enumerate(slot_tracks(take, len(settings.slots))):
        if not present.any():
            continue
        widths = np.array([image_width(p, shoulders) for p in positions[present]])
        low, high = otsu_two_thresholds(widths[np.isfinite(widths)])
        slot = settings.slots[slot_index]
        slot.turn_low, slot.turn_high = float(low), float(high)
        done += 1
    if not done:
        raise ConfigError(f"{path}: nobody in the take; record a turn with the performer in view")
    return done


# ---------------------------------------------------------------- hands-free and framing feedback


class GestureTrigger:
    """Fires once when a lasso hand (two fingers up) is held for ``hold_s`` seconds; re-arms on release."""

    def __init__(self, hold_s: float = 1.0):
        self.hold_s = float(hold_s)
        self._since: float | None = None
        self._fired = False

    def update(self, t: float, hands: tuple[int, int] | None) -> bool:
        lasso = hands is not None and HAND_LASSO in hands
        if not lasso:
            self._since, self._fired = None, False
            return False
        if self._since is None:
            self._since = t
        if not self._fired and t - self._since >= self.hold_s:
            self._fired = True
            return True
        return False


# Kinect v2 FrameEdges flags (Kinect for Windows SDK 2.0, Body::get_ClippedEdges).
EDGE_RIGHT, EDGE_LEFT, EDGE_TOP, EDGE_BOTTOM = 0x1, 0x2, 0x4, 0x8
TOO_NEAR_M, TOO_FAR_M = 1.0, 4.0  # the v2 sensor tracks bodies best between about 1 and 4 m


def framing_feedback(positions: np.ndarray, states: np.ndarray, *, clipped: int | None = None,
                     space: str = "kinect_camera") -> str | None:
    """A short hint for a performer badly placed in the frame, or None when all is well.

    ``positions (25, 3)`` canonical joints in the take's space (metres),
    ``states (25,)``, ``clipped`` the sensor's FrameEdges flags. Checks how
    many joints are lost, the clipped edges and, in camera space, the depth.
    """
    states = np.asarray(states)
    lost = int((states == NOT_TRACKED).sum())
    if lost > len(states) // 3:
        return f"out of frame: {lost} of {len(states)} joints lost — step into view"
    edges = clipped or 0
    for flag, text in ((EDGE_LEFT, "clipped at the left edge — step right"),
                       (EDGE_RIGHT, "clipped at the right edge — step left"),
                       (EDGE_TOP, "clipped at the top — step back"),
                       (EDGE_BOTTOM, "feet clipped — step back")):
        if edges & flag:
            return text
    if space != "kinect_camera":
        return None
    depth = float(np.asarray(positions)[J["SpineBase"], 2])
    if math.isfinite(depth) and depth < TOO_NEAR_M:
        return f"too near ({depth:.1f} m) — step back"
    if math.isfinite(depth) and depth > TOO_FAR_M:
        return f"too far ({depth:.1f} m) — come closer"
    return None
