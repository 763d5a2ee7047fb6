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
from kinect_retarget.io.bvh import simulate_bvh
from tests.conftest import SAMPLES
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


def test_widths_from_a_t_pose_calibrate_the_filter_from_the_first_frame(rng):
    """A T-pose's measured widths (``frontal_widths``) are the filter's from frame 0 and are not re-measured."""
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, noise=0.003, rng=rng)
    for variant in ("paper_calibrated", "robust"):
        f = TurningFilter(TurningSettings(variant=variant, frontal_widths=(0.30, 0.14)))
        for i in range(len(t)):
            q, s = f.relabel(t[i], p[i], st[i])
            assert f.update(t[i], q, s).calibrated
        assert f.frontal_widths() == (0.30, 0.14)  # the facing second at ~0.34 m did not replace them
        (s_max, s_min), (h_max, _h_min) = f.thresholds()
        assert (s_max, h_max) == (0.30, 0.14) and s_min == pytest.approx(0.30 * 0.25 / 0.35)
        f.reset()
        assert f.frontal_widths() == (0.30, 0.14)
    with pytest.raises(ConfigError, match="frontal_widths"):
        TurningSettings(frontal_widths=(0.3, float("nan")))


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


def _far_side_inferred(p: np.ndarray, st: np.ndarray) -> np.ndarray:
    """States as a Kinect marks them side-on: every joint of the side farther from the camera inferred."""
    from kinect_retarget.core.skeleton import INFERRED

    st = st.copy()
    left = np.array([i for i, n in enumerate(J) if "Left" in n])
    right = MIRROR[left]
    for i in range(len(p)):
        far_is_left = p[i, J["HipLeft"], 1] > p[i, J["HipRight"], 1]
        if abs(p[i, J["HipLeft"], 1] - p[i, J["HipRight"], 1]) > 0.08:  # well turned: one side hidden
            st[i, left if far_is_left else right] = INFERRED
    return st


@pytest.mark.parametrize("start_deg,swap_deg", [(-95.0, 90.0), (95.0, 90.0), (-100.0, 75.0)])
def test_starting_side_on_swapped_then_turning_to_face_makes_no_flip(start_deg, swap_deg):
    """Tracking starts exactly side-on with the labels already swapped (no line across the image for
    the feet to check); the performer then turns to face the sensor, which un-swaps its labels. The
    start-up state reads the region from the tracked/inferred pattern, so the un-swap lands the
    region right and the yaw never flips."""
    from kinect_retarget.core.metrics import flips

    fps = 30.0
    yaw = np.concatenate([np.full(30, start_deg), np.linspace(start_deg, 0.0, 45), np.zeros(30)])
    t = np.arange(len(yaw)) / fps
    p, st = sensed(turned(yaw), yaw, swap_deg=swap_deg)
    st = _far_side_inferred(p, st)
    out = run_filter(t, p, st, TurningSettings(variant="robust"))
    assert flips(t, out["yaw_deg"], yaw)["count"] == 0
    assert _err(out["yaw_deg"], yaw).max() < 15.0
    assert out["region"][-1] == 1 and abs(out["yaw_deg"][-1]) < 10.0  # unwrapped: not 360° away


@pytest.mark.skipif(not (SAMPLES / "bvh" / "scaled_131_03.bvh").is_file(), reason="samples/bvh missing")
@pytest.mark.parametrize("seed", [4, 6])
def test_the_hop_spin_is_never_followed_the_wrong_way_round(seed):
    """CMU 131_03's 430°/s hop-spin through the frozen simulator, camera 45° (tuning seeds): near
    side-on a line's depth is a guess and the feet lag the spin, so a reading may come depth-mirrored
    for a few frames. No body reverses such a spin within a frame: over every 0.1 s in which the truth
    turns more than 15° the estimate turns the same way, and the spin is met (no flip, no wrong-way
    unwrapping)."""
    from kinect_retarget.cli.eval import _sampled, world_bodies
    from kinect_retarget.core import simulator
    from kinect_retarget.core.evaluation import score_yaw

    take, truth = simulate_bvh(SAMPLES / "bvh" / "scaled_131_03.bvh", camera_yaw_deg=45.0, seed=seed)
    t, p, s, swaps = world_bodies(take)
    g = _sampled(truth["time"], truth["yaw_deg"], t) + simulator.truth_yaw_offset(truth)
    out = run_filter(t, p, s, TurningSettings(variant="robust", swaps=swaps))
    true_step, step = g[3:] - g[:-3], out["yaw_deg"][3:] - out["yaw_deg"][:-3]  # over 0.1 s
    fast = np.abs(true_step) > 15.0
    wrong_way = np.sign(step)[fast] != np.sign(true_step)[fast]
    assert not wrong_way.any(), np.flatnonzero(fast)[wrong_way]
    score = score_yaw(t, out["yaw_deg"], g, offset_deg=0.0)
    assert score["flips"] == 0 and score["turns_met"] == score["turns"]


def test_occlusion_pattern_says_which_labels_are_true():
    from kinect_retarget.core.skeleton import INFERRED
    from kinect_retarget.core.turning import _occlusion_score

    yaw = np.array([-90.0])
    p, st = sensed(turned(yaw), yaw, swap_deg=180.0)  # labels true
    st = _far_side_inferred(p, st)[0]
    left = np.array([math.cos(math.radians(-90.0)), math.sin(math.radians(-90.0))])  # the body's left
    assert _occlusion_score(st, left, 3) > 0.9  # the inferred side is the far (right) side: labels as seen
    assert _occlusion_score(st[MIRROR], left, 3) < -0.9  # the same body with swapped labels
    one = np.full(NUM_JOINTS, TRACKED, np.int8)
    one[J["HandLeft"]] = INFERRED
    assert _occlusion_score(one, left, 3) is None  # a lone inferred joint is no evidence
    assert _occlusion_score(st, np.array([1.0, 0.0]), 3) is None  # facing: both sides seen, no say


def test_result_before_the_first_body_is_not_an_estimate():
    t, yaw = _left_turn(degrees=90.0, seconds=1.0)
    p, st = sensed(turned(yaw), yaw)
    p[:5] = np.nan
    st[:5] = 0
    out = run_filter(t, p, st, TurningSettings(variant="robust"))
    assert not out["estimated"][:5].any() and out["estimated"][5:].all()
    assert out["held"][:5].all()
