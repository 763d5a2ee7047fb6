"""``docs/BENCHMARKS.md`` from ``runner.run_all``'s figures: every number, how it was measured, the paper beside it."""

from __future__ import annotations

import math
import os
from pathlib import Path

from .osc_latency import rows as osc_latency_rows
from . import batch_bench

COMMAND = ".venv/bpy45/bin/python -m kinect_retarget bench --out out/bench.json --table docs/BENCHMARKS.md"

# Kang et al. 2019, Table 1: Unity/C# on an Intel i7-6700 with a Kinect v2 (another machine and another engine).
PAPER = {"single": "60 fps", "multi": "50 fps"}


def _fmt(v, unit: str = "", digits: int = 1) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        if not math.isfinite(v):
            return "n/a"
        if isinstance(v, int):
            return f"{v:,}{unit}"
        if abs(v) < 0.1 and v != 0:
            return f"{v:.2g}{unit}"
        return f"{v:,.{digits}f}{unit}"
    return "n/a" if v is None else str(v)


def _bones(over: dict | None) -> str:
    if not over:
        return "none"
    return ", ".join(f"{name.split(':')[-1]} {deg:.2f}°" for name, deg in sorted(over.items()))


def rows(f: dict) -> list[tuple[str, str, str, str]]:
    """``(what, key, ours, paper)`` for the table."""
    ms, x, fps = " ms", "×", " fps"
    n = f.get("bake_frames")
    return [
        ("Core pipeline, 1 performer (numpy: filter → retarget → root)", "core_fps_1",
         _fmt(f["core_fps_1"], fps), "—"),
        ("Core pipeline, 6 performers", "core_fps_6", _fmt(f["core_fps_6"], fps), "—"),
        ("Blender live step, 1 rig, FK (pipeline + pose writing + depsgraph)", "blender_fps_1",
         _fmt(f["blender_fps_1"], fps), f"{PAPER['single']} (single user)"),
        ("Blender live step, 6 rigs, FK", "blender_fps_6", _fmt(f["blender_fps_6"], fps),
         f"{PAPER['multi']} (multi-user)"),
        ("Blender live step, 1 rig, IK", "blender_fps_1_ik", _fmt(f["blender_fps_1_ik"], fps),
         f"{PAPER['single']} (single user, with IK)"),
        ("Blender live step, 6 rigs, IK", "blender_fps_6_ik", _fmt(f["blender_fps_6_ik"], fps),
         f"{PAPER['multi']} (multi-user, with IK)"),
        ("IK cost, 1 rig (FK frames/s ÷ IK frames/s)", "ik_cost_ratio_1", _fmt(f["ik_cost_ratio_1"], x, 2), "—"),
        ("IK cost, 6 rigs", "ik_cost_ratio_6", _fmt(f["ik_cost_ratio_6"], x, 2), "—"),
        ("Action classifier, per frame (mean, decisions included)", "classifier_ms_per_frame",
         _fmt(f["classifier_ms_per_frame"], ms, 2), "—"),
        ("Action classifier, a frame that decides", "classifier_ms_per_decision",
         _fmt(f["classifier_ms_per_decision"], ms, 2), "—"),
        ("Online coach, per frame (OnlineCoach.push, mean / p95 wall; mean CPU)", "coach_ms_per_frame",
         f"{_fmt(f.get('coach_ms_per_frame'), ms, 2)} / {_fmt(f.get('coach_ms_p95'), ms, 2)}; "
         f"{_fmt(f.get('coach_cpu_ms_per_frame'), ms, 2)} CPU", "≤ 1 ms (docs/EVALUATION.md §7)"),
        ("Live frame with IK + classifier, 1 performer (budget 33.3 ms)", "live_frame_ms_1",
         _fmt(f["live_frame_ms_1"], ms, 2), "—"),
        ("Live frame with IK + classifier, 6 performers", "live_frame_ms_6", _fmt(f["live_frame_ms_6"], ms, 2), "—"),
        ("Receive latency p50 / p95 (reader send stamp → client)", "latency_recv_ms_p50/_p95",
         f"{_fmt(f['latency_recv_ms_p50'], ms, 2)} / {_fmt(f['latency_recv_ms_p95'], ms, 2)}", "—"),
        ("Reader → pose written p50 / p95, 1 performer", "latency_ms_p50/_p95",
         f"{_fmt(f['latency_ms_p50'], ms, 2)} / {_fmt(f['latency_ms_p95'], ms, 2)}", "—"),
        ("Reader → pose written p50 / p95, 6 performers", "latency6_ms_p50/_p95",
         f"{_fmt(f['latency6_ms_p50'], ms, 2)} / {_fmt(f['latency6_ms_p95'], ms, 2)}", "—"),
        (f"FK bake vs `bpy.ops.nla.bake`, {_fmt(n)} frames (speed-up)", "bake_fk_speedup_vs_nla",
         _fmt(f["bake_fk_speedup_vs_nla"], x), "—"),
        ("  seconds: ours / `nla.bake` (CPU-time speed-up)", "bake_fk_seconds / bake_fk_nla_seconds",
         f"{_fmt(f.get('bake_fk_seconds'), ' s', 2)} / {_fmt(f.get('bake_fk_nla_seconds'), ' s', 2)} "
         f"({_fmt(f.get('bake_fk_speedup_vs_nla_cpu'), x)})", "—"),
        ("  largest key difference between the two (frames over 0.01°)", "bake_fk_max_diff_deg",
         f"{_fmt(f['bake_fk_max_diff_deg'], '°')} ({_fmt(f.get('bake_fk_frames_over_0_01_deg'))})", "—"),
        (f"Visual (IK) bake vs `nla.bake(visual_keying=True)`, {_fmt(n)} frames", "bake_visual_speedup_vs_nla",
         _fmt(f["bake_visual_speedup_vs_nla"], x, 2), "—"),
        ("  seconds: ours / `nla.bake` (CPU-time speed-up)", "bake_visual_seconds / bake_visual_nla_seconds",
         f"{_fmt(f.get('bake_visual_seconds'), ' s', 2)} / {_fmt(f.get('bake_visual_nla_seconds'), ' s', 2)} "
         f"({_fmt(f.get('bake_visual_speedup_vs_nla_cpu'), x, 2)})", "—"),
        ("  largest key difference between the two (frames over 0.01°)", "bake_visual_max_diff_deg",
         f"{_fmt(f['bake_visual_max_diff_deg'], '°')} ({_fmt(f.get('bake_visual_frames_over_0_01_deg'))})", "—"),
        ("  bones over 0.01° (largest) / every other bone", "bake_visual_bones_over_0_01_deg",
         f"{_bones(f.get('bake_visual_bones_over_0_01_deg'))} / "
         f"{_fmt(f.get('bake_visual_max_diff_deg_other_bones'), '°')}", "—"),
        ("  per frame: ours / `nla.bake` (ours without the IK target step)", "bake_visual_ms_per_frame",
         f"{_fmt(f.get('bake_visual_ms_per_frame'), ms, 3)} / {_fmt(f.get('bake_visual_nla_ms_per_frame'), ms, 3)} "
         f"({_fmt(f.get('bake_visual_blender_ms_per_frame'), ms, 3)})", "—"),
        ("  frame by frame instead (one depsgraph update per frame), per frame",
         "bake_visual_frame_by_frame_ms_per_frame", _fmt(f.get("bake_visual_frame_by_frame_ms_per_frame"), ms, 3),
         "—"),
        ("  IK target step, whole take at once (`IKRig.compute_take`) / per frame (`IKRig.compute`)",
         "ik_targets_take_ms_per_frame / ik_targets_ms_per_frame",
         f"{_fmt(f.get('ik_targets_take_ms_per_frame'), ms, 3)} / {_fmt(f.get('ik_targets_ms_per_frame'), ms, 2)}",
         "—"),
        *batch_bench.table_rows(f, _fmt),
        ("Peak memory (largest process)", "peak_memory_mb", _fmt(f["peak_memory_mb"], " MB", 0), "—"),
    ] + osc_latency_rows(f)


def render(f: dict) -> str:
    m = f.get("machine", {})
    lines = [
        "# Benchmarks",
        "",
        "Measured by `make bench`, which runs:",
        "",
        "```sh",
        COMMAND,
        "```",
        "",
        f"Date: {f.get('date_utc', 'n/a')}. Machine: {m.get('cores')} cores, {m.get('cpu')}, "
        f"{m.get('memory_gb')} GB, Python {m.get('python')}, bpy {m.get('bpy')}, {m.get('platform')}. "
        f"The run took {_fmt(f.get('bench_seconds'), ' s', 0)}; 1-minute load average "
        f"{_fmt(f.get('load_average_1min', {}).get('before'), '', 2)} before, "
        f"{_fmt(f.get('load_average_1min', {}).get('after'), '', 2)} after (other processes share this machine). "
        f"Every process it starts imports the package from bytecode, as an installed package does (the "
        f"{_fmt(f.get('bench_modules_compiled'))} modules are compiled first: this machine sets "
        f"`PYTHONDONTWRITEBYTECODE=1`)."
        + (" **Quick run (`--quick`): small sizes, figures not to be quoted.**" if f.get("quick") else ""),
        "",
        "The paper's column is Kang et al. 2019, Table 1: their Unity/C# system on an Intel i7-6700 "
        "with one Kinect v2. It is another machine, another engine and another workload, so it stands "
        "beside our figures for context only; no ratio between the two columns means anything.",
        "",
        "| what | key in `out/bench.json` | this machine | paper (i7-6700, Unity) |",
        "|---|---|---|---|",
    ]
    lines += [f"| {a} | `{b}` | {c} | {d} |" for a, b, c, d in rows(f)]
    lines += [
        "",
        "## How each figure is measured",
        "",
        "* **Core frames/s** (`core_fps_*`): `bench.synthetic.bench_core` — deterministic moving bodies "
        "(`synthetic_bodies`) through `process_many` (camera → world, relabel and turning filter, retarget, "
        "root motion) on the Mixamo preset bound to the measured Y Bot skeleton; one frame = every performer "
        "updated. No bpy.",
        "* **Blender frames/s** (`blender_fps_*`): the bundled test character `test_blend/mixamo.blend` "
        "(Y Bot skeleton, 65 bones, skinned body mesh), copied to 6 rigs for the multi-performer figure; per "
        "frame the numpy pipeline for every performer, `PoseWriter.write` (bulk `foreach_set`) per rig and one "
        "`view_layer.update()` (depsgraph, armature and mesh deformation). With IK (`*_ik`), `IKRig.setup()` "
        "on every rig and, per frame, the IK targets computed (`IKRig.compute`) and placed (`IKRig.apply`) "
        "before the update. Frames measured: "
        f"{f.get('live_frames_measured', {}).get('1', 'n/a')} (1 rig), "
        f"{f.get('live_frames_measured', {}).get('6', 'n/a')} (6 rigs), after 10 warm-up frames.",
        "* **IK cost** (`ik_cost_ratio_*`): `blender_fps_N / blender_fps_N_ik`.",
        "* **Classifier** (`classifier_ms_*`): `core.actions.ActionRecognizer.push` with the bundled model "
        f"(`models/actions_default.npz`) on {_fmt(f.get('classifier_decisions'))} decisions; `live_frame_ms_N` "
        "adds it (per performer) to the IK live step, against the 33.3 ms a 30 fps sensor allows; "
        f"with all six deciding on the same frame: {_fmt(f.get('live_frame_ms_6_all_deciding'), ' ms', 2)}.",
        "* **Online coach** (`coach_ms_*`): `bench.core_bench.coach_cost` — `core.coach.OnlineCoach.push` with "
        "the bundled `squat` reference (angles and pose) on the deterministic moving body of `synthetic_bodies` "
        f"at 30 fps, {_fmt(f.get('coach_frames'))} pushes; every push runs the coach's own turning filter, every "
        "second one (the coach samples at 15 Hz) also the angles, their confidence, the pose and one column of "
        "the cyclic alignment; a push that closes a repetition scores it. The CPU figure is this process's "
        "CPU time over the pushes (`time.process_time`), which other work on the machine inflates least.",
        "* **Receive latency** (`latency_recv_ms_*`): `reader.bench.receive_latency` — the real reader "
        "subprocess replaying a 1-performer take at 30 fps (its own clock pacing) into a `ReaderClient`; "
        "from the reader's `sent` stamp to the client's I/O thread having parsed the line "
        f"({_fmt(f.get('latency_recv_frames'))} frames).",
        "* **OSC sender latency** (`osc_latency_ms_*_<profile>`): `bench.osc_latency` — each sender's encoder "
        "(`tests/core/osc_senders.py`) sends a recorded take over UDP to the real reader at 30 fps in real time; "
        "from the wall clock after the sender's last datagram of a frame to the reader's `sent` stamp on that "
        f"frame ({_fmt(f.get('osc_latency_frames'))} frames per profile).",
        "* **Reader → pose latency** (`latency_ms_*`, `latency6_ms_*`): the real reader replaying a "
        f"{_fmt(f.get('latency_seconds'), ' s', 0)} take of 1 or 6 bodies at 30 fps, ticked every 1/60 s like "
        f"the modal operator's timer; path: {f.get('latency_method', 'n/a')} (FK; the session stamps each "
        "sample when the pipeline has produced the poses it then writes). The first second (imports, "
        "calibration) is dropped. It includes the wait for the next tick (up to 16.7 ms) and, with 6 performers, "
        "the other performers' work in the same tick."
        + (f" `CaptureSession` could not be used: {f['latency_session_error']}; the same steps ran without it."
           if f.get("latency_session_error") else ""),
        "* **Bakes** (`bake_*`): the same poses (the pipeline run over a "
        f"{_fmt(f.get('bake_frames'))}-frame take) on the same rig. FK: `blender.rig.pose.bake_fk` (arrays → "
        "F-curves in bulk) against `bpy.ops.nla.bake` of that FK action (selected mapped bones, frame by frame). "
        "Visual: `blender.rig.ik.run_take` + `bake_fk`, against `nla.bake(visual_keying=True)` of the FK action "
        "with the IK constraints active and their targets, poles, influences and finger curls keyed. `run_take` "
        "computes the IK targets for the whole take first (stateless steps vectorised, the contact and hold "
        f"state machine in a lean loop), then evaluates {_fmt(f.get('bake_visual_batch_frames'))} frames per "
        "depsgraph update: as many temporary copies of the rig (each with its own pose and target empties, "
        "all sharing one trimmed copy of the Armature data that holds only the bones a constraint reaches and "
        "their parents) are posed with `foreach_set`, one `view_layer.update()` evaluates them all (on both "
        "cores), and their poses are read back; bones no constraint reaches key their basis. The "
        "target step is inside our time (that is what baking a take costs); measured alone, over the whole "
        "take, it is the figure in brackets subtracted. The frame-by-frame row is `run_take_frames` (the "
        f"reference the tests compare the batched path with) over the first "
        f"{_fmt(f.get('bake_visual_frame_by_frame_frames'))} frames. `nla.bake`'s keys "
        "are recorded from a frame-by-frame pass (what it wrote and placed each frame), which is not timed "
        f"({_fmt(f.get('bake_visual_nla_target_seconds'), ' s', 1)}): `nla.bake` is given its input for free. "
        "The two methods' keys are compared on every keyed bone and frame (rotation angle between the "
        "quaternions). Speed-ups are wall-clock; the CPU-time ratio (`*_cpu`) is beside it because other "
        "processes share this machine."
        + (f" The visual keys differ beyond 0.01° only on {_bones(f['bake_visual_bones_over_0_01_deg'])}: "
           "`run_take` turns bones after the constraints are evaluated (the feet: `IKRig.keep_feet` keeps their "
           "captured orientation), a step `nla.bake` does not have; every other bone agrees within "
           f"{_fmt(f.get('bake_visual_max_diff_deg_other_bones'), '°')}."
           if f.get("bake_visual_bones_over_0_01_deg") else ""),
        batch_bench.method_note(f, _fmt),
        "* **Peak memory**: the largest resident set of any benchmark process (`ru_maxrss`: this process, "
        "the Blender parts, the bake and reader subprocesses).",
        "",
        "Speed is never asserted in the tests; `tests/blender/test_bench.py` runs `bench --quick` and checks "
        "that every key is present and finite.",
        "",
    ]
    return "\n".join(lines)


def write_table(path: str | os.PathLike, figures: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(figures), encoding="utf-8")
    return path
