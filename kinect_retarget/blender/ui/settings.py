"""The sidebar's settings turned into work: the only code that reads ``scene.kinect``.

Operators, panels and the overlay get the settings through ``kinect_settings``
and hand plain values (``config``) to the floors below: a capture session, a
bake, a calibration, the take browser and the scrubber.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ...core.ik import SEGMENTS, calibrate_lengths
from ...core.skeleton import J
from ...core.slots import MAX_SLOTS
from ...core.takeplan import slot_tracks, trimmed
from ...core.turning import image_width, otsu_two_thresholds
from ...errors import ConfigError, FormatError, KinectRetargetError
from ...io.krec import read_krec, recording_marker
from ...reader.protocol import TOKEN_ENV
from ..capture.extensions import live_session
from ..capture.session import CaptureSession, active_session
from ..config import CALIBRATION_KEYS, ActionBinding, BakeOptions, CoachConfig, SlotConfig
from ..rig import driver as backends
from ..takes.bake import bake_take, compute_take


def kinect_settings(scene):
    """The scene's ``ui.props.KinectSettings`` (None for a scene without them, e.g. while unregistered)."""
    return getattr(scene, "kinect", None) if scene is not None else None


def active_index(collection, index: int) -> int | None:
    """A UI list's active ``index`` clamped to the collection (a removal can leave it past the end); None if empty."""
    return min(index, len(collection) - 1) if len(collection) else None


def active_slot(settings):
    """The performer slot selected in the sidebar's list, or None when there is none."""
    i = active_index(settings.slots, settings.active_slot)
    return None if i is None else settings.slots[i]


def active_take(settings):
    """The take selected in the take browser, or None when there is none."""
    i = active_index(settings.takes, settings.active_take)
    return None if i is None else settings.takes[i]


def ensure_slots(settings, count: int = 1) -> None:
    """At least ``count`` performer slots (at most six)."""
    while len(settings.slots) < min(count, MAX_SLOTS):
        settings.slots.add()


# ---------------------------------------------------------------- plain values from the sidebar


def bindings_from_props(items) -> tuple[ActionBinding, ...]:
    """From a slot's ``action_map`` collection (``ui.props.KinectActionMap`` items); empty rows are skipped."""
    out = []
    for item in items:
        if not item.label or item.action is None:
            continue
        out.append(ActionBinding(item.label, item.action.name, item.loop, item.blend_in, item.blend_out))
    return tuple(out)


def slot_config(slot) -> SlotConfig:
    """``config.SlotConfig`` from a ``ui.props.KinectSlot``; ``ConfigError`` naming the slot when it has no armature."""
    if slot.armature is None:
        raise ConfigError("a performer slot has no armature; pick one in the Kinect sidebar or remove the slot")
    calib = {k: getattr(slot, k) for k in CALIBRATION_KEYS if getattr(slot, k) > 0}
    kw = {k: getattr(slot, k) for k in SlotConfig.__dataclass_fields__
          if k not in ("armature", "calibration", "actions", "idle_action")}
    return SlotConfig(armature=slot.armature.name, calibration=calib, actions=bindings_from_props(slot.action_map),
                      idle_action=slot.idle_action.name if slot.idle_action is not None else "", **kw)


def coach_config_from_settings(settings) -> CoachConfig | None:
    """The sidebar's coach settings (``ui.props.KinectSettings``), or None when coach mode is off."""
    if not settings.use_coach:
        return None
    if settings.coach_slot >= len(settings.slots):
        raise ConfigError(f"coach mode follows performer {settings.coach_slot + 1}, but there are only "
                          f"{len(settings.slots)}; pick another performer")
    trainer = settings.coach_trainer.name if settings.coach_trainer is not None else ""
    return CoachConfig(slot=settings.coach_slot, reference=settings.coach_reference or "squat",
                       seated=settings.coach_seated, trainer=trainer)


def reader_args_for(settings, *, osc_port: int = 7000) -> list[str]:
    """The reader's arguments for the sidebar's source settings (``ui.props.KinectSettings``).

    Never the bridge token: any local user can read a command line (``ps``); the token goes
    through the reader's environment (``reader_env_for``).
    """
    source = settings.source
    if source == "replay":
        path = bpy.path.abspath(settings.replay_path) if settings.replay_path else ""
        if not path:
            raise ConfigError("no take to replay: choose one (Kinect sidebar → Source → Take), or press "
                              "Try the Sample to play the bundled one")
        if not Path(path).is_file():
            raise ConfigError(f"the take {path} is not there: choose another (Kinect sidebar → Source → Take), "
                              "or press Try the Sample to play the bundled one")
        args = ["--source", "replay", "--input", path, "--speed", f"{settings.replay_speed:g}"]
        return args + (["--loop"] if settings.replay_loop else [])
    if source == "tcp":
        if not settings.network_address:
            raise ConfigError("give the remote reader's HOST:PORT (Kinect sidebar → Source → Address)")
        return ["--source", "tcp", "--connect", settings.network_address]
    if source == "osc":
        return ["--source", "osc", "--port", str(osc_port)]
    return ["--source", source]


def reader_env_for(token: str) -> dict:
    """The reader's extra environment: the bridge token, when there is one."""
    return {TOKEN_ENV: token} if token else {}


def session_from_scene(scene, *, python: str | None = None, take_dir: str | Path | None = None,
                       osc_port: int = 7000, token: str = "", silence_restart: float | None = 10.0
                       ) -> CaptureSession:
    """A (not yet started) session for the scene's Kinect settings; ``ConfigError`` says what is missing.

    ``token`` (the add-on preference) reaches the reader through its environment only."""
    settings = kinect_settings(scene)
    reader_args = reader_args_for(settings, osc_port=osc_port)
    slots = [slot_config(s) for s in settings.slots]
    if not slots:
        raise ConfigError("no performers: add a performer slot and pick its armature first, or press "
                          "Try the Sample to see the bundled take on a character")
    if settings.source == "tcp" and not token:
        raise ConfigError("the network source needs the bridge token: set it in the add-on preferences "
                          "(Edit → Preferences → Add-ons → Kinect Retarget → Bridge Token)")
    return live_session(slots, reader_args=reader_args, python=python,
                        take_dir=take_dir, release_after=settings.release_after, hands_free=settings.use_gesture,
                        coach=coach_config_from_settings(settings), reader_env=reader_env_for(token),
                        silence_restart=silence_restart)


# ---------------------------------------------------------------- bake, take browser, scrub, calibration


def bake_from_settings(context, path: Path, *, strips_out: dict | None = None) -> dict[str, bpy.types.Action]:
    """The Bake operator's work: the sidebar's slots and bake options applied to the take at ``path``."""
    settings = kinect_settings(context.scene)
    slots = [slot_config(s) for s in settings.slots]
    if not slots:
        raise ConfigError("no performers: add a performer slot with an armature before baking")
    entry = next((t for t in settings.takes if bpy.path.abspath(t.filepath) == str(path)), None)
    options = BakeOptions(latency_offset_s=settings.latency_offset_ms / 1000.0, push_nla=settings.bake_push_nla,
                          tolerance_deg=settings.bake_tolerance_deg if settings.bake_reduce else None,
                          mode=settings.bake_mode,
                          trim_start=entry.trim_start if entry else 0.0, trim_end=entry.trim_end if entry else 0.0)
    return bake_take(context.scene, path, slots, options, window_manager=context.window_manager,
                     strips_out=strips_out)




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
    """Rename the take file of browser ``entry`` (a ``ui.props.KinectTake``) to ``new_name`` + ``.krec``.

    The take stays in its folder and keeps the ``.krec`` extension (a ``.krec``
    typed in the name is not doubled); its ``NAME.truth.npz`` sidecar (docs/FORMATS.md)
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
    if recording_marker(old).exists():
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




_scrub_cache: dict = {}


def scrub_active_take(scene, time_s: float) -> None:
    """Pose every slot's armature from the active take at ``time_s`` seconds (after trim), without baking."""
    settings = kinect_settings(scene)
    path = active_take_path(settings)
    if not path or active_session() is not None:
        return  # live capture owns the rigs
    path = Path(bpy.path.abspath(path))
    if not path.is_file():
        return
    entry = active_take(settings)
    slots = [slot_config(s) for s in settings.slots if s.armature is not None]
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




def calibrate(scene, mode: str, session) -> int:
    """Calibrate every slot with a live body (``tpose``) or from the active take (``turn``); returns the count.

    T-pose: from the slot's recent history (``capture.session.HISTORY_FRAMES``), the frontal shoulder and
    hip widths (they become the turning filter's ``d_max``), the pelvis height (σ) and the limb
    lengths of ``core.ik.SEGMENTS`` (median over the frames where both joints are tracked).
    Turn: the turning thresholds from the active take's width curve (two-threshold Otsu).
    """
    settings = kinect_settings(scene)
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


__all__ = ["kinect_settings", "active_index", "active_slot", "active_take", "ensure_slots", "bindings_from_props",
           "slot_config", "coach_config_from_settings", "reader_args_for", "session_from_scene",
           "bake_from_settings", "add_take_to_browser", "rename_take", "active_take_path", "scan_take_folder",
           "scrub_active_take", "calibrate"]
