"""Baking fault-injected simulator takes: the Hips stay within the bounds and near the truth, IK on and off."""

from __future__ import annotations

import subprocess
import sys

import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.cli import eval_faults  # noqa: E402
from kinect_retarget.evaluation.root_faults import passes  # noqa: E402
from kinect_retarget.io import bvh  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from tests.conftest import REPO, SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")
HOP = SAMPLES / "bvh" / "scaled_131_03.bvh"


@pytest.fixture(scope="module")
def mixamo(tmp_path_factory):
    path = make_fixtures.save_fixture("mixamo", tmp_path_factory.mktemp("rigs"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return path


@pytest.fixture(scope="module")
def occluded(tmp_path_factory):
    """Two people, the performer's legs hidden by the other (the second real failure, on the hop)."""
    take, truth = bvh.simulate_bvh(HOP, seed=1, faults=("legs_occluded",))
    path = tmp_path_factory.mktemp("takes") / "occluded.krec"
    write_krec(path, take)
    return take, truth, path


@pytest.mark.parametrize("use_ik", [False, True])
def test_a_fault_take_bakes_within_the_bounds(mixamo, occluded, use_ik, tmp_path):
    take, truth, path = occluded
    row = eval_faults.bake_and_score(take, truth, path, mixamo, use_ik=use_ik, work=tmp_path)
    assert row["frames_out"] == 0, row
    assert row["max_hips_ratio"] < 1.7 and row["min_foot_m"] > -0.02 and row["crouch_margin_m"] > -0.01
    assert row["median_m"] <= 0.05 and row["p95_m"] <= 0.15, row
    assert passes(row)
    assert any("plausibility gate" in n for n in row["notes"])


def test_the_bake_log_says_what_was_measured_and_held(mixamo, tmp_path):
    take, _ = bvh.simulate_bvh(HOP, seed=1, faults=("legs_mistracked",))
    path = tmp_path / "mistracked.krec"
    write_krec(path, take)
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "bake", str(path), "--rig", str(mixamo),
                           "--out", str(tmp_path / "o.blend"), "--no-ik"], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("body 1:")]
    assert len(lines) == 1 and "plausibility gate" in lines[0] and "ankle above knee" in lines[0]
