"""docs/EVALUATION.md metrics on hand-made signals: a flip is caught, a frozen filter fails, a locked foot fails."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core.metrics import (
    angle_std_deg, contact_scores, direction_angles, direction_fidelity, flips, foot_skate, jitter, lag_frames,
    responsiveness, time_lag, true_turns, wrap_deg, yaw_error, yaw_offset,
)
from kinect_retarget.errors import ConfigError

FPS = 30.0


def _ramp_turn(total_s=6.0, start=1.0, turn_s=1.0, degrees=90.0):
    t = np.arange(int(total_s * FPS)) / FPS
    yaw = np.clip((t - start) / turn_s, 0.0, 1.0) * degrees
    return t, yaw


def test_yaw_error_known_offset_and_wrap():
    truth = np.array([170.0, 175.0, -178.0])
    est = truth + 10.0  # crosses ±180
    e = yaw_error(est, truth, offset_deg=0.0)
    assert e["median"] == pytest.approx(10.0) and e["p95"] == pytest.approx(10.0)
    assert yaw_error(est, truth, offset_deg=10.0)["max"] == pytest.approx(0.0, abs=1e-9)
    fitted = yaw_error(est + 357.0, truth)  # real pairs: offset is the median difference
    assert fitted["offset"] == pytest.approx(wrap_deg(367.0)) and fitted["median"] == pytest.approx(0.0, abs=1e-9)
    assert abs(yaw_offset(np.array([179.0, -179.0]), np.zeros(2))) == pytest.approx(180.0, abs=1.01)  # not 0
    with pytest.raises(ConfigError):
        yaw_error(np.zeros(3), np.zeros(4))


def test_a_flip_is_detected_even_when_spread_over_frames():
    t = np.arange(90) / FPS
    truth = np.zeros(90)
    sudden = np.where(t > 1.0, 180.0, 0.0)
    assert flips(t, sudden, truth)["count"] == 1
    spread = np.clip((t - 1.0) / 0.3, 0.0, 1.0) * 170.0  # 170° over 9 frames
    assert flips(t, spread, truth)["count"] == 1
    slow = np.clip((t - 0.5) / 2.0, 0.0, 1.0) * 150.0  # 37.5° per 0.5 s: drift, not a flip
    assert flips(t, slow, truth)["count"] == 0
    twice = np.where((t > 1.0) & (t < 2.0), 180.0, 0.0)
    assert flips(t, twice, truth)["count"] == 2
    # A true fast turn followed by the estimate is not a flip.
    assert flips(t, sudden, sudden)["count"] == 0


def test_responsiveness_frozen_fails_delayed_within_half_second_passes():
    t, truth = _ramp_turn()
    frozen = np.zeros_like(truth)
    r = responsiveness(t, frozen, truth)
    assert r["turns"] == 1 and not r["passed"] and r["worst_fraction"] == pytest.approx(0.0)
    assert responsiveness(t, truth, truth)["passed"]
    late = np.interp(t - 0.3, t, truth)  # 0.3 s behind: reaches 80 % in time
    assert responsiveness(t, late, truth)["passed"]
    very_late = np.interp(t - 1.0, t, truth)
    assert not responsiveness(t, very_late, truth)["passed"]
    short = 0.7 * truth
    assert not responsiveness(t, short, truth)["passed"]
    none = responsiveness(t, np.zeros_like(t), np.zeros_like(t))
    assert none["turns"] == 0 and not none["passed"]  # no turn, nothing shown


def test_true_turns_on_a_staircase_and_a_reversal():
    t = np.arange(300) / FPS
    steps = np.floor(t / 2.0) * 100.0  # +100° every two seconds
    assert len(true_turns(t, steps)) == 4
    back = np.concatenate([np.linspace(0, 60, 100), np.linspace(60, -60, 200)])  # 120° the other way
    turns = true_turns(t, back)
    assert len(turns) == 1 and back[turns[0][1]] - back[turns[0][0]] <= -90.0


def test_jitter_of_constant_velocity_is_zero_and_of_noise_matches_theory(rng):
    line = np.linspace(0, 1, 100)[:, None, None] * np.array([1.0, 2.0, 0.5])
    assert jitter(line) == pytest.approx(0.0, abs=1e-12)
    sigma = 0.01
    noise = rng.normal(0.0, sigma, (5000, 2, 3))
    # Second difference of white noise has variance 6σ² per axis; three axes.
    assert jitter(noise) == pytest.approx(np.sqrt(18.0) * sigma, rel=0.05)
    states = np.full((5000, 2), 2)
    states[:, 1] = 0
    assert np.isfinite(jitter(noise, states))
    with pytest.raises(ConfigError):
        jitter(np.zeros((2, 3)))


def test_lag_frames_finds_a_known_shift(rng):
    x = np.cumsum(rng.normal(size=(400, 3)), axis=0)
    delayed = np.roll(x, 3, axis=0)
    delayed[:3] = x[0]
    assert lag_frames(x, delayed) == 3
    assert lag_frames(delayed, x) == -3
    assert lag_frames(x, x) == 0


def test_time_lag_aligns_streams_at_different_rates():
    t_kinect = np.arange(0, 6, 1 / 30)
    t_vicon = np.arange(0, 6, 1 / 60)
    signal = lambda t: np.sin(2 * np.pi * 0.4 * t) + 0.5 * np.sin(2 * np.pi * 1.3 * t)
    # The Vicon clock started 0.25 s after the Kinect's: its sample at t_v shows the Kinect's t_v + 0.25.
    lag = time_lag(t_kinect, signal(t_kinect), t_vicon, signal(t_vicon + 0.25))
    assert lag == pytest.approx(0.25, abs=1 / 60 + 1e-9)


def test_direction_angles_exact_at_the_ends_and_nan_when_degenerate():
    a = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], [1.0, 0, 0]])
    b = np.array([[2.0, 0, 0], [-1.0, 0, 0], [0, 3.0, 0], [1.0, 0, 0], [1.0, 1e-9, 0]])
    ang = direction_angles(a, b)
    assert ang[:3] == pytest.approx([0.0, 180.0, 90.0])
    assert np.isnan(ang[3])
    assert ang[4] == pytest.approx(np.degrees(1e-9), rel=1e-6)  # atan2 keeps precision near 0
    summary = direction_fidelity(a, b)
    assert summary["count"] == 4 and summary["max"] == pytest.approx(180.0)


def test_foot_skate_and_contacts_a_locked_foot_cannot_pass():
    t = np.arange(60) / FPS
    planted = np.tile([0.2, 1.0, 0.02], (60, 1))
    contacts = np.zeros(60, bool)
    contacts[:30] = True
    assert foot_skate(t, planted, contacts) == pytest.approx(0.0)
    sliding = planted.copy()
    sliding[:, 0] += 0.5 * t  # 0.5 m/s across the floor
    sliding[:, 2] += 0.3 * t  # vertical motion does not count
    assert foot_skate(t, sliding, contacts) == pytest.approx(0.5)
    truth = contacts
    locked_for_ever = np.ones(60, bool)
    never = np.zeros(60, bool)
    good = contacts.copy()
    s_locked, s_never, s_good = (contact_scores(x, truth) for x in (locked_for_ever, never, good))
    assert s_locked["recall"] == 1.0 and s_locked["precision"] == pytest.approx(0.5)  # fails precision
    assert s_never["recall"] == 0.0  # fails recall
    assert s_good["precision"] == s_good["recall"] == 1.0
    assert min(s_locked["precision"], s_locked["recall"]) < 0.8 and min(s_never["precision"], s_never["recall"]) < 0.8


def test_angle_std_is_unwrapped():
    assert angle_std_deg(np.array([179.0, -179.0, 179.0, -179.0])) == pytest.approx(1.0)


def test_jitter_leaves_out_dropped_frames_and_inferred_joints_when_asked(rng):
    """Constant velocity sampled with a dropped frame: the second difference across the gap is motion,
    not jitter; with ``times`` it is left out. ``min_state=2`` leaves out inferred joints."""
    t = np.arange(40) / 30.0
    t = np.delete(t, 20)  # one frame dropped
    track = np.stack([t * 1.5, np.zeros_like(t), np.ones_like(t)], axis=-1)[:, None, :]  # 1.5 m/s
    assert jitter(track) > 0.01  # the gap shows as a 5 cm "jitter" spike
    assert jitter(track, times=t) == pytest.approx(0.0, abs=1e-12)
    noisy = np.concatenate([track, track + rng.normal(0.0, 0.05, track.shape)], axis=1)  # joint 1: noisy
    states = np.full(noisy.shape[:2], 2, np.int8)
    states[:, 1] = 1  # the noisy joint is only inferred
    assert jitter(noisy, states, times=t) > 0.05
    assert jitter(noisy, states, times=t, min_state=2) == pytest.approx(0.0, abs=1e-12)
