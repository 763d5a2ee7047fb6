"""The per-performer pipeline: live step == offline run, batched performers, filter in the chain, bad frames."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.io.bvh import simulate_bvh
from kinect_retarget.core import retarget as R
from kinect_retarget.core.coords import estimate_pose_from_feet
from bench.synthetic import bench_core, synthetic_bodies
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings, hip_line_yaw_deg, process_many
from kinect_retarget.core.skeleton import J
from tests.conftest import SAMPLES
from tests.core._retarget_rigs import world_heads, ybot_rest

TAKE = SAMPLES / "labanotation" / "Ges03_drawlines.csv"


@pytest.fixture(scope="module")
def rig():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


@pytest.fixture(scope="module")
def real_take():
    from kinect_retarget.io import read_take

    if not TAKE.exists():
        pytest.skip("samples/labanotation not committed yet")
    t, p, s = read_take(TAKE).arrays()
    return t, p, s, estimate_pose_from_feet(p, s)


@pytest.mark.parametrize("use_filter", [False, True])
def test_live_steps_equal_the_offline_run(rig, real_take, use_filter):
    t, p, s, cam = real_take
    n = 60
    settings = PipelineSettings(use_filter=use_filter, use_root=True, calibration_frames=n)
    offline = PerformerPipeline(rig, settings, camera=cam).run(t[:n], p[:n], s[:n])
    live = PerformerPipeline(rig, settings, camera=cam)
    steps = [live.step(t[i], p[i], s[i]) for i in range(n)]
    quats = np.stack([r.quats for r in steps])
    assert np.allclose(np.abs((quats * offline.quats).sum(-1)), 1.0, atol=1e-9)
    assert np.allclose([r.yaw_deg for r in steps], offline.yaw_deg)
    # Live root motion calibrates on the frames seen so far; by the last frame it has seen them all.
    assert np.allclose(steps[-1].root_location, offline.root_location[-1], atol=1e-6)
    assert np.allclose(offline.input_joints, cam.apply(p[:n]))


def test_process_many_batches_performers_like_separate_pipelines(rig):
    bodies = synthetic_bodies(3, 40)
    bodies[1, 10:15, J["ElbowRight"]] = np.nan  # one performer loses an elbow for a while
    solo = [PerformerPipeline(rig) for _ in range(3)]
    many = [PerformerPipeline(rig) for _ in range(3)]
    for f in range(40):
        batch = process_many(many, f / 30.0, bodies[:, f])
        for k in range(3):
            one = solo[k].step(f / 30.0, bodies[k, f])
            assert np.allclose(np.abs((one.quats * batch[k].quats).sum(-1)), 1.0, atol=1e-9)
            assert np.allclose(one.root_location, batch[k].root_location)
            assert one.yaw_deg == pytest.approx(batch[k].yaw_deg)


def test_filtered_yaw_defines_character_space(rig, real_take):
    t, p, s, cam = real_take
    res = PerformerPipeline(rig, PipelineSettings(use_filter=True, torso_drive="pelvis"), camera=cam).run(t, p, s)
    raw = hip_line_yaw_deg(res.input_joints)
    ok = np.isfinite(raw)
    # The correction is the filtered yaw minus the raw hip-line yaw the retarget saw, wrapped.
    want = (res.yaw_deg - raw + 180.0) % 360.0 - 180.0
    assert np.allclose(res.yaw_correction_deg[ok], want[ok], atol=1e-6)
    # And the hips really face the filtered yaw: the rig's hip line turns with it.
    direct = R.retarget_frames(rig, R.rotate_about_z(res.input_joints, np.radians(res.yaw_correction_deg)[:, None]))
    assert np.allclose(np.abs((direct.local * res.quats).sum(-1)), 1.0, atol=1e-9)


def test_a_turn_through_the_back_is_relabelled_before_retargeting(rig):
    simulator = pytest.importorskip("kinect_retarget.core.simulator")
    bvh = SAMPLES / "bvh" / "131_03.bvh"
    if not bvh.exists():
        pytest.skip("samples/bvh/131_03.bvh not committed yet")
    take, truth = simulate_bvh(bvh, noise=False)
    t, p, s = take.arrays()
    camera = simulator.world_pose(truth)
    swapped = np.asarray(truth["swapped"], dtype=bool)[: len(t)]
    assert swapped.any(), "the 475° hop must show back-facing label swaps"
    raw = PerformerPipeline(rig, PipelineSettings(use_filter=False, use_root=False), camera=camera).run(t, p, s)
    filt = PerformerPipeline(rig, PipelineSettings(use_filter=True, use_root=False,
                                                   swaps_when_back_facing=True), camera=camera).run(t, p, s)
    truth_yaw = np.asarray(truth["yaw_deg"])[: len(t)]

    def rig_yaw(res):
        heads = world_heads(rig.rest, res.quats)
        left, right = rig.rest.index("mixamorig:LeftUpLeg"), rig.rest.index("mixamorig:RightUpLeg")
        return hip_line_yaw_deg(np.stack([heads[:, left], heads[:, right]], axis=1), pair=(0, 1))

    def wrap(a):
        return (a + 180.0) % 360.0 - 180.0

    # Unfiltered, the sensor's swapped labels turn the character around while the performer's back is turned.
    err_raw = np.abs(wrap(rig_yaw(raw) - truth_yaw))
    assert np.median(err_raw[swapped]) > 90.0
    # Filtered and relabelled, the character faces the filtered yaw on every frame (character space, docs/DESIGN.md#yaw).
    err = np.abs(wrap(rig_yaw(filt) - filt.yaw_deg))
    assert np.percentile(err, 95) < 5.0
    assert np.median(np.abs(wrap(rig_yaw(filt) - truth_yaw))[swapped]) < 45.0


def test_vanished_bodies_and_nan_frames_hold_the_pose(rig, real_take):
    t, p, s, cam = real_take
    p = p[:40].copy()
    s = s[:40].copy()
    p[10:20] = np.nan
    s[10:20] = 0
    res = PerformerPipeline(rig, PipelineSettings(use_filter=True), camera=cam).run(t[:40], p, s)
    assert np.isfinite(res.quats).all() and np.isfinite(res.root_location).all()
    assert not res.valid[10:20].any()
    assert np.allclose(res.quats[10:20], res.quats[9])
    assert np.allclose(res.root_location[10:20], res.root_location[9])


def test_benchmark_entry_point_reports_frames_per_second():
    fps = bench_core(2, 20)
    assert np.isfinite(fps) and fps > 0
