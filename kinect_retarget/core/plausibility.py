"""Plausibility of a tracked body, per frame, before anything trusts a joint (bpy-free).

Two layers, both usable on their own:

* ``malformed_reason(positions, states=None, *, up_axis=None) -> str | None``: whether a body is
  unusable as a whole, with a short reason (``None``: usable). A body is malformed when it does
  not have ``(25, 3)`` coordinates, when a joint the sensor reports (state > 0, or any joint when
  no states are given) is NaN, when any coordinate is infinite or beyond ``MAX_COORDINATE_M``,
  when it spans more than ``MAX_EXTENT_M`` (no person does) or less than ``MIN_EXTENT_M``
  (collapsed to a point), or when it is flat: every joint at the same height along ``up_axis``
  (within ``FLAT_M``) or all joints on one plane to ``PLANAR_M``. A body whose joints are all absent
  (NaN with state 0) is *absent*, not malformed (``None``). Never raises on array-like input.
* ``PlausibilityGate``: stateful, one per performer, in Blender world (metres, z up, the floor
  at z = 0). ``gate.update(t, positions, states) -> GateResult`` returns the body with every
  implausible joint *held*: its position is its last plausible one and its state is
  ``NOT_TRACKED``, so root motion, IK targets, foot contact and retargeting treat it as
  lost (they hold it) rather than follow it. A malformed body is rejected whole
  (``GateResult.rejected`` holds the reason, the body comes back all NaN / state 0). The
  rules (names as in ``GateResult.flags`` and ``RULES``):

  - ``bone_length``: a segment whose length breaks from the performer's measured length (the
    median over the first plausible frames; leg segments must also lie within
    ``LEG_SEGMENT_RANGE_M``) by more than ``BONE_TOLERANCE`` of it plus ``BONE_SLACK_M``; the joint
    most of whose segments broke is held;
  - ``teleport``: a joint farther from its last plausible position than ``MAX_SPEED_M_S`` (trunk,
    legs, arms) times the time since allows, plus ``TELEPORT_SLACK_M``: a step no body makes in
    1/30 s. The allowance grows with time, so a joint that really moved is taken back; a joint that
    lands where its Left/Right twin was is a label swap (the sensor's back-facing mirror), not a teleport;
  - ``ankle_above_knee``: while standing (upright trunk, or the pelvis above
    ``STANDING_PELVIS_Z``), both ankles above their knees or less than ``LEVEL_SHIN_M`` below them
    (knees off the floor: not kneeling), or an ankle within ``ANKLE_UNDER_PELVIS_M`` of the pelvis
    height: nobody stands like that;
  - ``leg_left_behind``: the pelvis farther from an ankle than the leg (thigh + shin + pelvis→hip)
    reaches, by ``LEFT_BEHIND_TOLERANCE``: the pelvis left that leg behind.

  Legs lost longer than ``STANCE_AFTER_S`` (held here, or not tracked by the sensor) of a standing
  performer (pelvis above ``STANDING_PELVIS_Z``) are put in a standing pose under the hips, state ``TRACKED`` so that IK follows that
  estimate (``stance=False``: held).

  The SDK's tracking state is one input: joints it calls inferred stay inferred (root motion may
  use them, IK holds them), joints it calls tracked can still be held here.

``untangle_ids(positions (P, F, 25, 3), states)`` undoes tracking-id swaps between performers
(the bake runs it on multi-person takes before each performer's gate).

``GateResult.flags`` maps joint index → rule for the joints held this frame; ``gate.counts``
totals them per rule and ``gate.summary()`` is a one-line account for logs (empty when nothing
was held). Defaults are documented in docs/EVALUATION.md "Root motion under tracking faults".
"""

from __future__ import annotations

import math
from bisect import insort
from dataclasses import dataclass, field

import numpy as np

from .quat import length, length3, vector_norm
from .skeleton import INFERRED, J, MIRROR, NOT_TRACKED, NUM_JOINTS, TRACKED

MAX_COORDINATE_M = 100.0
"""A coordinate farther than this from the origin is absurd (the Kinect v2 sees to 4.5 m)."""
MAX_EXTENT_M = 3.0
"""No person spans more than this (arms spread of a 2.1 m person is about 2.2 m)."""
MIN_EXTENT_M = 0.1
"""A body smaller than this along every axis has collapsed to a point."""
FLAT_M = 0.01
"""Every joint within this of one height (``up_axis``): a flat body."""
PLANAR_M = 1e-4
"""Every joint within this of one plane: a synthetic, flat body (real sensors are noisier)."""

RULES = ("bone_length", "teleport", "ankle_above_knee", "leg_left_behind")

SEGMENTS = (
    ("SpineBase", "SpineMid"), ("SpineMid", "SpineShoulder"), ("SpineShoulder", "Neck"), ("Neck", "Head"),
    ("SpineShoulder", "ShoulderLeft"), ("ShoulderLeft", "ElbowLeft"), ("ElbowLeft", "WristLeft"),
    ("SpineShoulder", "ShoulderRight"), ("ShoulderRight", "ElbowRight"), ("ElbowRight", "WristRight"),
    ("SpineBase", "HipLeft"), ("HipLeft", "KneeLeft"), ("KneeLeft", "AnkleLeft"), ("AnkleLeft", "FootLeft"),
    ("SpineBase", "HipRight"), ("HipRight", "KneeRight"), ("KneeRight", "AnkleRight"), ("AnkleRight", "FootRight"),
)
_SEG = np.array([[J[a], J[b]] for a, b in SEGMENTS])
_THIGHS = [SEGMENTS.index(s) for s in (("HipLeft", "KneeLeft"), ("HipRight", "KneeRight"))]
_SHINS = [SEGMENTS.index(s) for s in (("KneeLeft", "AnkleLeft"), ("KneeRight", "AnkleRight"))]
LEG_SEGMENT_RANGE_M = {("HipLeft", "KneeLeft"): (0.15, 0.7), ("KneeLeft", "AnkleLeft"): (0.15, 0.7),
                       ("HipRight", "KneeRight"): (0.15, 0.7), ("KneeRight", "AnkleRight"): (0.15, 0.7)}
"""Thigh and shin lengths outside these are not a person's, whatever the first frames say."""
_SPINE = (("SpineBase", "SpineMid"), ("SpineMid", "SpineShoulder"))
_HIP_OFFSET = SEGMENTS.index(("SpineBase", "HipLeft"))
_SHORTEST = np.array([LEG_SEGMENT_RANGE_M.get(seg, (-np.inf, np.inf))[0] for seg in SEGMENTS])
_LONGEST = np.array([LEG_SEGMENT_RANGE_M.get(seg, (-np.inf, np.inf))[1] for seg in SEGMENTS])
"""Per segment the bounds of ``LEG_SEGMENT_RANGE_M`` (unbounded for the others)."""
_RULE_SEGMENTS = np.array([seg in LEG_SEGMENT_RANGE_M or seg in _SPINE for seg in SEGMENTS])
"""The segments the ``bone_length`` rule judges: thighs, shins and the spine. Shoulder, hip and foot
offsets are too short and arms too often foreshortened for a length test (they stay in the measured
lengths)."""
_DEPTH = {J[n]: d for n, d in (("HipLeft", 1), ("HipRight", 1), ("KneeLeft", 2), ("KneeRight", 2),
                                ("AnkleLeft", 3), ("AnkleRight", 3), ("FootLeft", 4), ("FootRight", 4))}
BONE_TOLERANCE = 0.3
BONE_SLACK_M = 0.04
REFERENCE_FRAMES = 60
"""Plausible frames whose segment lengths make the performer's measured lengths."""
MIN_REFERENCE_FRAMES = 10

TRUNK = [J[n] for n in ("SpineBase", "SpineMid", "SpineShoulder", "Neck", "Head", "HipLeft", "HipRight",
                        "ShoulderLeft", "ShoulderRight")]
LEGS = [J[n] for n in ("KneeLeft", "AnkleLeft", "FootLeft", "KneeRight", "AnkleRight", "FootRight")]
MAX_SPEED_M_S = {"trunk": 6.0, "legs": 12.0, "arms": 25.0}
"""Fastest a joint of each group moves (sprint, kick, throw); faster is a teleport."""
TELEPORT_SLACK_M = 0.08
ANKLE_UNDER_PELVIS_M = 0.15
LEVEL_SHIN_M = 0.1
"""ankle_above_knee: an ankle less than this below its knee counts as level with it."""
KNEELING_KNEE_Z = 0.25
"""ankle_above_knee: knees lower than this (metres above the floor) may be kneeling, shins level."""
LEFT_BEHIND_TOLERANCE = 0.3
STANCE_AFTER_S = 0.2
"""A leg lost this long (or never seen) is put in a standing pose under its hip (``stance``)."""
STANCE_ANKLE_Z = 0.08
DEFAULT_LEG_M = (0.42, 0.42)
"""Thigh and shin (metres) of a leg never measured."""
UPRIGHT_COS = 0.7
STANDING_PELVIS_Z = 0.55
"""A pelvis this high above the floor (metres) is a standing body, even bent forward at the waist."""
"""The trunk (pelvis → SpineShoulder) within about 45° of vertical: standing or walking."""

_LEG_SIDES = {
    "Left": [J[n] for n in ("KneeLeft", "AnkleLeft", "FootLeft")],
    "Right": [J[n] for n in ("KneeRight", "AnkleRight", "FootRight")],
}


def _far_from_planar(centred: np.ndarray) -> bool:
    """True when the smallest singular value of ``centred (N, 3)`` is surely at least √2 · ``PLANAR_M`` · √N,
    without the SVD: for the eigenvalues λ1 ≥ λ2 ≥ λ3 of ``C = centredᵀ centred``, λ1 λ2 ≤ (trace / 2)²,
    so λ3 = det / (λ1 λ2) ≥ 4 det / trace². False leaves the decision to the SVD (a real body is
    centimetres thick; the bound is loose by the body's proportions, nowhere near a factor of 2)."""
    (a, b, c), (_, d, e), (_, _, f) = (centred.T @ centred).tolist()
    trace = a + d + f
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    return trace > 0.0 and 4.0 * det / (trace * trace) >= 2.0 * PLANAR_M * PLANAR_M * len(centred)


def malformed_reason(positions, states=None, *, up_axis: int | None = None) -> str | None:
    """Why ``positions (25, 3)`` is not a usable body, or None (see the module doc). ``states (25,)``
    optional; ``up_axis`` 0/1/2 when the frame has a known up (2 in Blender world, 1 in Kinect camera)."""
    try:
        p = np.asarray(positions, dtype=np.float64)
    except (TypeError, ValueError):
        return "joint positions are not numbers"
    if p.ndim != 2 or p.shape[1] != 3:
        return f"expected {NUM_JOINTS} joints × 3 coordinates, got shape {p.shape}"
    if p.shape[0] != NUM_JOINTS:
        return f"expected {NUM_JOINTS} joints, got {p.shape[0]}"
    reported = np.ones(NUM_JOINTS, dtype=bool)
    if states is not None:
        try:
            st = np.asarray(states).reshape(-1)
        except (TypeError, ValueError):
            return "joint states are not numbers"
        if st.shape != (NUM_JOINTS,):
            return f"expected {NUM_JOINTS} joint states, got {st.shape[0]}"
        reported = st > NOT_TRACKED
    if np.isfinite(p).all():  # the usual frame: nothing to look for but its shape
        q = p[reported] if reported.any() and not reported.all() else p
    else:
        if np.isinf(p).any():
            return "infinite joint coordinates"
        finite = np.isfinite(p).all(-1)
        if (reported & ~finite).any():
            if not finite.any():
                return None if states is not None else "every joint is NaN"
            return f"NaN coordinates on {int((reported & ~finite).sum())} reported joint(s)"
        use = finite & reported if reported.any() else finite
        if not use.any():
            return None  # absent body
        q = p[use]
    top, bottom = q.max(0), q.min(0)
    if max(float(top.max()), -float(bottom.min())) > MAX_COORDINATE_M:  # the largest |coordinate|
        return f"coordinates beyond {MAX_COORDINATE_M:.0f} m (absurd)"
    if len(q) < 3:
        return None  # too few joints to judge its shape; the gate decides per joint
    extent = top - bottom
    widest = float(extent.max())
    if widest > MAX_EXTENT_M:
        return f"the body spans {widest:.1f} m (more than {MAX_EXTENT_M:.0f} m: not a person)"
    if widest < MIN_EXTENT_M:
        return f"the body spans {widest * 100:.1f} cm (collapsed to a point)"
    if up_axis is not None and extent[up_axis] < FLAT_M:
        return "flat body: every joint at the same height"
    if len(q) >= 4:
        centred = q - np.add.reduce(q, axis=0) / len(q)  # q.mean(0), without its wrapper
        if not _far_from_planar(centred):
            smallest = np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(len(q))
            if smallest < PLANAR_M:
                return "flat body: every joint on one plane"
    return None


def surely_well_formed(positions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """``(F,)`` True for the frames of ``positions (F, 25, 3)``, ``states (F, 25)`` that ``malformed_reason(...,
    up_axis=2)`` surely passes: every coordinate finite, at least four joints judged, and every test passed by
    a margin where the test is not exact (the flatness bound of ``_far_from_planar`` by 2 %). False leaves the
    frame to ``malformed_reason`` (a whole take's frames tested at once; most are plain bodies)."""
    p = positions
    reported = states > NOT_TRACKED
    judged = reported | ~(reported.any(-1) & ~reported.all(-1))[:, None]  # every joint when all or none reported
    count = judged.sum(-1)
    with np.errstate(all="ignore"):
        finite = np.isfinite(p).all((-2, -1))
        mask = judged[..., None]
        top = np.where(mask, p, -np.inf).max(-2)
        bottom = np.where(mask, p, np.inf).min(-2)
        extent = top - bottom
        widest = extent.max(-1)
        fine = finite & (count >= 4) & (np.maximum(top.max(-1), -bottom.min(-1)) <= MAX_COORDINATE_M)
        fine &= (widest <= MAX_EXTENT_M) & (widest >= MIN_EXTENT_M) & (extent[:, 2] >= FLAT_M)
        centred = np.where(mask, p - (np.where(mask, p, 0.0).sum(-2) / count[:, None])[:, None], 0.0)
        c = np.einsum("fji,fjk->fik", centred, centred)
        a, b, cc, d, e, f = c[:, 0, 0], c[:, 0, 1], c[:, 0, 2], c[:, 1, 1], c[:, 1, 2], c[:, 2, 2]
        trace = a + d + f
        det = a * (d * f - e * e) - b * (b * f - e * cc) + cc * (b * e - d * cc)
        fine &= (trace > 0.0) & (4.0 * det / (trace * trace) >= 1.02 * 2.0 * PLANAR_M * PLANAR_M * count)
    return fine


@dataclass
class GateResult:
    """One frame through the gate: ``positions (25, 3)``, ``states (25,)`` (held joints: last plausible
    position, state 0), ``flags`` {joint index: rule}, ``rejected`` the malformed reason or None."""

    positions: np.ndarray
    states: np.ndarray
    flags: dict = field(default_factory=dict)
    rejected: str | None = None


def _group_speed(j: int) -> float:
    if j in TRUNK:
        return MAX_SPEED_M_S["trunk"]
    if j in LEGS:
        return MAX_SPEED_M_S["legs"]
    return MAX_SPEED_M_S["arms"]


_SPEED = np.array([_group_speed(j) for j in range(NUM_JOINTS)])
_LEG_ENDS = [J[n] for n in ("KneeLeft", "AnkleLeft", "KneeRight", "AnkleRight")]


class _Geometry:
    """What the gate reads of frames ``p (F, 25, 3)``, ``st (F, 25)`` before any joint is held, for all of them at
    once: ``ok (F, 25)`` usable joints (reported, finite), ``lengths (F, S)`` every ``SEGMENTS`` length,
    ``both (F, S)`` both ends usable, ``out_of_range (F, S)`` judged segments outside ``LEG_SEGMENT_RANGE_M``."""

    def __init__(self, p: np.ndarray, st: np.ndarray):
        self.ok = (st > NOT_TRACKED) & np.isfinite(p).all(-1)
        self.lengths = vector_norm(p[:, _SEG[:, 1]] - p[:, _SEG[:, 0]])
        self.both = self.ok[:, _SEG[:, 0]] & self.ok[:, _SEG[:, 1]]
        within = (self.lengths >= _SHORTEST) & (self.lengths <= _LONGEST)
        self.out_of_range = self.both & ~within & _RULE_SEGMENTS


class PlausibilityGate:
    """Per-performer plausibility gate (module doc). ``enabled=False`` passes bodies through (malformed
    ones are still rejected); ``stance=False`` holds lost legs instead of standing them under the hips."""

    def __init__(self, *, enabled: bool = True, stance: bool = True):
        self.enabled = enabled
        self.stance = stance
        self.reset()

    def reset(self) -> None:
        self._last_pos = np.full((NUM_JOINTS, 3), np.nan)
        self._last_t = np.full(NUM_JOINTS, np.nan)
        self._learnt = 0  # frames whose segment lengths were learnt
        self._sorted: list[list[float]] = [[] for _ in SEGMENTS]  # per segment, the lengths learnt, in order
        self.reference: np.ndarray | None = None  # per SEGMENTS, metres (NaN: unknown)
        self._legs_of: tuple[np.ndarray | None, tuple[float, float] | None] = (None, None)  # leg_lengths' last answer
        self._bounds_of: tuple = (None, None)  # _reference_bounds' last answer
        self.counts = {r: 0 for r in RULES}
        self.rejected = 0
        self.last_rejection: str | None = None
        self.frames = 0

    # ------------------------------------------------------------ public

    def update(self, t: float, positions, states=None) -> GateResult:
        """Gate one frame (Blender world); see the module doc."""
        self.frames += 1
        reason = malformed_reason(positions, states, up_axis=2)
        if reason is not None:
            return self._reject(reason)
        p = np.array(positions, dtype=np.float64)
        st = (np.where(np.isfinite(p).all(-1), TRACKED, NOT_TRACKED) if states is None
              else np.asarray(states)).astype(np.int8).copy()
        if not self.enabled:
            return GateResult(p, st)
        frame = _Geometry(p[None], st[None])
        return self._gate(float(t), p, st, frame.ok[0], frame.lengths[0], frame.both[0], frame.out_of_range[0])

    def update_take(self, times, positions, states=None) -> tuple[np.ndarray, np.ndarray]:
        """``update`` over every frame of a take ``positions (F, 25, 3)`` (Blender world), ``states (F, 25)`` or None:
        ``(positions (F, 25, 3), states (F, 25))``, rejected frames absent (NaN, state 0).

        The same frames as ``update`` one at a time, with what does not depend on the gate's state (the
        malformed test of the usual frame, the usable joints, the segment lengths) worked out for every
        frame at once."""
        t = np.asarray(times, dtype=np.float64)
        p = np.array(positions, dtype=np.float64)
        F = len(t)
        if p.shape != (F, NUM_JOINTS, 3) or (states is not None and np.shape(states) != (F, NUM_JOINTS)):
            rows = [self.update(t[i], p[i], None if states is None else states[i]) for i in range(F)]
            return (np.stack([r.positions for r in rows]).reshape(F, NUM_JOINTS, 3),
                    np.stack([r.states for r in rows]).reshape(F, NUM_JOINTS))
        st = (np.where(np.isfinite(p).all(-1), TRACKED, NOT_TRACKED) if states is None
              else np.asarray(states)).astype(np.int8)
        usual = surely_well_formed(p, st)
        frame = _Geometry(p, st) if self.enabled else None
        for i, ti in enumerate(t.tolist()):
            self.frames += 1
            if not usual[i]:
                reason = malformed_reason(p[i], None if states is None else states[i], up_axis=2)
                if reason is not None:
                    res = self._reject(reason)
                    p[i], st[i] = res.positions, res.states
                    continue
            if frame is not None:
                self._gate(ti, p[i], st[i], frame.ok[i], frame.lengths[i], frame.both[i], frame.out_of_range[i])
        return p, st

    def _reject(self, reason: str) -> GateResult:
        self.rejected += 1
        self.last_rejection = reason
        return GateResult(np.full((NUM_JOINTS, 3), np.nan), np.zeros(NUM_JOINTS, dtype=np.int8), {}, reason)

    def _gate(self, t: float, p: np.ndarray, st: np.ndarray, ok: np.ndarray, lengths: np.ndarray, both: np.ndarray,
              out_of_range: np.ndarray) -> GateResult:
        """The rules on one well-formed frame ``p``, ``st`` (edited in place: holds and stance) given its
        ``_Geometry`` row (``ok`` usable joints, segment ``lengths``, ``both`` ends usable, ``out_of_range``)."""
        flags: dict[int, str] = {}
        self._teleports(t, p, ok, flags)
        self._bone_lengths(lengths, both, out_of_range, flags)
        self._legs(p, ok, flags)
        good = ok
        if flags:
            for j, rule in flags.items():
                self.counts[rule] += 1
                st[j] = NOT_TRACKED
                if np.isfinite(self._last_pos[j]).all():
                    p[j] = self._last_pos[j]
            good = ok.copy()
            good[list(flags)] = False
        self._last_pos[good] = p[good]
        self._last_t[good] = t
        self._learn(good, st, lengths)
        if self.stance:
            self._stance_legs(t, p, st, good)
        return GateResult(p, st, flags)

    def _stance_legs(self, t: float, p: np.ndarray, st: np.ndarray, good: np.ndarray) -> None:
        """Legs the gate or the sensor lost for ``STANCE_AFTER_S`` (or never saw) stand under the hips.

        While the performer stands (pelvis above ``STANDING_PELVIS_Z``), such a leg's knee, ankle and foot are put where a standing leg of the performer's measured lengths would be (ankle at ``STANCE_ANKLE_Z`` under its hip, knee bent
        forward) instead of straight rest legs through the floor. They are reported ``TRACKED``: they
        are the gate's estimate, and IK and foot contact must follow them (an IK chain holds its last
        target while its joints are not tracked, which would pin the feet where the leg was lost).
        """
        pel = J["SpineBase"]
        if not (good[pel] and p[pel, 2] > STANDING_PELVIS_Z):  # a pelvis that low: kneeling, or a wrong floor
            return
        if np.count_nonzero(good[_LEG_ENDS]) == len(_LEG_ENDS):  # both legs seen: nothing to stand
            return
        hips = (J["HipLeft"], J["HipRight"])
        line = p[hips[0]] - p[hips[1]] if good[hips[0]] and good[hips[1]] else np.array([1.0, 0.0, 0.0])
        line[2] = 0.0
        n = length(line)
        line = line / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
        forward = np.array([line[1], -line[0], 0.0])  # hip line × z: the facing (−Y for a +X hip line)
        thigh, shin = self.leg_lengths or DEFAULT_LEG_M
        for side, sign in (("Left", 1.0), ("Right", -1.0)):
            knee, ankle, foot = _LEG_SIDES[side]
            if good[knee] and good[ankle]:
                continue
            since = np.nanmin([self._last_t[knee], self._last_t[ankle]]) if np.isfinite(
                self._last_t[[knee, ankle]]).all() else -np.inf
            if t - since < STANCE_AFTER_S:
                continue
            hip_j = J["Hip" + side]
            hip = p[hip_j] if good[hip_j] else p[pel] + sign * 0.08 * line
            target = np.array([hip[0], hip[1], STANCE_ANKLE_Z])
            d = float(np.clip(hip[2] - STANCE_ANKLE_Z, 0.05, 0.999 * (thigh + shin)))
            target[2] = hip[2] - d
            along = (thigh * thigh - shin * shin + d * d) / (2.0 * d)
            bend = float(np.sqrt(max(thigh * thigh - along * along, 0.0)))
            p[knee] = hip + np.array([0.0, 0.0, -along]) + bend * forward
            p[ankle] = target
            p[foot] = target + 0.1 * forward - np.array([0.0, 0.0, 0.05])
            st[[knee, ankle, foot]] = TRACKED

    def summary(self) -> str:
        """One line: what the gate held or rejected so far ('' when nothing)."""
        parts = [f"{rule.replace('_', ' ')} {n}" for rule, n in self.counts.items() if n]
        out = []
        if parts:
            out.append("held implausible joints (" + ", ".join(parts) + " joint-frames)")
        if self.rejected:
            out.append(f"rejected {self.rejected} malformed bod{'y' if self.rejected == 1 else 'ies'} "
                       f"(last: {self.last_rejection})")
        return "plausibility gate: " + "; ".join(out) if out else ""

    @property
    def leg_lengths(self) -> tuple[float, float] | None:
        """The performer's measured (thigh, shin) lengths, mean of both sides (None until measured)."""
        ref = self.reference
        if ref is None:
            return None
        if self._legs_of[0] is ref:  # asked several times a frame; the reference changes far less often
            return self._legs_of[1]
        legs = None
        if np.isfinite(ref[_THIGHS]).any() and np.isfinite(ref[_SHINS]).any():
            legs = _nanmean(ref[_THIGHS]), _nanmean(ref[_SHINS])
        self._legs_of = (ref, legs)
        return legs

    # ------------------------------------------------------------ rules

    def _teleports(self, t: float, p: np.ndarray, ok: np.ndarray, flags: dict) -> None:
        known = ok & np.isfinite(self._last_t)
        if not np.count_nonzero(known):  # (``count_nonzero``: per frame, a quarter of ``any``'s cost)
            return
        dt = np.maximum(t - self._last_t, 1.0 / 30.0)
        allowed = _SPEED * dt + TELEPORT_SLACK_M
        step = vector_norm(p - self._last_pos)
        bad = known & (step > allowed)
        if np.count_nonzero(bad):  # a Left/Right label swap (back-facing) moves names, not joints
            twin = vector_norm(p - self._last_pos[MIRROR])
            bad &= ~(np.isfinite(twin) & (twin <= allowed[MIRROR]))
        for j in np.flatnonzero(bad):
            flags[int(j)] = "teleport"

    def _bone_lengths(self, lengths: np.ndarray, both: np.ndarray, out_of_range: np.ndarray, flags: dict) -> None:
        """Flags the joints of broken segments (``lengths``, ``both`` and ``out_of_range`` of the frame's ``_Geometry``)."""
        broken = out_of_range
        if self.reference is not None:
            ref, measured, allowed = self._reference_bounds()
            broken = broken | (both & measured & (np.abs(lengths - ref) > allowed))
        if not np.count_nonzero(broken):
            return
        # Greedy: the joint that explains the most broken segments is held (ties: the one farther from the trunk).
        while broken.any():
            ends = _SEG[broken]
            joints, counts = np.unique(ends, return_counts=True)
            best = counts.max()
            j = int(max(joints[counts == best], key=lambda x: _DEPTH.get(int(x), 0)))
            flags.setdefault(j, "bone_length")
            broken = broken & ~((_SEG[:, 0] == j) | (_SEG[:, 1] == j))

    def _reference_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(reference with 0 where unknown, known, allowed departure)`` of the current ``reference`` (cached)."""
        ref = self.reference
        if self._bounds_of[0] is not ref:
            measured = np.isfinite(ref) & _RULE_SEGMENTS
            self._bounds_of = (ref, (np.where(measured, ref, 0.0), measured, BONE_TOLERANCE * ref + BONE_SLACK_M))
        return self._bounds_of[1]

    def _legs(self, p: np.ndarray, ok: np.ndarray, flags: dict) -> None:
        # Per frame on a few joints: Python floats (``length``'s dot product adds in the order written here).
        pel = J["SpineBase"]
        if not (ok[pel] and pel not in flags):
            return
        okl = ok.tolist()
        z = p[:, 2].tolist()
        sides = {}
        for side, (knee, ankle, foot) in _LEG_SIDES.items():
            if okl[knee] and okl[ankle] and knee not in flags and ankle not in flags:
                sides[side] = (knee, ankle, foot)
        if self._standing(p, ok):
            # Both shins level or upside down while the knees are off the floor (not kneeling), or an
            # ankle up near the pelvis: the sensor has the lower legs wrong. One raised shin is a kick.
            level = [s for s, (k, a, _f) in sides.items() if z[k] > KNEELING_KNEE_Z and z[a] > z[k] - LEVEL_SHIN_M]
            for side, (knee, ankle, foot) in sides.items():
                near_pelvis = z[ankle] > z[pel] - ANKLE_UNDER_PELVIS_M
                if near_pelvis or (len(level) == 2 and side in level):
                    flags.setdefault(ankle, "ankle_above_knee")
                    if okl[foot]:
                        flags.setdefault(foot, "ankle_above_knee")
        legs = self.leg_lengths
        if legs is None:
            return
        hip_offset = float(self.reference[_HIP_OFFSET])
        reach = (sum(legs) + (hip_offset if math.isfinite(hip_offset) else 0.1)) * (1.0 + LEFT_BEHIND_TOLERANCE)
        px, py, pz = p[pel].tolist()
        for side, (knee, ankle, foot) in _LEG_SIDES.items():
            if okl[ankle] and ankle not in flags:
                ax, ay, az = p[ankle].tolist()
                if length3(ax - px, ay - py, az - pz) > reach:
                    for j in (knee, ankle, foot):
                        if okl[j]:
                            flags.setdefault(j, "leg_left_behind")

    @staticmethod
    def _standing(p: np.ndarray, ok: np.ndarray) -> bool:
        """Upright trunk, or the pelvis high above the floor (bent forward at the waist)."""
        pel, chest = J["SpineBase"], J["SpineShoulder"]
        if not ok[pel]:
            return False
        (px, py, pz), (cx, cy, cz) = p[pel].tolist(), p[chest].tolist()
        if pz > STANDING_PELVIS_Z:
            return True
        if not ok[chest]:
            return False
        dz = cz - pz
        return dz > UPRIGHT_COS * max(length3(cx - px, cy - py, dz), 1e-6)  # ``length(trunk)``

    def _learn(self, good: np.ndarray, st: np.ndarray, lengths: np.ndarray) -> None:
        if self._learnt >= REFERENCE_FRAMES:
            return
        tracked = good & (st >= TRACKED)
        both = tracked[_SEG[:, 0]] & tracked[_SEG[:, 1]]
        if not np.count_nonzero(both):
            return
        # A segment with both ends good has the length ``_bone_lengths`` measured: holding moves no good joint.
        # Each segment's lengths stay sorted, so the median is two picks (np.nanmedian's, bit for bit).
        for k, v in zip(np.flatnonzero(both).tolist(), lengths[both].tolist()):
            insort(self._sorted[k], v)
        self._learnt += 1
        if self._learnt >= MIN_REFERENCE_FRAMES:
            med = [(s[(len(s) - 1) // 2] + s[len(s) // 2]) / 2.0 if len(s) >= MIN_REFERENCE_FRAMES else math.nan
                   for s in self._sorted]
            if any(v == v for v in med):
                self.reference = np.array(med)


def _nanmean(values: np.ndarray) -> float:
    """``np.nanmean`` of a few values (at least one not NaN), bit for bit: their sum in order over their count."""
    total, count = 0.0, 0
    for v in values.tolist():
        if v == v:
            total, count = total + v, count + 1
    return total / count


SWAP_MIN_M = 0.3
"""untangle_ids: a pairing must cost this much pelvis travel before a swap of ids is considered."""


class IdTracker:
    """Follows ``n`` tracks (performers, or live performer slots) through tracking-id swaps, frame by frame.

    ``update(pelvises (n, 3))`` takes each track's body pelvis this frame as the ids deliver it (NaN:
    no body) and returns ``order``: track ``k`` shows the body delivered for track ``order[k]``. Two
    tracks whose bodies are each far nearer the other track's last pelvis (swapping halves the pelvis
    travel, and keeping them would travel more than ``SWAP_MIN_M``) exchange bodies from that frame on.
    ``forget(k)``: track ``k`` has a new body (a live slot rebound): its crossing and last pelvis go.
    ``swaps`` counts the exchanges. Used by ``untangle_ids`` (a whole take) and by live capture."""

    def __init__(self, n: int):
        self.order = list(range(int(n)))
        self.last = np.full((int(n), 3), np.nan)
        self.swaps = 0

    def update(self, pelvises) -> list[int]:
        raw = np.asarray(pelvises, dtype=np.float64).reshape(len(self.order), 3)
        for a in range(len(self.order)):
            for b in range(a + 1, len(self.order)):
                if not (np.isfinite(self.last[a]).all() and np.isfinite(self.last[b]).all()):
                    continue
                pa, pb = raw[self.order[a]], raw[self.order[b]]
                keep = swap = 0.0
                ok = False
                for mine, other, track in ((pa, pb, self.last[a]), (pb, pa, self.last[b])):
                    if np.isfinite(mine).all():
                        keep += float(np.linalg.norm(mine - track))
                        ok = True
                    if np.isfinite(other).all():
                        swap += float(np.linalg.norm(other - track))
                if ok and keep > SWAP_MIN_M and swap < 0.5 * keep:
                    self.order[a], self.order[b] = self.order[b], self.order[a]
                    self.swaps += 1
        now = raw[self.order]
        here = np.isfinite(now).all(-1)
        self.last[here] = now[here]
        return list(self.order)

    def forget(self, k: int) -> None:
        if self.order[k] != k:  # undo the crossing: whoever showed k's body shows what k showed
            other = self.order.index(k)
            self.order[other], self.order[k] = self.order[k], k
        self.last[k] = np.nan


def untangle_ids(positions: np.ndarray, states: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Undo tracking-id swaps between performers: ``positions (P, F, 25, 3)`` (any rigid frame), ``states (P, F, 25)``.

    ``IdTracker`` frame by frame over the performers' pelvises. Returns ``(positions, states, frames swapped)``.
    """
    p = np.array(positions, dtype=np.float64, copy=True)
    st = None if states is None else np.array(states, copy=True)
    P, F = p.shape[:2]
    if P < 2:
        return p, st, 0
    tracker = IdTracker(P)
    for f in range(F):
        order = tracker.update(p[:, f, J["SpineBase"]])
        p[:, f] = p[order, f]
        if st is not None:
            st[:, f] = st[order, f]
    return p, st, tracker.swaps


def gate_take(times, positions, states=None, *, enabled: bool = True
              ) -> tuple[np.ndarray, np.ndarray, PlausibilityGate]:
    """``PlausibilityGate`` over a whole take ``(F, 25, 3)`` Blender world: ``(positions, states, gate)``.

    Rejected (malformed) frames come back as absent bodies (NaN, state 0)."""
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    st = None if states is None else np.asarray(states)
    gate = PlausibilityGate(enabled=enabled)
    out_p, out_s = gate.update_take(t, p, st)
    return out_p, out_s, gate


__all__ = ["malformed_reason", "PlausibilityGate", "GateResult", "gate_take", "untangle_ids", "IdTracker", "RULES",
           "INFERRED"]
