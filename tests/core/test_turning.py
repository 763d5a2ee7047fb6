"""Turning filter properties: monotonic turns, region flips only side-on, un-swap, no 2(π−Φ) jumps, calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinect_retarget.core.skeleton import J, MIRROR, NUM_JOINTS, TRACKED
from kinect_retarget.core.turning import (
    HIPS, SHOULDERS, VARIANTS, TurningFilter, TurningSettings, image_width, otsu_two_thresholds, run_filter,
    settings_for, width_angle,
)
from kinect_retarget.errors import ConfigError
from tests.core.turning_bodies import sensed, template, turn_profile, turned


def _fold(deg):
    a = np.abs((np.asarray(deg) + 180.0) % 360.0 - 180.0)
    return np.minimum(a, 180.0 - a)


def _err(est, truth):
    return np.abs((np.asarray(est) - truth + 180.0) % 360.0 - 180.0)


def _left_turn(degrees=475.0, seconds=3.0, fps=30.0):
    n = int(seconds * fps)
    t = np.arange(n + 30) / fps
    yaw = np.concatenate([np.zeros(30), np.linspace(0.0, degrees, n)])
    return t, yaw


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("swap_deg", [75.0, 90.0, 105.0])
def test_monotonic_turn_stays_monotonic_and_continuous(variant, swap_deg):
    t, yaw = _left_turn()
    p, st = sensed(turned(yaw), yaw, swap_deg=swap_deg)
    out = run_filter(t, p, st, TurningSettings(variant=variant))
    step = np.diff(out["yaw_deg"])
    # Never goes backwards by more than a wobble, never jumps like a flip (true step is 5.3° a frame).
    assert step.min() > -12.0, (variant, step.min())
    assert np.abs(step).max() < 60.0, (variant, np.abs(step).max())
    # Unwrapped through the whole 475°: ends one and a third turns round, not folded back.
    assert out["yaw_deg"][-1] > 400.0


@pytest.mark.parametrize("swap_deg", [75.0, 90.0, 105.0])
def test_robust_tracks_several_turns_both_ways(swap_deg, rng):
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, swap_deg=swap_deg, noise=0.01, rng=rng)
    out = run_filter(t, p, st, TurningSettings(variant="robust"))
    err = _err(out["yaw_deg"], yaw)
    assert np.median(err) < 5.0 and np.percentile(err, 95) < 12.0
    assert abs(out["yaw_deg"][-1] - yaw[-1]) < 15.0  # unwrapped: +475 then −200 ends at +275


@pytest.mark.parametrize("variant", VARIANTS)
def test_region_flips_only_near_side_on(variant, rng):
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, swap_deg=90.0, noise=0.005, rng=rng)
    out = run_filter(t, p, st, TurningSettings(variant=variant))
    changes = np.flatnonzero(np.diff(out["region"])) + 1
    assert len(changes) >= 4  # the profile passes side-on at least four times
    assert _fold(yaw[changes]).min() > 55.0, _fold(yaw[changes])


@pytest.mark.parametrize("variant", VARIANTS)
def test_unswap_restores_left_and_right(variant):
    t, yaw = turn_profile()
    truth = turned(yaw)
    p, st = sensed(truth, yaw, swap_deg=90.0)
    out = run_filter(t, p, st, TurningSettings(variant=variant))
    away = _fold(yaw) < 60.0  # facing or back-facing: the labels must be the true ones
    assert np.allclose(out["positions"][away], truth[away])
    # ... and back-facing frames really were swapped by the sensor, so this is not a no-op.
    back = away & (np.abs((yaw + 180) % 360 - 180) > 120)
    assert back.any() and not np.allclose(p[back], truth[back])


def test_a_source_that_does_not_swap_keeps_its_labels():
    t, yaw = turn_profile()
    truth = turned(yaw)
    out = run_filter(t, truth, None, TurningSettings(variant="robust", swaps=False))
    assert np.array_equal(out["positions"], truth)
    assert np.median(_err(out["yaw_deg"], yaw)) < 2.0


def test_relabel_and_update_out_of_step_jump_by_two_pi_minus_phi():
    """In step there is no jump; feeding update the sensor's labels while back-facing costs 2(180° − Φ)."""
    t, yaw = _left_turn(degrees=150.0, seconds=2.0)
    p, st = sensed(turned(yaw), yaw, swap_deg=90.0)
    in_step = TurningFilter(TurningSettings(variant="paper", calibrate=False))
    out_of_step = TurningFilter(TurningSettings(variant="paper", calibrate=False))
    for i in range(len(t)):
        q, s = in_step.relabel(t[i], p[i], st[i])
        good = in_step.update(t[i], q, s)
        out_of_step.relabel(t[i], p[i], st[i])
        bad = out_of_step.update(t[i], p[i], st[i])  # sensor labels: out of step with the region
    assert good.region == -1
    gap = abs((bad.yaw_deg - good.yaw_deg + 180.0) % 360.0 - 180.0)
    expected = abs((2.0 * (180.0 - good.phi_deg) + 180.0) % 360.0 - 180.0)  # ±2(π − Φ) on the circle
    assert gap == pytest.approx(expected, abs=1.0) and gap > 45.0


def test_update_without_relabel_relabels_itself():
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, swap_deg=90.0)
    a, b = TurningFilter(), TurningFilter()
    for i in range(len(t)):
        q, s = a.relabel(t[i], p[i], st[i])
        ra = a.update(t[i], q, s)
        rb = b.update(t[i], p[i], st[i])
        assert ra.yaw_deg == pytest.approx(rb.yaw_deg)


def test_robust_starts_side_on_with_swapped_labels():
    """A performer already past the swap angle when tracking starts: the feet set the region at once."""
    t = np.arange(60) / 30.0
    yaw = np.full(len(t), 130.0)
    p, st = sensed(turned(yaw), yaw, swap_deg=90.0)
    out = run_filter(t, p, st, TurningSettings(variant="robust"))
    assert out["region"][0] == -1
    assert _err(out["yaw_deg"], yaw).max() < 10.0


def test_paper_eq1_and_eq4_on_one_frame():
    """Φ = 0.6 E_s + 0.3 E_h + 0.1 |Φ_f| with E from the corrected Eq. 4 and the published thresholds."""
    body = turned(np.array([40.0]))[0]
    ls, lh = image_width(body, SHOULDERS), image_width(body, HIPS)
    e_s = math.degrees(width_angle(ls, 0.35, 0.25))
    e_h = math.degrees(width_angle(lh, 0.17, 0.05))
    f = TurningFilter(TurningSettings(variant="paper", vibration_compensation=False))
    res = f.update(0.0, body, None, face_yaw_deg=-20.0)
    assert res.phi_deg == pytest.approx(0.6 * e_s + 0.3 * e_h + 0.1 * 20.0)
    assert res.yaw_deg > 0  # left shoulder deeper: turning left
    g = TurningFilter(TurningSettings(variant="paper", vibration_compensation=False))
    assert g.update(0.0, body, None).phi_deg == pytest.approx(0.6 * e_s + 0.4 * e_h)  # no face: 0.6 / 0.4 / 0
    # Past the 60° cut-off on the previous frame, the face is ignored.
    side = turned(np.array([85.0]))[0]
    h = TurningFilter(TurningSettings(variant="paper", vibration_compensation=False))
    h.update(0.0, side, None, face_yaw_deg=0.0)
    res2 = h.update(1 / 30, side, None, face_yaw_deg=0.0)
    ls2, lh2 = image_width(side, SHOULDERS), image_width(side, HIPS)
    assert res2.phi_deg == pytest.approx(0.6 * math.degrees(width_angle(ls2, 0.35, 0.25))
                                         + 0.4 * math.degrees(width_angle(lh2, 0.17, 0.05)))


def test_width_angle_is_corrected_eq4():
    assert width_angle(0.40, 0.35, 0.25) == 0.0  # wider than d_max: facing
    assert width_angle(0.20, 0.35, 0.25) == pytest.approx(math.pi / 2)  # narrower than d_min: side-on
    assert width_angle(0.30, 0.35, 0.25) == pytest.approx(math.pi / 4)


def test_frontal_calibration_from_the_first_facing_second(rng):
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, noise=0.003, rng=rng)
    f = TurningFilter(TurningSettings(variant="paper_calibrated"))
    seen = []
    for i in range(len(t)):
        q, s = f.relabel(t[i], p[i], st[i])
        seen.append(f.update(t[i], q, s).calibrated)
    assert not seen[0] and seen[-1]
    assert seen.index(True) <= 35  # about one second at 30 fps
    (s_max, s_min), (h_max, h_min) = f.thresholds()
    assert s_max == pytest.approx(0.34, abs=0.01) and h_max == pytest.approx(0.16, abs=0.01)
    assert s_min == pytest.approx(s_max * 0.25 / 0.35)
    assert TurningFilter(TurningSettings(variant="paper")).thresholds() == ((0.35, 0.25), (0.17, 0.05))


def test_calibrate_from_a_recorded_turn_uses_two_threshold_otsu():
    t, yaw = turn_profile()
    truth = turned(yaw)
    f = TurningFilter(TurningSettings(variant="paper_calibrated"))
    got = f.calibrate_from(t, truth)
    d_max, d_min = got["shoulder_thresholds"]
    assert 0.0 < d_min < d_max < 0.34
    assert f.calibrated


def test_otsu_two_thresholds_separates_three_clusters(rng):
    values = np.concatenate([rng.normal(0.05, 0.01, 300), rng.normal(0.2, 0.01, 200), rng.normal(0.33, 0.01, 500)])
    lo, hi = otsu_two_thresholds(values)
    assert 0.06 < lo < 0.19 and 0.21 < hi < 0.32  # each between two clusters
    with pytest.raises(ConfigError):
        otsu_two_thresholds(np.full(10, 0.3))


@pytest.mark.parametrize("variant", ["paper_calibrated", "robust"])
def test_still_performer_trembles_less_with_vibration_compensation(variant, rng):
    t = np.arange(300) / 30.0
    yaw = np.full(len(t), 30.0)
    # 4 mm per axis: the still-stretch jitter the simulator's fit measured on real Kinect v2 shoulders.
    p, st = sensed(turned(yaw), yaw, noise=0.004, rng=rng)
    on = run_filter(t, p, st, TurningSettings(variant=variant))
    off = run_filter(t, p, st, TurningSettings(variant=variant, vibration_compensation=False))
    settled = t > 1.5
    assert np.std(off["yaw_deg"][settled]) >= 3.0 * np.std(on["yaw_deg"][settled])


def test_vibration_compensation_keeps_responsiveness(rng):
    from kinect_retarget.core.metrics import responsiveness

    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, noise=0.01, rng=rng)
    out = run_filter(t, p, st, TurningSettings(variant="robust"))
    r = responsiveness(t, out["yaw_deg"], yaw)
    assert r["turns"] >= 4 and r["passed"], r


def test_upper_body_only_twist_leaves_the_root_with_the_pelvis():
    t = np.arange(120) / 30.0
    twist = np.clip((t - 1.0) * 60.0, 0.0, 60.0)
    body = turned(np.zeros(len(t)), chest_extra_deg=twist)
    out = run_filter(t, body, None, TurningSettings(variant="robust"))
    assert np.abs(out["yaw_deg"]).max() < 5.0
    assert out["chest_yaw_deg"][-1] == pytest.approx(60.0, abs=5.0)


def test_lost_frames_hold_and_bad_input_is_a_clear_error():
    f = TurningFilter()
    body = template() + np.array([0.0, 2.5, 0.0])
    first = f.update(0.0, body, None)
    gone = f.update(1 / 30, np.full((NUM_JOINTS, 3), np.nan), np.zeros(NUM_JOINTS, np.int8))
    assert gone.held and gone.yaw_deg == first.yaw_deg
    with pytest.raises(ConfigError, match="25, 3"):
        f.update(0.1, np.zeros((20, 3)), None)
    with pytest.raises(ConfigError, match="variant"):
        TurningSettings(variant="magic")
    with pytest.raises(ConfigError, match="weights"):
        TurningSettings(weights=(0.5, 0.5, 0.5))
    with pytest.raises(ConfigError, match="unknown turning setting"):
        settings_for("robust", colour="red")


def test_reset_forgets_region_and_calibration():
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw)
    f = TurningFilter(TurningSettings(variant="paper_calibrated"))
    for i in range(len(t) // 2):
        f.update(t[i], p[i], st[i])
    f.reset()
    assert f.region == 1 and not f.calibrated


def test_still_compensator_pins_a_still_signal_and_lets_a_move_through(rng):
    from kinect_retarget.core.turning import StillCompensator

    comp = StillCompensator(d_s=10, window=8, band=0.02, move_threshold=0.03)
    still = 0.30 + rng.normal(0.0, 0.002, 60)
    out = np.array([comp.update(v) for v in still])
    assert np.ptp(out[30:]) < 1e-9  # after d_s frames of a still segment: exactly its start value
    moved = np.array([comp.update(v) for v in np.linspace(0.30, 0.10, 20)])
    assert moved[-1] < 0.15  # a real change of width is followed (within the fading compensation)


def test_run_filter_smooths_between_relabel_and_update(rng):
    from kinect_retarget.core.smoothing import make_smoother

    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, noise=0.01, rng=rng)
    plain = run_filter(t, p, st, TurningSettings(variant="robust"))
    smoothed = run_filter(t, p, st, TurningSettings(variant="robust"), smoother=make_smoother("one_euro"))
    assert np.array_equal(plain["positions"], smoothed["positions"])  # relabelled, not smoothed
    assert np.median(_err(smoothed["yaw_deg"], yaw)) < 6.0
