"""Benchmark parts that need bpy: live frames/s (FK and IK), reader → pose latency, bulk bake against ``nla.bake``.

Run one part per process so scenes and memory never leak between parts::

    python -m bench.blender_bench live|latency|bake|batch_profile --json OUT.json [--quick]

Every part opens the bundled test character (``test_blend/mixamo.blend``:
the Mixamo Y Bot skeleton, 65 bones) fresh and writes a JSON object of
figures plus ``peak_rss_mb`` of this process.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

from kinect_retarget.blender.capture.session import CaptureSession
from kinect_retarget.blender.config import SlotConfig
from kinect_retarget.blender.rig import anim
from kinect_retarget.blender.takes.headless import copy_rig, load_rig_file, pick_armature
from kinect_retarget.blender.rig.ik import BATCH_FRAMES, IKRig, run_take, run_take_frames, take_inputs
from kinect_retarget.blender.rig.pose import PoseWriter, bake_fk, reset_to_rest
from kinect_retarget.blender.rig.rest import rest_data
from kinect_retarget.core.coords import camera_pose_for
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings, process_many
from kinect_retarget.core.retarget import bind_preset
from kinect_retarget.errors import RigError
from kinect_retarget.reader.client import ReaderClient
from .batch_profile import batch_profile
from .synthetic import synthetic_bodies
from .takes import BENCH_RIG, synthetic_take

FPS = 30.0
TICK_SECONDS = 1.0 / 60.0  # the modal operator's timer interval (blender/operators.py)


class BenchRig:
    """The test character opened fresh: armature ``obj``, its ``RetargetRig`` and root bone name."""

    def __init__(self, path: Path = BENCH_RIG):
        load_rig_file(path)
        self.obj = pick_armature(None)
        rest = rest_data(self.obj)
        self.rig, _ = bind_preset(rest)
        preset, bone_map = self.rig.preset, self.rig.bone_map
        self.root_bone = bone_map.get(preset.root_bone, preset.root_bone) if preset.root_bone else None

    def copies(self, n: int) -> list[bpy.types.Object]:
        """``n`` armatures: the original and ``n − 1`` copies sharing its armature data."""
        return [self.obj] + [copy_rig(self.obj, f".{k:03d}") for k in range(1, n)]

    def writer(self, obj) -> PoseWriter:
        return PoseWriter(obj, self.rig.rest.bone_names, driven=self.rig.driven_names, root_bone=self.root_bone)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


# ---------------------------------------------------------------- live frames/s


def live_fps(n_rigs: int, n_frames: int, *, use_ik: bool, warmup: int = 10) -> float:
    """Frames/s of the whole live step on ``n_rigs`` characters: numpy pipeline for every performer,
    pose writing (``PoseWriter``), with ``use_ik`` the IK targets computed and placed, and one
    depsgraph evaluation (``view_layer.update``) per frame."""
    bench = BenchRig()
    objs = bench.copies(n_rigs)
    writers = [bench.writer(o) for o in objs]
    iks = []
    if use_ik:
        for o in objs:
            ik = IKRig(o, bench.rig)
            ik.setup()
            iks.append(ik)
    bodies = synthetic_bodies(n_rigs, n_frames + warmup)
    pipes = [PerformerPipeline(bench.rig, PipelineSettings(swaps_when_back_facing=False)) for _ in objs]
    view_layer = bpy.context.view_layer

    def step(f: int) -> None:
        t = f / FPS
        results = process_many(pipes, t, bodies[:, f])
        for k, res in enumerate(results):
            writers[k].write(res.quats, res.root_location)
            if use_ik:
                bases = iks[k].character_bases(res.quats, res.root_location)
                iks[k].apply(iks[k].compute(t, res.joints, res.states, 0.0, bases))
        view_layer.update()

    for f in range(warmup):
        step(f)
    start = time.perf_counter()
    for f in range(warmup, warmup + n_frames):
        step(f)
    return n_frames / (time.perf_counter() - start)


def part_live(quick: bool) -> dict:
    n1, n6, warmup = (20, 6, 3) if quick else (600, 200, 10)
    out = {"blender_fps_1": live_fps(1, n1, use_ik=False, warmup=warmup),
           "blender_fps_6": live_fps(6, n6, use_ik=False, warmup=warmup),
           "blender_fps_1_ik": live_fps(1, n1, use_ik=True, warmup=warmup),
           "blender_fps_6_ik": live_fps(6, n6, use_ik=True, warmup=warmup),
           "live_frames_measured": {"1": n1, "6": n6}}
    out["ik_cost_ratio_1"] = out["blender_fps_1"] / out["blender_fps_1_ik"]
    out["ik_cost_ratio_6"] = out["blender_fps_6"] / out["blender_fps_6_ik"]
    return out


# ---------------------------------------------------------------- latency through the real reader


def _session_latency(objs, take: Path, seconds: float, warmup: float) -> dict:
    """A ``CaptureSession`` ticked at the modal timer's rate against the real reader replaying ``take``."""
    slots = [SlotConfig(armature=o.name, use_smoothing=False) for o in objs]
    session = CaptureSession(slots, reader_args=["--source", "replay", "--input", str(take)], python=sys.executable)
    session.start()
    try:
        _tick_for(session.tick, seconds, lambda: session.client.status in ("ended", "failed", "stopped"),
                  session.latency_ms.clear, warmup)
        lat = np.asarray(session.latency_ms)
        return {"samples": int(lat.size), "p50": float(np.percentile(lat, 50)) if lat.size else math.nan,
                "p95": float(np.percentile(lat, 95)) if lat.size else math.nan, "method": "CaptureSession.tick"}
    finally:
        session.stop()


def _direct_latency(bench: BenchRig, objs, take: Path, seconds: float, warmup: float) -> dict:
    """The session's own steps without ``CaptureSession``: drain the real reader's client, newest body per
    performer, ``process_many``, ``PoseWriter.write``, depsgraph update; latency stamped after the update."""
    client = ReaderClient(["--source", "replay", "--input", str(take)], interpreter=sys.executable, restart=False)
    client.start()
    try:
        if not client.wait_for(lambda c: c.header is not None or c.status in ("failed", "ended"), 30.0) \
                or client.header is None:
            raise RigError(f"latency bench: the reader replaying {take} sent no hello: {client.last_error}")
        camera = camera_pose_for(client.header)
        pipes = [PerformerPipeline(bench.rig, PipelineSettings(swaps_when_back_facing=False), camera=camera)
                 for _ in objs]
        writers = [bench.writer(o) for o in objs]
        view_layer = bpy.context.view_layer
        samples: list[float] = []

        def tick() -> None:
            frames = client.drain()
            if not frames:
                return
            newest = frames[-1]
            bodies = sorted(newest.bodies, key=lambda b: b.id)[:len(objs)]
            if len(bodies) < len(objs):
                return
            results = process_many(pipes[:len(bodies)], newest.t, np.stack([b.positions for b in bodies]),
                                   np.stack([b.states for b in bodies]))
            for w, res in zip(writers, results):
                w.write(res.quats, res.root_location)
            view_layer.update()
            if newest.sent is not None:
                samples.append((time.time() - newest.sent) * 1000.0)

        _tick_for(tick, seconds, lambda: client.status in ("ended", "failed", "stopped"), samples.clear, warmup)
        lat = np.asarray(samples)
        return {"samples": int(lat.size), "p50": float(np.percentile(lat, 50)) if lat.size else math.nan,
                "p95": float(np.percentile(lat, 95)) if lat.size else math.nan,
                "method": "direct (reader client → process_many → PoseWriter → depsgraph)"}
    finally:
        client.close()


WARMUP_S = 1.0  # latency samples of the first second (imports, calibration, first evaluations) are dropped


def _tick_for(tick, seconds: float, ended, warmed_up, warmup: float = WARMUP_S) -> None:
    """Call ``tick`` every ``TICK_SECONDS`` (like the modal timer) until ``seconds`` pass or ``ended()``;
    ``warmed_up()`` once, ``warmup`` seconds after the first tick."""
    start = time.monotonic()
    deadline = start + seconds + 5.0
    next_tick = start
    warm = False
    while time.monotonic() < deadline:
        if not warm and time.monotonic() - start >= warmup:
            warmed_up()
            warm = True
        tick()
        if ended():
            tick()  # the last frames the reader sent before it ended
            return
        next_tick += TICK_SECONDS
        time.sleep(max(0.0, next_tick - time.monotonic()))


def latency(n_performers: int, seconds: float, folder: Path, *, warmup: float = WARMUP_S) -> dict:
    """Send stamp → pose written for ``n_performers`` bodies replayed at 30 fps for ``seconds``."""
    take = synthetic_take(folder / f"latency_{n_performers}.krec", n_performers, int((seconds + warmup) * FPS),
                          fps=FPS)
    bench = BenchRig()
    objs = bench.copies(n_performers)
    try:
        result = _session_latency(objs, take, seconds, warmup)
    except Exception as e:  # the live session is another engineer's moving target: fall back, say why
        bench = BenchRig()
        objs = bench.copies(n_performers)
        result = _direct_latency(bench, objs, take, seconds, warmup)
        result["session_error"] = f"{type(e).__name__}: {e}"
    if not result["samples"]:
        raise RigError(f"latency bench with {n_performers} performer(s): no pose was written")
    return result


def part_latency(quick: bool) -> dict:
    seconds, warmup = (1.5, 0.5) if quick else (10.0, WARMUP_S)
    with tempfile.TemporaryDirectory(prefix="kr-bench-") as tmp:
        one = latency(1, seconds, Path(tmp), warmup=warmup)
        six = latency(6, seconds, Path(tmp), warmup=warmup)
    out = {"latency_ms_p50": one["p50"], "latency_ms_p95": one["p95"],
           "latency6_ms_p50": six["p50"], "latency6_ms_p95": six["p95"],
           "latency_samples": {"1": one["samples"], "6": six["samples"]},
           "latency_method": one["method"], "latency_seconds": seconds}
    errors = {k: r["session_error"] for k, r in (("1", one), ("6", six)) if "session_error" in r}
    if errors:
        out["latency_session_error"] = errors
    return out


# ---------------------------------------------------------------- bake against nla.bake


def _select_only(obj, bone_names) -> None:
    """Pose mode on ``obj`` with exactly ``bone_names`` selected (Blender 4.5 and 5.0 keep the flag differently)."""
    view_layer = bpy.context.view_layer
    view_layer.objects.active = obj
    obj.select_set(True)
    if obj.mode != "POSE":
        bpy.ops.object.mode_set(mode="POSE")
    wanted = set(bone_names)
    for pb in obj.pose.bones:
        flag = pb.name in wanted
        bone = obj.data.bones[pb.name]
        if hasattr(bone, "select"):  # Blender 4.5: selection lives on the armature's bones
            bone.select = flag
        if hasattr(pb, "select"):  # Blender 5.0: on the pose bones
            pb.select = flag


class Stopwatch:
    """Wall-clock and CPU seconds (this process, all its threads) of a ``with`` block."""

    def __enter__(self) -> "Stopwatch":
        self._wall, self._cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall = time.perf_counter() - self._wall
        self.cpu = time.process_time() - self._cpu


def nla_bake(obj, n_frames: int, bones, *, visual: bool) -> tuple[Stopwatch, tuple]:
    """``bpy.ops.nla.bake`` of frames 1…``n_frames`` for ``bones`` into a new action.

    Returns ``(its Stopwatch, (action, slot))``.
    """
    _select_only(obj, bones)
    with Stopwatch() as watch:
        result = bpy.ops.nla.bake(frame_start=1, frame_end=n_frames, step=1, only_selected=True,
                                  visual_keying=visual, clear_constraints=False, clear_parents=False,
                                  use_current_action=False, bake_types={"POSE"})
    if "FINISHED" not in result:
        raise RigError(f"bpy.ops.nla.bake did not finish ({result})")
    bpy.ops.object.mode_set(mode="OBJECT")
    return watch, anim.active(obj)


def _rotation_keys(action, slot, bone: str, n_frames: int) -> np.ndarray | None:
    """``(n_frames, 4)`` rotation_quaternion keys of ``bone`` at frames 1…n, None when not keyed."""
    path = f'pose.bones["{bone}"].rotation_quaternion'
    curves = {fc.array_index: fc for fc in anim.fcurves(action, slot) if fc.data_path == path}
    if len(curves) != 4:
        return None
    out = np.empty((n_frames, 4))
    for c in range(4):
        frames, values = anim.read_keys(curves[c])
        index = np.rint(frames).astype(int) - 1
        ok = (index >= 0) & (index < n_frames)
        if ok.sum() < n_frames:
            return None
        out[index[ok], c] = values[ok]
    return out


def rotation_differences_deg(a: tuple, b: tuple, bones, n_frames: int) -> np.ndarray:
    """Angles (degrees) between the two actions' keyed rotations: ``(n_frames, len(bones))``.

    The rotation angle ``4·atan2(|q1 − q2|, |q1 + q2|)`` (unit quaternions, signs matched) stays
    accurate for tiny angles (float32 keys), where ``2·acos(|q1·q2|)`` would not.
    """
    out = np.empty((n_frames, len(bones)))
    for k, bone in enumerate(bones):
        qa, qb = _rotation_keys(*a, bone, n_frames), _rotation_keys(*b, bone, n_frames)
        if qa is None or qb is None:
            raise RigError(f"bake comparison: bone {bone!r} is not keyed on every frame by both methods")
        qa /= np.linalg.norm(qa, axis=1, keepdims=True)
        qb /= np.linalg.norm(qb, axis=1, keepdims=True)
        qb *= np.where(np.sum(qa * qb, axis=1) < 0, -1.0, 1.0)[:, None]
        out[:, k] = np.degrees(4.0 * np.arctan2(np.linalg.norm(qa - qb, axis=1), np.linalg.norm(qa + qb, axis=1)))
    return out


AGREE_DEG = 0.01  #: both methods' keys agree within this


def agreement(prefix: str, diff: np.ndarray, bones) -> dict:
    """Summary of ``diff (F, B)`` degrees: the largest, its bone and frame, the 99th percentile of each
    frame's worst bone, and how many frames have a bone off by more than ``AGREE_DEG``."""
    per_frame = diff.max(axis=1)
    per_bone = diff.max(axis=0)
    frame, bone = np.unravel_index(int(np.argmax(diff)), diff.shape)
    off = per_bone > AGREE_DEG
    return {f"{prefix}_max_diff_deg": float(diff.max()), f"{prefix}_p99_diff_deg": float(np.percentile(per_frame, 99)),
            f"{prefix}_frames_over_0_01_deg": int((per_frame > AGREE_DEG).sum()),
            f"{prefix}_worst": f"{bones[bone]} at frame {frame + 1}", f"{prefix}_bones_compared": len(bones),
            f"{prefix}_bones_over_0_01_deg": {bones[k]: float(per_bone[k]) for k in np.flatnonzero(off)},
            f"{prefix}_max_diff_deg_other_bones": float(per_bone[~off].max()) if (~off).any() else float("nan")}


def _visual_result(out, result) -> tuple[np.ndarray, np.ndarray | None]:
    """``(visual local quats (F, B, 4), root locations (F, 3) or None)`` from ``ik.run_take``'s return value
    (``(local, contacts)`` or ``(local, roots, contacts)``, whichever this build's version gives)."""
    if len(out) >= 3:
        return out[0], out[1]
    return out[0], result.root_location


class _RecordingWriter:
    """A ``PoseWriter`` stand-in that passes every write through and keeps the last one."""

    def __init__(self, writer: PoseWriter):
        self.writer = writer
        self.quats: np.ndarray | None = None
        self.root: np.ndarray | None = None

    def write(self, quats: np.ndarray, root_location: np.ndarray | None = None) -> None:
        self.writer.write(quats, root_location)
        self.quats = np.array(quats, dtype=np.float64)
        self.root = None if root_location is None else np.array(root_location, dtype=np.float64)


def record_ik_inputs(ik: IKRig, writer: PoseWriter, result) -> tuple[dict, dict, np.ndarray | None]:
    """The keys ``nla.bake(visual_keying=True)`` needs to see the same poses as ``ik.run_take``.

    Runs the frame-by-frame ``run_take_frames`` (not timed; ``run_take``'s batched
    path gives the same poses, which the key comparison checks) and records, for every frame, what
    it wrote and placed: the FK rotations and root (after whatever clamping
    or root lift ``run_take`` does), each IK and foot constraint's influence, its
    target and pole locations (and the foot targets' rotations) and the finger
    curls (``IKRig.apply``). Returns ``(armature channels {(data_path, index): (F,)},
    {empty name: (F, 7) location + rotation_quaternion}, roots (F, 3) or None)``.
    """
    obj = ik.obj
    names = ik.rest.bone_names
    constraints = []
    for cname, chain in ik.chains.items():
        con = obj.pose.bones[chain.bones[-1]].constraints.get(f"KR IK {cname}")
        if con is not None:
            constraints.append((chain.bones[-1], con))
    for chain_name, (foot, _points) in ik.feet.items():  # the feet's orientation constraints
        bone = names[foot]
        con = obj.pose.bones[bone].constraints.get(f"KR IK {chain_name} foot")
        if con is not None:
            constraints.append((bone, con))
    fingers = [n for side in ik.fingers.values() for group in side.values() for n in group]
    recorder = _RecordingWriter(writer)
    frames: list[tuple] = []
    place = ik.apply

    def apply_and_record(targets, bases=None) -> None:
        place(targets, bases)
        frames.append((recorder.quats, recorder.root, [con.influence for _, con in constraints],
                       {o.name: tuple(o.location) + tuple(o.rotation_quaternion) for _, con in constraints
                        for o in (con.target, getattr(con, "pole_target", None)) if o is not None},
                       [tuple(obj.pose.bones[n].rotation_quaternion) for n in fingers]))

    ik.apply = apply_and_record  # instance attribute: shadows the method for this run only
    try:
        run_take_frames(ik, recorder, result)
    finally:
        del ik.apply
    if len(frames) != len(result.time):
        raise RigError(f"bake comparison: run_take placed IK targets {len(frames)} times for {len(result.time)} frames")
    quats = np.stack([f[0] for f in frames])
    channels = _fk_channels(names, quats, ik.rig.driven_names, None, None)  # every bone a pose writes
    roots = None if frames[0][1] is None else np.stack([f[1] for f in frames])
    influence = np.array([f[2] for f in frames], dtype=np.float64).reshape(len(frames), len(constraints))
    for k, (bone, con) in enumerate(constraints):
        channels[(f'pose.bones["{bone}"].constraints["{con.name}"].influence', 0)] = influence[:, k]
    curls = np.array([f[4] for f in frames], dtype=np.float64).reshape(len(frames), len(fingers), 4)
    for k, name in enumerate(fingers):
        for c in range(4):
            channels[(f'pose.bones["{name}"].rotation_quaternion', c)] = curls[:, k, c]
    empties = {name: np.array([f[3][name] for f in frames]) for name in frames[0][3]}
    return channels, empties, roots


def ik_targets_ms_per_frame(ik: IKRig, result, max_frames: int = 1000) -> float:
    """Mean ms of ``IKRig.compute`` alone (the numpy/Python target step, no bpy) over the take's first frames."""
    n = min(len(result.time), max_frames)
    corr = result.yaw_correction_deg if result.yaw_correction_deg is not None else np.zeros(len(result.time))
    roots = None if result.root_location is None else result.root_location[:n]
    bases = ik.character_bases_many(result.quats[:n], roots)
    ik.targets.reset()
    start = time.perf_counter()
    for f in range(n):
        ik.compute(float(result.time[f]), result.input_joints[f], result.input_states[f], float(corr[f]), bases[f])
    return (time.perf_counter() - start) * 1000.0 / n


def _first_frames(result, n: int):
    """The take result ``result`` (``core.pipeline.TakeResult``) cut to its first ``n`` frames."""
    cut = {k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in vars(result).items()}
    return type(result)(**cut)


def visual_parts(ik: IKRig, writer: PoseWriter, result, frame_by_frame_frames: int = 2000) -> dict:
    """What the visual bake's time is made of, measured apart (not in the headline figure):

    the whole-take IK target step (inputs, numpy FK of the chain bases, ``IKRig.compute_take``) in ms
    per frame, and the frame-by-frame path (``run_take_frames``, one depsgraph update per frame, the
    targets computed frame by frame) in ms per frame over the take's first frames.
    """
    ik.targets.reset()
    with Stopwatch() as targets:
        joints, states, corr, _quats, _roots = take_inputs(ik, result, True)
        bases = ik.character_bases_arrays(result.quats, result.root_location)
        ik.compute_take(result.time, joints, states, corr, bases)
    first = _first_frames(result, min(frame_by_frame_frames, len(result.time)))
    with Stopwatch() as frames:
        run_take_frames(ik, writer, first)
    return {"ik_targets_take_ms_per_frame": targets.wall * 1000.0 / len(result.time),
            "bake_visual_frame_by_frame_ms_per_frame": frames.wall * 1000.0 / len(first.time),
            "bake_visual_frame_by_frame_frames": len(first.time)}


def _fk_channels(names, quats: np.ndarray, bones, root_bone, root_loc) -> dict:
    index = {n: i for i, n in enumerate(names)}
    channels = {}
    for name in bones:
        for c in range(4):
            channels[(f'pose.bones["{name}"].rotation_quaternion', c)] = quats[:, index[name], c]
    if root_bone is not None and root_loc is not None:
        for c in range(3):
            channels[(f'pose.bones["{root_bone}"].location', c)] = root_loc[:, c]
    return channels


def bake_comparison(n_frames: int) -> dict:
    """The project's bulk bakes against ``bpy.ops.nla.bake`` on the same rig and the same ``n_frames`` poses.

    FK: ``pose.bake_fk`` (arrays → Action) vs ``nla.bake`` of that FK action.
    Visual: ``ik.run_take`` (targets for the whole take, then ``BATCH_FRAMES`` frames per depsgraph
    update on temporary rig copies) + ``bake_fk`` of its visual rotations vs
    ``nla.bake(visual_keying=True)`` of the FK action (IK targets, influences
    and finger curls keyed too) with the IK constraints active. Speed-ups are
    ``nla seconds / ours``; ``*_max_diff_deg`` the largest key disagreement.
    """
    bench = BenchRig()
    obj, rig, names = bench.obj, bench.rig, bench.rig.rest.bone_names
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(FPS), 1.0
    scene.frame_start, scene.frame_end = 1, n_frames
    scene.frame_set(1)
    times = np.arange(n_frames) / FPS
    result = PerformerPipeline(rig, PipelineSettings(swaps_when_back_facing=False)).run(
        times, synthetic_bodies(1, n_frames, seed=7)[0])
    frames = 1.0 + np.arange(n_frames)
    mapped = list(rig.driven_names)  # what a bake keys: the mapped bones and the spine bones sharing the chest twist
    keyed = mapped + ([bench.root_bone] if bench.root_bone and bench.root_bone not in mapped else [])

    reset_to_rest(obj)
    with Stopwatch() as fk_time:
        ours_fk = bake_fk(obj, frames, result.quats, result.root_location, names, bones=mapped,
                          root_bone=bench.root_bone, action_name="bench_fk")
    ours_fk = (ours_fk, anim.active(obj)[1])
    nla_fk_time, nla_fk = nla_bake(obj, n_frames, keyed, visual=False)
    fk_agreement = agreement("bake_fk", rotation_differences_deg(ours_fk, nla_fk, mapped, n_frames), mapped)

    # The visual bake: IK on, the pose driven frame by frame (no action may override the written pose).
    obj.animation_data.action = None
    reset_to_rest(obj)
    scene.frame_set(1)
    ik = IKRig(obj, rig)
    ik.setup()
    writer = bench.writer(obj)
    with Stopwatch() as visual_time:
        visual, visual_roots = _visual_result(run_take(ik, writer, result), result)
        ours_visual = bake_fk(obj, frames, visual, visual_roots, names, root_bone=bench.root_bone,
                              action_name="bench_visual")
    ours_visual = (ours_visual, anim.active(obj)[1])
    visual_bones = sorted({fc.data_path.split('"')[1] for fc in anim.fcurves(*ours_visual)
                           if fc.data_path.endswith("rotation_quaternion")})

    # nla.bake's input: the FK action with IK targets, influences and finger curls keyed (not timed).
    obj.animation_data.action = None
    start = time.perf_counter()
    channels, empties, source_roots = record_ik_inputs(ik, writer, result)
    prep_seconds = time.perf_counter() - start
    if bench.root_bone is not None and source_roots is not None:
        for c in range(3):
            channels[(f'pose.bones["{bench.root_bone}"].location', c)] = source_roots[:, c]
    target_ms = ik_targets_ms_per_frame(ik, result)
    parts = visual_parts(ik, writer, result)
    source, slot = anim.new_action("bench_fk_ik_source", obj)
    anim.write_channels(source, slot, frames, channels)
    anim.assign(obj, source, slot)
    for name, track in empties.items():  # (F, 7): location, then rotation_quaternion
        empty = bpy.data.objects[name]
        act, eslot = anim.new_action(f"bench_{name}", empty)
        keys = {("location", c): track[:, c] for c in range(3)}
        if empty.rotation_mode == "QUATERNION":
            keys.update({("rotation_quaternion", c): track[:, 3 + c] for c in range(4)})
        anim.write_channels(act, eslot, frames, keys)
        anim.assign(empty, act, eslot)
    scene.frame_set(1)
    nla_visual_time, nla_visual = nla_bake(obj, n_frames, visual_bones, visual=True)
    visual_agreement = agreement("bake_visual", rotation_differences_deg(ours_visual, nla_visual, visual_bones,
                                                                          n_frames), visual_bones)
    return {"bake_frames": n_frames,
            "bake_fk_seconds": fk_time.wall, "bake_fk_nla_seconds": nla_fk_time.wall,
            "bake_fk_speedup_vs_nla": nla_fk_time.wall / fk_time.wall,
            "bake_fk_speedup_vs_nla_cpu": nla_fk_time.cpu / max(fk_time.cpu, 1e-9), **fk_agreement,
            "bake_visual_seconds": visual_time.wall, "bake_visual_nla_seconds": nla_visual_time.wall,
            "bake_visual_speedup_vs_nla": nla_visual_time.wall / visual_time.wall,
            "bake_visual_speedup_vs_nla_cpu": nla_visual_time.cpu / max(visual_time.cpu, 1e-9),
            "bake_visual_nla_target_seconds": prep_seconds, "ik_targets_ms_per_frame": target_ms,
            "bake_visual_ms_per_frame": visual_time.wall * 1000.0 / n_frames,
            "bake_visual_nla_ms_per_frame": nla_visual_time.wall * 1000.0 / n_frames,
            "bake_visual_blender_ms_per_frame": visual_time.wall * 1000.0 / n_frames
            - parts["ik_targets_take_ms_per_frame"],
            "bake_visual_batch_frames": BATCH_FRAMES, **parts, **visual_agreement}


def part_bake(quick: bool) -> dict:
    return bake_comparison(60 if quick else 10_000)


def part_batch_profile(quick: bool) -> dict:
    return batch_profile(1, seconds=0.5) if quick else batch_profile(10)


PARTS = {"live": part_live, "latency": part_latency, "bake": part_bake, "batch_profile": part_batch_profile}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.blender_bench",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("part", choices=sorted(PARTS))
    parser.add_argument("--json", required=True, help="where to write this part's figures")
    parser.add_argument("--quick", action="store_true", help="small sizes (for the test)")
    args = parser.parse_args(argv)
    figures = PARTS[args.part](args.quick)
    figures["peak_rss_mb"] = _peak_rss_mb()
    figures["bpy_version"] = bpy.app.version_string
    Path(args.json).write_text(json.dumps(figures, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
