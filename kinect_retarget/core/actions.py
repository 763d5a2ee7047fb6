"""Action recognition for non-humanoid rigs (paper §4.3, docs/DESIGN.md#action-classifier): window features and an SVM.

A window of the canonical body (Blender world, metres) becomes one feature
vector, normalised for position (pelvis), facing (the window's median hip and
shoulder yaw) and body size (its limb bones: ``body_size``), so the same action scores
alike wherever the performer stands, however they face the sensor and however
tall they are. The window is resampled to a fixed number of instants over its
own duration (speeds are per second), so a stretch shorter than the window
gives the same layout. The vector holds

* per-joint statistics of the body-frame pose (mean, spread, range, speed) on
  the 16 joints every supported joint set has (Kinect v1 lacks Neck, HandTip
  and Thumb; OpenNI lacks wrists and ankles, so hands and feet fall back);
* the mean pose in each third of the window against the whole window's (the
  order things happen in: bend then throw is not throw then bend);
* joint angles and hand/foot offsets from their shoulder/hip (``ANGLE_SIGNALS``),
  which do not depend on the performer's proportions: statistics and thirds,
  and their covariance over the window (which signals move together: a swing
  turns the trunk while the arm sweeps, a bend folds hips and trunk at once);
* the descriptors the paper takes from the Kinect SDK's gesture module: whole
  body or upper body, one hand or two, symmetric or not, hands involved; plus
  vertical pelvis range, airborne share, turning and torso twist.

The classifier is scikit-learn's ``SVC`` (RBF, one-vs-one) behind a
``StandardScaler``. Training may add varied copies of every window
(``augment``: time warped, trimmed, turned, tilted, resized, mirrored where the
action allows it). The trained model is kept as plain arrays and evaluated here in
numpy (no scikit-learn needed to predict), and it is saved as ``.npz`` with a
format version and ``allow_pickle=False`` — loading a model never executes
code. Rejection ("none of these", the rig waits) has three gates: too little
motion (idle), too small a one-vs-one vote share, and novelty (on the
statistics and descriptors, the window is farther from every real training
window of the winning class than that class's own windows are from each other).
A stretch (a file, a manifest entry) gets one label: the vote of its windows.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ModelError
from .skeleton import J, MIRROR, TRACKED

MODEL_FORMAT = "kinect_retarget.actions"
MODEL_VERSION = 4  # 2: per-second speeds, thirds, angle signals (509 features); 3: + angle covariance (785);
# 4: body size from the limb bones instead of the torso line (same 785 columns, other values)
NOVELTY_MARGIN = 1.6
"""Default novelty margin (``train``, ``classify train``): chosen on the committed takes' trade-off between
unknown motions rejected and known windows accepted (docs/EVALUATION.md §6)."""

FEATURE_JOINTS = (
    "SpineBase", "SpineMid", "SpineShoulder", "Head",
    "ShoulderLeft", "ElbowLeft", "HandLeft", "ShoulderRight", "ElbowRight", "HandRight",
    "HipLeft", "KneeLeft", "FootLeft", "HipRight", "KneeRight", "FootRight",
)
# Where a joint set lacks one of them, the nearest joint stands in (OpenNI: no wrists/ankles).
_FALLBACK = {"HandLeft": "WristLeft", "HandRight": "WristRight", "FootLeft": "AnkleLeft",
             "FootRight": "AnkleRight", "SpineMid": "SpineBase", "SpineShoulder": "Neck"}
_FJ = np.array([J[n] for n in FEATURE_JOINTS])
_FB = np.array([J[_FALLBACK.get(n, n)] for n in FEATURE_JOINTS])
_LEGS = np.array([FEATURE_JOINTS.index(n) for n in ("KneeLeft", "FootLeft", "KneeRight", "FootRight")])
_HANDS = (FEATURE_JOINTS.index("HandLeft"), FEATURE_JOINTS.index("HandRight"))
_ARMS = np.array([FEATURE_JOINTS.index(n) for n in ("ElbowLeft", "HandLeft", "ElbowRight", "HandRight")])
_HEAD = FEATURE_JOINTS.index("Head")
_MIRROR_F = np.array([FEATURE_JOINTS.index(FEATURE_JOINTS[i].replace("Left", "#").replace("Right", "Left")
                                            .replace("#", "Right")) for i in range(len(FEATURE_JOINTS))])
DESCRIPTORS = ("lower_body_share", "hands_share", "hand_balance", "symmetry", "antisymmetry",
               "hands_above_head", "hand_height", "pelvis_range", "airborne", "yaw_range", "twist_range",
               "motion_energy")


@dataclass(frozen=True)
class WindowConfig:
    """Window length and step in seconds, and samples a window is resampled to (fixed frame rate)."""

    length: float = 1.5
    hop: float = 0.25
    samples: int = 24


def _yaw(vec: np.ndarray) -> np.ndarray:
    """Yaw (radians) of a left→right line ``(..., 3)``: 0 when the body faces −Y (left joint at +X)."""
    return np.arctan2(vec[..., 1], vec[..., 0])


def _fill(positions: np.ndarray) -> np.ndarray:
    """Feature joints ``(F, 16, 3)`` with fall-backs; remaining gaps filled along time (nearest valid)."""
    p = positions[:, _FJ, :].copy()
    fb = positions[:, _FB, :]
    miss = ~np.isfinite(p).all(axis=-1)
    p[miss] = fb[miss]
    valid = np.isfinite(p).all(axis=-1)  # (F, 16)
    for j in np.flatnonzero(~valid.all(axis=0)):
        ok = valid[:, j]
        if not ok.any():
            p[:, j] = 0.0
            continue
        idx = np.arange(len(p))
        for c in range(3):
            p[:, j, c] = np.interp(idx, idx[ok], p[ok, j, c])
    return p


def resample(times: np.ndarray, positions: np.ndarray, samples: int) -> np.ndarray:
    """Positions ``(F, J, 3)`` at ``samples`` evenly spaced instants over ``times`` (linear, all columns at once)."""
    times = np.asarray(times, float)
    grid = np.linspace(times[0], times[-1], samples)
    flat = positions.reshape(len(times), -1)
    if len(times) < 2:
        return np.repeat(flat, samples, axis=0).reshape(samples, *positions.shape[1:])
    idx = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(times) - 2)
    t0, t1 = times[idx], times[idx + 1]
    w = np.where(t1 > t0, (grid - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)[:, None]
    out = flat[idx] * (1.0 - w) + flat[idx + 1] * w
    return out.reshape(samples, *positions.shape[1:])


ANGLE_SIGNALS = (
    "trunk_lean",
    *(f"{side}.{what}" for side in ("Left", "Right")
      for what in ("shoulder", "elbow", "hip", "knee", "forearm_up",
                   "hand_x", "hand_y", "hand_z", "foot_x", "foot_y", "foot_z")),
)
"""Per-frame signals that depend on the pose, not the performer's size: joint angles (radians) and the
hands and feet relative to their shoulder and hip (torso lengths, body frame)."""
PYRAMID = 3  # the window's thirds: where in the window a pose happens (order, not only spread)
FEATURE_GROUPS = ("stats", "pyramid", "angles", "angle_pyramid", "angle_cov", "descriptors")
_COV = np.triu_indices(len(ANGLE_SIGNALS))  # upper triangle (with the diagonal) of the signals' covariance


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    return np.arccos(np.clip((a * b).sum(-1) / np.maximum(na * nb, 1e-9), -1.0, 1.0))


def angle_signals(body: np.ndarray) -> np.ndarray:
    """``ANGLE_SIGNALS`` ``(S, 23)`` of a body-frame window ``(S, 16, 3)`` (facing −Y, +Z up, torso units)."""
    j = {n: body[:, i] for i, n in enumerate(FEATURE_JOINTS)}
    spine = j["SpineShoulder"] - j["SpineBase"]
    up = np.array([0.0, 0.0, 1.0])
    out = [_angle(spine, up)]
    for side in ("Left", "Right"):
        upper, fore = j["Elbow" + side] - j["Shoulder" + side], j["Hand" + side] - j["Elbow" + side]
        thigh, shin = j["Knee" + side] - j["Hip" + side], j["Foot" + side] - j["Knee" + side]
        hand = j["Hand" + side] - j["Shoulder" + side]
        foot = j["Foot" + side] - j["Hip" + side]
        out += [_angle(upper, -spine), _angle(upper, fore), _angle(thigh, -spine), _angle(thigh, shin),
                _angle(fore, up), hand[:, 0], hand[:, 1], hand[:, 2], foot[:, 0], foot[:, 1], foot[:, 2]]
    return np.stack(out, axis=1)


LIMB_BONES = tuple((f"{a}{side}", f"{b}{side}") for side in ("Left", "Right")
                   for a, b in (("Shoulder", "Elbow"), ("Elbow", "Wrist"), ("Hip", "Knee"), ("Knee", "Ankle")))
"""The bones whose lengths measure a performer's size: upper arms, forearms, thighs and shins."""
LIMB_TO_TORSO = 4.8
"""Limb bones' sum per unit of size: about the sum over the torso line (SpineBase to SpineShoulder) on the
committed Kinect v2 takes (4.2–5.8), so sizes stay near the units of the previous torso measure and fixed
thresholds (the airborne foot height) keep their meaning. The ratio is 8.5 on the simulated CMU body and
6.9 on MSR's Kinect v1: the torso line is what differs between joint sets (docs/EVALUATION.md §6)."""
_BONE_A = np.array([J[a] for a, _ in LIMB_BONES])
_BONE_B = np.array([J[b] for _, b in LIMB_BONES])
_BONE_B_FB = np.array([J[b.replace("Wrist", "Hand").replace("Ankle", "Foot")] for _, b in LIMB_BONES])


def body_size(positions: np.ndarray, fallback: np.ndarray | None = None) -> float:
    """A performer's size in metres from ``positions (F, 25, 3)``: the median length of each limb bone over
    the frames, summed, over ``LIMB_TO_TORSO``.

    Limb bones are rigid, so their lengths hardly depend on the pose, where the
    torso line (SpineBase to SpineShoulder, the previous measure) bends and is
    tracked loosely on Kinect v1; the sum over eight bones averages out the
    noise of each. A joint set without wrists or ankles (OpenNI) measures to
    the hands and feet. Without any limb, the torso of ``fallback (S, 16, 3)``
    feature joints (or 0.5 m) stands in.
    """
    a = positions[:, _BONE_A]
    b = positions[:, _BONE_B]
    miss = ~np.isfinite(b).all(-1)
    b = np.where(miss[..., None], positions[:, _BONE_B_FB], b)
    length = np.linalg.norm(b - a, axis=-1)  # (F, 8)
    with np.errstate(invalid="ignore"):
        length[~(length > 1e-3)] = np.nan  # lost joints (NaN) and joints on top of each other
    n = np.isfinite(length).sum(0)
    measured = n > 0
    if measured.sum() >= len(LIMB_BONES) // 2:
        ordered = np.sort(length[:, measured], axis=0)  # NaN sort last: the median of the first n of each bone
        n, cols = n[measured], np.arange(int(measured.sum()))
        bones = 0.5 * (ordered[(n - 1) // 2, cols] + ordered[n // 2, cols])
        return float(bones.sum()) * len(LIMB_BONES) / int(measured.sum()) / LIMB_TO_TORSO
    if fallback is not None:
        torso = np.linalg.norm(fallback[:, 2] - fallback[:, 0], axis=-1)
        torso = float(np.median(torso[np.isfinite(torso)])) if np.isfinite(torso).any() else 0.0
        if torso > 1e-3:
            return torso
    return 0.5


def window_body(times: np.ndarray, positions: np.ndarray, samples: int = 24, *,
                normalise_size: bool | str = True, normalise_facing: bool | str = True):
    """``(body (S, 16, 3), hip_yaw (S,), shoulder_yaw (S,))`` of one window: the ``FEATURE_JOINTS`` resampled
    to ``samples`` instants over the window and put in the window's frame (facing −Y, the floor at 0, centred
    on the pelvis's mean, in units of ``body_size``); the yaws are the hip and shoulder lines' in the world."""
    times = np.asarray(times, float)
    p = resample(times, _fill(np.asarray(positions, float)), samples)  # (S, 16, 3)
    hip_l, hip_r = FEATURE_JOINTS.index("HipLeft"), FEATURE_JOINTS.index("HipRight")
    sh_l, sh_r = FEATURE_JOINTS.index("ShoulderLeft"), FEATURE_JOINTS.index("ShoulderRight")
    hip_yaw = np.unwrap(_yaw(p[:, hip_l] - p[:, hip_r]))
    sh_yaw = np.unwrap(_yaw(p[:, sh_l] - p[:, sh_r]))
    if normalise_facing == "hips":
        facing = float(np.median(hip_yaw))
    elif normalise_facing == "shoulders":
        facing = float(np.median(sh_yaw))
    else:
        facing = float(np.median(hip_yaw) * 0.5 + np.median(sh_yaw) * 0.5) if normalise_facing else 0.0
    c, s = np.cos(-facing), np.sin(-facing)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pelvis = p[:, 0, :]
    size = body_size(np.asarray(positions, float), p) if normalise_size else 0.5
    if normalise_size == "torso":  # the previous measure (the ablation)
        torso = float(np.median(np.linalg.norm(p[:, 2] - p[:, 0], axis=-1)))
        size = torso if torso > 1e-3 else 0.5
    floor = float(np.min(p[:, :, 2]))
    origin = np.array([pelvis[:, 0].mean(), pelvis[:, 1].mean(), floor])
    return ((p - origin) @ rot.T) / size, hip_yaw, sh_yaw


def window_features(times: np.ndarray, positions: np.ndarray, samples: int = 24, *,
                    normalise_size: bool | str = True, normalise_facing: bool | str = True) -> np.ndarray:
    """Feature vector ``(D,)`` of one window: ``times (F,)`` s, canonical ``positions (F, 25, 3)`` world metres.

    The window is resampled to ``samples`` instants over its own duration, so a
    window of any length (a stretch shorter than the model's window too) gives
    the same layout; speeds are per second. ``normalise_size`` and
    ``normalise_facing`` exist for the ablation (docs/EVALUATION.md §6); the
    classifier always uses both.
    """
    times = np.asarray(times, float)
    body, hip_yaw, sh_yaw = window_body(times, positions, samples, normalise_size=normalise_size,
                                        normalise_facing=normalise_facing)  # facing −Y, floor at 0, size units
    rel = body - body[:, :1, :] * np.array([1.0, 1.0, 0.0])  # each joint relative to the pelvis (x, y)
    rel[:, 0, :2] = body[:, 0, :2]  # the pelvis keeps its own travel
    per_second = (samples - 1) / max(float(times[-1] - times[0]), 1e-3)
    vel = np.diff(body, axis=0) * per_second
    speed = np.linalg.norm(vel, axis=-1)  # (S-1, 16) torso lengths per second
    stats = np.concatenate([rel.mean(0), rel.std(0), rel.max(0) - rel.min(0), np.abs(vel).mean(0)], axis=-1)
    thirds = np.array_split(np.arange(samples), PYRAMID)
    pyramid = np.concatenate([(rel[k].mean(0) - rel.mean(0)).ravel() for k in thirds])
    ang = angle_signals(body)
    angles = np.concatenate([ang.mean(0), ang.std(0), ang.min(0), ang.max(0)])
    angle_pyramid = np.concatenate([ang[k].mean(0) - ang.mean(0) for k in thirds])
    centred = ang - ang.mean(0)
    angle_cov = (centred.T @ centred / max(samples - 1, 1))[_COV]

    energy = speed.sum(0) / per_second  # per joint, torso lengths travelled
    total = energy.sum() + 1e-9
    e_l, e_r = energy[_HANDS[0]], energy[_HANDS[1]]
    hand_l, hand_r = rel[:, _HANDS[0]], rel[:, _HANDS[1]]
    mirrored_r = hand_r * np.array([-1.0, 1.0, 1.0])
    dl, dr = hand_l - hand_l.mean(0), mirrored_r - mirrored_r.mean(0)
    denom = np.sqrt((dl ** 2).sum() * (dr ** 2).sum()) + 1e-9
    corr = float((dl * dr).sum() / denom)
    head_z = body[:, _HEAD, 2]
    descriptors = np.array([
        energy[_LEGS].sum() / total,                                   # whole body vs upper body
        (e_l + e_r) / total,                                           # hands involved
        min(e_l, e_r) / (max(e_l, e_r) + 1e-9),                        # one hand (0) or two (1)
        max(corr, 0.0),                                                # symmetric
        max(-corr, 0.0),                                               # alternating
        float(np.mean((body[:, _HANDS, 2] > head_z[:, None]).any(axis=1))),
        float(np.mean(body[:, _HANDS, 2]) - np.mean(body[:, FEATURE_JOINTS.index("SpineShoulder"), 2])),
        float(np.ptp(body[:, 0, 2])),                                  # squat / jump
        float(np.mean(body[:, [FEATURE_JOINTS.index("FootLeft"), FEATURE_JOINTS.index("FootRight")], 2]
                      .min(axis=1) > 0.15)),                           # both feet off the floor
        float(np.ptp(hip_yaw)),                                        # turning
        float(np.ptp(np.unwrap(sh_yaw - hip_yaw))),                    # torso twist
        float(np.log1p(total)),                                        # how much moves at all (last)
    ])
    return np.concatenate([stats.ravel(), pyramid, angles, angle_pyramid, angle_cov, descriptors])


def window_sequence(times: np.ndarray, positions: np.ndarray, samples: int = 24) -> np.ndarray:
    """The window as a sequence for the nearest-neighbour model: its ``ANGLE_SIGNALS`` ``(S, 23)`` at ``samples``
    instants of the normalised body (``window_body``), in time order, which the whole-window statistics lose."""
    return angle_signals(window_body(times, positions, samples)[0])


def dtw_distances(query: np.ndarray, references: np.ndarray) -> np.ndarray:
    """Dynamic-time-warping distance ``(N,)`` of ``query (S, D)`` to each of ``references (N, S, D)``.

    The cost of a pair of instants is their Euclidean distance; a path runs from
    the first pair to the last, one step right, down or diagonal at a time; the
    distance is the cheapest path's summed cost over ``2 S`` (path lengths run
    from S to 2 S - 1). The grid is filled one anti-diagonal at a time (each cell
    needs only the two before it), all references at once: 2 S - 1 steps.
    """
    q, r = np.asarray(query, float), np.asarray(references, float)
    dot = (r @ q.T).transpose(2, 1, 0)  # (S query, S reference, N): the references last, contiguous per cell
    cost = np.sqrt(np.maximum((q * q).sum(-1)[:, None, None] + (r * r).sum(-1).T[None] - 2.0 * dot, 0.0))
    s = q.shape[0]
    acc = np.full((s + 1, s + 1, len(r)), np.inf)  # acc[i + 1, j + 1]: the cheapest path to (i, j)
    acc[0, 0] = 0.0
    for k in range(2 * s - 1):
        i = np.arange(max(0, k - s + 1), min(k, s - 1) + 1)
        j = k - i
        acc[i + 1, j + 1] = cost[i, j] + np.minimum(np.minimum(acc[i, j + 1], acc[i + 1, j]), acc[i, j])
    return acc[s, s] / (2 * s)


def feature_names() -> list[str]:
    names = [f"{j}.{stat}.{axis}" for j in FEATURE_JOINTS for stat in ("mean", "std", "range", "speed")
             for axis in "xyz"]
    names += [f"{j}.third{k}.{axis}" for k in range(PYRAMID) for j in FEATURE_JOINTS for axis in "xyz"]
    names += [f"{a}.{stat}" for stat in ("mean", "std", "min", "max") for a in ANGLE_SIGNALS]
    names += [f"{a}.third{k}" for k in range(PYRAMID) for a in ANGLE_SIGNALS]
    names += [f"cov.{ANGLE_SIGNALS[i]}.{ANGLE_SIGNALS[j]}" for i, j in zip(*_COV)]
    return names + list(DESCRIPTORS)


NOVELTY_GROUPS = ("stats", "descriptors")
"""What the novelty gate compares: the per-joint statistics and descriptors, not the thirds and angles.
Nearest-neighbour distances over all the features crowd together (every window is about as far from
every other), so the gate measured there rejected far fewer unknown motions (docs/EVALUATION.md §6)."""


def novelty_columns() -> np.ndarray:
    """Indices of the ``NOVELTY_GROUPS`` columns of ``feature_names()``."""
    return np.array([i for i, n in enumerate(feature_names()) if feature_group(n) in NOVELTY_GROUPS], dtype=np.intp)


def feature_group(name: str) -> str:
    """Which of ``FEATURE_GROUPS`` a ``feature_names()`` entry belongs to (for the ablation)."""
    if name in DESCRIPTORS:
        return "descriptors"
    head = name.split(".")[0]
    if head == "cov":
        return "angle_cov"
    if head in FEATURE_JOINTS:
        return "pyramid" if ".third" in name else "stats"
    return "angle_pyramid" if ".third" in name else "angles"


def window_frames(times: np.ndarray, positions: np.ndarray, config: WindowConfig = WindowConfig(),
                  start: float | None = None, end: float | None = None, *, whole_if_short: bool = False):
    """Yield ``(t_start, t_end, times, positions)`` of every full window between ``start`` and ``end`` seconds.

    Only frames with a pelvis are handed out, and only windows where at least
    60 % of the frames have one. With ``whole_if_short`` a stretch shorter than
    one window (at least four frames) is handed out whole, so it still gets a label.
    """
    times = np.asarray(times, float)
    lo = times[0] if start is None else max(start, times[0])
    hi = times[-1] if end is None else min(end, times[-1])
    t0 = lo
    yielded = False
    while t0 + config.length <= hi + 1e-9:
        sel = (times >= t0 - 1e-9) & (times <= t0 + config.length + 1e-9)
        pos = positions[sel]
        ok = np.isfinite(pos[:, J["SpineBase"]]).all(axis=-1)
        if sel.sum() >= 4 and ok.mean() > 0.6:
            yielded = True
            yield t0, t0 + config.length, times[sel][ok], pos[ok]
        t0 += config.hop
    if whole_if_short and not yielded:
        sel = (times >= lo - 1e-9) & (times <= hi + 1e-9)
        ok = sel & np.isfinite(positions[:, J["SpineBase"]]).all(axis=-1)
        if ok.sum() >= 4:
            yield lo, hi, times[ok], positions[ok]


def windows(times: np.ndarray, positions: np.ndarray, config: WindowConfig = WindowConfig(),
            start: float | None = None, end: float | None = None, *, whole_if_short: bool = False):
    """Yield ``(t_start, t_end, features)`` for every window of ``window_frames``."""
    for t0, t1, t, p in window_frames(times, positions, config, start, end, whole_if_short=whole_if_short):
        yield t0, t1, window_features(t, p, config.samples)


def stretch_windows(times: np.ndarray, positions: np.ndarray, config: WindowConfig = WindowConfig()):
    """Features ``(N, D)`` of every full window of a stretch; a stretch shorter than one window is one window."""
    feats = [f for _t0, _t1, f in windows(times, positions, config, whole_if_short=True)]
    return np.array(feats).reshape(len(feats), -1) if feats else np.zeros((0, len(feature_names())))


def vote(labels: Sequence[str | None]) -> str | None:
    """One label for a stretch from its windows' labels: the most common accepted one (None if all rejected).

    Ties go to the label whose first window came first.
    """
    accepted = [lab for lab in labels if lab is not None]
    if not accepted:
        return None
    counts: dict[str, int] = {}
    for lab in accepted:
        counts[lab] = counts.get(lab, 0) + 1
    return max(counts, key=lambda lab: (counts[lab], -accepted.index(lab)))


TILT_DEG = 10.0
"""Largest camera tilt ``augment`` adds (degrees): how far a sensor's floor estimate or mounting leans
differs from one setting to the next (MSR Action3D's skeletons lean 19–28° per subject; docs/EVALUATION.md §6)."""


def augment(times: np.ndarray, positions: np.ndarray, rng: np.random.Generator, *, mirror: bool = False,
            tilt_deg: float = TILT_DEG):
    """One randomly varied copy ``(times, positions)`` of a window, for training (speed and people vary).

    Time is warped monotonically (the motion runs up to 15 % faster in one part
    and slower in another, so the speed profile changes while the start and end
    stay), up to 8 % is cut from either end, the body turns by up to ±20° about
    the vertical, tilts by up to ±``tilt_deg`` about the world X axis through
    the pelvis (a sensor pitched differently: for a performer facing the sensor,
    a lean towards or away from it) and its size changes by ±10 %. With
    ``mirror`` the copy is done with the other side (a left-handed performer)
    half of the time.
    """
    times, positions = np.asarray(times, float), np.asarray(positions, float)
    span = times[-1] - times[0]
    keep = (times >= times[0] + rng.uniform(0, 0.08) * span) & (times <= times[-1] - rng.uniform(0, 0.08) * span)
    if keep.sum() >= 4:
        times, positions = times[keep], positions[keep]
    u = (times - times[0]) / max(times[-1] - times[0], 1e-6)
    warped = u + rng.uniform(-0.15, 0.15) * np.sin(np.pi * u) / np.pi  # derivative 1 ± 0.15 > 0: monotone
    times = times[0] + warped * (times[-1] - times[0])
    a = np.radians(rng.uniform(-20.0, 20.0))
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    centre = np.nanmean(positions[:, J["SpineBase"]], axis=0) * np.array([1.0, 1.0, 0.0])
    positions = ((positions - centre) @ rot.T) * rng.uniform(0.9, 1.1) + centre
    if mirror and rng.random() < 0.5:
        positions = mirror_positions(positions)
    if tilt_deg > 0:
        b = np.radians(rng.uniform(-tilt_deg, tilt_deg))
        tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(b), -np.sin(b)], [0.0, np.sin(b), np.cos(b)]])
        pivot = np.nanmean(positions[:, J["SpineBase"]], axis=0)
        positions = (positions - pivot) @ tilt.T + pivot
    return times, positions


# ---------------------------------------------------------------- the model


def _sq_dist(a: np.ndarray, b: np.ndarray, b_sq: np.ndarray | None = None) -> np.ndarray:
    """Squared distances ``(N, M)`` between rows of ``a (N, D)`` and ``b (M, D)`` (``b_sq``: its row norms²)."""
    b_sq = (b * b).sum(1) if b_sq is None else b_sq
    return np.maximum((a * a).sum(1)[:, None] + b_sq[None, :] - 2.0 * a @ b.T, 0.0)


def _rbf(a: np.ndarray, b: np.ndarray, gamma: float, b_sq: np.ndarray | None = None) -> np.ndarray:
    return np.exp(-gamma * _sq_dist(a, b, b_sq))


@dataclass
class ActionModel:
    """A trained classifier as arrays: scaler, one-vs-one RBF SVM, novelty references.

    ``predict(features (N, D))`` gives labels (``None`` for rejected windows)
    and confidences; it needs only numpy.
    """

    classes: np.ndarray                 # (C,) str
    mean: np.ndarray                    # (D,)
    scale: np.ndarray                   # (D,)
    support_vectors: np.ndarray         # (S, D) scaled
    dual_coef: np.ndarray               # (C-1, S)
    intercept: np.ndarray               # (C(C-1)/2,)
    n_support: np.ndarray               # (C,)
    gamma: float
    train_features: np.ndarray          # (N, D) scaled, for novelty
    train_labels: np.ndarray            # (N,) int
    novelty_radius: np.ndarray          # (C,) scaled-space distance
    novelty_columns: np.ndarray | None = None  # (K,) feature columns the novelty gate measures (None: all)
    config: WindowConfig = field(default_factory=WindowConfig)
    min_vote_share: float = 0.6
    min_energy: float = 0.0
    meta: dict = field(default_factory=dict)
    dtw_weight: float = 0.0             # > 0: the nearest-neighbour model's votes are fused in (``fuse_ovo``)
    dtw_references: np.ndarray | None = None  # (R, S, 23) real training windows' ``window_sequence``, scaled
    dtw_labels: np.ndarray | None = None      # (R,) int
    dtw_scale: np.ndarray | None = None       # (23,) the signals' spread over the references' instants

    # ------------------------------------------------------------ prediction

    def __post_init__(self):
        # Cached for prediction: support-vector norms, the novelty references, and every one-vs-one pair's
        # weights over all support vectors as one matrix (so a decision is one product, not a loop of pairs).
        self._sv_sq = (self.support_vectors * self.support_vectors).sum(1)
        self._ref = np.asarray(self.train_features, float)
        self._ref_sq = (self._ref * self._ref).sum(1)
        c = len(self.classes)
        starts = np.r_[0, np.cumsum(self.n_support)]
        pairs = [(i, j) for i in range(c) for j in range(i + 1, c)]
        self._pair_i = np.array([i for i, _ in pairs], dtype=np.intp)
        self._pair_j = np.array([j for _, j in pairs], dtype=np.intp)
        weights = np.zeros((len(self.support_vectors), len(pairs)))
        if len(self.dual_coef) == c - 1:
            for p, (i, j) in enumerate(pairs):
                si, sj = slice(starts[i], starts[i + 1]), slice(starts[j], starts[j + 1])
                weights[si, p] = self.dual_coef[j - 1, si]
                weights[sj, p] = self.dual_coef[i, sj]
        self._pair_weights = weights

    def decision_ovo(self, x_scaled: np.ndarray) -> np.ndarray:
        """One-vs-one decision values ``(N, C(C-1)/2)``, in scikit-learn's pair order."""
        k = _rbf(x_scaled, self.support_vectors, self.gamma, self._sv_sq)  # (N, S)
        return k @ self._pair_weights + self.intercept

    @property
    def fused(self) -> bool:
        """Whether predictions need the windows' sequences (``window_sequence``) as well as their features."""
        return self.dtw_weight > 0 and self.dtw_references is not None

    def dtw_scores(self, sequences: np.ndarray) -> np.ndarray:
        """The nearest-neighbour model's class scores ``(N, C)`` of ``sequences (N, S, 23)``: minus the DTW
        distance to the nearest reference of each class, standardised over the classes for each window."""
        score = np.empty((len(sequences), len(self.classes)))
        for n, seq in enumerate(sequences):
            d = dtw_distances(seq / self.dtw_scale, self.dtw_references)
            score[n] = [-d[self.dtw_labels == k].min(initial=np.inf) for k in range(len(self.classes))]
        score[~np.isfinite(score)] = score[np.isfinite(score)].min()  # a class without references: last
        return (score - score.mean(1, keepdims=True)) / (score.std(1, keepdims=True) + 1e-12)

    def fuse_ovo(self, decision: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """One-vs-one decisions ``(N, P)`` with a second model's class ``scores (N, C)`` fused in: each pair's
        decision plus ``dtw_weight`` × the difference of the pair's two scores (late fusion; the vote follows)."""
        return decision + self.dtw_weight * (scores[:, self._pair_i] - scores[:, self._pair_j])

    def votes(self, x_scaled: np.ndarray, sequences: np.ndarray | None = None) -> np.ndarray:
        """One-vs-one votes per class ``(N, C)`` (fused with the nearest-neighbour model when it has one and
        ``sequences`` are given)."""
        decision = self.decision_ovo(x_scaled)
        if self.fused and sequences is not None:
            decision = self.fuse_ovo(decision, self.dtw_scores(sequences))
        win = decision > 0  # (N, P): True = the pair's first class wins
        c = len(self.classes)
        first = np.eye(c)[self._pair_i]   # (P, C)
        second = np.eye(c)[self._pair_j]
        return win.astype(float) @ first + (~win).astype(float) @ second

    def scale_features(self, features: np.ndarray) -> np.ndarray:
        return (np.atleast_2d(features) - self.mean) / self.scale

    def predict(self, features: np.ndarray, *, reject: bool = True, sequences: np.ndarray | None = None):
        """``(labels list[str | None], confidence (N,), winner (N,) int)`` for ``features (N, D)`` (and, for a
        fused model, the windows' ``sequences (N, S, 23)``; without them it is the SVM alone)."""
        x = self.scale_features(features)
        v = self.votes(x, sequences)
        winner = v.argmax(1)
        share = v.max(1) / max(len(self.classes) - 1, 1)
        xn = x if self.novelty_columns is None else x[:, self.novelty_columns]
        dist = np.sqrt(_sq_dist(xn, self._ref, self._ref_sq))  # (N, T)
        own = np.where(self.train_labels[None, :] == winner[:, None], dist, np.inf).min(1)
        novelty = own / np.maximum(self.novelty_radius[winner], 1e-9)
        confidence = share * np.clip(2.0 - novelty, 0.0, 1.0)
        labels: list[str | None] = [str(self.classes[w]) for w in winner]
        if reject:
            energy = np.atleast_2d(features)[:, -1]
            for n in range(len(labels)):
                if share[n] < self.min_vote_share or novelty[n] > 1.0 or energy[n] < self.min_energy:
                    labels[n] = None
        return labels, confidence, winner

    # ------------------------------------------------------------ files

    def save(self, path: str | Path) -> Path:
        """Write the model as ``.npz`` (arrays only; no pickle)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, format=np.array(MODEL_FORMAT), version=np.array(MODEL_VERSION),
                 classes=np.asarray(self.classes, dtype=str), mean=self.mean, scale=self.scale,
                 support_vectors=self.support_vectors, dual_coef=self.dual_coef, intercept=self.intercept,
                 n_support=self.n_support.astype(np.int64), gamma=np.array(self.gamma),
                 train_features=self.train_features.astype(np.float32), train_labels=self.train_labels.astype(np.int64),
                 novelty_radius=self.novelty_radius,
                 novelty_columns=(np.arange(self.mean.shape[0]) if self.novelty_columns is None
                                  else self.novelty_columns).astype(np.int64),
                 window=np.array([self.config.length, self.config.hop, self.config.samples], dtype=float),
                 min_vote_share=np.array(self.min_vote_share), min_energy=np.array(self.min_energy),
                 feature_count=np.array(self.mean.shape[0]), meta=np.array(json.dumps(self.meta)),
                 **({} if not self.fused else {
                     "dtw_weight": np.array(self.dtw_weight), "dtw_references": self.dtw_references.astype(np.float32),
                     "dtw_labels": self.dtw_labels.astype(np.int64), "dtw_scale": self.dtw_scale}))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "ActionModel":
        """Read a model written by ``save``; ``ModelError`` for anything else. Never unpickles."""
        path = Path(path)
        try:
            data = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
            raise ModelError(f"{path}: not an action model (.npz) file ({e})") from None
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ModelError(f"{path}: not an action model (.npz) file")
        with data:
            try:
                fmt = str(data["format"])
                version = int(data["version"])
            except (KeyError, ValueError):
                raise ModelError(f"{path}: not a Kinect Retarget action model (no format/version)") from None
            if fmt != MODEL_FORMAT:
                raise ModelError(f"{path}: format {fmt!r} is not {MODEL_FORMAT!r}")
            if version != MODEL_VERSION:
                raise ModelError(f"{path}: action model version {version}; this add-on reads version "
                                 f"{MODEL_VERSION} — retrain it with `classify train`")
            try:
                arrays = {k: data[k] for k in ("classes", "mean", "scale", "support_vectors", "dual_coef",
                                                "intercept", "n_support", "gamma", "train_features",
                                                "train_labels", "novelty_radius", "novelty_columns", "window",
                                                "min_vote_share",
                                                "min_energy", "feature_count", "meta")}
                arrays.update({k: data[k] for k in ("dtw_weight", "dtw_references", "dtw_labels", "dtw_scale")
                               if k in data.files})  # a fused model's nearest-neighbour part
            except KeyError as e:
                raise ModelError(f"{path}: action model lacks {e}") from None
            except ValueError as e:  # object arrays need pickle: refused
                raise ModelError(f"{path}: action model holds non-numeric data ({e})") from None
        model = cls._from_arrays(arrays, path)
        return model

    @classmethod
    def _from_arrays(cls, a: dict, path) -> "ActionModel":
        def check(cond, what):
            if not cond:
                raise ModelError(f"{path}: malformed action model ({what})")

        classes = a["classes"]
        check(classes.dtype.kind == "U" and classes.ndim == 1 and len(classes) >= 2, "classes")
        d = int(a["feature_count"])
        c = len(classes)
        check(a["mean"].shape == (d,) and a["scale"].shape == (d,), "scaler shape")
        sv = a["support_vectors"]
        check(sv.ndim == 2 and sv.shape[1] == d, "support vectors")
        check(a["dual_coef"].shape == (c - 1, sv.shape[0]), "dual coefficients")
        check(a["intercept"].shape == (c * (c - 1) // 2,), "intercepts")
        check(a["n_support"].shape == (c,) and int(a["n_support"].sum()) == sv.shape[0], "support counts")
        cols = a["novelty_columns"]
        check(cols.ndim == 1 and cols.dtype.kind == "i" and len(cols) >= 1 and (cols >= 0).all() and (cols < d).all(),
              "novelty columns")
        check(a["train_features"].ndim == 2 and a["train_features"].shape[1] == len(cols), "novelty references")
        check(a["train_labels"].shape == (a["train_features"].shape[0],), "novelty labels")
        check(a["novelty_radius"].shape == (c,), "novelty radius")
        check(a["window"].shape == (3,), "window")
        for k in ("mean", "scale", "support_vectors", "dual_coef", "intercept", "train_features"):
            check(a[k].dtype.kind == "f" and np.isfinite(a[k]).all(), k)
        check(d == len(feature_names()), f"{d} features, this version computes {len(feature_names())}")
        try:
            meta = json.loads(str(a["meta"]))
        except json.JSONDecodeError:
            meta = {}
        w = a["window"]
        dtw = {}
        if "dtw_weight" in a:
            check(all(k in a for k in ("dtw_references", "dtw_labels", "dtw_scale")), "nearest-neighbour arrays")
            refs, lab, scale = a["dtw_references"], a["dtw_labels"], a["dtw_scale"]
            check(refs.ndim == 3 and refs.shape[2] == len(ANGLE_SIGNALS) and refs.dtype.kind == "f"
                  and np.isfinite(refs).all() and lab.shape == (len(refs),) and lab.dtype.kind == "i"
                  and ((lab >= 0) & (lab < c)).all() and scale.shape == (len(ANGLE_SIGNALS),)
                  and (scale > 0).all() and float(a["dtw_weight"]) >= 0, "nearest-neighbour arrays")
            dtw = {"dtw_weight": float(a["dtw_weight"]), "dtw_references": refs.astype(float),
                   "dtw_labels": lab.astype(int), "dtw_scale": scale.astype(float)}
        return cls(classes=classes, mean=a["mean"], scale=a["scale"], support_vectors=sv,
                   dual_coef=a["dual_coef"], intercept=a["intercept"], n_support=a["n_support"].astype(int),
                   gamma=float(a["gamma"]), train_features=a["train_features"],
                   train_labels=a["train_labels"].astype(int), novelty_radius=a["novelty_radius"],
                   novelty_columns=cols.astype(np.intp),
                   config=WindowConfig(float(w[0]), float(w[1]), int(w[2])),
                   min_vote_share=float(a["min_vote_share"]), min_energy=float(a["min_energy"]),
                   meta=meta if isinstance(meta, dict) else {}, **dtw)


def train(features: np.ndarray, labels: Sequence[str], *, config: WindowConfig = WindowConfig(),
          C: float = 10.0, gamma_factor: float = 0.3, min_vote_share: float = 0.6,
          novelty_quantile: float = 0.98, novelty_margin: float = NOVELTY_MARGIN,
          references: np.ndarray | None = None, novelty_cols: np.ndarray | None = None,
          bags: np.ndarray | None = None, sequences: np.ndarray | None = None, dtw_weight: float = 0.0,
          meta: dict | None = None) -> ActionModel:
    """Fit the scaler and the SVM on ``features (N, D)`` with string ``labels (N,)``.

    The RBF width is ``gamma_factor / D`` on standardised features
    (scikit-learn's ``gamma="scale"`` when 1). ``references (N,)`` bool marks
    the windows kept for the novelty gate and its radii (default: all);
    augmented copies train the SVM but are left out of it, so the gate measures
    distances to real windows and the model stays small. ``novelty_cols`` are
    the columns the gate measures (default: ``novelty_columns()``, or every
    column of a column subset); the ablation passes the subset's own.
    The default novelty margin is ``NOVELTY_MARGIN``.

    ``bags (N,)`` ints bag the SVM over draws of the augmented copies: one SVM per draw
    ``b``, trained on the rows marked ``b`` and those marked -1 (the real windows,
    in every draw), all on the one scaler and RBF width; the model averages their
    decision values. With one width and scaling the average of K RBF SVMs is one
    RBF SVM (``_merge_svms``), so the model keeps the same arrays and runtime.

    ``dtw_weight`` > 0 with ``sequences (N, S, 23)`` (``window_sequence``) adds a
    second model: the real windows' sequences as DTW nearest-neighbour references,
    fused into the SVM's one-vs-one decisions with that weight (``ActionModel.fuse_ovo``).
    """
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    features = np.asarray(features, float)
    labels = np.asarray(labels, dtype=str)
    refs = np.ones(len(labels), bool) if references is None else np.asarray(references, bool)
    classes = np.unique(labels)
    if len(classes) < 2:
        raise ModelError(f"training needs at least two actions; got {list(classes)}")
    scaler = StandardScaler().fit(features)
    scale = np.where(scaler.scale_ > 1e-9, scaler.scale_, 1.0)
    x = (features - scaler.mean_) / scale
    gamma = gamma_factor / (x.shape[1] * max(float(x.var()), 1e-12))
    y = np.searchsorted(classes, labels)
    if bags is None:
        svc = SVC(kernel="rbf", C=C, gamma=gamma, decision_function_shape="ovo").fit(x, labels)
        sv, dual, intercept, n_support = svc.support_vectors_, svc.dual_coef_, svc.intercept_, svc.n_support_
    else:
        bags = np.asarray(bags, int)
        fits = []
        for b in np.unique(bags[bags >= 0]):
            rows = np.flatnonzero((bags == b) | (bags < 0))
            svc = SVC(kernel="rbf", C=C, gamma=gamma, decision_function_shape="ovo").fit(x[rows], labels[rows])
            if len(svc.classes_) != len(classes):
                raise ModelError(f"draw {b} of the augmented copies lacks an action; every draw needs them all")
            fits.append((rows[svc.support_], svc.dual_coef_, svc.intercept_))
        sv_rows, dual, intercept = _merge_svms(fits, y)
        sv, n_support = x[sv_rows], np.bincount(y[sv_rows], minlength=len(classes))
    # A column subset (the ablation) measures novelty on all of its columns.
    if novelty_cols is not None:
        cols = np.asarray(novelty_cols, dtype=np.intp)
    else:
        cols = novelty_columns() if x.shape[1] == len(feature_names()) else np.arange(x.shape[1])
    xn = x[:, cols]
    radius = np.empty(len(classes))
    for k in range(len(classes)):
        xi = xn[(y == k) & refs]
        if len(xi) < 2:
            radius[k] = 1.0
            continue
        d = np.sqrt(((xi[:, None] - xi[None]) ** 2).sum(-1))
        np.fill_diagonal(d, np.inf)
        radius[k] = np.quantile(d.min(1), novelty_quantile) * novelty_margin
    energy = features[:, -1]
    dual, intercept = np.array(dual, float), np.array(intercept, float)
    if len(classes) == 2:  # scikit-learn gives two classes the opposite sign (positive = the second class)
        dual, intercept = -dual, -intercept
    dtw = {}
    if dtw_weight > 0:
        if sequences is None:
            raise ModelError("a nearest-neighbour weight needs the windows' sequences")
        seqs = np.asarray(sequences, float)[refs]
        spread = seqs.reshape(-1, seqs.shape[-1]).std(0)
        spread = np.where(spread > 1e-9, spread, 1.0)
        dtw = {"dtw_weight": float(dtw_weight), "dtw_references": seqs / spread, "dtw_labels": y[refs],
               "dtw_scale": spread}
    return ActionModel(classes=classes, mean=scaler.mean_.copy(), scale=scale,
                       support_vectors=np.array(sv, float), dual_coef=dual,
                       intercept=intercept, n_support=np.asarray(n_support).astype(int),
                       gamma=float(gamma), train_features=xn[refs], train_labels=y[refs], novelty_radius=radius,
                       novelty_columns=cols,
                       config=config, min_vote_share=min_vote_share,
                       min_energy=float(np.quantile(energy, 0.01) * 0.5), meta=dict(meta or {}), **dtw)


def _merge_svms(fits, y: np.ndarray):
    """``(support rows, dual coefficients (C-1, S), intercepts)`` of the one SVM whose one-vs-one decisions are
    the mean of ``fits``: ``(rows, dual_coef, intercept)`` per SVM, ``rows`` its support vectors' rows of the
    training matrix (sorted by class, as scikit-learn orders them), ``y`` every row's class.

    A one-vs-one decision is a sum over support vectors of coefficient × kernel + intercept; with one kernel
    the mean of K such sums is one sum over the union of their support vectors, each coefficient the mean of
    its coefficients (0 where a row is not a support vector of that SVM), and the mean intercept. A row that
    is a support vector of several SVMs (a real window) is kept once, its coefficients added.
    """
    union = np.unique(np.concatenate([rows for rows, _d, _i in fits]))
    union = union[np.argsort(y[union], kind="stable")]  # by class, then row: scikit-learn's layout
    where = np.full(len(y), -1)
    where[union] = np.arange(len(union))
    dual = np.zeros((fits[0][1].shape[0], len(union)))
    for rows, coef, _i in fits:
        dual[:, where[rows]] += coef / len(fits)  # one SVM's rows are distinct
    intercept = np.mean([i for _r, _d, i in fits], axis=0)
    return union, dual, intercept


class ActionRecognizer:
    """Online recognition for one performer: push frames, read the current label (None = waiting).

    A label is reported once ``stable`` consecutive decisions agree, and dropped
    after as many rejections, so one odd window neither starts nor stops an action.
    """

    def __init__(self, model: ActionModel, *, stable: int = 2, step: float | None = None):
        self.model = model
        self.stable = stable
        self.step = model.config.hop if step is None else step
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._last_decision = -np.inf
        self._streak: tuple[str | None, int] = (None, 0)
        self.label: str | None = None
        self.confidence = 0.0
        self.started_at: float | None = None

    def reset(self) -> None:
        self.__init__(self.model, stable=self.stable, step=self.step)

    def push(self, t: float, positions: np.ndarray, states: np.ndarray | None = None) -> str | None:
        """Add one frame (``positions (25, 3)`` world metres); returns the current label."""
        p = np.asarray(positions, float).copy()
        if states is not None:
            p[np.asarray(states) == 0] = np.nan
        self._t.append(float(t))
        self._p.append(p)
        length = self.model.config.length
        while self._t and self._t[0] < t - length - 0.2:
            self._t.pop(0)
            self._p.pop(0)
        if t - self._last_decision < self.step or self._t[-1] - self._t[0] < length * 0.95:
            return self.label
        self._last_decision = t
        times = np.array(self._t)
        pos = np.stack(self._p)
        ok = np.isfinite(pos[:, J["SpineBase"]]).all(-1)
        if ok.mean() < 0.6:
            decided = None
        else:
            feats = window_features(times[ok], pos[ok], self.model.config.samples)
            seqs = window_sequence(times[ok], pos[ok], self.model.config.samples)[None] if self.model.fused else None
            labels, conf, _ = self.model.predict(feats[None], sequences=seqs)
            decided, self.confidence = labels[0], float(conf[0])
        prev, n = self._streak
        self._streak = (decided, n + 1 if decided == prev else 1)
        if self._streak[1] >= self.stable and self.label != decided:
            self.label = decided
            self.started_at = t if decided is not None else None
        return self.label


def mirror_positions(positions: np.ndarray) -> np.ndarray:
    """The same motion done with the other side: labels swapped and X negated (data augmentation)."""
    return positions[..., MIRROR, :] * np.array([-1.0, 1.0, 1.0])


def tracked_mask(states: np.ndarray) -> np.ndarray:
    return np.asarray(states) == TRACKED
