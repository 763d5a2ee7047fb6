"""The headless ``bake`` command's Blender side: load a rig, run every performer's pipeline, bake, save, dump.

``bake(...)`` is what ``python -m kinect_retarget bake`` calls (``cli/bake.py``
only parses arguments; docs/DESIGN.md#command-line). Every body of the take by default (one rig
copy per extra performer) or one chosen body; the dump ``.npz`` holds
``time (F,)``, ``bone_names (B,)``, ``heads``/``tails (P, F, B, 3)`` (every
bone, world metres, evaluated after constraints), ``yaw_deg (P, F)``,
``input_joints (P, F, J, 3)`` (canonical body in Blender world after the camera
conversion of docs/DESIGN.md, before smoothing or filtering), ``input_states (P, F, J)`` and
``joint_names (J,)``; frames where a performer is absent are NaN.
"""

from __future__ import annotations

import copy
import hashlib
import io
import math
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import bpy
import numpy as np

from ...core import presets as presets_mod
from ...core.coords import take_camera_pose
from ...core.pipeline import PerformerPipeline, PipelineSettings, TakeResult
from ...core.plausibility import untangle_ids
from ...core.retarget import bind_preset
from ...core.rig import RestData
from ...core.skeleton import CANONICAL, Take
from ...errors import ConfigError, RigError
from ...io import read_take
from ..rig import ik as IK
from ..rig import rigify
from ..rig.driver import IK_UNSUPPORTED, evaluated_take
from ..rig.pose import PoseWriter, bake_fk, reset_to_rest, writer_for
from ..rig.rest import find_armatures, rest_data

RIG_EXTENSIONS = (".blend", ".fbx", ".glb", ".gltf")
BAKE_BATCH_FRAMES = 8
"""At most this many frames per depsgraph update of a bake's IK pass (``bake_batch``)."""


def bake_batch(frames: int) -> int:
    """Frames per depsgraph update of a bake's IK pass (``ik.run_take``'s ``batch``) for a take of ``frames``.

    A bake builds the rig copies for every take: one copy costs about what three frames' share of the
    updates it saves does, so √(F/3) copies, and at most ``BAKE_BATCH_FRAMES`` (more copies per update
    did not evaluate faster on 2 cores): 5 for a 75-frame take (docs/BENCHMARKS.md, "Batch"). The outputs
    do not depend on it; at least 2, since ``batch=1`` is the frame-by-frame path."""
    return max(2, min(BAKE_BATCH_FRAMES, math.ceil(math.sqrt(frames / 3))))


def load_rig_file(path: str | os.PathLike, *, load_ui: bool = True) -> None:
    """Open a ``.blend`` or import an ``.fbx`` / ``.glb`` / ``.gltf`` into an empty file.

    ``load_ui=False`` opens a ``.blend`` without its screens and workspaces (a headless Blender shows none;
    a batch worker reopening its rig between takes saves the time)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such rig file: {path}")
    ext = path.suffix.lower()
    if ext not in RIG_EXTENSIONS:
        raise ConfigError(f"rig {path}: unsupported type {ext!r}; give a .blend, .fbx, .glb or .gltf")
    if ext == ".blend":
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=load_ui)
        return
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if ext == ".fbx":
        result = bpy.ops.import_scene.fbx(filepath=str(path))
    else:
        result = bpy.ops.import_scene.gltf(filepath=str(path))
    if "FINISHED" not in result:
        raise ConfigError(f"rig {path}: Blender could not import it ({result})")


_BOUND: dict[tuple, bytes] = {}


class _LayoutPickler(pickle.Pickler):
    """A pickler whose arrays come back laid out in memory as ``copy.deepcopy`` lays them out (``order="K"``):
    numpy pickles any array that is neither C- nor F-contiguous as a C-contiguous one, and a layout can change
    which path, and so which last bits, a numpy routine takes."""

    def reducer_override(self, obj):
        if type(obj) is not np.ndarray or obj.flags.c_contiguous or obj.flags.f_contiguous:
            return NotImplemented
        compact = obj.copy(order="K")
        axes = np.argsort([-s for s in compact.strides], kind="stable")
        return _keep_layout, (np.ascontiguousarray(compact.transpose(axes)), np.argsort(axes).tolist())


def _keep_layout(c_array: np.ndarray, axes: list[int]) -> np.ndarray:
    return c_array.transpose(axes).copy(order="K")


def _frozen(value) -> bytes:
    buffer = io.BytesIO()
    _LayoutPickler(buffer, protocol=4).dump(value)  # protocol 5 would give read-only arrays back
    return buffer.getvalue()


def binding_key(rest: RestData, preset: str = "auto") -> tuple:
    """What ``bind_preset(rest, preset)`` depends on: a digest of the rest pose, the preset and the version of
    the preset files it reads."""
    h = hashlib.sha256(repr((rest.name, list(rest.bone_names))).encode())
    for a in (rest.parents, rest.rest_matrices, rest.tails, rest.object_matrix):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest(), preset, presets_mod.preset_files_version(preset)


def bound_rig(rest: RestData, preset: str = "auto", *, key: tuple | None = None):
    """``bind_preset(rest, preset)``, worked out once per rest pose, preset and version of the preset files it
    reads (a batch worker binds the same rig take after take: ~5 ms each); every caller gets its own copy
    (unpickled from the bytes this process made of its own binding, never from anything received: a quarter
    of what ``copy.deepcopy`` takes, the same values and array layouts). ``key``: ``binding_key(rest, preset)``
    when the caller has it already."""
    key = binding_key(rest, preset) if key is None else key
    if key not in _BOUND:
        if len(_BOUND) >= 8:
            _BOUND.clear()
        bound = bind_preset(rest, preset)
        bound[0].rest.parent_relative()  # cached now, so that every take's copy carries them: no inverse per take
        bound[0].rest.inverse_object_matrix()
        _BOUND[key] = _frozen(bound)
    return pickle.loads(_BOUND[key])


def rig_file_compressed(path: str | os.PathLike) -> bool:
    """Whether ``bake`` saves a take baked onto this rig file compressed: a ``.blend`` saved compressed (zstd or,
    before Blender 3.0, gzip), or an imported ``.fbx``/``.glb`` under the preferences' *Compress File*."""
    path = Path(path)
    if path.suffix.lower() != ".blend":
        return bool(bpy.context.preferences.filepaths.use_file_compression)
    with open(path, "rb") as fh:
        head = fh.read(4)
    return head == b"\x28\xb5\x2f\xfd" or head[:2] == b"\x1f\x8b"


def pick_armature(name: str | None, preset: str = "auto") -> bpy.types.Object:
    """The armature called ``name``; else the only one in the file; else the one a preset fits best.

    A Rigify file holds the metarig and the generated rig: with ``preset="auto"``
    the armature whose bones a preset maps most completely wins (ties are a
    ``ConfigError`` naming the choices, so ``--armature NAME`` decides).
    """
    arms = find_armatures(bpy.context.scene)
    if name is not None:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "ARMATURE":
            raise ConfigError(f"no armature called {name!r}; armatures in the file: "
                              f"{', '.join(a.name for a in arms) or 'none'}")
        return obj
    if not arms:
        raise ConfigError("the rig file has no armature; give a file with a character rig")
    if len(arms) == 1:
        return arms[0]
    choices = ", ".join(a.name for a in arms)
    if preset != "auto":
        fitting = [a for a in arms if not presets_mod.match_preset(presets_mod.load_preset(preset),
                                                                    [b.name for b in a.data.bones]).missing_required]
        if len(fitting) == 1:
            return fitting[0]
        raise ConfigError(f"the rig file has {len(arms)} armatures ({choices}); choose one with --armature NAME")
    scored = []
    for a in arms:
        try:
            found, _, report = presets_mod.auto_detect([b.name for b in a.data.bones])
            # In a Rigify file the generated rig is the one to drive, not the metarig it came from.
            scored.append((report.score + (0.0 if found.name == "rigify_metarig" else 1e-4), a))
        except RigError:
            continue
    scored.sort(key=lambda sa: -sa[0])
    if not scored or (len(scored) > 1 and abs(scored[0][0] - scored[1][0]) < 1e-9):
        raise ConfigError(f"the rig file has {len(arms)} armatures ({choices}); choose one with --armature NAME")
    return scored[0][1]


def choose_bodies(take: Take, body: str | None) -> list[str]:
    """Every body id of the take, or the one ``body`` names (an id, or an index into the ids in order)."""
    ids = take.body_ids
    if not ids:
        raise ConfigError("the take has no bodies to retarget")
    if body is None:
        return ids
    if body in ids:
        return [body]
    if body.isdigit() and int(body) < len(ids):
        return [ids[int(body)]]
    raise ConfigError(f"--body {body}: the take's bodies are {', '.join(ids)} "
                      f"(give an id or an index 0–{len(ids) - 1})")


def copy_rig(obj: bpy.types.Object, suffix: str) -> bpy.types.Object:
    """A copy of armature ``obj`` (sharing its armature data) with copies of its child meshes."""
    new = obj.copy()
    new.name = f"{obj.name}{suffix}"
    new.animation_data_clear()
    for coll in obj.users_collection:
        coll.objects.link(new)
    for child in obj.children:
        c = child.copy()
        c.name = f"{child.name}{suffix}"
        c.parent = new
        c.matrix_parent_inverse = child.matrix_parent_inverse.copy()
        for mod in c.modifiers:
            if mod.type == "ARMATURE" and mod.object == obj:
                mod.object = new
        for coll in child.users_collection:
            coll.objects.link(c)
    return new


@dataclass
class BakeSummary:
    """What a bake did: the preset and prefix used, performers and frames, files written; ``warnings``
    includes one line per performer whose measurement or plausibility gate had something to say."""

    preset: str
    prefix: str
    armatures: list[str]
    bodies: list[str]
    frames: int
    outputs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    sigmas: list[float] = field(default_factory=list)
    """Per performer the root motion's σ (character ÷ performer hip height), NaN without root motion."""


@dataclass
class BakedTake:
    """What ``bake`` keys, before keying: the driven armature ``obj``, its ``rig`` (``RetargetRig``), the
    ``take``, the ``bodies`` baked, one ``TakeResult`` per body (IK already folded into its rotations and
    root), each body's root-motion ``sigmas`` (None without root motion), the bones to ``keyed`` and the
    ``root_name`` (None: no root motion)."""

    obj: object
    rig: object
    preset: object
    match: object
    take: Take
    bodies: list[str]
    results: list[TakeResult]
    sigmas: list[float | None]
    keyed: list[str]
    root_name: str | None
    messages: list[str] = field(default_factory=list)


def bake_results(input_path, rig_path, *, armature: str | None = None, preset: str = "auto",
                 use_filter: bool = True, use_root: bool = True, use_ik: bool = True, smoothing: str = "one_euro",
                 body: str | None = None, report: Callable[[str], None] = print,
                 take: Take | None = None, before_ik: Callable[[BakedTake], None] | None = None,
                 load_ui: bool = True) -> BakedTake:
    """Load the rig and run every performer's pipeline (and IK) on ``input_path``: ``bake`` without the keys
    and files. The evaluation of root motion on real rigs scores exactly this.

    ``take``: ``input_path`` already read (a batch worker reads it first to scale the take's time limit).
    ``before_ik``: called with the bake as ``use_ik=False`` returns it (its own copy of the results), before
    IK runs: one pipeline run gives both bakes (the pipeline does not depend on IK).
    ``load_ui``: passed to ``load_rig_file``.
    """
    take = read_take(input_path) if take is None else take
    if not take.frames:
        raise ConfigError(f"{input_path}: the take has no frames")
    bodies = choose_bodies(take, body)
    load_rig_file(rig_path, load_ui=load_ui)
    obj = pick_armature(armature, preset)
    rest = rest_data(obj)
    binding = binding_key(rest, preset)  # one digest and one look at the preset files per take
    rig, match = bound_rig(rest, preset, key=binding)
    chosen, bone_map = rig.preset, rig.bone_map
    for w in rig.warnings:
        report(f"warning: {w}")
    camera = take_camera_pose(take)
    settings = PipelineSettings(use_filter=use_filter, use_root=use_root, smoothing=smoothing,
                                swaps_when_back_facing=take.header.swaps)
    times = np.array([f.t for f in take.frames], dtype=np.float64)
    results: list[TakeResult] = []
    sigmas: list[float | None] = []
    messages: list[str] = []  # measurement and plausibility notes, one line per performer
    origin = None
    arrays = [take.arrays(body_id)[1:] for body_id in bodies]
    if len(arrays) > 1:  # tracking ids that jumped between people go back to their performer
        pos, sts, swaps = untangle_ids(np.stack([a[0] for a in arrays]), np.stack([a[1] for a in arrays]))
        arrays = list(zip(pos, sts))
        if swaps:
            report(f"warning: tracking ids swapped between performers {swaps} time(s); followed each body instead")
    for body_id, (p, s) in zip(bodies, arrays):
        pipe = PerformerPipeline(rig, settings, camera=camera)
        res = pipe.run(times, p, s, origin=origin, face_yaw=take.face_yaws(body_id))
        if pipe.root is not None and origin is None:
            origin = pipe.root.origin  # later performers keep their distance from the first
        if pipe.message:
            report(f"body {body_id}: {pipe.message}")
            messages.append(f"body {body_id}: {pipe.message}")
        results.append(res)
        sigmas.append(None if pipe.root is None else float(pipe.root.sigma))
    root_name = None
    if use_root and chosen.root_bone:
        root_name = bone_map.get(chosen.root_bone, chosen.root_bone)
    keyed = list(rig.driven_names)
    wants_ik = bool(use_ik and chosen.ik_chains)
    followers = _evaluated_keys(obj, rig, results, root_name, report, skipping_ik=wants_ik)
    if followers is not None:  # the rig needed the evaluated correction: FK keys only
        keyed += [n for n in followers if n not in keyed]
    if before_ik is not None:
        before_ik(BakedTake(obj, rig, chosen, match, take, bodies, copy.deepcopy(results), list(sigmas),
                            list(keyed), root_name, list(messages)))
    if followers is None and wants_ik:
        keyed += _apply_ik(obj, rig, take, bodies, results, root_name, rig_key=repr(binding))
    return BakedTake(obj, rig, chosen, match, take, bodies, results, sigmas, keyed, root_name, messages)


def bake(input_path, rig_path, *, out, armature: str | None = None, preset: str = "auto", use_filter: bool = True,
         use_root: bool = True, use_ik: bool = True, smoothing: str = "one_euro", body: str | None = None,
         bvh=None, fbx=None, dump=None, report: Callable[[str], None] = print, take: Take | None = None,
         load_ui: bool = True, compress: bool | None = None) -> BakeSummary:
    """Retarget ``input_path`` (anything ``kinect_retarget.io.read_take`` reads) onto ``rig_path``; see module doc.

    ``take``, ``load_ui``: see ``bake_results``. ``compress``: save the ``.blend`` compressed or not; None: as
    the rig file was (``rig_file_compressed``).
    """
    baked = bake_results(input_path, rig_path, armature=armature, preset=preset, use_filter=use_filter,
                         use_root=use_root, use_ik=use_ik, smoothing=smoothing, body=body, report=report,
                         take=take, load_ui=load_ui)
    obj, rig, chosen, match, take = baked.obj, baked.rig, baked.preset, baked.match, baked.take
    bodies, results, keyed, root_name = baked.bodies, baked.results, baked.keyed, baked.root_name
    rest = rig.rest
    times = np.array([f.t for f in take.frames], dtype=np.float64)
    scene = bpy.context.scene
    fps = float(take.header.fps) if take.header.fps and take.header.fps > 0 else 30.0
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps
    frames = 1.0 + (times - times[0]) * fps
    scene.frame_start = 1
    scene.frame_end = max(1, int(np.ceil(frames[-1])))
    rigs = [obj] + [copy_rig(obj, f".{k:03d}") for k in range(1, len(bodies))]
    for k, (target, res) in enumerate(zip(rigs, results)):
        reset_to_rest(target)
        bake_fk(target, frames, res.quats, res.root_location, rest.bone_names, bones=keyed,
                root_bone=root_name, action_name=f"{target.name}_{bodies[k]}_kinect")
    summary = BakeSummary(chosen.name, match.prefix, [r.name for r in rigs], bodies, len(times),
                          warnings=list(rig.warnings) + baked.messages,
                          sigmas=[float("nan") if v is None else v for v in baked.sigmas])
    if dump is not None:
        _write_dump(dump, times, frames, rigs, results)
        summary.outputs.append(str(dump))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save = {} if compress is None else {"compress": compress}
    bpy.ops.wm.save_as_mainfile(filepath=str(out.resolve()), check_existing=False, **save)
    summary.outputs.append(str(out))
    if bvh is not None:
        summary.outputs += _export_bvh(bvh, rigs, scene)
    if fbx is not None:
        summary.outputs.append(_export_fbx(fbx))
    return summary


def _evaluated_keys(obj, rig, results: list[TakeResult], root_name, report, *, skipping_ik: bool = False
                    ) -> list[str] | None:
    """Rigs whose mapped bones hang off constraint-driven bones (a generated Rigify rig): switch a Rigify
    rig's limbs to FK (``rig.rigify``), then turn each performer's locals into the ones that, played
    back WITH the rig's constraints, give the retargeted pose (``results`` edited). Returns the extra
    bones to key (the correction's followers), or None for a rig that needs no correction. Such a rig
    is baked without IK (``rig.driver.IK_UNSUPPORTED``; said when ``skipping_ik``)."""
    changes = rigify.apply_capture_setup(obj)
    if changes:
        report(rigify.setup_summary(changes))
    writer = writer_for(obj, rig, root_bone=root_name)
    if writer.correction is None:
        return None
    if skipping_ik:
        report(f"warning: {IK_UNSUPPORTED}; baking FK keys (they play back with the rig's own constraints)")
    for res in results:
        res.quats = evaluated_take(writer, res.quats, res.root_location if root_name else None)
    writer.restore_modes()
    return list(writer.correction.followers)


def _apply_ik(obj, rig, take: Take, bodies: list[str], results: list[TakeResult], root_name, *,
              rig_key: str | None = None) -> list[str]:
    """Run every performer through the IK constraints and keep the visual result as FK (``results`` edited).
    ``rig_key``: ``IK.IKRig``'s, for a ``rig`` that ``bound_rig`` bound.

    The constraints are removed again, so the saved rig carries plain keys that
    reproduce the IK pose (what exporters need). Returns the finger bones the
    hand states curled, to be keyed as well.
    """
    writer = PoseWriter(obj, rig.rest.bone_names, driven=rig.driven_names, root_bone=root_name)
    fingers: list[str] = []
    for k, body_id in enumerate(bodies):
        ikr = IK.IKRig(obj, rig, rig_key=rig_key)
        ikr.setup()
        hands = np.zeros((len(take.frames), 2), dtype=int)
        for i, f in enumerate(take.frames):
            for b in f.bodies:
                if b.id == body_id and b.hands is not None:
                    hands[i] = b.hands
        # The next performer's IK starts from the pose this one leaves; after the last, bake resets the pose.
        local, roots, _ = IK.run_take(ikr, writer, results[k], hands=hands if hands.any() else None,
                                      batch=bake_batch(len(take.frames)), leave=k < len(bodies) - 1)
        results[k].quats = local
        if roots is not None:
            results[k].root_location = roots
        if hands.any():
            fingers = sorted({n for side in ikr.fingers.values() for bones in side.values() for n in bones})
        IK.remove_ik(obj, update=k < len(bodies) - 1)  # after the last, the keys and the dump's frames come next
    writer.restore_modes()
    return fingers


def _write_dump(path, times, frames, rigs, results: list[TakeResult]) -> None:
    scene = bpy.context.scene
    P, F = len(rigs), len(times)
    names = [pb.name for pb in rigs[0].pose.bones]
    B = len(names)
    # Blender's float32 heads and tails and each rig's world matrix are read per frame, and put in
    # world metres once for the whole take (what ``evaluated_heads_tails`` does to one frame).
    local = np.empty((2, P, F, B * 3), dtype=np.float32)
    world = np.empty((P, F, 4, 4))
    with IK.meshes_off(*rigs, hide=True):  # the bones do not depend on the skin: no mesh is evaluated per frame
        depsgraph = bpy.context.evaluated_depsgraph_get()  # in here: the scene is evaluated once, without them
        for f in range(F):
            whole = int(np.floor(frames[f]))
            scene.frame_set(whole, subframe=float(frames[f] - whole))
            for k, r in enumerate(rigs):
                ev = r.evaluated_get(depsgraph)
                ev.pose.bones.foreach_get("head", local[0, k, f])
                ev.pose.bones.foreach_get("tail", local[1, k, f])
                world[k, f] = ev.matrix_world
    ends = local.reshape(2, P, F, B, 3).astype(np.float64)
    ends = np.einsum("pfij,spfbj->spfbi", world[..., :3, :3], ends) + world[None, :, :, None, :3, 3]
    heads, tails = ends[0], ends[1]
    present = np.stack([(res.input_states > 0).any(axis=-1) for res in results])  # (P, F)
    heads[~present] = np.nan
    tails[~present] = np.nan
    yaw = np.stack([res.yaw_deg for res in results]).astype(np.float64)
    yaw[~present] = np.nan
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(  # not compressed: deflating float64 bones saves ~10 % of the file for ~0.03 CPU-s a take
        tmp, time=times - times[0], bone_names=np.array(names), heads=heads, tails=tails, yaw_deg=yaw,
        input_joints=np.stack([res.input_joints for res in results]),
        input_states=np.stack([res.input_states for res in results]).astype(np.int8),
        joint_names=np.array(CANONICAL.joints),
    )
    os.replace(tmp, path)


def _export_bvh(path, rigs, scene) -> list[str]:
    out = []
    path = Path(path)
    for k, r in enumerate(rigs):
        target = path if k == 0 else path.with_name(f"{path.stem}_p{k}{path.suffix}")
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        r.select_set(True)
        bpy.context.view_layer.objects.active = r
        result = bpy.ops.export_anim.bvh(filepath=str(target.resolve()), frame_start=scene.frame_start,
                                         frame_end=scene.frame_end, root_transform_only=False)
        if "FINISHED" not in result:
            raise RigError(f"BVH export of {r.name!r} failed ({result})")
        out.append(str(target))
    return out


def _export_fbx(path) -> str:
    path = Path(path)
    result = bpy.ops.export_scene.fbx(filepath=str(path.resolve()), use_selection=False, bake_anim=True,
                                      add_leaf_bones=False)
    if "FINISHED" not in result:
        raise RigError(f"FBX export to {path} failed ({result})")
    return str(path)


__all__ = ["bake", "bake_results", "BakedTake", "BakeSummary", "load_rig_file", "rig_file_compressed", "bound_rig",
           "pick_armature", "choose_bodies",
           "copy_rig"]
