"""Chest (shoulder-region) yaw estimator: the width-based angle, the depth order and continuity, fused causally.

Input convention as core.turning: relabelled bodies in Blender world (depth is world Y, the image
plane world X–Z), yaw in degrees about +Z, 0 = facing the sensor, positive = turning to the
performer's left. For a chest at yaw ψ the vector ``ShoulderLeft − ShoulderRight`` is
``w·(cos ψ, sin ψ, 0)``, so:

* its horizontal image-plane length gives the unsigned angle ``arccos(|projected width| / frontal width)``
  (docs/DESIGN.md#turning-filter): the Kinect's x and height are its best measurements;
* its depth component's sign (the shoulders' depth order) says which way the chest is turned;
* its across component's sign says facing or back-facing.

The depth is the sensor's weakest measurement, so each frame four candidates ``±φ``, ``±(180° − φ)``
are scored: distance to the constant-velocity prediction (continuity) and to the turning filter's
chest (a soft reference: the filter knows the front/back region from the feet and the label swaps), plus a penalty growing with
the depth span for contradicting the depth order, and with the across span for contradicting the
facing half. Near side-on the depth order is strong and the across span tiny, so the front/back
change goes by continuity and the width (no flip at the crossing); near facing the across span is
strong and the depth order decides the sign only once it is clear of the sensor's noise. The
chosen reading is smoothed causally with an adaptive gain (heavy when the chest is still, light
when it turns), so a still performer's chest does not drift and a turn is followed with little lag.

Raised arms: the Kinect moves its shoulder joints with a raised arm, so with one arm up and the other
down, or with an arm above the head, the shoulder line reads a turn the chest does not make (on
KERAAL C-0 ELK the Kinect line turns one way while the Vicon shoulders turn the other). There the
output is pulled toward an anchor (the turning filter's root yaw, given by the caller) by a weight
fading with the elevation difference of the two upper arms (``arm_asymmetry_deg``; from 60° to 110°,
so one arm held out level with the other down is still read: on the simulator's hop-spin landing the
chest really is twisted 15–18° from the pelvis there) and with the
higher arm's elevation (``arm_raised_deg``); both arms held out level, as in a trunk rotation, keep
the full estimate. The estimator's own state is never pulled, so the estimate is back at once when
the arms come down.

The frontal width is the turning filter's (``TurningFilter.frontal_widths()[0]``: calibrated, given
in ``TurningSettings.frontal_widths``, or measured over recent near-frontal frames);
:func:`run_chest_yaw` runs the filter for the relabel and the width and this estimator beside it.
:func:`place_shoulders` puts a body's shoulders on a chest frame at a given yaw: what
``core.pipeline`` gives the retarget with ``torso_drive="chest"`` (docs/DESIGN.md#torso-drive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .coords import wrap_deg
from .quat import length3
from .skeleton import INFERRED, TRACKED, J
from .turning import SHOULDERS, TurningFilter, TurningSettings


@dataclass
class ChestYawSettings:
    """Tuning of :class:`ChestYawEstimator` (tuned on KERAAL C-0 RTK and simulator seeds 1–10).

    ``line_share``: weight of the line's own folded angle in the unsigned angle near facing
    (the width's arccos is flat there, so its noise is amplified); it fades to 0 between
    ``width_from_deg`` and ``width_full_deg`` of width angle. ``depth_weight``/``across_weight``:
    degrees of penalty per metre of depth/across span for contradicting the depth order/facing half.
    ``depth_noise_m``: depth spans below this carry no sign evidence. ``gain_still``/``gain_scale_deg``:
    the adaptive smoothing gain is ``clip(|innovation| / gain_scale_deg, gain_still, 1)``.
    ``max_step_deg``: the prediction's per-frame step is clipped to this. ``arm_asymmetry_deg``/``arm_raised_deg``:
    (full, none) — the estimate keeps its full weight against the anchor up to the first angle of upper-arm
    elevation difference / higher upper-arm elevation (0° = hanging down) and none from the second
    (module doc). ``reference_weight``:
    degrees of penalty per degree a reading lies from the reference (the turning filter's chest, which
    knows the front/back region and the feet). ``across_only``: the projected width is the horizontal
    image width alone (a tilted shoulder line's height difference never shortens to zero side-on);
    False uses the full image-plane length as core.turning does.
    """

    line_share: float = 1.0
    width_from_deg: float = 15.0
    width_full_deg: float = 45.0
    depth_weight: float = 600.0
    across_weight: float = 600.0
    depth_noise_m: float = 0.03
    gain_still: float = 0.2
    gain_scale_deg: float = 6.0
    max_step_deg: float = 15.0
    inferred_weight: float = 0.3
    reference_weight: float = 1.0
    across_only: bool = True
    arm_asymmetry_deg: tuple[float, float] = (60.0, 110.0)
    arm_raised_deg: tuple[float, float] = (110.0, 150.0)

    def __post_init__(self):
        if not 0.0 <= self.line_share <= 1.0:
            raise ConfigError(f"chest yaw line_share = {self.line_share}: need 0..1")
        if not 0.0 <= self.width_from_deg < self.width_full_deg <= 90.0:
            raise ConfigError(f"chest yaw width_from_deg/width_full_deg = {self.width_from_deg}/"
                              f"{self.width_full_deg}: need 0 <= from < full <= 90")
        for name in ("arm_asymmetry_deg", "arm_raised_deg"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo < hi:
                raise ConfigError(f"chest yaw {name} = {lo}/{hi}: need 0 <= full < none")
        if not 0.0 < self.gain_still <= 1.0 or self.gain_scale_deg <= 0.0:
            raise ConfigError(f"chest yaw gain_still = {self.gain_still}, gain_scale_deg = {self.gain_scale_deg}: "
                              "need 0 < gain_still <= 1 and gain_scale_deg > 0")


def _weight(state: int, inferred_weight: float) -> float:
    return 1.0 if state >= TRACKED else (inferred_weight if state == INFERRED else 0.0)


def _elevation_deg(p: np.ndarray, shoulder: int, elbow: int) -> float:
    """Angle (degrees) of the upper arm from hanging straight down; NaN without both joints."""
    (sx, sy, sz), (ex, ey, ez) = p[shoulder].tolist(), p[elbow].tolist()
    dz = ez - sz
    n = length3(ex - sx, ey - sy, dz)
    if not (math.isfinite(n) and n > 1e-6):
        return math.nan
    return math.degrees(math.acos(min(max(-dz / n, -1.0), 1.0)))


def arm_weight(positions, settings: "ChestYawSettings") -> float:
    """Weight (0..1) of the shoulder line's own chest yaw given the arms of ``positions (25, 3)`` (module doc)."""
    p = np.asarray(positions, dtype=np.float64)
    left = _elevation_deg(p, J["ShoulderLeft"], J["ElbowLeft"])
    right = _elevation_deg(p, J["ShoulderRight"], J["ElbowRight"])
    if not (math.isfinite(left) and math.isfinite(right)):
        return 1.0
    w = 1.0
    for x, (lo, hi) in ((abs(left - right), settings.arm_asymmetry_deg), (max(left, right), settings.arm_raised_deg)):
        w *= min(max((hi - x) / (hi - lo), 0.0), 1.0)
    return w


class ChestYawEstimator:
    """One performer's causal chest yaw; :meth:`update` per frame returns degrees (unwrapped) or None.

    None only before the first usable shoulder pair; after it, a frame without one holds the last value.
    """

    def __init__(self, settings: ChestYawSettings | None = None):
        self.settings = settings or ChestYawSettings()
        self.reset()

    def reset(self) -> None:
        self._out: float | None = None
        self._raw_prev: float | None = None
        self._raw_before: float | None = None

    def _predicted(self) -> float | None:
        if self._raw_prev is None:
            return None
        if self._raw_before is None:
            return self._raw_prev
        cap = self.settings.max_step_deg
        return self._raw_prev + min(max(self._raw_prev - self._raw_before, -cap), cap)

    def reading(self, positions, states, frontal_width: float, prediction: float | None,
                reference: float | None = None) -> float | None:
        """This frame's chosen reading (degrees, near ``prediction`` when given), or None when unusable."""
        s = self.settings
        p = np.asarray(positions, dtype=np.float64)
        (lx, ly, lz), (rx, ry, rz) = p[SHOULDERS[0]].tolist(), p[SHOULDERS[1]].tolist()
        if not all(map(math.isfinite, (lx, ly, lz, rx, ry, rz))) or not (frontal_width > 1e-3):
            return None
        conf = 1.0
        if states is not None:
            st = np.asarray(states)
            conf = min(_weight(int(st[SHOULDERS[0]]), s.inferred_weight), _weight(int(st[SHOULDERS[1]]), s.inferred_weight))
            if conf <= 0.0:
                return None
        across, depth = lx - rx, ly - ry
        width = abs(across) if s.across_only else math.hypot(across, lz - rz)
        if width < 1e-6 and abs(depth) < 1e-6:
            return None  # both shoulders at one point: no line
        phi_w = math.degrees(math.acos(min(max(width / frontal_width, 0.0), 1.0)))
        phi_l = math.degrees(math.atan2(abs(depth), abs(across)))  # the line's own angle folded to 0..90
        fade = min(max((phi_w - s.width_from_deg) / (s.width_full_deg - s.width_from_deg), 0.0), 1.0)
        share = s.line_share * (1.0 - fade) * conf
        phi = share * phi_l + (1.0 - share) * phi_w
        depth_ev = max(abs(depth) - s.depth_noise_m, 0.0) * conf
        across_ev = abs(across) * conf
        best, best_cost = None, math.inf
        for sign in (1.0, -1.0):
            for front in (True, False):
                c = sign * (phi if front else 180.0 - phi)
                cost = 0.0
                if depth != 0.0 and sign * depth < 0.0:
                    cost += s.depth_weight * depth_ev
                if (across >= 0.0) != front:
                    cost += s.across_weight * across_ev
                if prediction is not None:
                    c = prediction + wrap_deg(c - prediction)
                    cost += abs(c - prediction)
                if reference is not None:
                    cost += s.reference_weight * abs(wrap_deg(c - reference))
                if cost < best_cost:
                    best, best_cost = c, cost
        return best

    def update(self, positions, states=None, frontal_width: float = 0.35,
               reference_deg: float | None = None, anchor_deg: float | None = None) -> float | None:
        """Fuse one relabelled body (``(25, 3)`` world metres, ``(25,)`` states or None) with the frontal width (m).

        ``anchor_deg``: where the output is pulled when raised arms make the shoulder line unreliable
        (module doc; None: never pulled)."""
        s = self.settings
        raw = self.reading(positions, states, frontal_width, self._predicted(), reference_deg)
        if raw is not None:
            self._raw_before, self._raw_prev = self._raw_prev, raw
            if self._out is None:
                self._out = raw
            else:
                innovation = raw - self._out
                gain = min(max(abs(innovation) / s.gain_scale_deg, s.gain_still), 1.0)
                self._out += gain * innovation
        if self._out is None or anchor_deg is None or not math.isfinite(anchor_deg):
            return self._out
        w = arm_weight(positions, s)
        return self._out if w >= 1.0 else float(anchor_deg + w * wrap_deg(self._out - anchor_deg))


def place_shoulders(positions, yaw_deg: float, width: float, *, leaned: bool = True,
                    carry_arms: bool = True, centred: bool = True) -> np.ndarray:
    """A copy of ``positions (25, 3)`` (world) with the shoulders on the chest frame at ``yaw_deg``.

    The shoulders keep their measured midpoint (image x and height are the Kinect's good
    measurements) and their height difference; across the body they sit ``width`` metres apart
    along ``(cos ψ, sin ψ)``, so the shoulder line's yaw is ``yaw_deg`` and the depth the sensor
    measured for them no longer reaches the spine or the arms.

    ``leaned``: the retarget twists the chest bone (``SpineMid → SpineShoulder``) by the shoulder line
    projected square to it, and a leaning chest with a tilted shoulder line turns that projection off
    the line's own yaw (KERAAL C-0 RTK leans 15°: up to 7° at p95). So the line is given the small
    forward component that brings its projection square to the chest axis back onto ``yaw_deg``
    (docs/DESIGN.md#torso-drive).

    ``centred``: near side-on the far shoulder's depth error moves the measured midpoint across the
    body, so the two clavicles (``SpineShoulder → Shoulder``) get unequal lengths and the character's
    upper-arm heads turn off ``yaw_deg`` (simulator, camera 45°: up to 12°). The midpoint's offset from
    SpineShoulder along the placed line is removed in proportion to the share of that line lying along
    the sensor's depth (none facing, all side-on), so a frontal midpoint stays as measured.

    ``carry_arms``: each arm's joints move with their shoulder, so the character's upper arms start from
    the placed shoulders but keep the Kinect's own arm segments' directions (on the simulator the arms
    placed shoulder → measured elbow lost 0.6–2.6° of direction against the truth; carried, none).
    A body without both shoulders, or a width that is not positive, comes back unchanged.
    """
    # Per frame on two joints: Python floats, each sum in numpy's own order (the output is numpy's to the bit).
    p = np.array(positions, dtype=np.float64, copy=True)
    lx, ly, lz = p[SHOULDERS[0]].tolist()
    rx, ry, rz = p[SHOULDERS[1]].tolist()
    if not all(map(math.isfinite, (lx, ly, lz, rx, ry, rz))) or not (width > 1e-3) or not math.isfinite(yaw_deg):
        return p
    mid = (0.5 * (lx + rx), 0.5 * (ly + ry), 0.5 * (lz + rz))
    a = math.radians(yaw_deg)
    ux, uy = math.cos(a), math.sin(a)
    neck = p[J["SpineShoulder"]].tolist()
    if centred and all(map(math.isfinite, neck)):
        # uy² is the share of the shoulder line along the sensor's depth (0 facing, 1 side-on).
        along = uy * uy * ((mid[0] - neck[0]) * ux + (mid[1] - neck[1]) * uy)
        mid = (mid[0] - along * ux, mid[1] - along * uy, mid[2])
    line = [width * ux, width * uy, lz - rz]
    sx, sy, sz = (p[J["SpineShoulder"]] - p[J["SpineMid"]]).tolist()
    n_axis = math.sqrt(sx * sx + sy * sy + sz * sz)
    if leaned and math.isfinite(n_axis) and n_axis > 1e-6:
        # Horizontal part of line − (line·â)â parallel to u: solve for the forward component β·n.
        ax = (sx / n_axis, sy / n_axis, sz / n_axis)
        fwd = (-uy, ux)
        an = ax[0] * fwd[0] + ax[1] * fwd[1]
        if 1.0 - an * an > 1e-3:
            beta = (line[0] * ax[0] + line[1] * ax[1] + line[2] * ax[2]) * an / (1.0 - an * an)
            line[0] += beta * fwd[0]
            line[1] += beta * fwd[1]
    shifts = []
    for shoulder, sign, was in ((SHOULDERS[0], 1.0, (lx, ly, lz)), (SHOULDERS[1], -1.0, (rx, ry, rz))):
        half = sign * 0.5
        moved = [mid[0] + half * line[0], mid[1] + half * line[1], mid[2] + half * line[2]]
        p[shoulder] = moved
        shifts.append([[moved[0] - was[0], moved[1] - was[1], moved[2] - was[2]]])
    if carry_arms:  # both arms in one step; a joint with a coordinate that is not finite stays as it was
        arms = p[_BOTH_ARMS]
        carried = arms + np.array(shifts)
        p[_BOTH_ARMS] = np.where(np.isfinite(arms).all(axis=2, keepdims=True), carried, arms)
    return p


ARM_JOINTS = tuple(np.array([J[f"{n}{side}"] for n in ("Elbow", "Wrist", "Hand", "HandTip", "Thumb")])
                   for side in ("Left", "Right"))
"""The joints of each arm below the shoulder (left, right): what ``place_shoulders`` carries with it."""
_BOTH_ARMS = np.stack(ARM_JOINTS)  # (2, 5): p[_BOTH_ARMS] is (2, 5, 3)


def run_chest_yaw(times, positions, states=None, turning: TurningSettings | None = None,
                  settings: ChestYawSettings | None = None) -> dict[str, np.ndarray]:
    """Run the turning filter (relabel, frontal width) and the estimator over one performer's take.

    Returns ``chest_yaw_deg (F,)`` (NaN before the first usable frame), the filter's own
    ``filter_chest_yaw_deg (F,)``, the relabelled ``positions``/``states`` and ``frontal_width_m (F,)``.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[0] != len(t) or p.shape[2] != 3:
        raise ConfigError(f"run_chest_yaw: expected times (F,) and positions (F, J, 3); got {t.shape}, {p.shape}")
    st = np.where(np.isfinite(p).all(axis=2), TRACKED, 0).astype(np.int8) if states is None else np.asarray(states, np.int8)
    filt = TurningFilter(turning)
    est = ChestYawEstimator(settings)
    n = len(t)
    out = {"chest_yaw_deg": np.full(n, np.nan), "filter_chest_yaw_deg": np.zeros(n), "frontal_width_m": np.zeros(n)}
    rel, rel_st = np.full_like(p, np.nan), np.zeros_like(st)
    for i in range(n):
        q, s_i = filt.relabel(t[i], p[i], st[i])
        rel[i], rel_st[i] = q, s_i
        res = filt.update(t[i], q, s_i)
        fw = filt.frontal_widths()[0]
        y = est.update(q, s_i, fw, res.chest_yaw_deg, res.yaw_deg)
        out["chest_yaw_deg"][i] = np.nan if y is None else y
        out["filter_chest_yaw_deg"][i] = res.chest_yaw_deg
        out["frontal_width_m"][i] = fw
    out["positions"], out["states"] = rel, rel_st
    return out


def aligned_error(times, estimate_deg, truth_times, truth_deg, *, max_lag_s: float = 0.5,
                  step_s: float = 1.0 / 120.0) -> dict:
    """Absolute error (degrees) of an estimate against a truth at another rate, aligned as docs/EVALUATION.md says.

    The truth is resampled to ``times`` shifted by each lag within ``±max_lag_s``; the lag minimising
    the RMS of the mean-removed difference is kept, then the median difference is removed.
    Returns ``{"median", "p95", "lag_s", "offset_deg", "errors"}``.
    """
    t = np.asarray(times, dtype=np.float64)
    e = np.degrees(np.unwrap(np.radians(np.asarray(estimate_deg, dtype=np.float64))))
    tt = np.asarray(truth_times, dtype=np.float64)
    g = np.degrees(np.unwrap(np.radians(np.asarray(truth_deg, dtype=np.float64))))
    okt = np.isfinite(g)
    best = None
    for lag in np.arange(-max_lag_s, max_lag_s + 1e-9, step_s):
        gi = np.interp(t + lag, tt[okt], g[okt], left=np.nan, right=np.nan)
        diff = e - gi
        ok = np.isfinite(diff)
        if ok.sum() < 10:
            continue
        rms = float(np.sqrt(np.mean((diff[ok] - diff[ok].mean()) ** 2)))
        if best is None or rms < best[0]:
            best = (rms, float(lag), diff)
    if best is None:
        raise ConfigError("aligned_error: the estimate and the truth do not overlap")
    _, lag, diff = best
    ok = np.isfinite(diff)
    offset = float(np.median(diff[ok]))
    err = np.abs(diff[ok] - offset)
    return {"median": float(np.median(err)), "p95": float(np.percentile(err, 95)), "lag_s": lag,
            "offset_deg": offset, "errors": err}


__all__ = ["ChestYawSettings", "ChestYawEstimator", "arm_weight", "place_shoulders", "run_chest_yaw", "aligned_error"]
