"""The one-command demo (``make demo``): bundled takes, live, onto the bundled character; bake, export, preview.

``run_demo(out_dir)`` does, headless:

1. loads the character the add-on ships (``kinect_retarget/data/mannequin.blend``:
   the Mixamo-proportioned mannequin with its body mesh, as Try the Sample adds it);
2. replays two takes through the real reader subprocess into a live
   ``CaptureSession`` that poses the character and records what it received —
   a **real** Kinect v2 recording (Labanotation, a wave) and a **simulated**
   one (the Kinect simulator watching CMU mocap: a hop with a full turn, then
   squats);
3. bakes each recorded take to an Action (``takebake.bake_take``), and
   measures the turning filter on and off against the simulator's truth;
4. saves ``demo.blend`` and exports the simulated take's Action as
   ``demo.bvh``, ``demo.fbx`` and ``demo.glb``;
5. renders a Workbench preview with the raw captured skeleton as real curve
   geometry beside the character (``demo.mp4``, ``demo_contact.png``;
   ``blender/demo_preview.py``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import bpy
import numpy as np

from kinect_retarget.blender.config import BakeOptions, SlotConfig
from kinect_retarget.blender.rig import anim
from kinect_retarget.blender.rig.rest import rest_data
from kinect_retarget.blender.takes.bake import bake_take
from kinect_retarget.blender.ui.selftest import add_mannequin
from kinect_retarget.core import metrics
from kinect_retarget.core.coords import take_camera_pose
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings
from kinect_retarget.core.retarget import bind_preset
from kinect_retarget.core.simulator import truth_yaw_offset
from kinect_retarget.errors import RigError
from kinect_retarget.io.krec import read_krec
from .capture import (LEAD_IN_S, REAL_TAKE, CaptureReport, capture_take, describe_truth,
                           write_real_take, write_simulated_take)

FPS = 30


@dataclass
class DemoSummary:
    """Everything the demo measured and wrote; ``lines()`` is what it prints."""

    out_dir: Path
    quick: bool
    captures: list[CaptureReport] = field(default_factory=list)
    baked_frames: dict[str, int] = field(default_factory=dict)
    filter_figures: dict = field(default_factory=dict)
    simulated_contents: dict = field(default_factory=dict)
    outputs: dict[str, Path] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = [f"Kinect Retarget demo{' (quick)' if self.quick else ''} -> {self.out_dir}"]
        for c in self.captures:
            out.append(f"  {c.label}: {c.take.name}, {c.duration_s:.1f} s; live through the reader (pid "
                       f"{c.reader_pid}): {c.frames_received} frames received, {c.poses} poses written in "
                       f"{c.wall_s:.1f} s = {c.fps_posed:.1f} fps, send->pose latency p50 {c.latency_ms_p50:.1f} ms "
                       f"p95 {c.latency_ms_p95:.1f} ms; recorded {c.frames_recorded} frames to {c.recorded.name}")
        sim = self.simulated_contents
        if sim:
            def when(spans):
                return ", ".join(f"{a:.1f}–{b:.1f} s ({v * 100:.0f} cm)" for a, b, v in spans) or "none"
            out.append(f"  the simulated take holds (from its ground truth): a turn of {sim['turn_deg']:.0f} deg; "
                       f"jumps (both feet up) {when(sim['jumps'])}; squats (pelvis down) {when(sim['squats'])}")
        for name, n in self.baked_frames.items():
            out.append(f"  baked {name}: {n} frames at {FPS} fps")
        f = self.filter_figures
        if "sim" in f:
            s = f["sim"]
            out.append(f"  turning filter on the simulated take after its {LEAD_IN_S:g} s still lead-in (truth turns "
                       f"{s['truth_range_deg']:.0f} deg, the sensor swaps labels past {s['swap_angle_deg']:.0f} deg):")
            out.append(f"    filter ON : yaw error median {s['on']['median']:.1f} deg, p95 {s['on']['p95']:.1f}, "
                       f"max {s['on']['max']:.1f}; yaw range {s['on_range_deg']:.0f} deg")
            out.append(f"    filter OFF: yaw error median {s['off']['median']:.1f} deg, p95 {s['off']['p95']:.1f}, "
                       f"max {s['off']['max']:.1f}; yaw range {s['off_range_deg']:.0f} deg (raw hip line)")
        if "real" in f:
            r = f["real"]
            out.append(f"  real take (faces the sensor throughout): yaw spread (std) filter on "
                       f"{r['on_std_deg']:.2f} deg, off {r['off_std_deg']:.2f} deg")
        for key, path in self.outputs.items():
            if path.is_dir():
                out.append(f"  {key:8s} {path}/  ({sum(1 for _ in path.iterdir())} files)")
            else:
                size = path.stat().st_size if path.exists() else 0
                out.append(f"  {key:8s} {path}  ({size / 1024:.0f} KiB)")
        if self.timings_s:
            out.append("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.timings_s.items()))
        return out

    def to_json(self) -> dict:
        return {
            "quick": self.quick,
            "captures": [{"label": c.label, "take": str(c.take), "recorded": str(c.recorded),
                          "duration_s": c.duration_s, "wall_s": c.wall_s, "frames_received": c.frames_received,
                          "frames_recorded": c.frames_recorded, "poses": c.poses, "fps_posed": c.fps_posed,
                          "latency_ms_p50": c.latency_ms_p50, "latency_ms_p95": c.latency_ms_p95}
                         for c in self.captures],
            "baked_frames": self.baked_frames, "filter": self.filter_figures, "simulated": self.simulated_contents,
            "outputs": {k: str(v) for k, v in self.outputs.items()}, "timings_s": self.timings_s,
        }


# ---------------------------------------------------------------- the character


def build_character() -> bpy.types.Object:
    """The bundled character in an empty file: the add-on's own mannequin (``kinect_retarget/data/mannequin.blend``,
    the Mixamo-proportioned rig with its body mesh), appended as Try the Sample does."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    return add_mannequin(scene)


# ---------------------------------------------------------------- bake and measure


def bake_recorded(scene, take_path: Path, armature: str, action_name: str) -> tuple[bpy.types.Action, int]:
    """Bake a take the session recorded onto ``armature``; returns the Action and its frame count."""
    scene.frame_start = 1
    actions = bake_take(scene, take_path, [SlotConfig(armature=armature)], BakeOptions(mode="visual"))
    if armature not in actions:
        raise RigError(f"baking {take_path} gave no Action for {armature!r}: no body was bound to it")
    action = actions[armature]
    action.name = action_name
    start, end = (int(round(v)) for v in action.frame_range)
    return action, end - start + 1


def filter_figures(take_path: Path, obj, truth: dict | None = None, *, skip_s: float = 0.0) -> dict:
    """Turning filter on vs off over a recorded take (offline, same pipeline as live).

    With ``truth`` (the simulator's): yaw error (degrees, docs/EVALUATION.md, offset from
    the camera pose) and yaw ranges; without: the yaw's spread (std). The
    first ``skip_s`` seconds (a still lead-in) are run but not scored.
    """
    take = read_krec(take_path)
    t, p, s = take.arrays(take.body_ids[0])
    rest = rest_data(obj)
    rig, _ = bind_preset(rest)
    camera = take_camera_pose(take)
    yaws = {}
    for key, use_filter in (("on", True), ("off", False)):
        settings = PipelineSettings(use_filter=use_filter, smoothing="holt",
                                    swaps_when_back_facing=take.header.swaps)
        yaws[key] = PerformerPipeline(rig, settings, camera=camera).run(t, p, s).yaw_deg
    if truth is None:
        return {"on_std_deg": metrics.angle_std_deg(yaws["on"]), "off_std_deg": metrics.angle_std_deg(yaws["off"])}
    scored = t - t[0] >= skip_s
    t, yaws = t[scored], {k: v[scored] for k, v in yaws.items()}
    true_t = np.asarray(truth["time"], dtype=np.float64)
    true_yaw = np.degrees(np.unwrap(np.radians(np.asarray(truth["yaw_deg"], dtype=np.float64))))
    truth_at = np.interp(t, true_t, true_yaw)  # the recorded take keeps the simulator's time stamps
    offset = truth_yaw_offset(truth)

    def span(y):
        u = np.degrees(np.unwrap(np.radians(y[np.isfinite(y)])))
        return float(u.max() - u.min()) if u.size else float("nan")

    swap = truth.get("swap_angle_deg")
    return {"on": metrics.yaw_error(yaws["on"], truth_at, offset_deg=offset),
            "off": metrics.yaw_error(yaws["off"], truth_at, offset_deg=offset),
            "truth_range_deg": span(truth_at), "on_range_deg": span(yaws["on"]), "off_range_deg": span(yaws["off"]),
            "swap_angle_deg": float(np.asarray(swap)) if swap is not None else float("nan")}


# ---------------------------------------------------------------- exports


def _select_only(objects, active) -> None:
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    for o in objects:
        o.select_set(True)
    bpy.context.view_layer.objects.active = active


def _finished(result, what: str, path: Path) -> Path:
    if "FINISHED" not in result or not path.is_file():
        raise RigError(f"{what} export to {path} failed ({result})")
    return path


def export_bvh(obj, path: Path, frame_start: int, frame_end: int) -> Path:
    """The armature's active Action as BVH (every bone, every frame), in metres.

    Blender's BVH exporter writes armature units and ignores the object's
    scale; a Mixamo-style rig is in centimetres under a 0.01 object scale, so
    the object's scale is passed as the exporter's global scale to keep a
    1.8 m character 1.8 m tall when the file is imported again.
    """
    _select_only([obj], obj)
    scale = float(np.mean(np.asarray(obj.matrix_world.to_scale())))
    result = bpy.ops.export_anim.bvh(filepath=str(path.resolve()), frame_start=frame_start, frame_end=frame_end,
                                     root_transform_only=False, global_scale=scale)
    return _finished(result, "BVH", path)


def export_fbx(obj, path: Path) -> Path:
    """Armature and body mesh as FBX, the active Action only, one key per frame, no leaf bones."""
    _select_only([obj, *obj.children], obj)
    result = bpy.ops.export_scene.fbx(filepath=str(path.resolve()), use_selection=True,
                                      object_types={"ARMATURE", "MESH"}, add_leaf_bones=False,
                                      apply_unit_scale=True, global_scale=1.0, bake_anim=True,
                                      bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                      bake_anim_simplify_factor=0.0)
    return _finished(result, "FBX", path)


def export_glb(obj, path: Path) -> Path:
    """Armature and body mesh as binary glTF with the active Action."""
    _select_only([obj, *obj.children], obj)
    result = bpy.ops.export_scene.gltf(filepath=str(path.resolve()), export_format="GLB", use_selection=True,
                                       export_animation_mode="ACTIVE_ACTIONS", export_force_sampling=True)
    return _finished(result, "glTF", path)


def export_all(obj, out_dir: Path, stem: str = "demo") -> dict[str, Path]:
    """``{"bvh", "fbx", "glb"}`` paths of ``obj`` and its active Action over the scene's frame range."""
    scene = bpy.context.scene
    return {"bvh": export_bvh(obj, out_dir / f"{stem}.bvh", scene.frame_start, scene.frame_end),
            "fbx": export_fbx(obj, out_dir / f"{stem}.fbx"),
            "glb": export_glb(obj, out_dir / f"{stem}.glb")}


# ---------------------------------------------------------------- the demo


def run_demo(out_dir: str | Path, *, quick: bool = False, speed: float = 1.0, render: bool = True,
             report: Callable[[str], None] = print) -> DemoSummary:
    """The whole demo into ``out_dir`` (see the module docstring); returns its summary.

    ``quick``: short takes and a tiny render (for the tests); ``speed``:
    replay speed factor of the reader (1 = real time).
    """
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    summary = DemoSummary(out, quick)
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        summary.timings_s[name] = now - clock
        clock = now

    report("building the character and the takes …")
    obj = build_character()
    real_take = write_real_take(out / "real_kinect_take.krec", quick=quick)
    sim_take, truth = write_simulated_take(out / "simulated_cmu_take.krec", quick=quick)
    summary.simulated_contents = describe_truth(truth)
    lap("setup")

    takes = (("REAL Kinect v2 take (Labanotation Ges01: a wave)", "real", real_take),
             ("SIMULATED Kinect from CMU mocap: full turn, jump, squats", "sim", sim_take))
    for label, key, path in takes:
        report(f"live capture through the reader: {label} …")
        summary.captures.append(capture_take(label, path, obj.name, out / f"captured_{key}.krec", speed=speed))
    lap("live capture")

    scene = bpy.context.scene
    actions = {}
    for (label, key, _), cap in zip(takes, summary.captures):
        action, frames = bake_recorded(scene, cap.recorded, obj.name, f"demo_{key}")
        actions[key] = action
        summary.baked_frames[action.name] = frames
    summary.filter_figures["sim"] = filter_figures(summary.captures[1].recorded, obj, truth, skip_s=LEAD_IN_S)
    summary.filter_figures["real"] = filter_figures(summary.captures[0].recorded, obj)
    lap("bake + filter figures")

    # The exports carry the simulated take (turn, hop, squats); the real one stays in the .blend on an NLA track.
    anim.push_to_nla(obj, actions["real"], anim.slot_for(actions["real"], obj))
    obj.animation_data.nla_tracks[-1].mute = True
    anim.assign(obj, actions["sim"], anim.slot_for(actions["sim"], obj))
    start, end = (int(round(v)) for v in actions["sim"].frame_range)
    scene.frame_start, scene.frame_end = start, end
    scene.frame_set(start)
    blend = out / "demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False, compress=True)
    summary.outputs["blend"] = blend
    summary.outputs.update(export_all(obj, out))
    lap("save + export")

    if render:
        from .preview import render_preview

        report("rendering the preview (Workbench, CPU) …")
        segments = [(label, cap.recorded, actions[key]) for (label, key, _), cap in zip(takes, summary.captures)]
        summary.outputs.update(render_preview(obj, segments, out, quick=quick))
        lap("render")
    (out / "demo_summary.json").write_text(json.dumps(summary.to_json(), indent=2, default=float), encoding="utf-8")
    summary.outputs["summary"] = out / "demo_summary.json"
    return summary


__all__ = ["DemoSummary", "run_demo", "build_character", "bake_recorded", "filter_figures", "export_all",
           "export_bvh", "export_fbx", "export_glb", "REAL_TAKE"]
