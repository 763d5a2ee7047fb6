"""Jitter smoothing: Holt (Kinect SDK presets) and One Euro per joint, NaN/untracked handling, quaternion signs."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core.metrics import jitter, lag_frames
from kinect_retarget.core.quat import continuous_quaternions
from kinect_retarget.core.smoothing import (
    HOLT_PRESETS, HoltParameters, HoltSmoother, OneEuroSmoother, make_smoother, smooth_track,
)
from kinect_retarget.errors import ConfigError
from tests.conftest import SAMPLES

KINDS = [("holt", {}), ("holt", {"preset": "sample_v2"}), ("one_euro", {})]


def test_sdk_presets_are_the_published_numbers():
    assert HOLT_PRESETS["default"] == (0.5, 0.5, 0.5, 0.05, 0.04)
    assert HOLT_PRESETS["smooth"] == (0.7, 0.3, 1.0, 1.0, 1.0)
    assert HOLT_PRESETS["sample_v2"] == (0.25, 0.25, 0.25, 0.03, 0.05)
    assert make_smoother("holt", preset="smooth").params == HoltParameters(0.7, 0.3, 1.0, 1.0, 1.0)
    assert make_smoother("holt", preset="default", smoothing=0.6).params.smoothing == 0.6


@pytest.mark.parametrize("kind,params", KINDS)
def test_still_input_stays_put(kind, params):
    p = np.tile(np.array([[0.1, 2.0, 1.2], [-0.3, 2.1, 0.4]]), (50, 1, 1))
    out = smooth_track(make_smoother(kind, **params), np.arange(50) / 30.0, p)
    assert np.allclose(out, p)


@pytest.mark.parametrize("kind,params", [("holt", {}), ("one_euro", {})])
def test_jitter_is_at_least_halved_on_noisy_still_joints(kind, params, rng):
    p = np.full((300, 25, 3), 1.0) + rng.normal(0.0, 0.004, (300, 25, 3))
    out = smooth_track(make_smoother(kind, **params), np.arange(300) / 30.0, p)
    assert jitter(out) <= 0.5 * jitter(p)


@pytest.mark.parametrize("kind,params,most", [("holt", {}, 1), ("holt", {"preset": "sample_v2"}, 1),
                                              ("one_euro", {}, 2)])
def test_motion_is_followed_with_little_lag(kind, params, most, rng):
    """A 0.7 Hz, ±0.3 m sweep (faster than the Labanotation gestures, where One Euro lags ≤ 1 frame)."""
    t = np.arange(240) / 30.0
    x = 0.3 * np.sin(2 * np.pi * 0.7 * t)
    p = np.zeros((240, 1, 3))
    p[:, 0, 0] = x
    p += rng.normal(0.0, 0.003, p.shape)
    out = smooth_track(make_smoother(kind, **params), t, p)
    assert lag_frames(p, out) <= most


def test_untracked_joint_holds_then_restarts_at_its_new_place():
    for smoother in (HoltSmoother(), OneEuroSmoother()):
        a = np.array([[0.0, 2.0, 1.0], [1.0, 2.0, 1.0]])
        for i in range(10):
            out = smoother.update(i / 30, a, np.array([2, 2]))
        held = out[1].copy()
        gone = a.copy()
        gone[1] = np.nan
        out = smoother.update(10 / 30, gone, np.array([2, 0]))
        assert np.allclose(out[1], held)  # NaN / not tracked: hold the last output
        back = a.copy()
        back[1] = [5.0, 5.0, 5.0]
        out = smoother.update(11 / 30, back, np.array([2, 2]))
        assert np.allclose(out[1], [5.0, 5.0, 5.0])  # history restarted: no blending with the old place
        assert np.allclose(out[0], a[0])  # the other joint was never disturbed


def test_joint_never_seen_stays_nan():
    p = np.array([[np.nan, np.nan, np.nan], [0.0, 1.0, 2.0]])
    for kind, params in KINDS:
        out = make_smoother(kind, **params).update(0.0, p, None)
        assert np.isnan(out[0]).all() and np.allclose(out[1], p[1])


def test_inferred_joints_get_wider_radii_in_holt():
    """The SDK sample doubles jitter and deviation radii for inferred joints."""
    tracked, inferred = HoltSmoother(), HoltSmoother()
    p = np.zeros((1, 3))
    for i in range(5):
        tracked.update(i / 30, p, np.array([2]))
        inferred.update(i / 30, p, np.array([1]))
    step = np.array([[0.06, 0.0, 0.0]])  # beyond 0.05 (tracked) but within 0.10 (inferred)
    a = tracked.update(5 / 30, step, np.array([2]))
    b = inferred.update(5 / 30, step, np.array([1]))
    assert b[0, 0] < a[0, 0]  # the inferred joint is pulled back harder toward its last place


def test_bad_parameters_are_config_errors():
    with pytest.raises(ConfigError, match="smoothing"):
        HoltParameters(smoothing=1.5)
    with pytest.raises(ConfigError, match="preset"):
        make_smoother("holt", preset="silky")
    with pytest.raises(ConfigError, match="min_cutoff"):
        make_smoother("one_euro", min_cutoff=0.0)
    with pytest.raises(ConfigError, match="unknown smoother"):
        make_smoother("kalman")
    with pytest.raises(ConfigError, match="One Euro"):
        make_smoother("one_euro", cutoff=3)
    with pytest.raises(ConfigError, match="positions"):
        HoltSmoother().update(0.0, np.zeros((25, 2)))


def test_quaternion_signs_are_continuous(rng):
    q = rng.normal(size=(3, 200, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    # A smooth stream with random sign flips on top.
    base = np.cumsum(rng.normal(0, 0.05, (3, 200, 4)), axis=1) + np.array([1.0, 0, 0, 0])
    base /= np.linalg.norm(base, axis=-1, keepdims=True)
    flipped = base * rng.choice([-1.0, 1.0], size=(3, 200, 1))
    flipped[1, 50] = 0.0  # a Kinect leaf joint: all zeros
    flipped[2, 70] = np.nan
    out = continuous_quaternions(flipped)
    assert out.shape == flipped.shape
    dots = np.sum(out[:, 1:] * out[:, :-1], axis=-1)
    ok = np.isfinite(dots) & (np.abs(out[:, 1:]).sum(-1) > 0) & (np.abs(out[:, :-1]).sum(-1) > 0)
    assert (dots[ok] >= 0).all()
    same_rotation = np.abs(np.sum(out * flipped, axis=-1))
    fine = np.isfinite(same_rotation) & (np.abs(flipped).sum(-1) > 0)
    assert np.allclose(same_rotation[fine], 1.0)  # only signs changed
    assert (out[1, 50] == 0).all() and np.isnan(out[2, 70]).all()
    with pytest.raises(ConfigError):
        continuous_quaternions(np.zeros((5, 3)))


@pytest.mark.skipif(not (SAMPLES / "labanotation").is_dir(), reason="samples/labanotation missing")
def test_real_labanotation_takes_jitter_down_and_lag_at_most_a_frame():
    from kinect_retarget.io.labanotation import read_labanotation_csv

    paths = sorted((SAMPLES / "labanotation").glob("*.csv"))
    assert paths
    for path in paths:
        t, p, s = read_labanotation_csv(path).arrays()
        for kind, params, most in (("one_euro", {}, 0.5), ("holt", {}, 0.85)):
            out = smooth_track(make_smoother(kind, **params), t, p, s)
            assert jitter(out, s) <= most * jitter(p, s), (path.name, kind)
            assert lag_frames(p, out) <= 1, (path.name, kind)


def _holt_reference(track, states, smoothing, correction, prediction, jitter_radius, max_deviation):
    """The SDK joint filter's documented steps for one joint, one frame at a time, written plainly."""
    out, level, trend, raw_prev, count, last = [], None, None, None, 0, np.full(3, np.nan)
    for x, state in zip(track, states):
        if state == 0:  # not tracked: hold the output, restart the history
            count = 0
            out.append(last.copy())
            continue
        j, m = (2 * jitter_radius, 2 * max_deviation) if state == 1 else (jitter_radius, max_deviation)
        if count == 0:
            new_level, new_trend = x.copy(), np.zeros(3)
        elif count == 1:
            new_level = 0.5 * (x + raw_prev)
            new_trend = (new_level - level) * correction + trend * (1 - correction)
        else:
            dist = np.linalg.norm(x - level)
            blended = x * (dist / j) + level * (1 - dist / j) if dist <= j else x
            new_level = blended * (1 - smoothing) + (level + trend) * smoothing
            new_trend = (new_level - level) * correction + trend * (1 - correction)
        predicted = new_level + new_trend * prediction  # prediction goes to the output only
        dev = np.linalg.norm(predicted - x)
        if dev > m:
            predicted = predicted * (m / dev) + x * (1 - m / dev)
        level, trend, raw_prev, count, last = new_level, new_trend, x, count + 1, predicted
        out.append(predicted)
    return np.array(out)


@pytest.mark.parametrize("preset", ["default", "smooth", "sample_v2"])
def test_holt_matches_the_sdk_filter_step_by_step(preset, rng):
    """Against a plain one-joint rewrite of the SDK sample's steps: first frame as is, second the mean
    with the previous raw, jitter-radius blend, Holt level and trend, prediction on the output only,
    max-deviation clamp toward the raw, radii doubled when inferred, restart when not tracked."""
    n = 120
    track = np.cumsum(rng.normal(0.0, 0.02, (n, 2, 3)), axis=0)  # two joints wandering, 2 cm steps
    states = np.full((n, 2), 2, np.int8)
    states[30:45, 0] = 1  # inferred stretch
    states[60:63, 1] = 0  # lost for three frames
    out = smooth_track(make_smoother("holt", preset=preset), np.arange(n) / 30.0, track, states)
    for joint in range(2):
        ref = _holt_reference(track[:, joint], states[:, joint], *HOLT_PRESETS[preset])
        assert np.allclose(out[:, joint], ref, atol=1e-12, equal_nan=True), (preset, joint)


def test_single_frame_spikes_pass_holt_and_dominate_the_rms(rng):
    """The SDK filter keeps its output within the max-deviation radius of the raw: a 10 cm spike leaks through."""
    from kinect_retarget.core.evaluation import smoothing_table
    from kinect_retarget.core.skeleton import J
    from tests.core.turning_bodies import turned

    n = 150
    t = np.arange(n) / 30.0
    states = np.full((n, 25), 2)
    clean = turned(np.zeros(n)) + rng.normal(0.0, 0.002, (n, 25, 3))
    spiked = clean.copy()
    spiked[10:140:10, J["ThumbLeft"]] += (0.10, 0.0, 0.0)
    holt = smoothing_table(t, spiked, states)["holt_default"]
    assert holt["raw_top5_share"] > 0.7
    assert holt["ratio_bulk"] < 0.15
    assert holt["ratio"] > 3 * holt["ratio_bulk"]
    assert smoothing_table(t, clean, states)["holt_default"]["ratio"] < holt["ratio"] / 3
