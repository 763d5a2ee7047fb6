"""The chest-yaw estimator (core.chest_yaw): through side-on without a flip, still without drift, signed by depth."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import metrics
from kinect_retarget.core.chest_yaw import ChestYawEstimator, ChestYawSettings, aligned_error, arm_weight, run_chest_yaw
from kinect_retarget.core.skeleton import J, TRACKED
from kinect_retarget.core.turning import TurningSettings
from kinect_retarget.errors import ConfigError

from .turning_bodies import sensed, turn_profile, turned

FRONTAL = 0.34  # the hand-made body's shoulder width (m)


def test_turn_through_side_on_and_back_has_no_flip():
    t, yaw = turn_profile()
    rng = np.random.default_rng(3)
    p, st = sensed(turned(yaw), yaw, noise=0.005, rng=rng)
    out = run_chest_yaw(t, p, st, TurningSettings(swaps=True))
    est = out["chest_yaw_deg"]
    assert np.isfinite(est).all()
    err = np.abs(est - yaw)
    assert metrics.flips(t, est, yaw)["count"] == 0
    assert np.median(err) < 3.0
    assert np.percentile(err, 95) < 8.0
    assert err.max() < 20.0  # never the mirrored or back-to-front reading


def test_slow_quarter_turn_tracks_the_width_across_side_on():
    yaw = np.concatenate([np.linspace(0.0, 130.0, 260), np.full(30, 130.0)])
    p = turned(yaw)
    est = ChestYawEstimator()
    out = np.array([est.update(p[i], None, FRONTAL) for i in range(len(yaw))])
    side_on = np.abs(yaw - 90.0) < 20.0
    assert np.abs(out - yaw)[side_on].max() < 6.0
    assert abs(out[-1] - 130.0) < 2.0


def test_still_performer_does_not_drift():
    n = 30 * 30
    yaw = np.full(n, 25.0)
    p, st = sensed(turned(yaw), yaw, noise=0.01, rng=np.random.default_rng(7))
    est = ChestYawEstimator()
    out = np.array([est.update(p[i], st[i], FRONTAL) for i in range(n)])
    first, last = out[30:120].mean(), out[-90:].mean()
    assert abs(last - first) < 1.5
    assert np.abs(out[30:] - 25.0).max() < 15.0
    assert np.std(out[30:]) < 5.0


@pytest.mark.parametrize("yaw", [35.0, -35.0, 150.0, -150.0])
def test_sign_comes_from_the_depth_order(yaw):
    p = turned(np.array([yaw]))[0]
    got = ChestYawEstimator().update(p, None, FRONTAL)
    assert got is not None and abs(got - yaw) < 2.0
    flipped = p.copy()  # the same widths with the shoulders' depth order swapped: the mirrored yaw
    flipped[[J["ShoulderLeft"], J["ShoulderRight"]], 1] = p[[J["ShoulderRight"], J["ShoulderLeft"]], 1]
    got = ChestYawEstimator().update(flipped, None, FRONTAL)
    assert got is not None and abs(got + yaw) < 2.0


def test_degenerate_shoulders_give_no_exception():
    est = ChestYawEstimator()
    p = turned(np.array([0.0]))[0]
    st = np.full(len(p), TRACKED, np.int8)
    flat = p.copy()
    flat[J["ShoulderRight"]] = flat[J["ShoulderLeft"]]  # both shoulders at one point
    assert est.update(flat, st, FRONTAL) is None
    nan = p.copy()
    nan[J["ShoulderLeft"]] = np.nan
    assert est.update(nan, st, FRONTAL) is None
    assert est.update(p, st, 0.0) is None  # no frontal width yet
    lost = st.copy()
    lost[J["ShoulderLeft"]] = 0
    assert est.update(p, lost, FRONTAL) is None
    first = est.update(p, st, FRONTAL)
    assert first is not None and abs(first) < 2.0
    assert est.update(flat, st, FRONTAL) == first  # holds the last value
    vertical = p.copy()
    vertical[J["ShoulderLeft"]] = vertical[J["ShoulderRight"]] + (0.0, 0.0, 0.3)  # width all in height
    assert np.isfinite(est.update(vertical, st, FRONTAL))
    wide = p.copy()
    wide[J["ShoulderLeft"], 0] += 0.5  # wider than frontal: facing, clipped
    assert np.isfinite(est.update(wide, st, FRONTAL))


def _arms(left_deg, right_deg):
    """Shoulders 0.34 m apart, each upper arm (0.3 m) at its elevation from hanging down, out to its side."""
    p = np.zeros((25, 3))
    for side, x, deg in (("Left", 0.17, left_deg), ("Right", -0.17, right_deg)):
        a = np.radians(deg)
        p[J[f"Shoulder{side}"]] = (x, 0.0, 1.4)
        p[J[f"Elbow{side}"]] = (x + np.sign(x) * 0.3 * np.sin(a), 0.0, 1.4 - 0.3 * np.cos(a))
    return p


def test_the_raised_arm_pull_reads_a_level_arm_and_pulls_a_one_sided_or_overhead_raise():
    s = ChestYawSettings()
    assert arm_weight(_arms(10.0, 10.0), s) == 1.0
    assert arm_weight(_arms(90.0, 90.0), s) == 1.0  # both arms out level, as in a trunk rotation
    assert arm_weight(_arms(90.0, 10.0), s) == pytest.approx(0.6)  # one arm level, the other down: still read
    assert arm_weight(_arms(150.0, 10.0), s) == 0.0  # an arm above the head, the other down
    assert arm_weight(_arms(150.0, 150.0), s) == 0.0  # both above the head
    assert arm_weight(_arms(130.0, 130.0), s) == pytest.approx(0.5)


def test_settings_are_checked():
    with pytest.raises(ConfigError):
        ChestYawSettings(line_share=1.5)
    with pytest.raises(ConfigError):
        ChestYawSettings(width_from_deg=60.0, width_full_deg=30.0)


def test_aligned_error_finds_the_lag_and_removes_the_offset():
    tt = np.arange(0.0, 20.0, 1.0 / 100.0)
    truth = 30.0 * np.sin(2 * np.pi * tt / 5.0)
    t = np.arange(0.5, 19.5, 1.0 / 30.0)
    est = 30.0 * np.sin(2 * np.pi * (t + 0.2) / 5.0) + 7.0  # leads by 0.2 s, 7° off
    r = aligned_error(t, est, tt, truth)
    assert abs(r["lag_s"] - 0.2) < 0.02
    assert abs(r["offset_deg"] - 7.0) < 0.5
    assert r["p95"] < 1.0


def test_the_chest_yaw_section_scores_the_estimator_and_the_character_beside_the_raw_line(tmp_path):
    from kinect_retarget.cli import eval as ev

    ev._load_extra_sections()
    res = ev.SECTIONS["chest_yaw"].run(ev.EvalContext(out=tmp_path, seeds=(1,), camera_yaws=(90.0,)))
    assert res.skipped is None
    rtk = res.data["keraal"]["RTK"]
    assert set(rtk) == {"raw shoulder line", "turning filter chest", "chest-yaw estimator",
                        "character, pelvis drive (before)", "character, chest drive",
                        "Kinect SDK SpineShoulder orientation (not fused)"}
    # Tuned on this take: the estimator must beat the raw shoulder line's p95 against the Vicon shoulders,
    # and the character driven by it must beat the character whose chest follows the Kinect shoulders.
    assert rtk["chest-yaw estimator"]["p95"] < rtk["raw shoulder line"]["p95"]
    assert rtk["character, chest drive"]["p95"] < rtk["character, pelvis drive (before)"]["p95"]
    assert all(abs(r["lag_s"]) <= 0.5 + 1e-9 for r in rtk.values())
    sim = res.data["sim"]["pooled"]
    assert sim["chest-yaw estimator"]["flips"] == 0
    assert sim["character, chest drive"]["flips"] == 0
    assert "KERAAL RTK" in res.text and "chest-yaw estimator" in res.text
    # The limbs: carried with their shoulders, the arms point exactly as with the pelvis drive.
    limbs = res.data["sim"]["limbs"]
    assert abs(limbs["change, worst take"]["arms"]) < 1e-6 and abs(limbs["change, worst take"]["legs"]) < 1e-6
    assert 0.0 < limbs["character, chest drive"]["arms"] < 30.0
