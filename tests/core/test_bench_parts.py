"""The bpy-free benchmark pieces: inputs written to disk, the classifier and core figures, the Markdown table."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from bench import REQUIRED_KEYS
from bench.core_bench import classifier_cost, coach_cost, core_fps
from bench.report import render
from bench.takes import machine_info, simulated_takes, synthetic_take
from kinect_retarget.io.krec import read_krec
from tests.conftest import REPO


def test_bench_modules_do_not_import_bpy():
    code = ("import sys; import bench.runner, bench.batch_bench, "
            "kinect_retarget.cli.bench; print('bpy' in sys.modules, 'mathutils' in sys.modules)")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


def test_synthetic_take_round_trips_with_every_performer(tmp_path):
    path = synthetic_take(tmp_path / "six.krec", 6, 45)
    take = read_krec(path)
    assert len(take.frames) == 45 and take.header.space == "blender_world"
    assert [len(f.bodies) for f in take.frames] == [6] * 45
    assert np.allclose(np.diff([f.t for f in take.frames]), 1 / 30)
    _, p, s = take.arrays("3")
    assert p.shape == (45, 25, 3) and np.isfinite(p).all() and (s == 2).all()


def test_simulated_batch_takes_differ_from_each_other(tmp_path):
    paths = simulated_takes(tmp_path, 2, seconds=1.0)
    a, b = (read_krec(p) for p in paths)
    assert len(a.frames) == len(b.frames) == 30
    pa = a.arrays(a.body_ids[0])[1]
    pb = b.arrays(b.body_ids[0])[1]
    assert np.nanmax(np.abs(pa - pb)) > 0.05  # another camera angle and seed, not the same file twice


def test_core_and_classifier_figures_are_positive_and_finite():
    assert 0 < core_fps(2, 8) < math.inf
    c = classifier_cost(120)
    assert c["classifier_decisions"] >= 1
    assert 0 < c["classifier_ms_per_frame"] <= c["classifier_ms_per_decision"] + 1e-9


def test_online_coach_cost_is_measured_over_every_frame():
    c = coach_cost(40)
    assert c["coach_frames"] == 40
    assert 0 < c["coach_ms_per_frame"] < math.inf and c["coach_ms_p95"] > 0
    assert 0 < c["coach_cpu_ms_per_frame"] < math.inf


def test_machine_names_the_cpu_and_cores():
    m = machine_info("4.5.0")
    assert m["cores"] == os.cpu_count() and m["cpu"] and m["bpy"] == "4.5.0"


def _figures():
    f = {k: 1.5 for k in REQUIRED_KEYS}
    f.update(machine=machine_info("x"), date_utc="2026-01-01 00:00 UTC", bench_seconds=10.0, bake_frames=10_000,
             batch_takes=40, batch_outputs_identical=True, bake_visual_bones_over_0_01_deg={"mixamorig:LeftFoot": 3.0})
    return f


def test_table_has_a_row_per_figure_and_the_paper_beside_it():
    text = render(_figures())
    table = [ln for ln in text.splitlines() if ln.startswith("| ")]
    for key in ("core_fps_1", "core_fps_6", "blender_fps_1", "blender_fps_6", "blender_fps_1_ik", "blender_fps_6_ik",
                "latency_recv_ms_p50/_p95", "latency_ms_p50/_p95", "latency6_ms_p50/_p95", "bake_fk_speedup_vs_nla",
                "bake_visual_speedup_vs_nla", "peak_memory_mb", "batch_speedup_2_jobs", "classifier_ms_per_frame"):
        assert sum(f"`{key}`" in ln for ln in table) == 1, key
    assert "LeftFoot 3.00°" in text
    paper = [ln for ln in table if "60 fps" in ln or "50 fps" in ln]
    assert len(paper) == 4  # beside the four Blender frames/s figures, never divided into them
    assert "Quick run" not in text


@pytest.mark.parametrize("bad", [math.nan, None])
def test_missing_figure_reads_not_available(bad):
    f = _figures()
    f["latency_ms_p95"] = bad
    assert "n/a" in [ln for ln in render(f).splitlines() if "`latency_ms_p50/_p95`" in ln][0]
