"""Baking fault-injected simulator takes: the Hips stay within the bounds and near the truth, IK on and off."""

from __future__ import annotations

import subprocess
import sys

import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.cli import eval_faults, eval_root  # noqa: E402
from kinect_retarget.cli.eval_root import score_bake  # noqa: E402
from kinect_retarget.core.rootbounds import FULL_CROUCH, HIGH, SINK  # noqa: E402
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
    return eval_faults.write_fault_take("hop legs_occluded", HOP, ("legs_occluded",), tmp_path_factory.mktemp("takes"))


@pytest.mark.parametrize("use_ik", [False, True])
def test_a_fault_take_bakes_within_the_bounds(mixamo, occluded, use_ik):
    """A row of the root_bounds table for a simulated take: the bounds of core.rootbounds and the truth."""
    assert eval_root.truth_take_path(occluded).is_file()
    row = score_bake(mixamo, occluded, use_ik=use_ik)
    assert row["bad_frames"] == 0, row
    assert row["high"] < HIGH and row["sink"] <= SINK and row["low"] >= FULL_CROUCH, row
    assert row["median_m"] <= 0.05 and row["p95_m"] <= 0.15, row
    assert passes(row) and row["ok"]
    assert any("plausibility gate" in n for n in row["notes"])


def test_a_take_without_a_truth_has_no_error_columns(mixamo, tmp_path):
    take, _truth = bvh.simulate_bvh(HOP, seed=1, faults=("joint_jump",))
    path = tmp_path / "jump.krec"
    write_krec(path, take)
    row = score_bake(mixamo, path, use_ik=False)
    assert "median_m" not in row and "ok" not in row and row["bad_frames"] == 0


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
