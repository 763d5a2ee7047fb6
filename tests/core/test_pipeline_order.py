"""Order of the performer chain (docs/DESIGN.md#the-chain): relabel and turning filter on the raw body, smoothing after the relabel."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import presets as P
from kinect_retarget.core import retarget as R
from kinect_retarget.core.chest_yaw import ARM_JOINTS
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings
from kinect_retarget.core.skeleton import J
from kinect_retarget.core.turning import SHOULDERS, TurningSettings, run_filter
from tests.core._retarget_rigs import ybot_rest
from tests.core.turning_bodies import sensed, turn_profile, turned


@pytest.fixture(scope="module")
def rig():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


@pytest.fixture(scope="module")
def turning_take():
    t, yaw = turn_profile()
    truth = turned(yaw)
    p, st = sensed(truth, yaw, swap_deg=90.0, noise=0.01, rng=np.random.default_rng(5))
    return t, yaw, truth, p, st


@pytest.mark.parametrize("smoothing,params", [("one_euro", {}), ("holt", {"preset": "smooth"})])
def test_the_smoother_does_not_change_the_turning_decision(rig, turning_take, smoothing, params):
    """By default the filter's yaw is the same with any smoother: the smoother's lag never reaches the turn."""
    t, yaw, truth, p, st = turning_take
    plain = PerformerPipeline(rig, PipelineSettings(use_root=False)).run(t, p, st)
    smooth = PerformerPipeline(rig, PipelineSettings(use_root=False, smoothing=smoothing,
                                                     smoothing_params=params)).run(t, p, st)
    alone = run_filter(t, p, st, TurningSettings())
    assert np.array_equal(plain.yaw_deg, smooth.yaw_deg)
    assert np.allclose(smooth.yaw_deg, alone["yaw_deg"])
    # ... while the positions given to retargeting are smoothed (less jitter than the relabelled input).
    # The shoulders and the arms carried with them are placed by the chest drive (its own smoothing,
    # tests/core/test_torso_drive.py), not by this smoother: they are left out here.
    own = [j for j in range(p.shape[1]) if j not in set(SHOULDERS) | {int(a) for arm in ARM_JOINTS for a in arm}]
    second = np.diff(smooth.filtered_joints[:, own], 2, axis=0)
    raw_second = np.diff(alone["positions"][:, own], 2, axis=0)
    assert np.sqrt(np.nanmean(second ** 2)) < 0.7 * np.sqrt(np.nanmean(raw_second ** 2))


def test_smoothing_runs_on_relabelled_joints(rig, turning_take):
    """Back-facing, the smoothed left shoulder is the anatomical left one (labels fixed before smoothing)."""
    t, yaw, truth, p, st = turning_take
    res = PerformerPipeline(rig, PipelineSettings(use_root=False, smoothing="one_euro")).run(t, p, st)
    back = np.abs(((yaw + 180.0) % 360.0) - 180.0) > 120.0  # clearly back-facing frames
    assert back.sum() > 10
    left, right = J["ShoulderLeft"], J["ShoulderRight"]
    err_kept = np.linalg.norm(res.filtered_joints[back, left] - truth[back, left], axis=-1)
    err_swapped = np.linalg.norm(res.filtered_joints[back, left] - truth[back, right], axis=-1)
    assert np.median(err_kept) < 0.05 < np.median(err_swapped)


def test_the_drawn_order_is_kept_as_an_option(rig, turning_take):
    """``turning_on_smoothed``: the filter sees the smoothed body, so its yaw differs from the filter alone."""
    t, yaw, truth, p, st = turning_take
    settings = PipelineSettings(use_root=False, smoothing="one_euro", turning_on_smoothed=True)
    res = PerformerPipeline(rig, settings).run(t, p, st)
    alone = run_filter(t, p, st, TurningSettings())
    assert not np.allclose(res.yaw_deg, alone["yaw_deg"])
    assert np.median(np.abs((res.yaw_deg - yaw + 180.0) % 360.0 - 180.0)) < 6.0
