"""Coach mode (paper §6.4, "Personal Trainer"): follow a reference exercise, count and score repetitions.

Everything is computed on joint angles in the body's own frame (knee, hip and
elbow flexion, shoulder elevation and direction, trunk rotation, flexion and
lateral bend), so standing at an angle to the camera costs no points. The
body's frames come from the view-robust yaws of the turning filter
(``core.turning``, which also restores a Kinect's swapped labels): the
pelvis frame from the pelvis yaw, the chest frame (for the arms) from the
chest yaw, and trunk rotation is chest yaw − pelvis yaw. A single depth
camera loses the far shoulder and hip when a body turns side-on (they
collapse toward their near twins); the filter carries both yaws through
side-on from the lines' widths and continuity, where the sensor's own
shoulder line would read a trunk rotated by 150°. Mocap needs no filter:
its lines' yaws are exact.

Every angle has a per-frame *confidence* (``frame_angles``): the least of
its joints' tracking (tracked 1, inferred ``INFERRED_WEIGHT``, lost 0) times
how well one camera sees them (``camera_visibility``: the far-side arm and
leg of a body turned by φ, and the arm directions measured against the
chest's yaw, get ``|cos φ|``). A frame counts in a mean by its confidence
squared; an angle that is *reliable* (confidence ≥ ``RELIABLE_CONFIDENCE``)
in less than ``MIN_RELIABLE`` of a repetition is not scored at all rather
than scored wrong.

The performer's motion is aligned to one repetition of the reference with a
*cyclic* dynamic time warping: every user frame advances the alignment by 0–3
reference frames (so a user up to three times faster, or as slow as they like,
still aligns), and the alignment may wrap from the reference's last frame to
its first — each wrap is one repetition. The same recursion runs online
(``OnlineCoach.push``, one column per frame) and offline
(``score_repetitions``, with backtracking to find each repetition's stretch).

Scores: per angle two deviations, the *shape* deviation (confidence-weighted
mean |Δ| over the aligned repetition) and the *range-of-motion* deviation
(half the difference between the user's and the reference's 5–95 % range
over the reliable frames, so a repetition that stops short loses points even
where the warping hides it); the angle's deviation is the larger of the two,
a part's the largest of its scored angles', and the part scores
``100·exp(−deviation / tolerance)``. Without a pose (below) the overall
score weights each scored part by how much it moves in the reference, so an
exercise is judged on the joints it exercises.

*Pose*: a reference made from a take also keeps the body's pose along the
repetition (``body_pose``: 18 joints from the pelvis, metres). A repetition's
overall score is then its pose distance to the reference along a symmetric
DTW of the whole repetition (``pose_deviation``; a joint's distance counts
softly within a depth camera's error), over how far a correct
repetition strays (``POSE_NOISE_M`` plus the reference's own mean motion),
times a timing factor: ``100·exp(−D / POSE_SCALE)``. So every joint counts,
also one the exercise holds still (a leaning trunk, a bent knee in a leg
raise, the other arm joining in: how clinical exercises usually go wrong),
and the alignment is the whole repetition's, not the cyclic one's. A learned
model of correct variation (``core.coach_model``, optional) can give the
overall score instead (``score_repetitions(..., model=)``). The parts'
scores and the hint stay on the angles. Figures on real correct and incorrect
repetitions (UI-PRMD) are in docs/EVALUATION.md §7. Angles in degrees, times
in seconds.
"""

from __future__ import annotations

import zipfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ModelError
from .coords import line_yaw_deg, wrap_deg
from .quat import cross3, vector_norm
from .skeleton import INFERRED, J, TRACKED
from .turning import TurningFilter, TurningSettings, run_filter

ANGLES = ("knee_flexion_left", "knee_flexion_right", "hip_flexion_left", "hip_flexion_right",
          "elbow_flexion_left", "elbow_flexion_right", "shoulder_elevation_left", "shoulder_elevation_right",
          "shoulder_forward_left", "shoulder_forward_right", "shoulder_outward_left", "shoulder_outward_right",
          "trunk_rotation", "trunk_flexion", "trunk_lateral")
PARTS = {
    "left knee": ("knee_flexion_left",), "right knee": ("knee_flexion_right",),
    "left hip": ("hip_flexion_left",), "right hip": ("hip_flexion_right",),
    "left elbow": ("elbow_flexion_left",), "right elbow": ("elbow_flexion_right",),
    "left shoulder": ("shoulder_elevation_left", "shoulder_forward_left", "shoulder_outward_left"),
    "right shoulder": ("shoulder_elevation_right", "shoulder_forward_right", "shoulder_outward_right"),
    "trunk": ("trunk_rotation", "trunk_flexion", "trunk_lateral"),
}
_TRUNK = ("SpineBase", "SpineShoulder")
# The joints each angle is measured from (their tracking states give the angle's confidence). The
# body frames' yaws come from the turning filter, which carries them through inferred shoulders and
# hips (widths, continuity), so the frames themselves depend only on the trunk's central joints.
ANGLE_JOINTS = {
    **{f"knee_flexion_{s.lower()}": (f"Hip{s}", f"Knee{s}", f"Ankle{s}") for s in ("Left", "Right")},
    **{f"hip_flexion_{s.lower()}": _TRUNK + (f"Hip{s}", f"Knee{s}") for s in ("Left", "Right")},
    **{f"elbow_flexion_{s.lower()}": (f"Shoulder{s}", f"Elbow{s}", f"Wrist{s}") for s in ("Left", "Right")},
    **{f"shoulder_{k}_{s.lower()}": _TRUNK + (f"Shoulder{s}", f"Elbow{s}")
       for s in ("Left", "Right") for k in ("elevation", "forward", "outward")},
    "trunk_rotation": _TRUNK, "trunk_flexion": _TRUNK, "trunk_lateral": _TRUNK,
}
# What to say when an angle falls short of the reference (first) or overshoots it (second).
_HINTS = {
    "knee_flexion": ("bend more", "bend less"), "hip_flexion": ("bend more at the hip", "bend less at the hip"),
    "elbow_flexion": ("bend the elbow more", "straighten the elbow"),
    "shoulder_elevation": ("raise the arm higher", "lower the arm"),
    "shoulder_forward": ("bring the arm further forward", "take the arm further back"),
    "shoulder_outward": ("take the arm further out to the side", "keep the arm closer to the body"),
    "trunk_rotation": ("rotate further", "rotate less"), "trunk_flexion": ("lean forward more", "stay more upright"),
    "trunk_lateral": ("lean further to the side", "lean less to the side"),
}
_IDX = {a: i for i, a in enumerate(ANGLES)}
REFERENCE_FORMAT = "kinect_retarget.coach_reference"
REFERENCE_VERSION = 2  # 2: arms in the chest frame, frames and trunk rotation from the turning filter's yaws

INFERRED_WEIGHT = 0.25
"""Confidence of an inferred joint: the turning filter's ``TurningSettings.inferred_weight`` (weighs its square)."""
RELIABLE_CONFIDENCE = 0.5
"""A frame of an angle is *reliable* from this confidence: not with an inferred joint, nor a far-side limb past 60°."""
MIN_RELIABLE = 0.5
"""An angle is scored in a repetition only when it is reliable in at least this share of its frames."""
RANGE_PERCENTILES = (5.0, 95.0)
"""Range of motion compared between user and reference: this percentile range (robust to single-frame spikes)."""

POSE_JOINTS = ("SpineMid", "SpineShoulder", "Neck", "Head",
               "ShoulderLeft", "ElbowLeft", "WristLeft", "ShoulderRight", "ElbowRight", "WristRight",
               "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight")
"""The joints of the *pose*: their positions from the pelvis (SpineBase), world axes, metres (``body_pose``)."""
POSE_PARTS = {
    "trunk": ("SpineMid", "SpineShoulder", "Neck", "Head"),
    "left shoulder": ("ShoulderLeft", "ElbowLeft"), "left elbow": ("WristLeft",),
    "right shoulder": ("ShoulderRight", "ElbowRight"), "right elbow": ("WristRight",),
    "left hip": ("HipLeft", "KneeLeft"), "left knee": ("AnkleLeft", "FootLeft"),
    "right hip": ("HipRight", "KneeRight"), "right knee": ("AnkleRight", "FootRight"),
}
"""Which part places each pose joint (the elbow is where the shoulder puts it, the ankle where the knee does)."""
POSE_NOISE_M = 0.02
"""How far a correct repetition's pose strays from the reference, beyond a share of the reference's own
motion: a person's repeat-to-repeat difference (m). Chosen on UI-PRMD subjects s01–s05 (docs/EVALUATION.md §7)."""
POSE_JOINT_ERROR_M = 0.04
"""A joint's distance counts *softly* below about this (m): ``√(d² + e²) − e``, nearly ``d²/2e`` for a small
``d``, ``d − e`` for a large one. One depth camera misplaces a joint by a few centimetres, and by how much
depends on where it stands (the far side, a limb in front of the trunk); a limb done wrongly is off by more.
Chosen on UI-PRMD s01–s05 together with the simulated exercises' view ranges (docs/EVALUATION.md §7)."""
POSE_SHARE = 1.0
"""The share of the reference's mean joint motion (each joint's mean distance from its mean place) a correct
repetition may stray besides ``POSE_NOISE_M``."""
TIMING_EXPONENT = 0.5
"""The normalised pose distance is multiplied by (the longer / the shorter of user and reference) to this power:
a repetition much slower or faster than the reference differs by more than its path shows."""
POSE_SCALE = 1.0
"""A repetition whose pose deviation (normalised distance × timing) is this scores 100/e ≈ 37."""


# The per-frame helpers below avoid numpy's conveniences (``np.linalg.norm``, ``np.cross``, ``np.stack``)
# whose Python-side handling costs more than the arithmetic on one frame (the online coach's case); the
# lengths and cross products are core.quat's.


def _unit(v: np.ndarray) -> np.ndarray:
    n = vector_norm(v, keepdims=True)
    return v / np.where(n > 1e-9, n, 1.0)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between vectors ``(..., 3)``, by atan2 (exact near 0° and 180°)."""
    return np.degrees(np.arctan2(vector_norm(cross3(a, b)), (a * b).sum(-1)))


def line_yaws(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(pelvis yaw, chest yaw)`` ``(...)`` degrees of the hip and shoulder lines of true-labelled ``(..., 25, 3)``.

    docs/DESIGN.md#yaw: 0 facing −Y, positive turning to the performer's left; exact
    on mocap, unreliable on a single camera's side-on body (use ``body_yaws``).
    """
    p = np.asarray(positions, float)
    return (line_yaw_deg(p[..., J["HipLeft"], :], p[..., J["HipRight"], :]),
            line_yaw_deg(p[..., J["ShoulderLeft"], :], p[..., J["ShoulderRight"], :]))


def _frame(yaw_deg: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, forward)`` of a body frame whose left axis has horizontal direction ``yaw_deg``, made ⟂ to ``z``."""
    r = np.radians(yaw_deg)
    x = np.zeros(z.shape)
    x[..., 0], x[..., 1] = np.cos(r), np.sin(r)
    x = _unit(x - (x * z).sum(-1, keepdims=True) * z)
    return x, cross3(x, z)


def _pairs(*names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays ``(from, to)`` of joint pairs: the vectors ``p[to] − p[from]`` in one fancy index."""
    return np.array([J[a] for a, _ in names]), np.array([J[b] for _, b in names])


_SIDES = ("Left", "Right")
# The two vectors of every flexion and of the elevation, both sides at once: the angle between
# A = p[a1] − p[a0] and B = p[b1] − p[b0]. "Down" the trunk is SpineShoulder → SpineBase (an angle
# does not depend on the vectors' lengths). Order: the angles ``_FLEX_IDX`` names.
_FLEX = (("knee_flexion", ("Hip", "Knee"), ("Knee", "Ankle")), ("hip_flexion", None, ("Hip", "Knee")),
         ("elbow_flexion", ("Shoulder", "Elbow"), ("Elbow", "Wrist")),
         ("shoulder_elevation", None, ("Shoulder", "Elbow")))
_DOWN = ("SpineShoulder", "SpineBase")
_FLEX_A = _pairs(*[(_DOWN if a is None else (a[0] + s, a[1] + s)) for _, a, _ in _FLEX for s in _SIDES])
_FLEX_B = _pairs(*[(b[0] + s, b[1] + s) for _, _, b in _FLEX for s in _SIDES])
_FLEX_IDX = np.array([_IDX[f"{k}_{s.lower()}"] for k, _, _ in _FLEX for s in _SIDES])
_UPPER_ARM = _pairs(*[("Shoulder" + s, "Elbow" + s) for s in _SIDES])
_ARM_DIRECTION_IDX = np.array([_IDX[f"shoulder_{k}_{s.lower()}"] for k in ("forward", "outward") for s in _SIDES])
_OUTWARD_SIGN = np.array([1.0, -1.0])  # the left arm points out along the body's left, the right against it


def joint_angles(positions: np.ndarray, pelvis_yaw_deg=None, chest_yaw_deg=None) -> np.ndarray:
    """Body-frame joint angles ``(..., 15)`` in degrees (order ``ANGLES``) of canonical ``positions (..., 25, 3)``.

    Blender world positions (Z up), true labels. The trunk axis z is pelvis
    (SpineBase) → SpineShoulder; the pelvis frame's x points to the body's
    left at ``pelvis_yaw_deg`` and the chest frame's at ``chest_yaw_deg``
    (both ``(...)``, docs/DESIGN.md#yaw; ``None``: the hip / shoulder line's own yaw,
    exact on mocap), forward = x × z. Flexions are 0 for a straight limb. The
    upper arm, in the chest frame, is described without a wrap-around
    anywhere in its range: elevation (0 hanging, 180 overhead) and how far it
    points forward and outward (−90…90). Trunk rotation is chest yaw − pelvis
    yaw; trunk flexion and lateral bend are the trunk axis's lean in the
    pelvis frame.
    """
    p = np.asarray(positions, float)
    lines = line_yaws(p) if pelvis_yaw_deg is None or chest_yaw_deg is None else None
    pelvis = lines[0] if pelvis_yaw_deg is None else np.asarray(pelvis_yaw_deg, float)
    chest = lines[1] if chest_yaw_deg is None else np.asarray(chest_yaw_deg, float)
    z = _unit(p[..., J["SpineShoulder"], :] - p[..., J["SpineBase"], :])
    out = np.empty(p.shape[:-2] + (len(ANGLES),))
    # Every flexion and the elevation (both sides) by one angle call: a single frame costs its op count.
    out[..., _FLEX_IDX] = _angle(p[..., _FLEX_A[1], :] - p[..., _FLEX_A[0], :],
                                 p[..., _FLEX_B[1], :] - p[..., _FLEX_B[0], :])
    # The upper arm's direction in the chest frame: forward (left, right), then outward (left, right).
    x_chest, fwd_chest = _frame(chest, z)
    u = _unit(p[..., _UPPER_ARM[1], :] - p[..., _UPPER_ARM[0], :])  # (..., 2, 3)
    ahead = (u * fwd_chest[..., None, :]).sum(-1)
    outward = (u * x_chest[..., None, :]).sum(-1) * _OUTWARD_SIGN
    out[..., _ARM_DIRECTION_IDX] = np.degrees(np.arcsin(np.clip(np.concatenate((ahead, outward), -1), -1, 1)))
    out[..., _IDX["trunk_rotation"]] = wrap_deg(chest - pelvis)
    # The trunk's lean against the vertical, measured in the pelvis's horizontal directions
    # (left = (cos, sin, 0) of the pelvis yaw, forward = left × up = (sin, −cos, 0)).
    r = np.radians(pelvis)
    c, s = np.cos(r), np.sin(r)
    zx, zy, zz = z[..., 0], z[..., 1], z[..., 2]
    out[..., _IDX["trunk_flexion"]] = np.degrees(np.arctan2(zx * s - zy * c, zz))
    out[..., _IDX["trunk_lateral"]] = np.degrees(np.arctan2(-(zx * c + zy * s), zz))
    return out


_CHEST_FRAME = tuple(f"shoulder_{k}_{s}" for k in ("forward", "outward") for s in ("left", "right"))
_ARM = ("Shoulder", "Elbow", "Wrist", "Hand", "HandTip", "Thumb")
_LEG = ("Hip", "Knee", "Ankle", "Foot")
_ARM_CHAINS, _LEG_CHAINS = (tuple(np.array([J[n + side] for n in chain]) for side in _SIDES) for chain in (_ARM, _LEG))


FRONTAL_PERCENTILE = 90.0
"""A line's frontal across-image separation: this percentile of it over the performance (it faces the sensor
at some point of most exercises; a performer who never does reads as seen better than they are)."""


def across_image(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(shoulders, hips)`` ``(...)`` metres: how far apart the camera sees each line's joints across its image.

    ``positions (..., 25, 3)`` Blender world; the image's across axis is
    world X (the camera looks along +Y).
    """
    p = np.asarray(positions, float)
    return (np.abs(p[..., J["ShoulderLeft"], 0] - p[..., J["ShoulderRight"], 0]),
            np.abs(p[..., J["HipLeft"], 0] - p[..., J["HipRight"], 0]))


def frontal_across_image(positions: np.ndarray) -> tuple[float, float]:
    """``(shoulders, hips)`` frontal separations (m) of a performance ``(F, 25, 3)``: ``FRONTAL_PERCENTILE``."""
    out = []
    for d in across_image(positions):
        d = d[np.isfinite(d)]
        out.append(float(np.percentile(d, FRONTAL_PERCENTILE)) if len(d) else float("nan"))
    return out[0], out[1]


def camera_visibility(positions: np.ndarray, pelvis_yaw_deg, chest_yaw_deg, frontal=None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """How well one depth camera at the world origin sees a turned body: ``(joints (..., 25), chest (...))``.

    A body turned by φ from facing the camera shows its shoulder and hip
    lines shortened to ``|cos φ|`` of their frontal width (the geometry the
    turning filter's width estimate rests on). The far-side arm and leg (the
    side whose shoulder / hip is further from the camera) hide behind the
    trunk in the same proportion, so their joints get the seen share (arms
    from the chest, legs from the pelvis), every other joint 1. The chest's
    own share is returned too: the arm directions are measured against the
    chest's yaw, which the camera sees as badly. The share is ``|cos φ|`` of
    the estimated yaw and, with ``frontal`` (``frontal_across_image``), at
    most the line's measured across-image separation over its frontal one:
    the yaw estimate itself reads too frontal where the far side collapses.
    ``positions (..., 25, 3)`` Blender world (the camera at the XY origin).
    """
    p = np.asarray(positions, float)
    to_camera = _unit(-p[..., J["SpineBase"], :2])
    measured = across_image(p)
    joints = np.ones(p.shape[:-1])
    chest_seen = None
    for line, (yaw, (left_chain, right_chain)) in enumerate(((chest_yaw_deg, _ARM_CHAINS),
                                                             (pelvis_yaw_deg, _LEG_CHAINS))):
        r = np.radians(np.asarray(yaw, float))
        c, s = np.cos(r), np.sin(r)
        tx, ty = to_camera[..., 0], to_camera[..., 1]
        seen = np.abs(s * tx - c * ty)  # the body's forward (sin, −cos) toward the camera
        if frontal is not None and np.isfinite(frontal[line]) and frontal[line] > 0:
            seen = np.minimum(seen, np.clip(measured[line] / frontal[line], 0.0, 1.0))
        chest_seen = seen if chest_seen is None else chest_seen
        left_far = (c * tx + s * ty)[..., None] < 0.0  # the body's left (cos, sin) points away from the camera
        seen_ = seen[..., None]
        joints[..., left_chain] = np.where(left_far, seen_, 1.0)
        joints[..., right_chain] = np.where(left_far, 1.0, seen_)
    return np.where(np.isfinite(joints), joints, 0.0), np.where(np.isfinite(chest_seen), chest_seen, 0.0)


def joint_confidence(states: np.ndarray, visibility: np.ndarray | None = None) -> np.ndarray:
    """``(..., 25)`` say of each joint: tracked 1, inferred ``INFERRED_WEIGHT``, lost 0, times ``visibility``."""
    st = np.asarray(states)
    w = np.where(st >= TRACKED, 1.0, np.where(st == INFERRED, INFERRED_WEIGHT, 0.0))
    return w if visibility is None else w * visibility


def _angle_joint_index() -> np.ndarray:
    """``(15, 4)`` the joints of each angle (``ANGLE_JOINTS``), padded with its first (a minimum ignores repeats)."""
    rows = [[J[n] for n in ANGLE_JOINTS[a]] for a in ANGLES]
    width = max(len(r) for r in rows)
    return np.array([r + r[:1] * (width - len(r)) for r in rows])


_ANGLE_JOINT_IDX = _angle_joint_index()
_CHEST_FRAME_IDX = np.array([_IDX[a] for a in _CHEST_FRAME])


def angle_confidence(joint_conf: np.ndarray, chest_conf: np.ndarray | None = None) -> np.ndarray:
    """Per-angle confidence ``(..., 15)`` in [0, 1]: the least confident of its joints (``ANGLE_JOINTS``).

    ``joint_conf (..., 25)`` from ``joint_confidence``; ``chest_conf (...)``
    how well the chest's yaw is seen (``camera_visibility``), which also
    bounds the arm directions measured against it (shoulder forward and
    outward). Trunk rotation keeps the trunk joints' confidence: it is the
    turning filter's chest − pelvis yaw, carried through side-on by design.
    """
    w = np.asarray(joint_conf, float)
    out = w[..., _ANGLE_JOINT_IDX].min(-1)
    if chest_conf is not None:
        out[..., _CHEST_FRAME_IDX] = np.minimum(out[..., _CHEST_FRAME_IDX], np.asarray(chest_conf)[..., None])
    return out


def body_yaws(times: np.ndarray, positions: np.ndarray, states: np.ndarray | None = None, *,
              swaps: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The turning filter over a whole performance: ``(positions, states, pelvis yaw, chest yaw)``.

    ``times (F,)`` s, ``positions (F, 25, 3)`` world metres as the source
    labelled them, ``states (F, 25)`` (None: tracked where finite);
    ``swaps``: the source swaps left and right with its back to the sensor
    (a Kinect; not mocap). Returns the positions and states with true labels
    and the unwrapped yaws ``(F,)`` in degrees.
    """
    out = run_filter(times, positions, states, TurningSettings(swaps=swaps))
    return out["positions"], out["states"], out["pelvis_yaw_deg"], out["chest_yaw_deg"]


def _fill_gaps(a: np.ndarray) -> np.ndarray:
    """Angles ``(F, K)`` with NaN stretches (lost joints) filled by linear interpolation in time."""
    a = a.copy()
    idx = np.arange(len(a))
    for k in range(a.shape[1]):
        ok = np.isfinite(a[:, k])
        if ok.all():
            continue
        if not ok.any():
            a[:, k] = 0.0
            continue
        a[:, k] = np.interp(idx, idx[ok], a[ok, k])
    return a


def smooth(a: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of ``(F, K)`` over ``width`` frames (edges use what exists)."""
    if width <= 1:
        return a
    kernel = np.ones(width)
    num = np.apply_along_axis(lambda c: np.convolve(c, kernel, "same"), 0, a)
    den = np.convolve(np.ones(len(a)), kernel, "same")[:, None]
    return num / den


def frame_angles(positions: np.ndarray, states: np.ndarray, pelvis_yaw_deg, chest_yaw_deg, *,
                 single_camera: bool = True, frontal=None, with_pose_confidence: bool = False
                 ) -> tuple[np.ndarray, ...]:
    """``(angles (..., 15), confidence (..., 15))`` of true-labelled bodies and their yaws (``body_yaws``).

    ``single_camera``: seen by one depth camera at the world origin, so the
    far side of a turned body counts less (``camera_visibility``, with the
    performance's ``frontal`` separations); False for mocap. Angles of lost
    joints are NaN with confidence 0. ``with_pose_confidence``: a third array,
    ``pose_confidence`` from the same visibility (computed once).
    """
    angles = joint_angles(positions, pelvis_yaw_deg, chest_yaw_deg)
    if single_camera:
        seen, chest_seen = camera_visibility(positions, pelvis_yaw_deg, chest_yaw_deg, frontal)
        joint_conf = joint_confidence(states, seen)
        conf = angle_confidence(joint_conf, chest_seen)
    else:
        joint_conf = joint_confidence(states)
        conf = angle_confidence(joint_conf)
    out = (angles, np.where(np.isfinite(angles), conf, 0.0))
    return out + (_pose_confidence(positions, joint_conf),) if with_pose_confidence else out


_POSE_IDX = np.array([J[n] for n in POSE_JOINTS])


def body_pose(positions: np.ndarray) -> np.ndarray:
    """``(..., 18, 3)``: the ``POSE_JOINTS`` from the pelvis (SpineBase), world axes, metres.

    ``positions (..., 25, 3)`` world, true labels. The pose keeps the world's
    yaw; ``pose_deviation`` turns a repetition onto the reference as a whole.
    """
    p = np.asarray(positions, float)
    return p[..., _POSE_IDX, :] - p[..., J["SpineBase"]:J["SpineBase"] + 1, :]


def angle_series(times: np.ndarray, positions: np.ndarray, states: np.ndarray | None = None,
                 fps: float = 15.0, *, swaps: bool = True, single_camera: bool = True, with_pose: bool = False
                 ) -> tuple[np.ndarray, ...]:
    """``(times (N,), angles (N, 15), confidence (N, 15))`` resampled to ``fps``; angles lightly smoothed (≈0.2 s).

    ``with_pose``: two more arrays, the body's pose ``(N, 18, 3)`` (``body_pose``
    of the true-labelled body) on the same grid, smoothed alike, and each pose
    joint's confidence ``(N, 18)`` (``pose_confidence``).

    ``positions (F, 25, 3)`` world metres as the source labelled them and
    ``states (F, 25)``: the turning filter (``body_yaws``) restores the labels
    and gives the body frames' yaws; ``swaps`` and ``single_camera`` say
    whether the source is a Kinect (both True) or mocap (both False: the
    labels are true and the lines' own yaws exact, so the filter is not
    needed). Lost frames have confidence 0 and their angles are interpolated.
    """
    times = np.asarray(times, float)
    if swaps or single_camera:
        p, st, pelvis, chest = body_yaws(times, positions, states, swaps=swaps)
    else:
        p = np.asarray(positions, float)
        st = np.where(np.isfinite(p).all(-1), TRACKED, 0) if states is None else np.asarray(states)
        pelvis, chest = line_yaws(p)
    frontal = frontal_across_image(p) if single_camera else None
    raw, conf = frame_angles(p, st, pelvis, chest, single_camera=single_camera, frontal=frontal)
    ang = _fill_gaps(raw)
    grid = np.arange(times[0], times[-1] + 1e-9, 1.0 / fps)
    resample = lambda a: np.stack([np.interp(grid, times, a[:, k]) for k in range(a.shape[1])], axis=1)
    width = max(1, int(round(0.2 * fps)))
    out = (grid, smooth(resample(ang), width), resample(conf))
    if not with_pose:
        return out
    pose = smooth(resample(_fill_gaps(body_pose(p).reshape(len(p), -1))), width)
    pose_conf = pose_confidence(p, st, pelvis, chest, single_camera=single_camera, frontal=frontal)
    return out + (pose.reshape(len(grid), len(POSE_JOINTS), 3), resample(pose_conf))


def pose_confidence(positions: np.ndarray, states: np.ndarray, pelvis_yaw_deg, chest_yaw_deg, *,
                    single_camera: bool = True, frontal=None) -> np.ndarray:
    """``(..., 18)`` confidence of each ``POSE_JOINTS`` joint: its tracking times what one camera sees of it.

    As for the angles (``joint_confidence``, ``camera_visibility`` when
    ``single_camera``), and at most the pelvis's, which the pose is measured
    from. Lost joints 0.
    """
    seen = camera_visibility(positions, pelvis_yaw_deg, chest_yaw_deg, frontal)[0] if single_camera else None
    return _pose_confidence(positions, joint_confidence(states, seen))


def _pose_confidence(positions: np.ndarray, joint_conf: np.ndarray) -> np.ndarray:
    """``pose_confidence`` from the joints' confidence ``(..., 25)`` (``joint_confidence``)."""
    conf = np.minimum(joint_conf[..., _POSE_IDX], joint_conf[..., J["SpineBase"]:J["SpineBase"] + 1])
    return np.where(np.isfinite(np.asarray(positions, float)[..., _POSE_IDX, :]).all(-1), conf, 0.0)


def _percentile_range(a: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``(K,)`` range of motion of ``a (M, K)``: its ``RANGE_PERCENTILES`` spread.

    ``weights (M, K)`` ≥ 0 make it a weighted percentile (rows of weight 0
    are left out; NaN where a column has no weight at all).
    """
    lo, hi = RANGE_PERCENTILES
    if weights is None:
        return np.percentile(a, hi, axis=0) - np.percentile(a, lo, axis=0)
    out = np.full(a.shape[1], np.nan)
    for k in range(a.shape[1]):
        keep = weights[:, k] > 0
        if not keep.any():
            continue
        order = np.argsort(a[keep, k])
        v, w = a[keep, k][order], weights[keep, k][order]
        at = (np.cumsum(w) - 0.5 * w) / w.sum()  # each sample's position in the weighted distribution
        out[k] = np.interp(hi / 100.0, at, v) - np.interp(lo / 100.0, at, v)
    return out


@dataclass
class Reference:
    """One repetition of an exercise as angle curves ``angles (L, 15)``; ``weights (15,)`` how much each matters."""

    name: str
    times: np.ndarray
    angles: np.ndarray
    fps: float = 15.0
    tolerance_deg: float = 20.0
    weights: np.ndarray = field(default=None)
    seated: bool = False
    pose: np.ndarray | None = None
    """``(L, 18, 3)`` the body's pose along the repetition (``body_pose``), or None: the angles alone score."""

    def __post_init__(self):
        if self.weights is None:
            rng = np.ptp(self.angles, axis=0)
            self.weights = rng / max(rng.sum(), 1e-9)
        if self.seated:
            for a in ("knee_flexion_left", "knee_flexion_right", "hip_flexion_left", "hip_flexion_right"):
                self.weights[_IDX[a]] = 0.0
            self.weights = self.weights / max(self.weights.sum(), 1e-9)
        # (15,) the reference's range of motion per angle, degrees (RANGE_PERCENTILES).
        self.ranges = _percentile_range(self.angles)
        if self.pose is not None:
            # (18,) how far each pose joint moves in the reference: its mean distance from its mean place.
            self.pose_motion = np.linalg.norm(self.pose - self.pose.mean(0), axis=-1).mean(0)

    @property
    def length(self) -> int:
        return len(self.angles)

    def save(self, path) -> "Path":
        """Write the reference as ``.npz`` (arrays only, no pickle)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, format=np.array(REFERENCE_FORMAT), version=np.array(REFERENCE_VERSION),
                 name=np.array(self.name), times=self.times, angles=self.angles, angle_names=np.array(ANGLES),
                 fps=np.array(self.fps), tolerance_deg=np.array(self.tolerance_deg), weights=self.weights,
                 seated=np.array(self.seated),
                 **({} if self.pose is None else {"pose": self.pose, "pose_joints": np.array(POSE_JOINTS)}))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "Reference":
        """Read a reference written by ``save``; ``ModelError`` for anything else. Never unpickles."""

        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
            raise ModelError(f"{path}: not a coach reference (.npz) file ({e})") from None
        if str(d.get("format", "")) != REFERENCE_FORMAT:
            raise ModelError(f"{path}: not a Kinect Retarget coach reference")
        if int(d.get("version", -1)) != REFERENCE_VERSION:
            raise ModelError(f"{path}: coach reference version {d.get('version')}; this add-on reads "
                             f"{REFERENCE_VERSION} — make it again from its take")
        try:
            names = tuple(str(n) for n in d["angle_names"])
            angles, times, weights = d["angles"], d["times"], d["weights"]
        except KeyError as e:
            raise ModelError(f"{path}: coach reference lacks {e}") from None
        if names != ANGLES or angles.ndim != 2 or angles.shape[1] != len(ANGLES) or len(times) != len(angles) \
                or weights.shape != (len(ANGLES),) or not np.isfinite(angles).all() or len(angles) < 4:
            raise ModelError(f"{path}: malformed coach reference (angles {angles.shape})")
        pose = d.get("pose")
        if pose is not None and (pose.shape != (len(angles), len(POSE_JOINTS), 3) or not np.isfinite(pose).all()
                                 or tuple(str(n) for n in d.get("pose_joints", ())) != POSE_JOINTS):
            raise ModelError(f"{path}: malformed coach reference (pose {pose.shape})")
        return cls(str(d["name"]), times.astype(float), angles.astype(float), float(d["fps"]),
                   float(d["tolerance_deg"]), weights.astype(float), bool(d["seated"]),
                   None if pose is None else pose.astype(float))

    def part_weights(self) -> dict[str, float]:
        return {part: float(sum(self.weights[_IDX[a]] for a in names)) for part, names in PARTS.items()}


def make_reference(name: str, times: np.ndarray, positions: np.ndarray, start: float | None = None,
                   end: float | None = None, *, states: np.ndarray | None = None, swaps: bool = True,
                   fps: float = 15.0, seated: bool = False, tolerance_deg: float = 20.0) -> Reference:
    """A reference repetition from world ``positions (F, 25, 3)`` (and ``states``) between ``start`` and ``end`` s.

    ``swaps``: as in ``angle_series`` (False for mocap, True for a Kinect take; also
    ``single_camera``). The reference is taken as reliable throughout.
    The whole take goes through the turning filter, then the stretch is cut.
    The reference keeps the body's pose too (``Reference.pose``).
    """
    t, a, _conf, pose, _pose_conf = angle_series(times, positions, states, fps, swaps=swaps, single_camera=swaps,
                                                 with_pose=True)
    sel = np.ones(len(t), bool)
    if start is not None:
        sel &= t >= start
    if end is not None:
        sel &= t <= end
    if sel.sum() < 4:
        raise ConfigError(f"reference {name!r}: the repetition {start}–{end} s holds fewer than 4 samples")
    return Reference(name, t[sel] - t[sel][0], a[sel], fps, tolerance_deg, seated=seated, pose=pose[sel])


def confidence_weight(confidence: np.ndarray) -> np.ndarray:
    """The say of a frame of an angle in a mean: its confidence squared.

    Confidence is read as inverse measurement error (a far-side limb seen at
    ``|cos φ|`` of its width is measured that much less precisely), so the
    inverse-variance weight of the estimate is its square.
    """
    return np.asarray(confidence, float) ** 2


# ---------------------------------------------------------------- cyclic DTW

_STEPS = np.array([0, 1, 2, 3])
_STEP_COST = np.array([1.3, 1.0, 1.1, 1.3])  # staying or skipping costs a little more than keeping pace
_START_SPAN = 0.15  # a performance may start within the first 15 % of the repetition


def frame_cost(ref: Reference, angles: np.ndarray, confidence: np.ndarray | None = None) -> np.ndarray:
    """Cost of matching user angles ``(..., 15)`` to every reference frame: ``(..., L)``, weighted mean |Δ|°.

    Each angle counts by the reference's weight (a little for every angle, the
    exercised ones most) times its ``confidence (..., 15)`` this frame,
    squared (``confidence_weight``); a frame with nothing confident costs
    nothing anywhere.
    """
    a = np.asarray(angles, float)
    w = ref.weights + 0.02
    w = w if confidence is None else w * confidence_weight(confidence)
    w = np.broadcast_to(w, a.shape)
    d = np.abs(a[..., None, :] - ref.angles)  # (..., L, 15)
    return (d * w[..., None, :]).sum(-1) / np.maximum(w.sum(-1), 1e-9)[..., None]


class CyclicAligner:
    """Online cyclic DTW against a reference repetition: one ``step`` per user frame.

    State per reference frame j: the best cumulative cost of a path ending at j,
    how many repetitions that path has completed (wraps), and where its current
    repetition started (user frame index).
    """

    def __init__(self, ref: Reference):
        self.ref = ref
        self.cost = None
        self.wraps = None
        self.rep_start = None
        self.n = 0
        # (steps, L): the reference frame each step comes from, and whether it wraps past the end.
        self._cols = np.arange(ref.length)
        self._src = (self._cols[None, :] - _STEPS[:, None]) % ref.length
        self._crossed = self._cols[None, :] < _STEPS[:, None]

    def step(self, angles: np.ndarray, confidence: np.ndarray | None = None) -> tuple[int, int]:
        """Feed one user frame (``angles (15,)``, ``confidence (15,)``); returns ``(reference index, repetitions)``."""
        c = frame_cost(self.ref, angles, confidence)
        L = self.ref.length
        if self.cost is None:
            start_ok = np.arange(L) < max(1, int(_START_SPAN * L))
            self.cost = np.where(start_ok, c, np.inf)
            self.wraps = np.zeros(L, dtype=int)
            self.rep_start = np.zeros(L, dtype=int)
        else:
            cand = self.cost[self._src] + _STEP_COST[:, None] * c
            best = cand.argmin(0)
            src, crossed = self._src[best, self._cols], self._crossed[best, self._cols]
            self.cost = cand[best, self._cols]
            self.wraps = self.wraps[src] + crossed
            self.rep_start = np.where(crossed, self.n, self.rep_start[src])
        self.n += 1
        jstar = int(np.argmin(self.cost))
        return jstar, int(self.wraps[jstar])

    def completed(self) -> int:
        """Repetitions completed so far: wraps, plus the current one once it is 80 % through."""
        jstar = int(np.argmin(self.cost))
        return int(self.wraps[jstar]) + int(jstar >= 0.8 * (self.ref.length - 1))


def align_offline(ref: Reference, angles: np.ndarray, confidence: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Best cyclic alignment of a whole performance ``angles (N, 15)`` (``confidence (N, 15)``).

    Returns ``(ref_index (N,), repetition (N,))``: the reference frame each user
    frame matches and which repetition (0-based) it belongs to.
    """
    n, L = len(angles), ref.length
    cost_all = frame_cost(ref, angles, confidence)  # (N, L)
    back = np.zeros((n, L), dtype=np.int8)
    start_ok = np.arange(L) < max(1, int(_START_SPAN * L))
    cost = np.where(start_ok, cost_all[0], np.inf)
    j = np.arange(L)
    for i in range(1, n):
        cand = np.stack([cost[(j - s) % L] + _STEP_COST[k] * cost_all[i] for k, s in enumerate(_STEPS)])
        best = cand.argmin(0)
        back[i] = best
        cost = cand[best, j]
    idx = np.empty(n, dtype=int)
    rep = np.zeros(n, dtype=int)
    cur = int(np.argmin(cost))
    wraps = 0
    for i in range(n - 1, -1, -1):
        idx[i] = cur
        rep[i] = wraps  # counted from the end; flipped below
        if i > 0:
            s = _STEPS[back[i, cur]]
            if cur - s < 0:
                wraps += 1
            cur = (cur - s) % L
    rep = wraps - rep
    return idx, rep


# ---------------------------------------------------------------- scoring


@dataclass
class RepScore:
    """One repetition: when, its score, each part's score and deviation, and the range of motion.

    ``parts`` and ``deviation_deg`` hold None for a part that was not scored
    (its joints tracked in too few frames); ``rom`` per angle ``(min, max)``
    degrees over the tracked frames, or None when too few were tracked.
    """

    start: float
    end: float
    score: float
    parts: dict[str, float | None]
    deviation_deg: dict[str, float | None]
    rom: dict[str, tuple[float, float] | None]
    hint: str
    pose_deviation: float | None = None
    """The pose deviation that set ``score`` (``pose_deviation``), or None: scored on the angles alone."""


@dataclass
class AngleDeviation:
    """Per-angle comparison of one aligned repetition with the reference; arrays ``(15,)``, degrees.

    ``shape``: mean |user − reference| along the alignment, each frame weighted by
    ``confidence_weight``; ``range``: half the difference of the two ranges of
    motion over the reliable frames (user − reference, so negative = stopped
    short); ``scored``: reliable in at least ``MIN_RELIABLE`` of the frames;
    ``user_range``: the user's range.
    """

    shape: np.ndarray
    range: np.ndarray
    scored: np.ndarray
    user_range: np.ndarray

    @property
    def deviation(self) -> np.ndarray:
        """The larger of the shape and the range-of-motion deviation, per angle."""
        return np.maximum(self.shape, np.abs(self.range))


def _reliable(confidence: np.ndarray | None, shape: tuple) -> np.ndarray:
    return np.ones(shape, bool) if confidence is None else np.asarray(confidence) >= RELIABLE_CONFIDENCE


def angle_deviations(ref: Reference, user: np.ndarray, ref_idx: np.ndarray,
                     confidence: np.ndarray | None = None) -> AngleDeviation:
    """Compare user angles ``(M, 15)`` aligned to ``ref_idx (M,)`` with the reference (see ``AngleDeviation``)."""
    conf = np.ones_like(user) if confidence is None else confidence_weight(confidence)
    diff = np.abs(user - ref.angles[ref_idx])
    shape = (diff * conf).sum(0) / np.maximum(conf.sum(0), 1e-9)
    reliable = _reliable(confidence, user.shape)
    scored = reliable.mean(0) >= MIN_RELIABLE
    if confidence is None:
        user_range, ref_range = _percentile_range(user), ref.ranges
    else:
        seen = np.where(reliable, conf, 0.0)  # reliable frames, each by its weight
        user_range, ref_range = _percentile_range(user, seen), _reference_range(ref, ref_idx, seen)
    half = 0.5 * np.where(scored, user_range - ref_range, 0.0)
    return AngleDeviation(shape, half, scored, user_range)


def _reference_range(ref: Reference, ref_idx: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """``(15,)`` the reference's range weighted by how well the user was seen at each of its frames.

    ``seen (M, 15)``: the weight of each aligned user frame (0 = unreliable).
    Every reference frame counts (the warping may skip the frames a short
    repetition never reached: they must still count) with the largest
    weight of its nearest aligned user frames, so a stretch the camera could
    not see is compared like with like.
    """
    dist = np.abs(ref_idx[:, None] - np.arange(ref.length)[None, :])  # (M, L)
    nearest = dist == dist.min(0, keepdims=True)
    weights = np.where(nearest[:, :, None], seen[:, None, :], 0.0).max(0)  # (L, 15)
    return _percentile_range(ref.angles, weights)


def part_scores(ref: Reference, user: np.ndarray, ref_idx: np.ndarray, confidence: np.ndarray | None = None
                ) -> tuple[dict, dict, float]:
    """``(part score 0–100 or None, part deviation ° or None, overall)`` of an aligned repetition.

    ``user (M, 15)`` angles, ``ref_idx (M,)`` the reference frames they match,
    ``confidence (M, 15)``. A part's deviation is the largest over its scored
    angles; a part with none scored is left out of the overall score.
    """
    dev = angle_deviations(ref, user, ref_idx, confidence)
    parts, devs = {}, {}
    weights = ref.part_weights()
    total, wsum = 0.0, 0.0
    for part, names in PARTS.items():
        scored = [dev.deviation[_IDX[a]] for a in names if dev.scored[_IDX[a]]]
        if not scored:
            parts[part] = devs[part] = None
            continue
        d = float(max(scored))
        devs[part] = d
        parts[part] = float(100.0 * np.exp(-d / ref.tolerance_deg))
        w = weights[part] + 0.02
        total += w * parts[part]
        wsum += w
    return parts, devs, total / wsum if wsum else 0.0


def hint_for(ref: Reference, user: np.ndarray, ref_idx: np.ndarray, parts: dict[str, float | None],
             confidence: np.ndarray | None = None) -> str:
    """Plain words for the worst-scoring part, e.g. ``"left knee: bend more"``."""
    weights = ref.part_weights()
    scored = [p for p in PARTS if parts.get(p) is not None]
    if not scored:
        return "the sensor cannot see the exercised joints: face it and step into view"
    # The part whose shortfall costs the most: its lost points weighted by how much the exercise uses it.
    worst = max(scored, key=lambda p: (100.0 - parts[p]) * (weights[p] + 0.05))
    if parts[worst] >= 85.0:
        return "well done: keep going"
    dev = angle_deviations(ref, user, ref_idx, confidence)
    names = [a for a in PARTS[worst] if dev.scored[_IDX[a]]]
    angle = max(names, key=lambda a: dev.deviation[_IDX[a]])
    k = _IDX[angle]
    if abs(dev.range[k]) >= dev.shape[k]:
        short = dev.range[k] < 0  # the range of motion is what differs most
    else:
        # The shape: does the user reach the reference's extreme (on the side it goes furthest)?
        rest = np.median(ref.angles[:, k])
        ref_ext = ref.angles[np.argmax(np.abs(ref.angles[:, k] - rest)), k] - rest
        reliable = _reliable(confidence, user.shape)[:, k]
        u = user[reliable, k] if reliable.any() else user[:, k]
        user_ext = (u.max() if ref_ext >= 0 else u.min()) - rest
        short = abs(user_ext) < abs(ref_ext) or np.sign(user_ext) != np.sign(ref_ext)
    base = angle.rsplit("_", 1)[0] if angle.endswith(("_left", "_right")) else angle
    return f"{worst}: {_HINTS[base][0 if short else 1]}"


def range_of_motion(user: np.ndarray, confidence: np.ndarray | None = None) -> dict[str, tuple[float, float] | None]:
    """Per angle ``(min, max)`` degrees of ``user (M, 15)`` over its reliable frames (None: fewer than 3)."""
    reliable = _reliable(confidence, user.shape)
    out = {}
    for a, i in _IDX.items():
        v = user[reliable[:, i], i]
        out[a] = (float(v.min()), float(v.max())) if len(v) >= 3 else None
    return out


def dtw(cost: np.ndarray) -> tuple[float, np.ndarray]:
    """Symmetric DTW of a cost matrix ``(N, M)`` (steps (1, 0), (0, 1), (1, 1)).

    Returns ``(the path's summed cost / (N + M), path (K, 2))``. Each row is
    one vectorised pass: ``acc[i, j] = min(best[j], acc[i, j−1] + cost[i, j])``
    with ``best`` from the row above is ``C[j] + min_{k≤j}(best[k] − C[k])``,
    ``C`` the row's running cost.
    """
    n, m = cost.shape
    acc = np.empty((n, m))
    acc[0] = np.cumsum(cost[0])
    for i in range(1, n):
        prev = acc[i - 1]
        best = np.minimum(prev, np.concatenate(([np.inf], prev[:-1]))) + cost[i]
        best[0] = prev[0] + cost[i, 0]
        run = np.cumsum(cost[i])
        acc[i] = run + np.minimum.accumulate(best - run)
    i, j, path = n - 1, m - 1, [(n - 1, m - 1)]
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            k = int(np.argmin((acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1])))
            i, j = (i - 1, j - 1) if k == 0 else (i - 1, j) if k == 1 else (i, j - 1)
        path.append((i, j))
    return float(acc[-1, -1] / (n + m)), np.array(path[::-1])


def _turned_onto(pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``pose (N, 18, 3)`` turned about the vertical by the one angle that best fits its mean onto ``target``'s."""
    a, b = pose.mean(0)[:, :2], target.mean(0)[:, :2]
    th = np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum())
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * pose[..., 0] - s * pose[..., 1], s * pose[..., 0] + c * pose[..., 1], pose[..., 2]], -1)


@dataclass
class PoseDeviation:
    """One repetition's pose against the reference's (``pose_deviation``).

    ``value``: the normalised pose distance times the timing factor; ``distance``
    the DTW distance (m, mean soft joint distance per path step); ``joints (18,)``
    each pose joint's mean distance along the path (m); ``path (K, 2)`` user
    and reference frames matched.
    """

    value: float
    distance: float
    joints: np.ndarray
    path: np.ndarray


def pose_deviation(ref: Reference, pose: np.ndarray, confidence: np.ndarray | None = None) -> PoseDeviation:
    """Compare a whole repetition's pose ``(N, 18, 3)`` with the reference's along a symmetric DTW.

    The repetition is first turned about the vertical onto the reference (so
    where the camera stands does not count). A joint's distance counts softly
    within a camera's error (``POSE_JOINT_ERROR_M``). The DTW distance is divided by
    how far a correct repetition strays (``POSE_NOISE_M`` + ``POSE_SHARE`` ×
    the reference's mean joint motion) and multiplied by
    ``max(N / L, L / N) ** TIMING_EXPONENT`` for a repetition much slower or
    faster than the reference.
    ``confidence (N, 18)`` (``pose_confidence``): a joint's say in a frame's
    cost is its ``confidence_weight``, so a far-side joint one camera barely
    sees counts little.
    """
    pose = _turned_onto(np.asarray(pose, float), ref.pose)
    d = np.linalg.norm(pose[:, None] - ref.pose[None], axis=-1)  # (N, L, 18)
    cost = np.sqrt(d ** 2 + POSE_JOINT_ERROR_M ** 2) - POSE_JOINT_ERROR_M
    w = np.ones(pose.shape[:2]) if confidence is None else confidence_weight(confidence) + 1e-6
    distance, path = dtw((cost * w[:, None]).sum(-1) / w.sum(-1)[:, None])
    wp = w[path[:, 0]]
    joints = (d[path[:, 0], path[:, 1]] * wp).sum(0) / wp.sum(0)
    value = distance / pose_normaliser(ref) * timing_factor(ref, len(pose))
    return PoseDeviation(float(value), distance, joints, path)


def pose_normaliser(ref: Reference) -> float:
    """How far a correct repetition's pose strays (m): ``POSE_NOISE_M`` + ``POSE_SHARE`` × the mean motion."""
    return POSE_NOISE_M + POSE_SHARE * float(ref.pose_motion.mean())


def timing_factor(ref: Reference, frames: int) -> float:
    """``max(N / L, L / N) ** TIMING_EXPONENT`` of a repetition of ``frames`` against the reference's length."""
    return max(frames / ref.length, ref.length / frames) ** TIMING_EXPONENT


def _rep_score(ref: Reference, times: np.ndarray, user: np.ndarray, idx: np.ndarray,
               conf: np.ndarray | None, pose: np.ndarray | None = None,
               pose_conf: np.ndarray | None = None, model=None) -> RepScore:
    """Score one repetition: the parts and hint on the angles; overall on the pose when both sides have one.

    ``model`` (a ``coach_model.ExerciseModel``, optional): its ``deviation`` replaces ``pose_deviation``.
    """
    parts, devs, overall = part_scores(ref, user, idx, conf)
    dev = None
    if ref.pose is not None and pose is not None and len(pose) >= 2:
        dev = (pose_deviation if model is None else model.deviation)(ref, pose, pose_conf)
        overall = float(100.0 * np.exp(-dev.value / POSE_SCALE))
    return RepScore(float(times[0]), float(times[-1]), overall, parts, devs, range_of_motion(user, conf),
                    hint_for(ref, user, idx, parts, conf), None if dev is None else dev.value)


def _without_end_holds(idx: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """``sel (N,)`` minus the frames held at the repetition's first or last reference frame before or after it.

    Waiting at the start pose before a repetition, or moving on to something
    else after it while the alignment stays on the reference's last frame, is
    not part of the repetition (it would count toward its range of motion).
    """
    rows = np.flatnonzero(sel)
    if len(rows) < 3:
        return sel
    first, last = 0, len(rows) - 1
    while first < last and idx[rows[first + 1]] == idx[rows[first]]:
        first += 1
    while last > first and idx[rows[last - 1]] == idx[rows[last]]:
        last -= 1
    out = np.zeros_like(sel)
    out[rows[first:last + 1]] = True
    return out


def score_repetitions(ref: Reference, times: np.ndarray, angles: np.ndarray,
                      confidence: np.ndarray | None = None, pose: np.ndarray | None = None,
                      pose_conf: np.ndarray | None = None, model=None) -> list[RepScore]:
    """Score every repetition of a performance (``angle_series`` output at the reference's rate).

    ``pose (N, 18, 3)`` and ``pose_conf (N, 18)`` (``angle_series(..., with_pose=True)``): each
    repetition's overall score is its pose's (``pose_deviation``) over all the
    frames the cyclic alignment gave it. When the whole performance is one
    repetition — it lasts 0.4–1.5 times the reference (too short for two at
    the reference's pace), or up to 2.5 times when the alignment completes at
    most one, and its joints move at least 30 % as much as the reference's —
    it is scored whole as that one repetition, aligned by the pose's DTW: a
    cyclic alignment that wraps early or late would cut it. ``model`` (a learned
    ``coach_model.ExerciseModel``, optional) gives each repetition's overall score instead
    of the pose deviation alone.
    """
    idx, rep = align_offline(ref, angles, confidence)
    out = []
    key = ref.weights > 0.5 * ref.weights.max()
    ref_range = np.ptp(ref.angles[:, key], axis=0)
    for r in np.unique(rep):
        sel = _without_end_holds(idx, rep == r)
        covered = idx[sel]
        user = angles[sel]
        # A repetition counts when it went through most of the reference, took a plausible time
        # (0.4–2.5 times the reference's) and moved the exercised joints at least 30 % as far.
        duration = sel.sum() / ref.length
        moved = np.ptp(user[:, key], axis=0) >= 0.3 * ref_range
        if np.ptp(covered) < 0.6 * (ref.length - 1) or sel.sum() < 3 or not 0.4 <= duration <= 2.5 \
                or not moved.all():
            continue
        out.append(_rep_score(ref, times[sel], user, covered, None if confidence is None else confidence[sel],
                              None if pose is None else pose[rep == r],
                              None if pose_conf is None else pose_conf[rep == r], model))
    ratio = len(angles) / ref.length
    if (ratio <= 1.5 or len(out) <= 1) and 0.4 <= ratio <= 2.5 and ref.pose is not None and pose is not None \
            and np.linalg.norm(pose - pose.mean(0), axis=-1).mean() >= 0.3 * ref.pose_motion.mean():
        path = pose_deviation(ref, pose, pose_conf).path
        covered = np.zeros(len(angles), int)
        np.maximum.at(covered, path[:, 0], path[:, 1])  # each user frame's last matched reference frame
        out = [_rep_score(ref, times, angles, covered, confidence, pose, pose_conf, model)]
    return out


def _mean_or_none(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def session_summary(ref: Reference, reps: list[RepScore]) -> dict:
    """The JSON of ``score`` (docs/DESIGN.md#command-line): overall, repetitions, parts with hints (None: not scored)."""
    if not reps:
        return {"reference": ref.name, "overall": 0.0, "repetitions": [], "parts": {},
                "hint": "no repetition of the exercise was found"}
    parts = {}
    worst_rep = min(reps, key=lambda r: r.score)
    for p in PARTS:
        parts[p] = {"score": _mean_or_none(r.parts[p] for r in reps),
                    "deviation_deg": _mean_or_none(r.deviation_deg[p] for r in reps),
                    "weight": ref.part_weights()[p],
                    "hint": worst_rep.hint if worst_rep.hint.startswith(p + ":") else ""}
    return {
        "reference": ref.name, "overall": float(np.mean([r.score for r in reps])),
        "spread": float(np.std([r.score for r in reps])),
        "hint": worst_rep.hint,
        "repetitions": [{"score": r.score, "start": r.start, "end": r.end, "parts": r.parts,
                         "deviation_deg": r.deviation_deg, "hint": r.hint,
                         "rom": {k: None if v is None else list(v) for k, v in r.rom.items()}} for r in reps],
        "parts": parts,
    }


FRONTAL_REFRESH = 8
"""The online coach re-reads the frontal separations (a percentile over the last minute) every this many samples
(every sample in its first two seconds)."""


class OnlineCoach:
    """Live coaching of one performer: push frames, read the repetition count, last score and hint.

    Every pushed frame goes through the coach's own turning filter (labels
    restored, body yaws), so feed it every frame the sensor gives; the
    alignment samples at the reference's rate.
    """

    def __init__(self, ref: Reference, *, swaps: bool = True, single_camera: bool = True):
        self.ref = ref
        self.single_camera = single_camera
        # Across-image separations (m) of the shoulder and hip lines over the last minute of samples.
        self._across = (deque(maxlen=int(60 * ref.fps)), deque(maxlen=int(60 * ref.fps)))
        self._frontal: tuple[float, float] | None = None
        self.aligner = CyclicAligner(ref)
        self.turning = TurningFilter(TurningSettings(swaps=swaps))
        self._wraps = 0
        self._next_t: float | None = None
        self._t: list[float] = []
        self._a: list[np.ndarray] = []
        self._c: list[np.ndarray] = []
        self._idx: list[int] = []
        self._rep: list[int] = []
        self._pose: list[np.ndarray] = []
        self._pose_conf: list[np.ndarray] = []
        self.last: RepScore | None = None
        self.phase = 0.0
        self.part_deviation: dict[str, float] = {}

    @property
    def repetitions(self) -> int:
        """Repetitions completed so far (the current one counts once it is 80 % through)."""
        return 0 if self.aligner.cost is None else self.aligner.completed()

    def push(self, t: float, positions: np.ndarray, states: np.ndarray | None = None) -> int:
        """Add one frame (``positions (25, 3)`` world, sensor labels; ``states (25,)``); returns repetitions so far."""
        p, st = self.turning.relabel(t, positions, states)
        yaw = self.turning.update(t, p, st)
        if self._next_t is not None and t < self._next_t:
            return self.repetitions
        self._next_t = t + 1.0 / self.ref.fps
        for seen, d in zip(self._across, across_image(p)):
            if np.isfinite(d):
                seen.append(float(d))
        if len(self._t) < 2 * self.ref.fps or len(self._t) % FRONTAL_REFRESH == 0:
            self._frontal = tuple(float(np.percentile(d, FRONTAL_PERCENTILE)) if d else float("nan")
                                  for d in self._across)
        ang, conf, pose_conf = frame_angles(p, st, yaw.pelvis_yaw_deg, yaw.chest_yaw_deg,
                                            single_camera=self.single_camera, frontal=self._frontal,
                                            with_pose_confidence=True)
        if not np.isfinite(ang).all():
            ang = np.where(np.isfinite(ang), ang, self._a[-1] if self._a else 0.0)
        self._t.append(t)
        self._a.append(ang)
        self._c.append(conf)
        if self.ref.pose is not None:
            pose = body_pose(p)
            self._pose.append(np.where(np.isfinite(pose), pose, self._pose[-1] if self._pose else 0.0))
            self._pose_conf.append(pose_conf)
        j, wraps = self.aligner.step(ang, conf)
        self._idx.append(j)
        self._rep.append(wraps)
        self.phase = j / max(self.ref.length - 1, 1)
        if wraps > self._wraps:
            self._close_repetition(wraps - 1)
            self._wraps = wraps
        d = np.abs(ang - self.ref.angles[j])
        self.part_deviation = {p: float(max(d[_IDX[a]] for a in names)) for p, names in PARTS.items()}
        return self.repetitions

    def _close_repetition(self, rep: int) -> None:
        # The online path's repetition labels are provisional; score the stretch between wraps.
        idx = np.array(self._idx)
        mine = np.array(self._rep) == rep
        sel = np.flatnonzero(_without_end_holds(idx, mine))
        if len(sel) < 3:
            return
        pose = np.stack(self._pose)[mine] if self._pose else None
        pose_conf = np.stack(self._pose_conf)[mine] if self._pose_conf else None
        self.last = _rep_score(self.ref, np.array(self._t)[sel], np.stack(self._a)[sel], idx[sel],
                               np.stack(self._c)[sel], pose, pose_conf)

    @property
    def hint(self) -> str:
        return self.last.hint if self.last else "follow the trainer"

    def series(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(times (N,), angles (N, 15), confidence (N, 15))`` of every sample so far (for reports)."""
        if not self._t:
            return np.zeros(0), np.zeros((0, len(ANGLES))), np.zeros((0, len(ANGLES)))
        return np.array(self._t), np.stack(self._a), np.stack(self._c)
