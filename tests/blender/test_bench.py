"""``bench --quick`` end to end: every figure of out/bench.json is there and finite, and the table names them.

Speed is never asserted: only that each benchmark ran and measured something.
The bpy parts run in subprocesses of this interpreter (bpy 4.5 or 5.0.1).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import REQUIRED_KEYS
from tests.conftest import REPO


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bench")
    out, table = folder / "bench.json", folder / "BENCHMARKS.md"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "bench", "--out", str(out), "--table", str(table),
                           "--quick"], capture_output=True, text=True, env=env, cwd=folder, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), table.read_text(), proc


def test_every_key_present_and_finite(quick_bench):
    figures, _, _ = quick_bench
    bad = {k: figures.get(k) for k in REQUIRED_KEYS
           if not isinstance(figures.get(k), (int, float)) or not math.isfinite(figures[k])}
    assert not bad, bad
    for key in ("core_fps_1", "core_fps_6", "blender_fps_1", "blender_fps_6", "blender_fps_1_ik", "blender_fps_6_ik",
                "latency_recv_ms_p50", "latency_ms_p50", "latency6_ms_p50", "bake_fk_speedup_vs_nla",
                "bake_visual_speedup_vs_nla", "batch_speedup_2_jobs", "peak_memory_mb", "classifier_ms_per_frame"):
        assert figures[key] > 0, key
    assert figures["latency_ms_p95"] >= figures["latency_ms_p50"]
    assert figures["latency6_ms_p95"] >= figures["latency6_ms_p50"]
    assert figures["ik_cost_ratio_1"] == pytest.approx(figures["blender_fps_1"] / figures["blender_fps_1_ik"])
    assert figures["quick"] is True
    # the batch worker's profile: the stages a take runs through add up to no more than the take
    top = sum(figures[f"batch_profile_cpu_s_{k}"] for k in ("read", "reload", "bind", "pipeline", "ik", "keys", "dump"))
    assert figures["batch_profile_cpu_s_pipeline"] > 0 and figures["batch_profile_cpu_s_ik"] > 0
    assert top <= figures["batch_profile_cpu_s_total"] + 1e-9 and figures["batch_profile_frames"] == 15
    wall = sum(figures[f"batch_profile_wall_s_{k}"] for k in ("read", "reload", "bind", "pipeline", "ik", "keys", "dump"))
    assert figures["batch_profile_wall_s_ik"] > 0 and wall <= figures["batch_profile_wall_s"] + 1e-9


def test_bakes_agree_and_batch_outputs_identical(quick_bench):
    figures, _, _ = quick_bench
    # both bake methods key the same poses: on a short take they agree far inside the 0.01° the bake is held to
    assert figures["bake_fk_max_diff_deg"] < 0.01
    assert figures["bake_fk_bones_compared"] >= 10
    # and the visual (IK) bake keys what Blender evaluates with the constraints live (nla.bake): its reference
    # must key every bone a pose writes, the spine bones that share the chest twist too (it once keyed only
    # the mapped ones and read up to 7.9° off on the arms and spine)
    assert figures["bake_visual_max_diff_deg"] < 0.01, figures.get("bake_visual_bones_over_0_01_deg")
    assert figures["bake_visual_bones_compared"] >= figures["bake_fk_bones_compared"]
    assert figures["batch_outputs_identical"] is True
    assert figures["batch_checked_one_by_one"] >= 1


def test_the_package_is_measured_from_bytecode(quick_bench):
    """Every module of the package is compiled before anything is timed, as an installed package is."""
    figures, table, _ = quick_bench
    modules = [p for p in (REPO / "kinect_retarget").rglob("*.py") if "__pycache__" not in p.parts]
    assert figures["bench_modules_compiled"] >= len(modules) > 100
    assert all(Path(importlib.util.cache_from_source(str(p))).is_file() for p in modules)
    assert f"the {figures['bench_modules_compiled']:,} modules are compiled first" in table


def test_machine_is_described(quick_bench):
    figures, _, _ = quick_bench
    m = figures["machine"]
    assert m["cores"] == os.cpu_count()
    assert m["cpu"] and m["python"] and m["bpy"]
    import bpy

    assert m["bpy"] == bpy.app.version_string


def test_table_names_every_figure_and_the_paper(quick_bench):
    figures, table, _ = quick_bench
    for key in ("core_fps_1", "blender_fps_6_ik", "latency6_ms_p50", "bake_visual_speedup_vs_nla",
                "batch_speedup_2_jobs", "peak_memory_mb"):
        assert f"`{key}" in table, key
    assert "i7-6700" in table and "60 fps" in table and "50 fps" in table
    assert "python -m kinect_retarget bench --out out/bench.json --table docs/BENCHMARKS.md" in table
    assert "Quick run" in table
    assert "n/a" not in table.split("## How")[0]  # every row of the table has a number


def test_without_bpy_bench_is_refused_clearly(tmp_path):
    """A Python without bpy gets exit code 2 and one line saying what to run instead."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    code = ("import sys, importlib.util; real = importlib.util.find_spec; "
            "importlib.util.find_spec = lambda n, *a: None if n == 'bpy' else real(n, *a); "
            "from kinect_retarget.cli import main; sys.exit(main(['bench', '--out', sys.argv[1], '--quick']))")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "b.json")], capture_output=True, text=True,
                          env=env, timeout=60)
    assert proc.returncode == 2
    assert "bpy" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "b.json").exists()


def test_dump_comparison_sees_one_changed_value(tmp_path):
    from bench.batch_bench import _dumps_equal

    a = {"time": np.arange(5.0), "heads": np.full((1, 5, 3, 3), np.nan), "bone_names": np.array(["a", "b", "c"])}
    np.savez(tmp_path / "a.npz", **a)
    np.savez(tmp_path / "b.npz", **a)
    assert _dumps_equal(tmp_path / "a.npz", tmp_path / "b.npz")  # NaN equals NaN
    b = {**a, "heads": a["heads"].copy()}
    b["heads"][0, 4, 2, 1] = 0.5
    np.savez(tmp_path / "c.npz", **b)
    assert not _dumps_equal(tmp_path / "a.npz", tmp_path / "c.npz")
    np.savez(tmp_path / "d.npz", **{k: v for k, v in a.items() if k != "time"})
    assert not _dumps_equal(tmp_path / "a.npz", tmp_path / "d.npz")


def test_rotation_difference_of_two_actions_is_the_angle_between_their_keys():
    """Known angles, a sign flip (same rotation) and a tiny angle float32 keys still resolve."""
    import bpy

    from bench.blender_bench import agreement, rotation_differences_deg
    from kinect_retarget.blender.rig import anim

    arm = bpy.data.objects.new("Arm", bpy.data.armatures.new("Arm"))
    bpy.context.scene.collection.objects.link(arm)
    frames = np.arange(1.0, 4.0)
    angles_deg = np.array([0.0, 0.005, 30.0])
    half = np.radians(angles_deg) / 2
    base = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    turned = np.stack([np.cos(half), np.zeros(3), np.sin(half), np.zeros(3)], axis=1)
    turned[0] *= -1.0  # -q is the same rotation as q
    actions = []
    for name, q in (("a", base), ("b", turned)):
        act, slot = anim.new_action(name, arm)
        anim.write_channels(act, slot, frames, {('pose.bones["Bone"].rotation_quaternion', c): q[:, c]
                                                for c in range(4)})
        actions.append((act, slot))
    diff = rotation_differences_deg(actions[0], actions[1], ["Bone"], 3)
    assert diff[:, 0] == pytest.approx(angles_deg, abs=2e-4)
    summary = agreement("x", diff, ["Bone"])
    assert summary["x_frames_over_0_01_deg"] == 1
    assert summary["x_worst"] == "Bone at frame 3"
    from kinect_retarget.errors import RigError

    with pytest.raises(RigError, match="not keyed"):
        rotation_differences_deg(actions[0], actions[1], ["Other"], 3)


@pytest.mark.parametrize("flag", ["--out", "--table"])
def test_unwritable_output_is_refused_before_measuring(tmp_path, flag):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    args = {"--out": str(tmp_path / "b.json"), "--table": None}
    args[flag] = str(blocker / "sub" / "x.out")  # its parent would have to be made inside a file
    argv = ["bench", "--quick", "--out", args["--out"]] + (["--table", args["--table"]] if args["--table"] else [])
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", *argv], capture_output=True, text=True, env=env,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert flag in proc.stderr and "a_file" in proc.stderr
    assert "bench:" not in proc.stderr  # no part ran
    assert not (tmp_path / "b.json").exists()
