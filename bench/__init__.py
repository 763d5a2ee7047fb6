"""``make bench``: the project's performance figures, measured on this machine (docs/DESIGN.md#command-line).

``runner.run_all`` runs every part and writes ``out/bench.json`` and the
table in ``docs/BENCHMARKS.md``. Parts that need bpy (``blender_bench``) run in
their own Blender-module subprocess, so one part's scene, memory and
depsgraph never affect another; the rest (``core_bench``, ``batch_bench``)
are plain numpy and subprocesses. Nothing here asserts a speed.
"""

# Every figure ``out/bench.json`` must hold (docs/DESIGN.md#command-line plus the items the issues ask for).
REQUIRED_KEYS = (
    "core_fps_1", "core_fps_6",
    "blender_fps_1", "blender_fps_6", "blender_fps_1_ik", "blender_fps_6_ik",
    "ik_cost_ratio_1", "ik_cost_ratio_6",
    "latency_recv_ms_p50", "latency_recv_ms_p95",
    "latency_ms_p50", "latency_ms_p95", "latency6_ms_p50", "latency6_ms_p95",
    "bake_fk_speedup_vs_nla", "bake_visual_speedup_vs_nla",
    "bake_fk_max_diff_deg", "bake_visual_max_diff_deg", "bake_frames",
    "classifier_ms_per_frame", "classifier_ms_per_decision", "coach_ms_per_frame",
    "live_frame_ms_1", "live_frame_ms_6",
    "peak_memory_mb", "batch_speedup_2_jobs",
)
