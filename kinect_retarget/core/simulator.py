"""Kinect v2 simulator: optical mocap (a ground-truth take) seen as a Kinect would report it, plus its truth.

The evaluation benchmark of docs/EVALUATION.md. FROZEN as of the commit that adds it
(2026-12-13): the noise, jitter, inferred and lost-frame parameters below were
fitted to still stretches of real Kinect v2 takes by ``fit_noise_model`` and the
other constants were chosen before any filter was scored on the output. Changing
any number here is a change of the benchmark: say so in the commit and in
docs/SIMULATOR.md.

The model, in the order it is applied to the true joints (docs/DESIGN.md#coordinates camera space):

1. **Placement.** The camera stands ``camera_distance`` m (horizontally) from the
   performer's median pelvis position, ``camera_height`` m above the floor,
   level or pitched down by ``camera_tilt_deg``, looking at the performer.
   ``camera_yaw_deg = 0`` puts it in front of the performer's starting facing;
   positive moves it counter-clockwise seen from above (toward the performer's
   left), so the performer appears turned by ``−camera_yaw_deg``.
2. **Side-on collapse.** With ``φ`` the angle between the body's facing and
   the line of sight folded into [0°, 90°] (0 facing or back-facing, 90 side-on)
   and ``w = smoothstep((φ − 45°) / 45°)``, the far-side arm and leg (the side
   whose shoulder / hip is deeper) lose depth: their depth offset from the
   near-side twin shrinks by ``COLLAPSE_DEPTH_PULL · w``, their image-plane
   offset by ``COLLAPSE_IMAGE_PULL · w``, and a slowly wandering depth error of
   ``COLLAPSE_DEPTH_NOISE_M · w`` is added (the sensor cannot see them, so it
   guesses as if the body were frontal). Far-side joints are reported inferred
   with probability ``w``.
3. **Noise.** Per joint and camera axis, AR(1) noise with the fitted standard
   deviations and lag-one coefficients, scaled with depth (x, y ∝ z, depth ∝ z²,
   relative to the fit's median depth).
4. **Inferred joints and lost frames** as two-state Markov chains with the
   fitted enter / stay probabilities; joints outside the depth camera's field
   of view (70.6° × 60°, 0.5–4.5 m) are reported inferred, as the real take
   recorded too close to the sensor shows for its legs.
5. **Back-facing label swap.** A Kinect assumes the person faces it: once
   ``|θ|`` (the view angle, 0 facing, 180 back) passes the take's swap angle
   (drawn uniformly in [70°, 110°] per seed) every Left joint is reported
   under its Right name and vice versa, until ``|θ|`` comes back below the swap
   angle minus ``SWAP_HYSTERESIS_DEG``. Positions stay true; only names swap.

The truth (docs/FORMATS.md ``NAME.truth.npz``) is expressed in the world that
``coords.pose_from_floor(take.header.floor)`` gives for the simulated take, so
an evaluator maps the take with that pose and compares directly;
``truth_yaw_offset(truth)`` is the yaw offset between the two worlds (0 by
construction, computed from the stored camera matrix, never fitted).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..errors import ConfigError, FormatError
from .coords import CameraPose, line_yaw_deg, pose_from_floor, unwrap_deg, wrap_deg
from .skeleton import (INFERRED, J, MIRROR, NUM_JOINTS, TRACKED, Body, Frame, KINECT_V2, Take, TakeHeader)

SIMULATOR_VERSION = 1
"""Bumped on any change of the model or its constants (a change of the benchmark)."""

KINECT_FPS = 30.0

# ---------------------------------------------------------------- frozen constants

FIT_DATE = "2026-12-13"
FIT_SOURCES = (
    "samples/labanotation/Ges01_wavehand.csv", "samples/labanotation/Ges02_balancinghands.csv",
    "samples/labanotation/Ges03_drawlines.csv", "samples/labanotation/Ges04_comehere.csv",
    "samples/labanotation/Ges05_demopoint.csv", "samples/labanotation/Ges06_chickenwing.csv",
    "samples/labanotation/KinectReader_Data_joints.csv",
    "samples/keraal/G3-Kinect-CTK-P1T1-Unknown-C-0.txt", "samples/keraal/G3-Kinect-ELK-P1T1-Unknown-C-0.txt",
    "samples/keraal/G3-Kinect-RTK-P1T1-Unknown-C-0.txt",
)
"""The real takes ``fit_noise_model`` was run on to produce ``NOISE_MODEL`` (tests re-run the fit)."""

# NOISE_MODEL_BEGIN (written from fit_noise_model's output; see docs/SIMULATOR.md)
NOISE_MODEL: dict = {
    'fps': 30.0,
    'window_frames': 30,
    'reference_depth_m': 2.7068,
    'sigma_m': [  # per joint (Kinect v2 order): camera x, y, z, metres
        [0.002687, 0.004211, 0.001583],  # SpineBase
        [0.001517, 0.002518, 0.001933],  # SpineMid
        [0.002269, 0.002505, 0.002976],  # Neck
        [0.00078, 0.002559, 0.0008505],  # Head
        [0.004191, 0.003957, 0.002617],  # ShoulderLeft
        [0.00142, 0.002107, 0.001803],  # ElbowLeft
        [0.001455, 0.003695, 0.00366],  # WristLeft
        [0.00131, 0.003844, 0.002282],  # HandLeft
        [0.003569, 0.002286, 0.002222],  # ShoulderRight
        [0.001947, 0.002492, 0.002987],  # ElbowRight
        [0.002292, 0.002471, 0.001832],  # WristRight
        [0.002683, 0.001358, 0.002946],  # HandRight
        [0.00165, 0.002307, 0.001664],  # HipLeft
        [0.001477, 0.005371, 0.002807],  # KneeLeft
        [0.001214, 0.002082, 0.001341],  # AnkleLeft
        [0.0013, 0.002188, 0.003487],  # FootLeft
        [0.003863, 0.003618, 0.001767],  # HipRight
        [0.002024, 0.004202, 0.002759],  # KneeRight
        [0.001614, 0.001368, 0.001373],  # AnkleRight
        [0.001612, 0.002219, 0.003711],  # FootRight
        [0.001884, 0.002174, 0.002515],  # SpineShoulder
        [0.003994, 0.00313, 0.00272],  # HandTipLeft
        [0.002391, 0.007479, 0.004517],  # ThumbLeft
        [0.001592, 0.002812, 0.001938],  # HandTipRight
        [0.0008751, 0.005487, 0.001077],  # ThumbRight
    ],
    'rho': [
        0.95, 0.95, 0.95, 0.6382, 0.95, 0.95, 0.95, 0.6622, 0.95, 0.95,
        0.95, 0.1765, 0.95, 0.95, 0.7095, 0.2526, 0.95, 0.8752, 0.4408, 0.6073,
        0.95, 0.2209, 0, 0.2635, 0.1468,
    ],
    'inferred_enter': [
        0.0003411, 0.0003411, 0.0003411, 0.001979, 0.0003411, 0.001159, 0.01254, 0.009378, 0.004441, 0.001157,
        0.01031, 0.007591, 0.0003411, 0.0003411, 0.0003411, 0.0003411, 0.0003411, 0.0003411, 0.0003411, 0.0003411,
        0.0003411, 0.0003411, 0.0003411, 0.0003411, 0.0003411,
    ],
    'inferred_stay': [
        0.8481, 0.8481, 0.8481, 0.8421, 0.8481, 0.8405, 0.8434, 0.8691, 0.8291, 0.8439,
        0.8136, 0.8793, 0.8481, 0.8481, 0.8481, 0.8481, 0.8481, 0.8481, 0.8481, 0.8481,
        0.8481, 0.8481, 0.8481, 0.8481, 0.8481,
    ],
    'still_windows': [22, 26, 20, 16, 17, 4, 5, 3, 13, 3, 2, 1, 22, 19, 36, 33, 20, 23, 36, 29, 21, 2, 2, 1, 1],
    'lost_enter': 0.01344,
    'lost_stay': 0,
    'takes': [
        'Ges01_wavehand.csv',
        'Ges02_balancinghands.csv',
        'Ges03_drawlines.csv',
        'Ges04_comehere.csv',
        'Ges05_demopoint.csv',
        'Ges06_chickenwing.csv',
        'KinectReader_Data_joints.csv',
        'G3-Kinect-CTK-P1T1-Unknown-C-0.txt',
        'G3-Kinect-ELK-P1T1-Unknown-C-0.txt',
        'G3-Kinect-RTK-P1T1-Unknown-C-0.txt',
    ],
    'takes_for_states': [
        'Ges01_wavehand.csv',
        'Ges02_balancinghands.csv',
        'Ges03_drawlines.csv',
        'Ges04_comehere.csv',
        'Ges05_demopoint.csv',
        'Ges06_chickenwing.csv',
    ],
    'takes_for_lost_frames': [
        'Ges01_wavehand.csv',
        'Ges02_balancinghands.csv',
        'Ges03_drawlines.csv',
        'Ges04_comehere.csv',
        'Ges05_demopoint.csv',
        'Ges06_chickenwing.csv',
        'KinectReader_Data_joints.csv',
    ],
}
# NOISE_MODEL_END

SWAP_ANGLE_RANGE_DEG = (70.0, 110.0)
SWAP_HYSTERESIS_DEG = 15.0
COLLAPSE_START_DEG = 45.0
COLLAPSE_DEPTH_PULL = 0.85
COLLAPSE_IMAGE_PULL = 0.3
COLLAPSE_DEPTH_NOISE_M = 0.06
COLLAPSE_NOISE_RHO = 0.9
INFERRED_PERSISTENCE_RHO = 0.8
# Kinect v2 depth camera: 70.6° x 60° field of view, 0.5-4.5 m (Microsoft's published sensor specification).
FIELD_OF_VIEW_DEG = (70.6, 60.0)
DEPTH_RANGE_M = (0.5, 4.5)
CONTACT_HEIGHT_M = 0.05
CONTACT_SPEED_M_S = 0.4

# Fit settings (part of the frozen model: they define what "still" means).
STILL_WINDOW_S = 1.0
STILL_SMOOTH_FRAMES = 9
STILL_MAX_RANGE_M = 0.02
STATES_MIN_DEPTH_M = 1.5
RHO_MAX = 0.95

_ARM_LEFT = [J[n] for n in ("ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft", "HandTipLeft", "ThumbLeft")]
_ARM_RIGHT = [J[n] for n in ("ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HandTipRight",
                             "ThumbRight")]
_LEG_LEFT = [J[n] for n in ("HipLeft", "KneeLeft", "AnkleLeft", "FootLeft")]
_LEG_RIGHT = [J[n] for n in ("HipRight", "KneeRight", "AnkleRight", "FootRight")]


# ---------------------------------------------------------------- yaw helpers


def _circular_mean_deg(angle: np.ndarray) -> float:
    a = np.radians(np.asarray(angle, dtype=np.float64))
    return float(np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean())))


def _rotz(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------- noise model fit


def _ar1_from_differences(var_diff: np.ndarray, cov_diff: np.ndarray) -> tuple[float, np.ndarray]:
    """``(ρ, σ (3,))`` of AR(1) noise from its first differences' variance and lag-one covariance per axis.

    For AR(1) noise ``e`` the differences ``d_t = e_t − e_{t−1}`` have
    ``Var d = 2σ²(1 − ρ)`` and ``Cov(d_t, d_{t−1}) = −σ²(1 − ρ)²``, so
    ``ρ = 1 + 2·Cov/Var`` (pooled over the axes) and ``σ² = Var / (2(1 − ρ))``.
    Slow body sway barely moves the differences, so it is not mistaken for
    sensor noise (a detrend over a short window would keep part of it).
    """
    ratio = float(cov_diff.sum() / var_diff.sum()) if var_diff.sum() > 0 else -0.5
    rho = min(max(1.0 + 2.0 * ratio, 0.0), RHO_MAX)
    return rho, np.sqrt(var_diff / (2.0 * (1.0 - rho)))


def _take_name(take: Take) -> str:
    meta = take.header.meta or {}
    return str(meta.get("imported_from", take.header.source))


def fit_noise_model(takes: Iterable[Take]) -> dict:
    """Fit the simulator's noise, jitter, inferred and lost-frame parameters to real Kinect v2 takes.

    ``takes``: camera-space Kinect v2 takes of one standing performer each.

    * **Still stretches**: non-overlapping windows of ``STILL_WINDOW_S`` in which
      a joint is tracked every frame, no frame is missing, and its position
      smoothed over ``STILL_SMOOTH_FRAMES`` frames stays within a ball of
      ``STILL_MAX_RANGE_M``. Per window the joint's track is detrended (a line
      per axis removes slow sway); the residuals' pooled second moments give,
      per joint, the AR(1) ``σ`` per camera axis and one ``ρ`` (bias-corrected
      for the detrend). Joints with no still window take the median over joints.
    * **Inferred joints**: per joint two-state Markov probabilities
      ``enter = P(inferred | tracked before)`` and ``stay = P(inferred | inferred
      before)`` over the frames of the still windows (position-still, whatever
      the state), shrunk toward the all-joint rate with 200 pseudo-frames. Takes
      without tracking states (every joint always tracked, as KERAAL) or whose
      performer stands nearer than ``STATES_MIN_DEPTH_M`` (legs out of the
      field of view) are left out of this part.
    * **Lost frames**: from timestamp gaps (a step over 1.5 frame periods loses
      ``round(dt·fps) − 1`` frames) in takes whose time stamps are real; the
      Markov ``enter`` / ``stay`` of "no body this frame".

    Returns a dict of plain lists and floats (the form of ``NOISE_MODEL``).
    """
    takes = list(takes)
    if not takes:
        raise ConfigError("fit_noise_model needs at least one take")
    n_win = None
    d0 = np.zeros((NUM_JOINTS, 3))  # pooled variance of first differences
    d1 = np.zeros((NUM_JOINTS, 3))  # pooled lag-one covariance of first differences
    windows = np.zeros(NUM_JOINTS, dtype=np.int64)
    depths: list[float] = []
    trans = np.zeros((NUM_JOINTS, 2, 2))  # [joint, previous inferred?, now inferred?]
    lost_counts = np.zeros((2, 2))
    used_states, used_lost = [], []
    for take in takes:
        if take.header.space != "kinect_camera":
            raise ConfigError(f"{_take_name(take)}: fit_noise_model needs camera-space takes, got {take.header.space}")
        fps = float(take.header.fps)
        w = int(round(STILL_WINDOW_S * fps))
        if n_win is None:
            n_win = w
        elif w != n_win:
            raise ConfigError(f"{_take_name(take)}: every take must have the same frame rate for the fit")
        t, pos, st = take.arrays()
        present = np.isfinite(pos).all(axis=(1, 2))
        if present.sum() < w:
            continue  # too short (or no body) to hold a still window
        dt = np.diff(t)
        step_ok = np.concatenate([[True], dt < 1.5 / fps])
        smooth = _moving_average(pos, STILL_SMOOTH_FRAMES)
        has_states = bool((st[present] != TRACKED).any())
        deep = float(np.nanmedian(pos[present, J["SpineBase"], 2])) >= STATES_MIN_DEPTH_M
        use_states = has_states and deep
        depths.append(float(np.nanmedian(pos[present, J["SpineBase"], 2])))
        for start in range(0, len(t) - w + 1, w):
            sl = slice(start, start + w)
            if not (present[sl].all() and step_ok[start + 1:start + w].all()):
                continue
            span = smooth[sl].max(axis=0) - smooth[sl].min(axis=0)  # (J, 3)
            still = np.linalg.norm(span, axis=-1) < STILL_MAX_RANGE_M
            tracked = (st[sl] == TRACKED).all(axis=0)
            for j in np.flatnonzero(still & tracked):
                d = np.diff(pos[sl, j], axis=0)
                d0[j] += (d * d).mean(axis=0)
                d1[j] += (d[1:] * d[:-1]).mean(axis=0)
                windows[j] += 1
        if use_states:
            ok = present[:-1] & present[1:] & step_ok[1:]
            inf = st == INFERRED
            for j in range(NUM_JOINTS):
                np.add.at(trans[j], (inf[:-1, j][ok].astype(int), inf[1:, j][ok].astype(int)), 1)
            used_states.append(_take_name(take))
        synthetic_clock = np.allclose(t, np.arange(len(t)) / fps, rtol=0.0, atol=1e-9)
        if len(dt) and not synthetic_clock:
            missed = np.maximum(np.round(dt * fps).astype(int) - 1, 0)
            lost_counts[0, 0] += len(dt)
            lost_counts[0, 1] += int((missed > 0).sum())
            lost_counts[1, 1] += int(np.maximum(missed - 1, 0).sum())
            lost_counts[1, 0] += int((missed > 0).sum())
            used_lost.append(_take_name(take))
    if n_win is None or windows.sum() == 0:
        raise ConfigError("no still stretch found in the takes; fit_noise_model needs a performer standing still")
    sigma = np.full((NUM_JOINTS, 3), np.nan)
    rho = np.full(NUM_JOINTS, np.nan)
    for j in np.flatnonzero(windows):
        g0, g1 = d0[j] / windows[j], d1[j] / windows[j]
        rho[j], sigma[j] = _ar1_from_differences(g0, g1)
    missing = windows == 0
    sigma[missing] = np.nanmedian(sigma, axis=0)
    rho[missing] = np.nanmedian(rho)
    pooled = trans.sum(axis=0)
    prior_enter = pooled[0, 1] / max(pooled[0].sum(), 1.0)
    prior_stay = pooled[1, 1] / max(pooled[1].sum(), 1.0) if pooled[1].sum() else 0.0
    k = 200.0
    enter = (trans[:, 0, 1] + k * prior_enter) / (trans[:, 0].sum(axis=1) + k)
    stay = (trans[:, 1, 1] + k * prior_stay) / (trans[:, 1].sum(axis=1) + k)
    lost_enter = lost_counts[0, 1] / max(lost_counts[0, 0], 1.0)
    lost_stay = lost_counts[1, 1] / max(lost_counts[1, 1] + lost_counts[1, 0], 1.0)
    return {
        "fps": round(n_win / STILL_WINDOW_S, 3),
        "window_frames": int(n_win),
        "reference_depth_m": round(float(np.median(depths)), 4),
        "sigma_m": sigma.tolist(),
        "rho": rho.tolist(),
        "still_windows": windows.tolist(),
        "inferred_enter": enter.tolist(),
        "inferred_stay": stay.tolist(),
        "lost_enter": float(lost_enter),
        "lost_stay": float(lost_stay),
        "takes": [_take_name(t) for t in takes],
        "takes_for_states": used_states,
        "takes_for_lost_frames": used_lost,
    }


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average along axis 0 over the finite samples (edges use what is there; NaN stays local)."""
    pad = n // 2
    finite = np.isfinite(x)
    xp = np.concatenate([np.zeros_like(x[:pad]), np.where(finite, x, 0.0), np.zeros_like(x[:pad])], axis=0)
    cp = np.concatenate([np.zeros(finite[:pad].shape), finite, np.zeros(finite[:pad].shape)], axis=0)
    sums = np.cumsum(np.concatenate([np.zeros_like(xp[:1]), xp], axis=0), axis=0)
    counts = np.cumsum(np.concatenate([np.zeros_like(cp[:1]), cp], axis=0), axis=0)
    total, count = sums[n:] - sums[:-n], counts[n:] - counts[:-n]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def format_noise_model(model: dict) -> str:
    """``model`` as the Python literal that sits between the NOISE_MODEL markers of this module."""
    def nums(values, per_line: int = 10) -> str:
        text = [f"{float(v):.4g}" for v in values]
        if len(text) <= per_line:
            return "[" + ", ".join(text) + "]"
        rows = [", ".join(text[k:k + per_line]) for k in range(0, len(text), per_line)]
        return "[\n        " + ",\n        ".join(rows) + ",\n    ]"

    def names(values) -> str:
        return "[\n" + "".join(f"        {v!r},\n" for v in values) + "    ]"

    lines = ["NOISE_MODEL: dict = {"]
    for key in ("fps", "window_frames", "reference_depth_m"):
        lines.append(f"    {key!r}: {model[key]!r},")
    lines.append("    'sigma_m': [  # per joint (Kinect v2 order): camera x, y, z, metres")
    for name, row in zip(KINECT_V2.joints, model["sigma_m"]):
        lines.append(f"        {nums(row)},  # {name}")
    lines.append("    ],")
    for key in ("rho", "inferred_enter", "inferred_stay"):
        lines.append(f"    {key!r}: {nums(model[key])},")
    lines.append(f"    'still_windows': {list(model['still_windows'])!r},")
    for key in ("lost_enter", "lost_stay"):
        lines.append(f"    {key!r}: {float(model[key]):.4g},")
    for key in ("takes", "takes_for_states", "takes_for_lost_frames"):
        lines.append(f"    {key!r}: {names(model[key])},")
    lines.append("}")
    return "\n".join(lines)


# ---------------------------------------------------------------- simulation


def _check_placement(camera_yaw_deg, camera_distance, camera_height, camera_tilt_deg, fps):
    for name, v in (("camera_yaw_deg", camera_yaw_deg), ("camera_distance", camera_distance),
                    ("camera_height", camera_height), ("camera_tilt_deg", camera_tilt_deg), ("fps", fps)):
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{name} must be a finite number, got {v!r}")
    if not 0.5 <= camera_distance <= 8.0:
        raise ConfigError(f"camera_distance {camera_distance} m is outside 0.5..8 m (a Kinect v2 sees 0.5..4.5 m)")
    if not 0.0 < camera_height <= 4.0:
        raise ConfigError(f"camera_height {camera_height} m must be above the floor and at most 4 m")
    if not -60.0 <= camera_tilt_deg <= 60.0:
        raise ConfigError(f"camera_tilt_deg {camera_tilt_deg} must be within ±60°")
    if not 1.0 <= fps <= 240.0:
        raise ConfigError(f"fps {fps} must be within 1..240")


def _resample(t: np.ndarray, pos: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(F, J, 3)`` at times ``t`` linearly resampled to ``fps`` from ``t[0]``; ``(t', pos')``."""
    t_out = np.arange(0.0, (t[-1] - t[0]) + 0.5e-9, 1.0 / fps)
    flat = pos.reshape(len(t), -1)
    out = np.empty((len(t_out), flat.shape[1]))
    rel = t - t[0]
    for k in range(flat.shape[1]):
        out[:, k] = np.interp(t_out, rel, flat[:, k])
    return t_out, out.reshape(len(t_out), *pos.shape[1:])


def _ar1(rng: np.random.Generator, shape: tuple, rho: np.ndarray) -> np.ndarray:
    """Unit-variance AR(1) noise ``shape = (F, ...)`` with coefficient ``rho`` broadcast over the trailing axes."""
    white = rng.standard_normal(shape)
    rho = np.broadcast_to(np.asarray(rho, dtype=np.float64), shape[1:])
    gain = np.sqrt(1.0 - rho * rho)
    out = np.empty(shape)
    out[0] = white[0]
    for i in range(1, shape[0]):
        out[i] = rho * out[i - 1] + gain * white[i]
    return out


def _markov(uniform: np.ndarray, enter, stay) -> np.ndarray:
    """Two-state chains (off → on with ``enter``, on → on with ``stay``) driven by uniforms ``(F, ...)``.

    ``enter`` and ``stay`` broadcast against one frame ``(...)`` or, with a
    leading frame axis, against ``(F, ...)``; the first frame starts from the
    stationary probability.
    """
    f = len(uniform)
    enter = np.broadcast_to(np.asarray(enter, dtype=np.float64), uniform.shape if np.ndim(enter) == uniform.ndim
                            else uniform.shape[1:])
    stay = np.broadcast_to(np.asarray(stay, dtype=np.float64), uniform.shape if np.ndim(stay) == uniform.ndim
                           else uniform.shape[1:])
    per_frame_e = enter.ndim == uniform.ndim
    per_frame_s = stay.ndim == uniform.ndim
    on = np.zeros(uniform.shape, dtype=bool)
    e0, s0 = (enter[0] if per_frame_e else enter), (stay[0] if per_frame_s else stay)
    on[0] = uniform[0] < e0 / np.maximum(1.0 - s0 + e0, 1e-12)
    for i in range(1, f):
        e = enter[i] if per_frame_e else enter
        s = stay[i] if per_frame_s else stay
        on[i] = np.where(on[i - 1], uniform[i] < s, uniform[i] < e)
    return on


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _swap_state(abs_view_deg: np.ndarray, swap_angle: float, hysteresis: float) -> np.ndarray:
    """Whether the sensor reports swapped labels each frame: on past ``swap_angle``, off below it minus hysteresis."""
    swapped = np.zeros(len(abs_view_deg), dtype=bool)
    on = False
    for i, a in enumerate(abs_view_deg):
        if not on and a > swap_angle:
            on = True
        elif on and a < swap_angle - hysteresis:
            on = False
        swapped[i] = on
    return swapped


def _contacts(joints: np.ndarray, fps: float) -> np.ndarray:
    """Left/right foot planted ``(F, 2)``: foot joint under ``CONTACT_HEIGHT_M``, slower than ``CONTACT_SPEED_M_S``."""
    out = np.zeros((len(joints), 2), dtype=bool)
    for k, name in enumerate(("FootLeft", "FootRight")):
        foot = joints[:, J[name]]
        vel = np.gradient(foot[:, :2], axis=0) * fps if len(foot) > 1 else np.zeros((len(foot), 2))
        speed = np.linalg.norm(vel, axis=1)
        out[:, k] = (foot[:, 2] < CONTACT_HEIGHT_M) & (speed < CONTACT_SPEED_M_S)
    return out


def _noise_model() -> dict:
    if not NOISE_MODEL:
        raise ConfigError("the simulator's NOISE_MODEL is empty: run fit_noise_model and freeze it first")
    return NOISE_MODEL


def _checked_truth(truth_take: Take, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """``(time (F,), joints (F, 25, 3))`` of the ground truth resampled to ``fps``; errors for unusable truth."""
    t_in, pos_in, _ = truth_take.arrays()
    if len(t_in) < 2:
        raise ConfigError("simulate_take needs a take of at least two frames")
    if not np.isfinite(pos_in).all():
        bad = int(np.argmax(~np.isfinite(pos_in).all(axis=(1, 2))))
        raise ConfigError(f"ground-truth frame {bad} has missing or non-finite joints; the truth must be complete")
    if np.any(np.diff(t_in) <= 0):
        raise ConfigError("ground-truth frame times must increase")
    return _resample(t_in, pos_in, fps)


def _placement(mocap: np.ndarray, fps: float, camera_yaw_deg: float, camera_distance: float) -> np.ndarray:
    """4×4 mocap world → truth world: floor at z = 0, the camera above the origin looking along +Y.

    The camera stands ``camera_distance`` from the median pelvis position, in
    the direction the pelvis faces over the first 0.5 s turned by ``camera_yaw_deg``.
    """
    floor_z = float(np.percentile(mocap[:, [J["FootLeft"], J["FootRight"]], 2], 1))
    pelvis_yaw = line_yaw_deg(mocap[:, J["HipLeft"]], mocap[:, J["HipRight"]])
    first = max(1, int(round(0.5 * fps)))
    alpha = _circular_mean_deg(pelvis_yaw[:first]) + camera_yaw_deg
    centre = np.median(mocap[:, J["SpineBase"], :2], axis=0)
    facing = _rotz(alpha) @ np.array([0.0, -1.0, 0.0])
    camera_xy = centre + camera_distance * facing[:2]
    to_world = np.eye(4)
    to_world[:3, :3] = _rotz(-alpha)
    to_world[:3, 3] = -(_rotz(-alpha) @ np.array([camera_xy[0], camera_xy[1], floor_z]))
    return to_world


def _yaws_and_view(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(pelvis yaw, chest yaw, view angle)`` per frame, degrees, truth world (camera at the origin).

    The view angle is the torso's facing (mean of pelvis and chest) against the
    line of sight from the pelvis to the camera: 0 facing it, ±180 back to it.
    """
    pelvis = line_yaw_deg(joints[:, J["HipLeft"]], joints[:, J["HipRight"]])
    chest = line_yaw_deg(joints[:, J["ShoulderLeft"]], joints[:, J["ShoulderRight"]])
    p, c = np.radians(pelvis), np.radians(chest)
    torso = np.degrees(np.arctan2(np.sin(p) + np.sin(c), np.cos(p) + np.cos(c)))
    to_camera = -joints[:, J["SpineBase"], :2]
    line_of_sight = np.degrees(np.arctan2(to_camera[:, 0], -to_camera[:, 1]))
    return pelvis, chest, wrap_deg(torso - line_of_sight)


def _side_on_collapse(camera: np.ndarray, view: np.ndarray, rng: np.random.Generator, *,
                      noise: bool) -> tuple[np.ndarray, np.ndarray]:
    """Far-side arm and leg squeezed toward their near twins and marked inferred as the body turns side-on.

    ``camera (F, 25, 3)`` true camera-space joints; returns ``(positions, states)``.
    """
    n = len(camera)
    folded = np.degrees(np.arcsin(np.abs(np.sin(np.radians(view)))))
    collapse = _smoothstep((folded - COLLAPSE_START_DEG) / (90.0 - COLLAPSE_START_DEG))
    measured = camera.copy()
    states = np.full(camera.shape[:2], TRACKED, dtype=np.int8)
    far_noise = _ar1(rng, (n, 2), COLLAPSE_NOISE_RHO) * COLLAPSE_DEPTH_NOISE_M
    far_pick = rng.random((n, 2))
    rows = np.arange(n)[:, None]
    w = collapse[:, None]
    pull = np.stack([1 - COLLAPSE_IMAGE_PULL * w, 1 - COLLAPSE_IMAGE_PULL * w, 1 - COLLAPSE_DEPTH_PULL * w], axis=-1)
    chains = ((_ARM_LEFT, _ARM_RIGHT, (J["ShoulderLeft"], J["ShoulderRight"])),
              (_LEG_LEFT, _LEG_RIGHT, (J["HipLeft"], J["HipRight"])))
    for chain, (left, right, anchor) in enumerate(chains):
        left_far = camera[:, anchor[0], 2] > camera[:, anchor[1], 2]
        far = np.where(left_far[:, None], np.array(left), np.array(right))
        near = np.where(left_far[:, None], np.array(right), np.array(left))
        moved = camera[rows, near] + (camera[rows, far] - camera[rows, near]) * pull
        if noise:
            moved[..., 2] += (collapse * far_noise[:, chain])[:, None]
            # Sticky chains whose stationary probability is w: runs of inferred frames, not flicker.
            c = 1.0 - INFERRED_PERSISTENCE_RHO
            inferred = _markov(far_pick[:, chain], collapse * c, 1.0 - (1.0 - collapse) * c)
        else:
            inferred = collapse >= 0.5
        measured[rows, far] = moved
        states[rows, far] = np.where(inferred[:, None], INFERRED, states[rows, far])
    return measured, states


def _outside_view(camera: np.ndarray) -> np.ndarray:
    """``(F, 25)`` joints outside the Kinect v2 depth camera's field of view or range."""
    z = camera[..., 2]
    half_h, half_v = (math.tan(math.radians(a / 2.0)) for a in FIELD_OF_VIEW_DEG)
    return ((z < DEPTH_RANGE_M[0]) | (z > DEPTH_RANGE_M[1]) | (np.abs(camera[..., 0]) > half_h * z)
            | (np.abs(camera[..., 1]) > half_v * z))


def _sensor_noise(measured: np.ndarray, states: np.ndarray,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fitted noise, inferred joints and lost frames on camera-space joints; ``(positions, states, lost (F,))``."""
    model = _noise_model()
    n = len(measured)
    sigma = np.asarray(model["sigma_m"], dtype=np.float64)
    rho = np.asarray(model["rho"], dtype=np.float64)
    depth = np.clip(measured[..., 2:3], 0.5, None) / float(model["reference_depth_m"])
    scale = np.concatenate([depth, depth, depth * depth], axis=-1)  # x, y grow with z; depth with z²
    measured = measured + _ar1(rng, (n, NUM_JOINTS, 3), rho[:, None]) * sigma * scale
    base_inferred = _markov(rng.random((n, NUM_JOINTS)), np.asarray(model["inferred_enter"]),
                            np.asarray(model["inferred_stay"]))
    states = np.where(base_inferred, np.minimum(states, INFERRED), states).astype(np.int8)
    lost = _markov(rng.random(n), np.float64(model["lost_enter"]), np.float64(model["lost_stay"]))
    return measured, states, lost


def simulate_take(
    truth_take: Take,
    *,
    camera_yaw_deg: float = 0.0,
    camera_distance: float = 3.0,
    camera_height: float = 0.8,
    camera_tilt_deg: float = 0.0,
    seed: int = 0,
    noise: bool = True,
    swap_angle_deg: float | None = None,
    fps: float = KINECT_FPS,
    body_id: str | None = None,
    faults: Sequence[str] = (),
) -> tuple[Take, dict]:
    """Simulate a Kinect v2 viewing a ground-truth take; returns ``(camera-space take, truth dict)``.

    ``truth_take``: ``space="blender_world"`` (Z up, metres), Kinect v2 joints,
    one performer, every joint valid (as ``io.bvh.bvh_to_take`` gives). Its
    floor is taken as the 1st percentile of the foot joints' heights.
    ``seed`` fixes every random draw, the swap angle included (uniform in
    ``SWAP_ANGLE_RANGE_DEG``; ``swap_angle_deg`` overrides it, the draw still
    happens so other draws do not shift). ``noise=False`` keeps only the
    systematic effects: collapse (without its random depth error), the swap,
    far-side joints inferred where ``w ≥ 0.5``; no jitter, no random inferred
    joints, no lost frames.

    The take: ``kinect_camera`` space at ``fps``, ``floor`` and ``sensor`` in
    the header, one body per frame (none in lost frames), labels swapped while
    back-facing. The truth: see ``write_truth``.

    ``faults``: opt-in tracking faults (``FAULT_MODES``, docs/SIMULATOR.md "Fault
    injection"), applied after the model above from their own random stream, so
    a take without faults is byte-identical to one made before they existed. The
    truth of a faulty take adds ``faults`` (the names) and ``fault_frames (F,)``.
    """
    faults = _check_faults(faults)
    _check_placement(camera_yaw_deg, camera_distance, camera_height, camera_tilt_deg, fps)
    if truth_take.header.space != "blender_world":
        raise ConfigError(f"simulate_take needs a blender_world ground-truth take, got {truth_take.header.space}")
    if truth_take.header.joint_set != KINECT_V2.name:
        raise ConfigError(f"simulate_take needs kinect_v2 joints, got {truth_take.header.joint_set}")
    rng = np.random.default_rng(seed)
    drawn_swap = float(rng.uniform(*SWAP_ANGLE_RANGE_DEG))
    swap_angle = drawn_swap if swap_angle_deg is None else float(swap_angle_deg)
    if not 0.0 < swap_angle < 180.0:
        raise ConfigError(f"swap_angle_deg {swap_angle_deg} must be within (0, 180)")

    t, mocap = _checked_truth(truth_take, fps)
    to_world = _placement(mocap, fps, camera_yaw_deg, camera_distance)
    joints = mocap @ to_world[:3, :3].T + to_world[:3, 3]
    tilt = math.radians(camera_tilt_deg)
    floor = (0.0, math.cos(tilt), -math.sin(tilt), float(camera_height))
    pose = pose_from_floor(floor)
    camera = (joints - pose.offset) @ pose.rotation  # world -> camera: R^T (p - offset)
    pelvis_yaw, chest_yaw, view = _yaws_and_view(joints)

    measured, states = _side_on_collapse(camera, view, rng, noise=noise)
    states = np.where(_outside_view(camera), np.minimum(states, INFERRED), states).astype(np.int8)
    lost = np.zeros(len(t), dtype=bool)
    if noise:
        measured, states, lost = _sensor_noise(measured, states, rng)
    swapped = _swap_state(np.abs(view), swap_angle, SWAP_HYSTERESIS_DEG)
    measured = np.where(swapped[:, None, None], measured[:, MIRROR], measured)
    states = np.where(swapped[:, None], states[:, MIRROR], states)

    bid = body_id or "1"
    others: list = []
    fault_frames = np.zeros(len(t), dtype=bool)
    if faults:
        measured, states, lost, others, fault_frames = _apply_faults(
            faults, camera, measured, states, lost, np.random.default_rng([int(seed), FAULT_STREAM]), bid)
    frames = []
    for i in range(len(t)):
        bodies = [] if lost[i] else [Body(id=bid, positions=measured[i].copy(), states=states[i].copy())]
        for oid, op, ost, present in others:
            if present[i]:
                bodies.append(Body(id=oid, positions=op[i].copy(), states=ost[i].copy()))
        frames.append(Frame(t=float(t[i]), seq=i, bodies=bodies))
    src = truth_take.header.source
    header = TakeHeader(
        joint_set=KINECT_V2.name, fps=float(fps), source=f"simulator:{src}", space="kinect_camera",
        swaps_when_back_facing=True, floor=floor,
        sensor={"height": float(camera_height), "tilt_deg": float(camera_tilt_deg)},
        meta={"simulator_version": SIMULATOR_VERSION, "seed": int(seed), "noise": bool(noise),
              "ground_truth": src},
    )
    truth = {
        "time": t,
        "yaw_deg": unwrap_deg(pelvis_yaw),
        "chest_yaw_deg": unwrap_deg(chest_yaw),
        "view_deg": view,
        "joints": joints,
        "contacts": _contacts(joints, fps),
        "camera": pose.as_matrix(),
        "floor": np.array(floor),
        "mocap_to_world": to_world,
        "camera_yaw_deg": float(camera_yaw_deg),
        "camera_distance": float(camera_distance),
        "camera_height": float(camera_height),
        "camera_tilt_deg": float(camera_tilt_deg),
        "swap_angle_deg": swap_angle,
        "swapped": swapped,
        "lost": lost,
        "seed": int(seed),
        "simulator_version": SIMULATOR_VERSION,
        "source": src,
    }
    if faults:
        header.meta["faults"] = list(faults)
        truth["faults"] = np.array(faults)
        truth["fault_frames"] = fault_frames
    return Take(header, frames), truth


# ---------------------------------------------------------------- fault injection

FAULT_MODES = ("legs_mistracked", "legs_occluded", "cropped_knees", "enter_leave", "id_swap", "joint_jump")
"""Opt-in tracking faults of ``simulate_take(faults=...)`` (docs/SIMULATOR.md "Fault injection")."""
FAULT_STREAM = 1017
"""The faults draw from ``default_rng([seed, FAULT_STREAM])``: the model's own stream is untouched."""
MISTRACK_PULL = 0.95
"""legs_mistracked: ankles and feet pulled this fraction of the way to the pelvis."""
MISTRACK_PULL_KNEE = 0.35
"""legs_mistracked: knees pulled this fraction of the way (on CMU 13_29 the legs then measure 0.52 m, the
pelvis starts 4 cm above the ankles and drops 0.76 m: the real squat take's 0.52 m, 5 cm and 0.72 m)."""
OCCLUDER_DEPTH_FRACTION = 0.55
"""legs_occluded: the second person stands at this fraction of the performer's depth, in front of them."""
OCCLUDED_PULL = 0.7
"""legs_occluded: the hidden knees, ankles and feet are reported this far toward the occluder's legs."""
SECOND_PERSON_OFFSET_M = 1.2
"""id_swap: the second person stands this far to the performer's side (camera x)."""
JUMP_M = 0.5
JUMP_FRAMES = 4
JUMP_JOINTS = ("AnkleLeft", "SpineBase", "KneeRight")
_LOWER_LEGS = [J[n] for n in ("KneeLeft", "AnkleLeft", "FootLeft", "KneeRight", "AnkleRight", "FootRight")]


def _check_faults(faults) -> tuple[str, ...]:
    if isinstance(faults, str):
        faults = (faults,)
    out = tuple(str(f) for f in faults)
    unknown = [f for f in out if f not in FAULT_MODES]
    if unknown:
        raise ConfigError(f"unknown simulator fault(s) {', '.join(unknown)}; known: {', '.join(FAULT_MODES)}")
    return out


def _second_person(camera: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Another person ``offset (3,)`` (camera space) from the performer's pelvis all take long, in the
    performer's true poses played backwards (a different body in motion, never far away)."""
    pel = camera[:, J["SpineBase"]]
    pose = camera[::-1] - pel[::-1, None]
    return pose + (pel + offset)[:, None]


def _apply_faults(faults, camera, measured, states, lost, rng, bid):
    """The opt-in faults on the simulated camera-space body: ``(measured, states, lost, others, fault_frames)``.

    ``camera (F, 25, 3)`` the true joints (camera space, true labels); ``others`` lists the extra
    bodies ``(id, positions (F, 25, 3), states (F, 25), present (F,))``.
    """
    n = len(camera)
    measured, states, lost = measured.copy(), states.copy(), lost.copy()
    fault = np.zeros(n, dtype=bool)
    others = []
    pelvis = measured[:, J["SpineBase"]]
    other_id = "2" if bid != "2" else "3"
    if "legs_mistracked" in faults:
        # The sensor keeps the legs "tracked" but puts the ankles and feet up near the pelvis.
        for name, pull in (("Ankle", MISTRACK_PULL), ("Foot", MISTRACK_PULL), ("Knee", MISTRACK_PULL_KNEE)):
            for side in ("Left", "Right"):
                j = J[name + side]
                measured[:, j] += pull * (pelvis - measured[:, j])
        fault[:] = True
    if "legs_occluded" in faults:
        depth = float(np.median(camera[:, J["SpineBase"], 2]))
        offset = np.array([0.15, 0.0, -(1.0 - OCCLUDER_DEPTH_FRACTION) * depth])
        occluder = _second_person(camera, offset)
        start, stop = int(0.15 * n), int(0.85 * n)
        hidden = np.zeros(n, dtype=bool)
        hidden[start:stop] = True
        drift = _ar1(rng, (n, len(_LOWER_LEGS), 3), 0.9) * 0.05
        legs = measured[:, _LOWER_LEGS]
        guess = legs + OCCLUDED_PULL * (occluder[:, _LOWER_LEGS] - legs) + drift
        measured[:, _LOWER_LEGS] = np.where(hidden[:, None, None], guess, legs)
        inferred = _markov(rng.random((n, len(_LOWER_LEGS))), 0.3, 0.8)
        sub = states[:, _LOWER_LEGS]
        states[:, _LOWER_LEGS] = np.where(hidden[:, None] & inferred, np.minimum(sub, INFERRED), sub)
        others.append((other_id, occluder, np.full((n, NUM_JOINTS), TRACKED, dtype=np.int8), np.ones(n, bool)))
        fault |= hidden
    if "cropped_knees" in faults:
        # Sensor too close: the image ends just above the knees; joints below are guessed at its edge.
        knee_y = float(np.median(camera[:, [J["KneeLeft"], J["KneeRight"]], 1]))
        edge = knee_y + 0.05
        below = measured[..., 1] < edge
        measured[..., 1] = np.where(below, edge + rng.normal(0.0, 0.01, below.shape), measured[..., 1])
        states = np.where(below, np.minimum(states, INFERRED), states).astype(np.int8)
        fault |= below.any(-1)
    if "enter_leave" in faults:
        absent = np.zeros(n, dtype=bool)
        absent[:int(0.2 * n)] = True
        absent[n - int(0.2 * n):] = True
        lost |= absent
        # The first and last half second in view: only the near half of the body is seen well.
        edge = np.zeros(n, dtype=bool)
        k = int(0.2 * n)
        edge[k:k + 15] = True
        edge[max(n - k - 15, 0):n - k] = True
        far = _ARM_RIGHT + _LEG_RIGHT
        states[np.ix_(edge, far)] = np.minimum(states[np.ix_(edge, far)], INFERRED)
        measured[np.ix_(edge, far)] += rng.normal(0.0, 0.05, (int(edge.sum()), len(far), 3))
        fault |= absent | edge
    if "id_swap" in faults:
        other = _second_person(camera, np.array([SECOND_PERSON_OFFSET_M, 0.0, 0.3]))
        other = other + _ar1(rng, other.shape, 0.9) * 0.004
        other_states = np.full((n, NUM_JOINTS), TRACKED, dtype=np.int8)
        swap = np.zeros(n, dtype=bool)
        swap[int(0.4 * n):int(0.7 * n)] = True
        mine, mine_st = measured.copy(), states.copy()
        measured = np.where(swap[:, None, None], other, measured)
        states = np.where(swap[:, None], other_states, states)
        theirs = np.where(swap[:, None, None], mine, other)
        theirs_st = np.where(swap[:, None], mine_st, other_states)
        present = np.ones(n, dtype=bool)
        others.append((other_id if "legs_occluded" not in faults else "3", theirs, theirs_st, present))
        fault |= swap
    if "joint_jump" in faults:
        for k, name in enumerate(JUMP_JOINTS):
            start = int((k + 1) * n / (len(JUMP_JOINTS) + 1))
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            sl = slice(start, min(start + JUMP_FRAMES, n))
            measured[sl, J[name]] += JUMP_M * direction
            states[sl, J[name]] = TRACKED
            fault[sl] = True
    return measured, states, lost, others, fault


# ---------------------------------------------------------------- truth file

_TRUTH_ARRAYS = ("time", "yaw_deg", "chest_yaw_deg", "view_deg", "joints", "contacts", "camera", "floor",
                 "mocap_to_world", "swapped", "lost")
_TRUTH_SCALARS = ("camera_yaw_deg", "camera_distance", "camera_height", "camera_tilt_deg", "swap_angle_deg",
                  "seed", "simulator_version", "source")


def truth_path_for(take_path: str | os.PathLike) -> Path:
    """``NAME.truth.npz`` beside ``NAME.krec`` (docs/FORMATS.md)."""
    p = Path(take_path)
    return p.with_name(p.stem + ".truth.npz")


def write_truth(path: str | os.PathLike, truth: dict) -> Path:
    """Save ``truth`` as ``.npz`` (plain arrays, no pickle), atomically.

    Keys: ``time (F,)`` s; ``yaw_deg (F,)`` pelvis (hip-line) yaw, unwrapped,
    docs/DESIGN.md#yaw convention, truth world; ``chest_yaw_deg (F,)`` shoulder-line yaw;
    ``view_deg (F,)`` torso facing against the line of sight (0 facing the
    camera, ±180 back to it); ``joints (F, 25, 3)`` true positions, truth
    world, true labels; ``contacts (F, 2)`` bool left/right foot planted;
    ``camera (4, 4)`` camera space → truth world; ``floor (4,)`` the take's
    floor plane; ``mocap_to_world (4, 4)`` mocap world → truth world;
    ``swapped (F,)`` / ``lost (F,)`` bool per frame; scalars
    ``camera_yaw_deg``, ``camera_distance``, ``camera_height``,
    ``camera_tilt_deg``, ``swap_angle_deg``, ``seed``, ``simulator_version``, ``source``.
    """
    path = Path(path)
    missing = [k for k in _TRUTH_ARRAYS + _TRUTH_SCALARS if k not in truth]
    if missing:
        raise ConfigError(f"truth for {path} lacks {', '.join(missing)}")
    data = {k: np.asarray(truth[k]) for k in _TRUTH_ARRAYS}
    data.update({k: np.asarray(truth[k]) for k in _TRUTH_SCALARS})
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def read_truth(path: str | os.PathLike) -> dict:
    """Load a ``.truth.npz`` written by ``write_truth``; ``FormatError`` naming the file if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as e:
        raise FormatError(f"not a simulator truth file (.npz): {e}", path=path) from None
    missing = [k for k in _TRUTH_ARRAYS + _TRUTH_SCALARS if k not in data]
    if missing:
        raise FormatError(f"truth file lacks {', '.join(missing)}", path=path)
    n = len(data["time"])
    for k in ("yaw_deg", "joints", "contacts", "swapped", "lost"):
        if len(data[k]) != n:
            raise FormatError(f"truth array {k} has {len(data[k])} frames, time has {n}", path=path)
    for k in _TRUTH_SCALARS:
        data[k] = data[k].item()
    return data


def truth_yaw_offset(truth: dict) -> float:
    """Degrees to subtract, besides ``truth["yaw_deg"]``, from a yaw estimated in ``pose_from_floor(floor)``'s world.

    The yaw of the rotation from the truth world to the world
    ``coords.pose_from_floor(truth["floor"])`` builds from the take's header,
    computed from the stored camera matrix. The simulator builds the truth in
    that very world, so this is 0 (to float precision); evaluators still call
    it so that a differently placed truth would be handled. Error:
    ``wrap(ψ_est − truth["yaw_deg"] − truth_yaw_offset(truth))``.
    """
    estimator = pose_from_floor(tuple(np.asarray(truth["floor"], dtype=np.float64)))
    truth_rot = np.asarray(truth["camera"], dtype=np.float64)[:3, :3]
    delta = estimator.rotation @ truth_rot.T
    return float(np.degrees(np.arctan2(delta[1, 0], delta[0, 0])))


def world_pose(truth: dict) -> CameraPose:
    """The camera pose (camera space → truth world) stored in ``truth``."""
    m = np.asarray(truth["camera"], dtype=np.float64)
    return CameraPose(m[:3, :3].copy(), m[:3, 3].copy())


__all__ = [
    "simulate_take", "fit_noise_model", "format_noise_model", "write_truth", "read_truth",
    "truth_path_for", "truth_yaw_offset", "world_pose", "NOISE_MODEL",
    "SIMULATOR_VERSION", "SWAP_ANGLE_RANGE_DEG", "SWAP_HYSTERESIS_DEG", "FAULT_MODES",
]
