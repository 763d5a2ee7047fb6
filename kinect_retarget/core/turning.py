"""The turning filter (docs/DESIGN.md#turning-filter, paper §3 corrected): body yaw through side-on and back-facing, and the label un-swap.

Input convention: canonical bodies in Blender world (``CameraPose.apply``
output). The camera looks along +Y, so depth is world Y and the image plane is
the world X–Z plane. Yaw follows docs/DESIGN.md#yaw: degrees about +Z, 0 = facing the
sensor (the character faces −Y), positive = turning to the performer's left.
For a body at yaw ψ the anatomical vector ``ShoulderLeft − ShoulderRight`` is
``w·(cos ψ, sin ψ, 0)``: its image-plane length ``w·|cos ψ|`` is the width the
paper measures and its depth component ``w·sin ψ`` gives the turning direction.

Per performer one :class:`TurningFilter`; each frame call
:meth:`TurningFilter.relabel` first (on the sensor's labels, before any
smoothing), then :meth:`TurningFilter.update` on the relabelled (optionally
smoothed) body. :func:`run_filter` does both over a whole take.

Variants (``TurningSettings.variant``):

* ``"paper"``: Eq. 1, corrected Eq. 4 with the published thresholds, the
  weights 0.6/0.3/0.1 (0.6/0.4/0 past the 60° face cut-off or without face
  data), causal ``L_loss``, Algorithm 1 with the region flip. Never calibrated.
* ``"paper_calibrated"``: the same, with ``d_max`` taken from the performer's
  frontal widths (first facing second) and ``d_min`` scaled by the published
  ratio, or both from a recorded turn by two-threshold Otsu
  (:meth:`TurningFilter.calibrate_from`).
* ``"robust"`` (ours, the default): the relabelled shoulder and hip lines'
  own angle ``atan2(depth, across)``, blended with ``arccos(L / L_front)``
  where the width is the better witness (near side-on, inferred joints);
  label swaps detected as all left/right joint pairs trading places between
  frames; the feet (ankle→foot points forward whatever the labels) settle
  the depth-mirror ambiguity near side-on and out-vote a wrong region, a
  constant-angular-velocity prediction refuses a reading no body could turn
  to within a frame, and a start-up state takes the region from the feet and
  the tracked/inferred pattern until the evidence is clear; the
  still-performer compensation acts on the angle; the root follows the
  pelvis, the chest is reported for the spine twist. docs/EVALUATION.md
  compares the three.

Each variant is a strategy object (``PaperVariant``, ``PaperCalibratedVariant``,
``RobustVariant``; ``STRATEGIES``) with ``region`` (the front/back decision
before the relabel) and ``estimate`` (the yaws from the relabelled body);
:class:`TurningFilter` keeps the state they share and calls them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import ConfigError
from .coords import wrap_deg
from .skeleton import INFERRED, J, MIRROR, NUM_JOINTS, TRACKED

VARIANTS = ("paper", "paper_calibrated", "robust")
"""Known variants; ``"paper"`` is the baseline, ``"robust"`` our best."""

SHOULDERS = (J["ShoulderLeft"], J["ShoulderRight"])
HIPS = (J["HipLeft"], J["HipRight"])
_LEFT = np.array([i for i, n in enumerate(J) if "Left" in n])
_RIGHT = MIRROR[_LEFT]

# Published thresholds (paper §3.1, found by the authors on 50 people), metres.
PAPER_SHOULDER_THRESHOLDS = (0.35, 0.25)
PAPER_HIP_THRESHOLDS = (0.17, 0.05)


@dataclass(frozen=True)
class TurningSettings:
    """Settings of one performer's turning filter. Lengths in metres, angles in degrees.

    ``shoulder_thresholds`` / ``hip_thresholds``: ``(d_max, d_min)`` of Eq. 4,
    the published values until calibrated. ``weights``: ``(λ_s, λ_h, λ_f)``
    while the face is usable, ``weights_without_face`` past ``face_cutoff_deg``
    (tested on the previous frame's Φ) or without face data.

    Vibration compensation (``L_loss``): a segment is *still* once the signal
    stayed within ``still_band`` (peak to peak) for ``still_window`` frames; it
    ends when the signal leaves the segment's start value by more than
    ``move_threshold``. While still, the compensation moves linearly toward
    ``L_start − L_now`` over ``d_s`` frames (default 10 ≈ 0.33 s at 30 fps);
    while moving it fades out over ``d_s`` frames. The bands are metres for
    widths (paper variants) and degrees for the robust variant's angle.

    Region (Algorithm 1): the front/back region flips only when the sensor's
    shoulder depth order flips (``|Δdepth| > depth_hysteresis`` of the other
    sign than the last confident one) while the shoulder line itself is
    at least ``side_on_deg`` from facing (35°: with the sensor's depth
    collapse near side-on, a swap can show as a line only ~40° from facing),
    so a torso that twists through facing never flips it (its depth order
    becomes confident ~10° from facing). The robust variant instead flips
    when, between frames at most ``swap_gap_s`` apart, the left/right pairs
    (at least ``swap_min_pairs``) are explained by trading places with a
    squared-distance cost below ``swap_cost_ratio`` of keeping them and at
    least ``swap_min_evidence_m2`` lower; the feet outvote a region they
    disagree with (decisive frames only, ``|score| >= feet_decisive``, lines
    whose unit vector is at least ``feet_min_across`` across the image; an
    exponential vote over ``feet_vote_frames`` frames past 0.8). Start-up:
    until a frame where such a line agrees with the feet by at least
    ``feet_initial_decisive`` (which commits the region), the region
    provisionally follows each frame's cues: those lines and the
    tracked/inferred pattern (at least ``occlusion_min_pairs`` left/right
    pairs with one joint inferred: the inferred side is the far side). A line's
    depth sign is trusted only when its depth span exceeds
    ``depth_trust_m``; otherwise the sign nearer the previous estimate is
    kept, and a pelvis more than ``max_twist_deg`` from the chest takes its
    depth-mirrored reading when that is nearer. ``swaps``: whether the source reports left/right swapped
    with its back to the sensor (Kinect: yes; BVH, Vicon, simulator truth: no).

    Until calibrated, the robust variant's frontal widths are the
    ``frontal_length_percentile`` percentile of the lines' horizontal lengths
    over recent tracked, near-facing frames (a high percentile: a hidden
    joint's depth collapse only ever shortens a line), but never below
    ``frontal_floor`` times the published ``d_max`` (0.75: the low end of the
    facing widths measured on real takes, docs/DESIGN.md#turning-filter, 0.27/0.35 and 0.14/0.17).

    Calibration: frontal widths from the first ``calibration_seconds`` in which
    the raw shoulder line is within ``facing_tolerance_deg`` of facing (or of
    back-facing: both show the full width). ``frontal_widths``: ``(shoulders,
    hips)`` metres measured beforehand (a T-pose calibration); when given, the
    filter starts calibrated with them and does not re-measure online.

    Direction: Algorithm 1's ε keeps its previous value while the shoulders'
    depth difference is within ``direction_deadband_m`` (sensor noise while
    facing must not flip the sign of Φ).

    Robust variant only: ``inferred_weight`` is the say of a line with an
    inferred joint; ``depth_trust_m`` the depth span below which a line's
    depth sign is doubted (the feet, with ``feet_margin_deg`` of preference
    held ``mirror_persist_frames`` frames for a big jump, or continuity then
    decide); a reading the feet choose that is more than ``mirror_jump_deg``
    farther from the constant-angular-velocity prediction (the last step,
    clipped to ``max_predict_step_deg`` per frame) than the other reading must
    be chosen ``mirror_persist_frames`` frames running; without a decisive
    foot vote the reading nearer the prediction wins (with feet in view, only
    when nearer by ``continuity_margin_deg``); ``max_twist_deg`` the largest chest−pelvis twist believed;
    ``chest_share`` the shoulders' say in the root (0: the root is the pelvis,
    best on the benchmark) while the twist stays within ``twist_band_deg`` of
    its slow estimate (updated at ``twist_rate`` per frame);
    ``feet_initial_decisive`` how clear the feet must be to set the region
    on the first frames; a jump of more than ``max_step_deg`` in one frame
    (no body turns that fast) is held back unless it lasts
    ``jump_persist_frames`` frames.
    """

    variant: str = "robust"
    shoulder_thresholds: tuple[float, float] = PAPER_SHOULDER_THRESHOLDS
    hip_thresholds: tuple[float, float] = PAPER_HIP_THRESHOLDS
    weights: tuple[float, float, float] = (0.6, 0.3, 0.1)
    weights_without_face: tuple[float, float, float] = (0.6, 0.4, 0.0)
    face_cutoff_deg: float = 60.0
    vibration_compensation: bool = True
    d_s: int = 10
    still_window: int = 8
    still_band_m: float = 0.02
    move_threshold_m: float = 0.03
    still_band_deg: float = 4.0
    move_threshold_deg: float = 6.0
    side_on_deg: float = 35.0
    depth_hysteresis_m: float = 0.05
    direction_deadband_m: float = 0.02
    swaps: bool = True
    calibrate: bool = True
    calibration_seconds: float = 1.0
    frontal_widths: tuple[float, float] | None = None
    facing_tolerance_deg: float = 20.0
    inferred_weight: float = 0.25
    twist_band_deg: tuple[float, float] = (10.0, 25.0)
    twist_rate: float = 0.05
    chest_share: float = 0.0
    # 0.6: about the geometric middle of the gap between the largest traded/kept ratio at a simulated
    # label swap (0.37) and the smallest without one (1.13), tuning seeds 1-10, cameras 0-180°.
    swap_cost_ratio: float = 0.6
    swap_min_evidence_m2: float = 0.02
    swap_min_pairs: int = 4
    swap_gap_s: float = 0.25
    depth_trust_m: float = 0.08
    max_twist_deg: float = 60.0
    feet_margin_deg: float = 40.0
    min_line_m: float = 0.03
    feet_decisive: float = 0.5
    feet_vote_frames: int = 6
    feet_min_across: float = 0.5
    feet_initial_decisive: float = 0.85
    mirror_persist_frames: int = 6
    mirror_jump_deg: float = 30.0
    occlusion_min_pairs: int = 3
    continuity_margin_deg: float = 120.0
    frontal_length_percentile: float = 90.0
    frontal_floor: float = 0.75
    max_predict_step_deg: float = 30.0
    max_step_deg: float = 90.0
    jump_persist_frames: int = 3

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ConfigError(f"turning filter variant {self.variant!r} unknown; use one of {', '.join(VARIANTS)}")
        for name in ("shoulder_thresholds", "hip_thresholds"):
            d_max, d_min = getattr(self, name)
            if not (np.isfinite(d_max) and np.isfinite(d_min) and d_max > d_min >= 0.0):
                raise ConfigError(f"turning filter {name} = {(d_max, d_min)}: need d_max > d_min >= 0 (metres)")
        for name in ("weights", "weights_without_face"):
            w = getattr(self, name)
            if len(w) != 3 or min(w) < 0 or not math.isclose(sum(w), 1.0, abs_tol=1e-6):
                raise ConfigError(f"turning filter {name} = {w}: need three weights >= 0 summing to 1")
        if self.frontal_widths is not None and not (
                len(self.frontal_widths) == 2 and all(np.isfinite(w) and w > 0.0 for w in self.frontal_widths)):
            raise ConfigError(f"turning filter frontal_widths = {self.frontal_widths}: need (shoulders, hips) > 0 "
                              "metres; calibrate again in a T-pose facing the sensor")
        if self.d_s < 1 or self.still_window < 2:
            raise ConfigError(f"turning filter d_s = {self.d_s}, still_window = {self.still_window}: need d_s >= 1, window >= 2")


@dataclass
class TurnResult:
    """One frame's turning estimate (degrees, unwrapped, docs/DESIGN.md#yaw convention).

    ``yaw_deg``: filtered root (pelvis) yaw; ``chest_yaw_deg``: chest yaw (the
    spine twists by ``chest − yaw``); ``raw_yaw_deg``: the hip line's own
    angle on the sensor's labels (what "only retarget" sees);
    ``region``: +1 front, −1 back; ``phi_deg``: unsigned turning angle Φ
    (0 facing, 90 side-on); ``calibrated``: frontal widths are the performer's;
    ``held``: this frame had no usable shoulders and hips, so the last estimate is repeated;
    ``estimated``: False until the filter has seen its first usable body (the angles are then
    0 placeholders, not estimates: scoring starts at the first estimated frame).
    """

    yaw_deg: float
    chest_yaw_deg: float
    raw_yaw_deg: float
    region: int
    phi_deg: float
    calibrated: bool
    pelvis_yaw_deg: float = 0.0
    raw_chest_yaw_deg: float = 0.0
    held: bool = False
    estimated: bool = True


class StillCompensator:
    """Causal form of the paper's vibration compensation ``L_loss`` (Eq. 3) on one scalar signal.

    ``update(value) -> value + L_loss``. See :class:`TurningSettings` for the
    still/moving rule; ``circular=True`` treats the signal as degrees.
    """

    def __init__(self, d_s: int, window: int, band: float, move_threshold: float, *, circular: bool = False):
        self.d_s, self.band, self.move_threshold, self.circular = d_s, band, move_threshold, circular
        self.recent: deque[float] = deque(maxlen=window)
        self.reset()

    def reset(self) -> None:
        self.recent.clear()
        self.still = False
        self.start = 0.0
        self.frames = 0
        self.loss = 0.0
        self.loss_at_move = 0.0

    def _diff(self, a: float, b: float) -> float:
        d = a - b
        return wrap_deg(d) if self.circular else d

    def update(self, value: float) -> float:
        if self.recent and self.circular:  # keep the window unwrapped around its newest value
            value = self.recent[-1] + self._diff(value, self.recent[-1])
        self.recent.append(value)
        if self.still and abs(self._diff(value, self.start)) > self.move_threshold:
            self.still, self.frames, self.loss_at_move = False, 0, self.loss
        elif not self.still and len(self.recent) == self.recent.maxlen \
                and max(self.recent) - min(self.recent) <= self.band:  # np.ptp, without a deque → array per frame
            self.still, self.frames = True, 0
            self.start = float(np.mean(self.recent))
        self.frames += 1
        if self.still:
            target = self._diff(self.start, value)
            # Move from the loss we had toward the full compensation, reaching it after d_s frames.
            remaining = max(self.d_s - self.frames + 1, 1)
            self.loss += (target - self.loss) / remaining
        else:
            self.loss = self.loss_at_move * max(0.0, 1.0 - self.frames / self.d_s)
        return value + self.loss


def width_angle(width: float, d_max: float, d_min: float) -> float:
    """Corrected Eq. 4: ``(π/2)·clip((d_max − L)/(d_max − d_min), 0, 1)`` in radians (0 facing, π/2 side-on)."""
    return 0.5 * math.pi * min(max((d_max - width) / (d_max - d_min), 0.0), 1.0)


def arccos_angle(width: float, frontal: float) -> float:
    """``arccos(L / L_front)`` in radians: the geometric angle of a segment of frontal length ``L_front``."""
    return math.acos(min(max(width / frontal, 0.0), 1.0))


def image_width(positions: np.ndarray, pair: tuple[int, int]) -> float:
    """Distance (m) between two joints projected on the image plane (world X–Z)."""
    d = positions[pair[0]] - positions[pair[1]]
    return math.hypot(d[0], d[2])


def line_yaw(positions: np.ndarray, pair: tuple[int, int]) -> float:
    """Yaw (degrees) of the body whose left−right vector is this pair's: ``atan2(Δy, Δx)`` (``line_yaw_deg`` of one
    line, on Python floats: math's atan2 and degrees give numpy's bits)."""
    (ax, ay, _), (bx, by, _) = positions[pair[0]].tolist(), positions[pair[1]].tolist()
    return math.degrees(math.atan2(ay - by, ax - bx))


def otsu_two_thresholds(values: np.ndarray, *, bins: int = 64) -> tuple[float, float]:
    """Two thresholds ``(t_low, t_high)`` splitting ``values`` into three classes (Eq. 2, multi-level Otsu).

    The pair maximising the between-class variance ``Σ w_k (μ_k − μ)²`` over a
    ``bins``-bin histogram; thresholds sit at bin edges.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size < 3 or np.ptp(v) <= 0:
        raise ConfigError("threshold calibration needs a recorded turn: the width curve is empty or flat")
    hist, edges = np.histogram(v, bins=bins)
    p = hist / hist.sum()
    centres = 0.5 * (edges[:-1] + edges[1:])
    cw = np.concatenate([[0.0], np.cumsum(p)])  # cw[i] = weight of bins < i
    cm = np.concatenate([[0.0], np.cumsum(p * centres)])
    mu = cm[-1]
    best, best_pair = -1.0, (1, 2)
    for a in range(1, bins - 1):
        for b in range(a + 1, bins):
            w = (cw[a], cw[b] - cw[a], 1.0 - cw[b])
            m = (cm[a], cm[b] - cm[a], mu - cm[b])
            if min(w) <= 0:
                continue
            score = sum(m[k] ** 2 / w[k] for k in range(3)) - mu * mu
            if score > best:
                best, best_pair = score, (a, b)
    return float(edges[best_pair[0]]), float(edges[best_pair[1]])


def percentile_linear(values, q: float) -> float:
    """``float(np.percentile(values, q))`` of a few finite numbers, bit for bit, without its array machinery
    (once per frame it cost more than the turning rules it feeds): the order statistics either side of
    ``(n − 1)·q/100`` interpolated as numpy does (``a + (b − a)·γ``, from above ``b − (b − a)·(1 − γ)`` when
    ``γ ≥ ½``)."""
    ordered = sorted(values)
    n = len(ordered)
    at = (n - 1) * (q / 100.0)
    if at >= n - 1:
        return float(ordered[-1])
    below = math.floor(at)
    gamma = at - below
    a, b = ordered[below], ordered[below + 1]
    diff = b - a
    return float(b - diff * (1.0 - gamma) if gamma >= 0.5 else a + diff * gamma)


def _trades(kept: float, traded: float, s: "TurningSettings"):
    """The pair-trade rule on the squared distances of keeping the labels and of trading them (``RobustVariant``)."""
    return (traded < s.swap_cost_ratio * kept) & (kept - traded > s.swap_min_evidence_m2)


def pair_trades(times: np.ndarray, positions: np.ndarray, states: np.ndarray, s: "TurningSettings") -> list:
    """Per frame of a take (sensor labels) whether its left/right pairs traded places since the last frame with a
    body, by the robust region rule (``RobustVariant._region_swaps``): True, False, or None where the sums come
    within 1e-9 of a threshold (numpy adds a frame's few pairs in another order than all frames' at once;
    the frame is then tested on its own) and before the take's first body (the filter's last one decides)."""
    ok = np.isfinite(positions).all(-1) & (states > 0)
    pairs = ok[:, _LEFT] & ok[:, _RIGHT]
    frames = np.arange(len(times))
    last = np.maximum.accumulate(np.where(ok.any(-1), frames, -1))
    prev = np.r_[-1, last[:-1]]  # the last frame with a body before each
    before = np.maximum(prev, 0)
    both = pairs & pairs[before]
    tested = (prev >= 0) & (times - times[before] <= s.swap_gap_s) & (np.count_nonzero(both, axis=-1) >= s.swap_min_pairs)
    L, R = positions[:, _LEFT], positions[:, _RIGHT]
    with np.errstate(invalid="ignore"):
        def cost(a, b):
            return np.where(both, ((a - b) ** 2).sum(-1), 0.0).sum(-1)
        kept = cost(L, L[before]) + cost(R, R[before])
        traded = cost(L, R[before]) + cost(R, L[before])
        scale = 1e-9 * (kept + traded + s.swap_min_evidence_m2)
        clear = (np.abs(traded - s.swap_cost_ratio * kept) > scale) & (np.abs(kept - traded - s.swap_min_evidence_m2) > scale)
        answer = _trades(kept, traded, s) & tested
    return [None if p < 0 or (k and not c) else bool(a)
            for a, c, k, p in zip(answer.tolist(), clear.tolist(), tested.tolist(), prev.tolist())]


def _fold(deg: float) -> float:
    """Unsigned angle from facing, folded onto [0, 90]: 0 facing or back, 90 side-on."""
    a = abs(wrap_deg(deg))
    return 180.0 - a if a > 90.0 else a


def _confidence(states: np.ndarray, pair: tuple[int, int], inferred_weight: float) -> float:
    s = min(int(states[pair[0]]), int(states[pair[1]]))
    return 1.0 if s >= TRACKED else (inferred_weight if s == INFERRED else 0.0)


def _joint_ok(positions: np.ndarray, states: np.ndarray) -> list[bool]:
    """Per joint of one frame: reported (state > 0) with finite coordinates (what ``_usable`` asks of a pair)."""
    return ((states > 0) & np.isfinite(positions).all(axis=1)).tolist()


def _usable(ok: list[bool], pair: tuple[int, int]) -> bool:
    """Both joints of ``pair`` usable, by the frame's ``_joint_ok`` (worked out once a frame, asked ten times)."""
    return ok[pair[0]] and ok[pair[1]]


_FEET = ((J["AnkleLeft"], J["FootLeft"]), (J["AnkleRight"], J["FootRight"]))
_MIRRORED_HIPS = (int(MIRROR[HIPS[0]]), int(MIRROR[HIPS[1]]))
_MIRRORED_SHOULDERS = (int(MIRROR[SHOULDERS[0]]), int(MIRROR[SHOULDERS[1]]))


def _feet_forward(p: np.ndarray, ok: list[bool]) -> np.ndarray | None:
    """Unit facing direction (XY) from the ankle→foot vectors, or None when the feet are not usable."""
    x = y = 0.0  # Python floats: per frame, two numpy temporaries per foot cost more than the sums
    for ankle, foot in _FEET:
        if _usable(ok, (ankle, foot)):
            x += float(p[foot, 0] - p[ankle, 0])
            y += float(p[foot, 1] - p[ankle, 1])
    n = math.hypot(x, y)
    return None if n < 0.04 else np.array([x / n, y / n])


def _occlusion_score(states: np.ndarray, left: np.ndarray, min_pairs: int) -> float | None:
    """The tracked/inferred pattern as a label cue: ``+1`` labels as expected, ``−1`` swapped, None without evidence.

    A sensor infers the joints it cannot see, which are on the far side of a body turned away from
    facing. ``left (2,)`` is the body's left (from the feet) in world XY; its Y component (depth,
    the camera looks along +Y) says how far the true left side is. Every left/right pair with one
    joint tracked and its twin inferred votes: its sensor-labelled inferred side should be the far
    side. The vote is weighted by ``left[1]`` (0 while facing: then both sides are seen). Fewer
    than ``min_pairs`` such pairs are no evidence (a sensor also infers the odd joint at random).
    """
    asym = [(l, r) for l, r in zip(_LEFT, _RIGHT) if {int(states[l]), int(states[r])} == {INFERRED, TRACKED}]
    if len(asym) < min_pairs or abs(left[1]) < 0.5:
        return None
    return float(np.mean([(1.0 if states[l] == INFERRED else -1.0) * left[1] for l, _ in asym]))


def check_body(positions, states) -> tuple[np.ndarray, np.ndarray]:
    """Validate one canonical body: ``positions (25, 3)`` float, ``states (25,)`` int8."""
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (NUM_JOINTS, 3):
        raise ConfigError(f"turning filter: expected positions (25, 3) on the canonical body, got {p.shape}")
    if states is None:
        s = np.where(np.isfinite(p).all(axis=1), TRACKED, 0).astype(np.int8)
    else:
        s = np.asarray(states, dtype=np.int8)
        if s.shape != (NUM_JOINTS,):
            raise ConfigError(f"turning filter: expected states (25,), got {s.shape}")
    return p, s


@dataclass
class _Calibration:
    frontal_shoulders: float | None = None
    frontal_hips: float | None = None
    shoulder_thresholds: tuple[float, float] | None = None
    hip_thresholds: tuple[float, float] | None = None
    samples: list = field(default_factory=list)
    first_t: float | None = None


class TurningFilter:
    """One performer's turning filter; see the module docstring for the order of calls.

    >>> f = TurningFilter(TurningSettings(variant="paper"))
    """

    def __init__(self, settings: TurningSettings | None = None):
        self.settings = settings or TurningSettings()
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget everything (region, calibration gathered online, compensation, last output)."""
        s = self.settings
        self.variant = STRATEGIES[s.variant]
        self.region = 1
        self._depth_sign = 0  # last confident sign of the sensor-labelled shoulder depth order
        self._last_body = None  # robust: (positions, usable left/right pairs) of the last frame with a body, sensor labels
        self._last_body_t = None
        self._feet_disagree = 0.0
        self._feet_seen = False
        self._mirror_votes: dict = {}
        self._jumps: dict = {}
        self._lengths = {SHOULDERS: deque(maxlen=90), HIPS: deque(maxlen=90)}
        self._lengths_added = {SHOULDERS: 0, HIPS: 0}  # appends so far: ``frontal_widths``' percentile is
        self._percentile_of: dict = {}  # computed once per change of ``_lengths`` (pair: (appends, value))
        self._twist = None  # robust: slow estimate of chest − pelvis yaw (degrees)
        self._phi_prev = 0.0
        self._eps = 1
        self._relabelled_since_update = False
        self._last: TurnResult | None = None
        self._before_last: TurnResult | None = None
        self._cal = _Calibration()
        self._calibrated_fixed = False
        if s.frontal_widths is not None:  # measured beforehand (T-pose): calibrated from the first frame
            self._cal.frontal_shoulders, self._cal.frontal_hips = (float(w) for w in s.frontal_widths)
            self._calibrated_fixed = True
        self._comp_s = StillCompensator(s.d_s, s.still_window, s.still_band_m, s.move_threshold_m)
        self._comp_h = StillCompensator(s.d_s, s.still_window, s.still_band_m, s.move_threshold_m)
        self._comp_chest = StillCompensator(s.d_s, s.still_window, s.still_band_deg, s.move_threshold_deg, circular=True)
        self._comp_pelvis = StillCompensator(s.d_s, s.still_window, s.still_band_deg, s.move_threshold_deg, circular=True)

    @property
    def calibrated(self) -> bool:
        return self._cal.frontal_shoulders is not None or self._cal.shoulder_thresholds is not None

    def thresholds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((d_max, d_min) shoulders, (d_max, d_min) hips)`` in use now (metres)."""
        s, c = self.settings, self._cal
        if not self.variant.calibrates or not s.calibrate:
            return s.shoulder_thresholds, s.hip_thresholds
        out = []
        for thr, frontal, published in ((c.shoulder_thresholds, c.frontal_shoulders, s.shoulder_thresholds),
                                        (c.hip_thresholds, c.frontal_hips, s.hip_thresholds)):
            if thr is not None:
                out.append(thr)
            elif frontal is not None:
                out.append((frontal, frontal * published[1] / published[0]))
            else:
                out.append(published)
        return out[0], out[1]

    def frontal_widths(self) -> tuple[float, float]:
        """``(shoulders, hips)`` frontal widths (m): calibrated; else, for the robust variant, the
        ``frontal_length_percentile`` percentile of the line's horizontal length over recent frames
        where it was tracked and within 30° of facing or back-facing (a length does not depend on
        yaw, and depth collapse only shortens it), at least ``frontal_floor`` × the published
        ``d_max``; else the published ``d_max``."""
        s, c = self.settings, self._cal
        out = []
        for cal, pair, published in ((c.frontal_shoulders, SHOULDERS, s.shoulder_thresholds[0]),
                                     (c.frontal_hips, HIPS, s.hip_thresholds[0])):
            seen = self._lengths[pair]
            if cal is not None:
                out.append(cal)
            elif self.variant.provisional_frontal and len(seen) >= 5:
                added, value = self._percentile_of.get(pair, (None, None))
                if added != self._lengths_added[pair]:
                    value = percentile_linear(seen, s.frontal_length_percentile)
                    self._percentile_of[pair] = (self._lengths_added[pair], value)
                out.append(max(value, s.frontal_floor * published))
            else:
                out.append(published)
        return out[0], out[1]

    # ----------------------------------------------------------- calibration
    def calibrate_from(self, times, positions, states=None, *, turn: bool | None = None) -> dict:
        """Calibrate from recorded frames of this performer (relabelled or not: widths do not care).

        ``times (F,)`` s, ``positions (F, 25, 3)``, ``states (F, 25)``. The
        frontal widths come from the frames facing the sensor; when the frames
        hold a turn (``turn=None``: the shoulder width spans more than half its
        frontal value) the thresholds ``(d_max, d_min)`` come from the
        two-threshold Otsu of each width curve. Returns what was calibrated.
        """
        t = np.asarray(times, dtype=np.float64)
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3) or len(t) != len(p):
            raise ConfigError(f"calibrate_from: expected times (F,) and positions (F, 25, 3); got {t.shape}, {p.shape}")
        st = np.full(p.shape[:2], TRACKED, np.int8) if states is None else np.asarray(states, np.int8)
        ws, wh, facing = [], [], []
        for i in range(len(p)):
            ok = _joint_ok(p[i], st[i])
            if not (_usable(ok, SHOULDERS) and _usable(ok, HIPS)):
                continue
            ws.append(image_width(p[i], SHOULDERS))
            wh.append(image_width(p[i], HIPS))
            facing.append(abs(wrap_deg(line_yaw(p[i], SHOULDERS))) <= self.settings.facing_tolerance_deg)
        if not ws:
            raise ConfigError("calibrate_from: no frame has both shoulders and both hips tracked")
        ws, wh, facing = np.array(ws), np.array(wh), np.array(facing)
        out: dict = {}
        if facing.sum() >= 3:
            self._cal.frontal_shoulders = float(np.median(ws[facing]))
            self._cal.frontal_hips = float(np.median(wh[facing]))
            out.update(frontal_shoulders=self._cal.frontal_shoulders, frontal_hips=self._cal.frontal_hips)
        if turn is None:
            turn = np.ptp(ws) > 0.5 * np.percentile(ws, 95)
        if turn:
            lo, hi = otsu_two_thresholds(ws)
            self._cal.shoulder_thresholds = (hi, lo)
            lo, hi = otsu_two_thresholds(wh)
            self._cal.hip_thresholds = (hi, lo)
            out.update(shoulder_thresholds=self._cal.shoulder_thresholds, hip_thresholds=self._cal.hip_thresholds)
        if not out:
            raise ConfigError("calibrate_from: no facing frames and no turn in the frames given; record a facing second or a turn")
        self._calibrated_fixed = True
        return out

    def _calibrate_online(self, t: float, p: np.ndarray, st: np.ndarray, ok: list[bool]) -> None:
        s, c = self.settings, self._cal
        if self._calibrated_fixed or not s.calibrate or not self.variant.calibrates or c.frontal_shoulders is not None:
            return
        if not (_usable(ok, SHOULDERS) and _usable(ok, HIPS)) or min(st[list(SHOULDERS + HIPS)]) < TRACKED:
            return
        if _fold(line_yaw(p, SHOULDERS)) > s.facing_tolerance_deg:  # facing or back-facing: both show the full width
            return
        if c.first_t is None:
            c.first_t = t
        c.samples.append((image_width(p, SHOULDERS), image_width(p, HIPS)))
        if t - c.first_t >= s.calibration_seconds and len(c.samples) >= 5:
            arr = np.array(c.samples)
            c.frontal_shoulders, c.frontal_hips = (float(v) for v in np.median(arr, axis=0))

    # --------------------------------------------------------------- relabel
    def relabel(self, t: float, positions, states=None) -> tuple[np.ndarray, np.ndarray]:
        """Update the front/back region from the sensor's labels and return the body with true labels.

        ``positions (25, 3)`` world metres as the sensor labelled them,
        ``states (25,)``. While in the back region of a source that swaps,
        left and right labels are exchanged (positions are kept, only names
        change). Call before any smoothing.
        """
        p, st = check_body(positions, states)
        return self._relabel(t, p, st)

    def relabel_take(self, times, positions, states):
        """``relabel`` over a whole take ``times (F,)``, ``positions (F, 25, 3)``, ``states (F, 25)`` int8, one
        frame per ``next()`` (so that each frame's ``update`` can follow it): the same bodies as ``relabel``
        frame after frame, the robust variant's pair-trade test worked out for every frame at once
        (``pair_trades``)."""
        t = np.asarray(times, dtype=np.float64)
        p = np.asarray(positions, dtype=np.float64)
        st = np.asarray(states, dtype=np.int8)
        if p.shape != (len(t), NUM_JOINTS, 3) or st.shape != (len(t), NUM_JOINTS):
            raise ConfigError(f"relabel_take: expected times (F,), positions (F, 25, 3), states (F, 25); got "
                              f"{t.shape}, {p.shape}, {st.shape}")
        trades = pair_trades(t, p, st, self.settings) if self.variant.name == "robust" and self.settings.swaps \
            else [None] * len(t)
        for i in range(len(t)):
            yield self._relabel(t[i], p[i], st[i], trades[i])

    def _relabel(self, t: float, p: np.ndarray, st: np.ndarray, trade: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``relabel`` of a checked body; ``trade``: ``pair_trades``' answer for this frame (None: test it here)."""
        self.variant.region(self, t, p, st, trade)
        self._relabelled_since_update = True
        if self.settings.swaps and self.region < 0:
            return p[MIRROR], st[MIRROR]  # indexing copies
        return p.copy(), st.copy()

    def _region_algorithm1(self, p: np.ndarray, st: np.ndarray) -> None:
        """Algorithm 1's region: flip on a confident change of the sensor's shoulder depth order near side-on."""
        s = self.settings
        if not _usable(_joint_ok(p, st), SHOULDERS):
            return
        d = p[SHOULDERS[0]] - p[SHOULDERS[1]]
        # Near side-on, measured on the line itself: a turn that passes through facing changes the
        # depth order with the line nearly across the image, a sensor's label swap with it nearly in depth.
        side_on = _fold(math.degrees(math.atan2(d[1], d[0]))) >= s.side_on_deg
        # Swapping sensors flip the depth order when they swap labels; true labels flip the across order.
        signal = d[1] if s.swaps else d[0] * self.region
        if abs(signal) <= s.depth_hysteresis_m:
            return
        sign = 1 if signal > 0 else -1
        if s.swaps:
            if self._depth_sign and sign != self._depth_sign and side_on:
                self.region = -self.region
            self._depth_sign = sign
        elif sign < 0 and side_on:
            self.region = -self.region

    # ---------------------------------------------------------------- update
    def update(self, t: float, positions, states=None, face_yaw_deg: float | None = None) -> TurnResult:
        """This frame's yaw from the relabelled body (``relabel`` output, smoothed or not).

        ``positions (25, 3)`` world metres with true labels, ``states (25,)``,
        ``face_yaw_deg`` the face tracker's yaw (degrees) or None. When
        ``relabel`` was not called since the last update, it is called here
        (the body is then taken as the sensor labelled it). Frames without
        usable shoulders hold the previous result (``held=True``).
        """
        if not self._relabelled_since_update:
            positions, states = self.relabel(t, positions, states)
        self._relabelled_since_update = False
        p, st = check_body(positions, states)
        ok = _joint_ok(p, st)
        if not (_usable(ok, SHOULDERS) and _usable(ok, HIPS)):
            if self._last is None:
                return TurnResult(0.0, 0.0, 0.0, self.region, 0.0, self.calibrated, 0.0, 0.0, held=True,
                                  estimated=False)
            return replace(self._last, held=True, region=self.region)
        self._calibrate_online(t, p, st, ok)
        res = self.variant.estimate(self, p, st, face_yaw_deg, ok)
        swapped = self._swapped()  # the sensor's labels: the pairs' mirror rows
        res.raw_yaw_deg = self._unwrap("raw_yaw_deg", line_yaw(p, _MIRRORED_HIPS if swapped else HIPS))
        res.raw_chest_yaw_deg = self._unwrap("raw_chest_yaw_deg",
                                             line_yaw(p, _MIRRORED_SHOULDERS if swapped else SHOULDERS))
        self._before_last, self._last = self._last, res
        return res

    def _swapped(self) -> bool:
        return self.settings.swaps and self.region < 0

    def _unwrap(self, name: str, deg: float) -> float:
        """``deg`` moved by whole turns to be nearest this result's previous value (continuous over turns)."""
        prev = None if self._last is None else getattr(self._last, name)
        return deg if prev is None else prev + wrap_deg(deg - prev)


# ---------------------------------------------------------------- the variants, one strategy each


class PaperVariant:
    """``"paper"``: the paper as printed (corrected Eq. 4, Eq. 1, Algorithm 1), published thresholds.

    A strategy holds no state: the filter ``f`` it is handed keeps the region,
    the compensators and the last results, so every variant reads the same
    state and only what it computes differs.
    """

    name = "paper"
    calibrates = False  # never calibrated: the published thresholds only
    provisional_frontal = False  # frontal widths before calibration: the published d_max

    def region(self, f, t: float, p: np.ndarray, st: np.ndarray, trade: bool | None = None) -> None:
        f._region_algorithm1(p, st)

    def _direction(self, f, p: np.ndarray) -> int:
        """Algorithm 1's ε on true labels: +1 when the left shoulder is deeper (turning left)."""
        dy = p[SHOULDERS[0], 1] - p[SHOULDERS[1], 1]
        band = f.settings.direction_deadband_m  # sensor noise must not flip ε while facing
        if dy > band:
            f._eps = 1
        elif dy < -band:
            f._eps = -1
        return f._eps

    def _signed(self, f, phi_deg: float, eps: int) -> float:
        return eps * phi_deg if f.region > 0 else eps * (180.0 - phi_deg)

    def estimate(self, f, p: np.ndarray, st: np.ndarray, face_yaw_deg: float | None = None,
                 ok: list[bool] | None = None) -> TurnResult:
        """Eq. 1 over the widths' angles (corrected Eq. 4), signed by Algorithm 1's direction and region."""
        s = f.settings
        (s_max, s_min), (h_max, h_min) = f.thresholds()
        ls, lh = image_width(p, SHOULDERS), image_width(p, HIPS)
        if s.vibration_compensation:
            ls, lh = f._comp_s.update(ls), f._comp_h.update(lh)
        e_s = math.degrees(width_angle(ls, s_max, s_min))
        e_h = math.degrees(width_angle(lh, h_max, h_min))
        use_face = face_yaw_deg is not None and np.isfinite(face_yaw_deg) and f._phi_prev <= s.face_cutoff_deg
        lam_s, lam_h, lam_f = s.weights if use_face else s.weights_without_face
        e_f = abs(float(face_yaw_deg)) if use_face else 0.0
        phi = lam_s * e_s + lam_h * e_h + lam_f * e_f
        f._phi_prev = phi
        eps = self._direction(f, p)
        return TurnResult(
            yaw_deg=f._unwrap("yaw_deg", self._signed(f, phi, eps)),
            chest_yaw_deg=f._unwrap("chest_yaw_deg", self._signed(f, e_s, eps)),
            raw_yaw_deg=0.0, region=f.region, phi_deg=phi, calibrated=f.calibrated,
            pelvis_yaw_deg=f._unwrap("pelvis_yaw_deg", self._signed(f, e_h, eps)),
        )


class PaperCalibratedVariant(PaperVariant):
    """``"paper_calibrated"``: the paper's estimate with ``d_max``/``d_min`` from this performer."""

    name = "paper_calibrated"
    calibrates = True


class RobustVariant:
    """``"robust"`` (ours, the default): the lines' own angles, label swaps as pair trades, the feet's vote."""

    name = "robust"
    calibrates = True
    provisional_frontal = True  # until calibrated, frontal widths from recent line lengths

    def region(self, f, t: float, p: np.ndarray, st: np.ndarray, trade: bool | None = None) -> None:
        if f.settings.swaps:
            self._region_swaps(f, t, p, st, trade)
        else:
            f._region_algorithm1(p, st)

    def _observe_lengths(self, f, p: np.ndarray, st: np.ndarray) -> None:
        for pair in (SHOULDERS, HIPS):
            a, b = p[pair[0]].tolist(), p[pair[1]].tolist()
            if _confidence(st, pair, 0.0) >= 1.0 and all(map(math.isfinite, a + b)):
                dx, dy = a[0] - b[0], a[1] - b[1]
                if _fold(math.degrees(math.atan2(dy, dx))) < 30.0:
                    f._lengths[pair].append(math.hypot(dx, dy))
                    f._lengths_added[pair] += 1

    def _region_swaps(self, f, t: float, p: np.ndarray, st: np.ndarray, trade: bool | None = None) -> None:
        """Our region rule: a sensor's label swap shows as every left/right pair of joints trading
        places between consecutive frames, so the swapped assignment explains the new frame much
        better than the kept one; the feet, which point forward whatever their labels, vote slowly
        against a region that disagrees with them (and set it on the first frame they are clear).
        ``trade``: whether the pairs traded places since the last body (``pair_trades``; None: tested here)."""
        s = f.settings
        ok = np.isfinite(p).all(axis=1) & (st > 0)
        ok_list = ok.tolist()
        pairs = ok[_LEFT] & ok[_RIGHT]  # the left/right pairs with both joints usable
        prev = f._last_body
        if trade is None and prev is not None and t - f._last_body_t <= s.swap_gap_s:
            p0, pairs0 = prev
            both = pairs & pairs0
            if np.count_nonzero(both) >= s.swap_min_pairs:
                left, right = _LEFT[both], _RIGHT[both]
                L, R, L0, R0 = p[left], p[right], p0[left], p0[right]
                total = np.add.reduce  # np.sum over every element, without its wrapper
                kept = float(total((L - L0) ** 2, axis=None) + total((R - R0) ** 2, axis=None))
                traded = float(total((L - R0) ** 2, axis=None) + total((R - L0) ** 2, axis=None))
                trade = _trades(kept, traded, s)
        if trade:
            f.region = -f.region
            f._feet_disagree = 0.0
        if any(ok_list):
            f._last_body = (p.copy(), pairs)
            f._last_body_t = t
        forward = _feet_forward(p, ok_list)
        if forward is None:
            return
        left = np.array([-forward[1], forward[0]])  # the feet's forward rotated +90° about Z: the body's left
        line_score = self._feet_line_score(f, p, ok_list, left)
        if not f._feet_seen:
            # Start-up: a performer may start side-on or back-facing, labels already swapped, and no
            # swap has been seen to flip the region from. Until the lines are clearly across the image
            # and agree with the feet (feet_initial_decisive), the region provisionally follows each
            # frame's cues (lines across the image and the tracked/inferred pattern, averaged); the
            # first clear frame commits it, and only then do the slow vote and the pair trades rule.
            cues = [c for c in (line_score, _occlusion_score(st, left, s.occlusion_min_pairs)) if c is not None]
            score = float(np.mean(cues)) if cues else 0.0
            if abs(score) >= s.feet_decisive:
                f.region = -1 if score < 0 else 1
            f._feet_seen = line_score is not None and abs(line_score) >= s.feet_initial_decisive and \
                (line_score < 0) == (f.region < 0)
            return
        if line_score is None or abs(line_score) < s.feet_decisive:
            return
        says_swapped = line_score < 0
        disagree = says_swapped != (f.region < 0)
        rate = 1.0 / max(s.feet_vote_frames, 1)
        f._feet_disagree += rate * ((1.0 if disagree else 0.0) - f._feet_disagree)
        if f._feet_disagree > 0.8:
            f.region = -f.region
            f._feet_disagree = 0.0

    def _feet_line_score(self, f, p: np.ndarray, ok: list[bool], left: np.ndarray) -> float | None:
        """Mean ``cos`` between the sensor-labelled shoulder/hip lines and the feet's left (+1: labels
        as the feet expect, −1: swapped), over lines well across the image; None without one.

        Near side-on the hidden joint's depth is a guess, so the depth component (all that is left of
        the line there) says nothing about the labels: such lines do not vote."""
        s = f.settings
        votes = []
        lx, ly = float(left[0]), float(left[1])
        for pair in (SHOULDERS, HIPS):
            if _usable(ok, pair):
                dx, dy = float(p[pair[0], 0] - p[pair[1], 0]), float(p[pair[0], 1] - p[pair[1], 1])
                n = math.hypot(dx, dy)
                if n >= s.min_line_m and abs(dx) / n >= s.feet_min_across:
                    votes.append(dx / n * lx + dy / n * ly)  # Python floats: per frame, cheaper than numpy
        return sum(votes) / len(votes) if votes else None

    def _line_estimate(self, f, p: np.ndarray, st: np.ndarray, pair, frontal: float, ref: float | None,
                       feet: float | None):
        """``(yaw degrees, weight)`` of one relabelled line, near ``ref`` (the previous estimate) when ambiguous.

        The unsigned angle blends the line's own angle with ``arccos(width / frontal)``: near side-on
        a hidden joint's depth is pulled toward its visible twin (the line reads too frontal) while
        the width keeps shrinking and is at its most precise (arccos is steepest near 0), so the
        width's say grows from none at a width angle of 40° to all of it at 70°, and takes at least
        the say an inferred joint loses. Near facing the line's angle is far less noisy than the width's.
        """
        s = f.settings
        d = (p[pair[0]] - p[pair[1]]).tolist()  # Python floats: per frame
        line = math.degrees(math.atan2(d[1], d[0]))
        conf = _confidence(st, pair, s.inferred_weight)
        wrapped = wrap_deg(line)
        phi_l = 180.0 - abs(wrapped) if abs(wrapped) > 90.0 else abs(wrapped)  # _fold(line)
        phi_w = math.degrees(arccos_angle(math.hypot(d[0], d[2]), frontal))  # image_width
        b = max(min(max((phi_w - 40.0) / 30.0, 0.0), 1.0), 1.0 - conf)
        phi = (1.0 - b) * phi_l + b * phi_w
        front = abs(wrapped) <= 90.0
        yaw = (1.0 if wrapped >= 0 else -1.0) * (phi if front else 180.0 - phi)
        # A hidden joint's depth is a guess, so when the depth span is weak (below depth_trust_m, or
        # below half of what the angle implies) the depth-mirrored reading (−yaw) may be the true one:
        # the feet (pointing forward whatever their labels) decide when they clearly prefer it; without
        # feet, continuity decides near side-on.
        weak = abs(d[1]) < max(s.depth_trust_m, 0.8 * frontal * math.sin(math.radians(phi)))
        if not weak:
            f._mirror_votes[pair] = 0
            return yaw, max(conf, s.inferred_weight)
        # ``ref`` is the constant-angular-velocity prediction of this line's yaw for this frame.
        feet_pref = None if feet is None else abs(wrap_deg(yaw - feet)) - abs(wrap_deg(-yaw - feet))
        if feet_pref is not None and abs(feet_pref) >= s.feet_margin_deg:
            chosen, other = (-yaw, yaw) if feet_pref > 0 else (yaw, -yaw)
            # A reading the feet choose far from the motion's prediction must be chosen a few frames
            # running: a fast spin (a hop) can leave the feet behind for a frame or two, and no body
            # reverses a 400°/s spin within one frame.
            jump = ref is not None and abs(wrap_deg(chosen - ref)) > abs(wrap_deg(other - ref)) + s.mirror_jump_deg
            f._mirror_votes[pair] = f._mirror_votes.get(pair, 0) + 1 if jump else 0
            yaw = chosen if not jump or f._mirror_votes[pair] >= s.mirror_persist_frames else other
        elif ref is not None and max(phi_w, phi_l) >= 60.0 and (abs(d[1]) < s.depth_trust_m or conf < 1.0):
            # The feet cannot tell (absent, or about as far from both readings: a twisting torso
            # over forward-pointing feet): when the depth span is small or rests on an inferred joint
            # (whose depth is a guess), the reading nearer the predicted motion wins; with feet in
            # view only by continuity_margin_deg, i.e. when the line's own depth sign would mean a
            # near-reversal within a frame (on real frontal exercises the sign is the better witness).
            f._mirror_votes[pair] = 0
            margin = s.continuity_margin_deg if feet is not None else 0.0
            if abs(wrap_deg(-yaw - ref)) < abs(wrap_deg(yaw - ref)) - margin:
                yaw = -yaw
        return yaw, max(conf, s.inferred_weight)

    def _predicted(self, f, name: str) -> float | None:
        """This frame's yaw (degrees) of ``name`` by constant angular velocity from the last two
        estimates (the step clipped to ``max_predict_step_deg``); None before the first estimate."""
        if f._last is None:
            return None
        last = getattr(f._last, name)
        before = f._before_last
        if before is None or f.settings.max_predict_step_deg <= 0:
            return last
        step = last - getattr(before, name)
        cap = f.settings.max_predict_step_deg
        return last + min(max(step, -cap), cap)

    def _rate_guard(self, f, name: str, value: float) -> float:
        """Hold the previous estimate through a jump no body can make (over ``max_step_deg`` in one
        frame) unless it persists for ``jump_persist_frames`` frames: then it was a correction."""
        s = f.settings
        prev = None if f._last is None else getattr(f._last, name)
        if prev is not None and abs(value - prev) > s.max_step_deg:
            f._jumps[name] = f._jumps.get(name, 0) + 1
            if f._jumps[name] < s.jump_persist_frames:
                return prev
        f._jumps[name] = 0
        return value

    def estimate(self, f, p: np.ndarray, st: np.ndarray, face_yaw_deg: float | None = None,
                 ok: list[bool] | None = None) -> TurnResult:
        """Pelvis and chest from the relabelled lines' own angles, the root fused from both (module doc)."""
        s = f.settings
        self._observe_lengths(f, p, st)
        fs, fh = f.frontal_widths()
        forward = _feet_forward(p, _joint_ok(p, st) if ok is None else ok)
        feet = None if forward is None else math.degrees(math.atan2(forward[0], -forward[1]))
        chest, w_c = self._line_estimate(f, p, st, SHOULDERS, fs, self._predicted(f, "chest_yaw_deg"), feet)
        pelvis, w_p = self._line_estimate(f, p, st, HIPS, fh, self._predicted(f, "pelvis_yaw_deg"), feet)
        # Anatomy: the pelvis cannot face far from the chest; a hip line past that is read depth-mirrored.
        if abs(wrap_deg(pelvis - chest)) > s.max_twist_deg and abs(wrap_deg(-pelvis - chest)) < abs(wrap_deg(pelvis - chest)):
            pelvis = -pelvis
        if s.vibration_compensation:
            prev_c = chest if f._last is None else f._last.chest_yaw_deg
            prev_p = pelvis if f._last is None else f._last.pelvis_yaw_deg
            chest = f._comp_chest.update(prev_c + wrap_deg(chest - prev_c))
            pelvis = f._comp_pelvis.update(prev_p + wrap_deg(pelvis - prev_p))
        chest = self._rate_guard(f, "chest_yaw_deg", f._unwrap("chest_yaw_deg", chest))
        pelvis = self._rate_guard(f, "pelvis_yaw_deg", f._unwrap("pelvis_yaw_deg", pelvis))
        # Root: the pelvis (docs/DESIGN.md#turning-filter: the root follows the pelvis, the spine twists by chest − root).
        # The shoulder line is wider and steadier, so its frame-to-frame change helps the pelvis as
        # long as the twist stays what it has been lately: fuse the chest minus a slow twist estimate.
        twist_now = wrap_deg(chest - pelvis)
        if f._twist is None or abs(wrap_deg(twist_now - f._twist)) > s.twist_band_deg[1]:
            f._twist = twist_now
        else:
            f._twist += s.twist_rate * wrap_deg(twist_now - f._twist)
        lo, hi = s.twist_band_deg
        agreement = min(max((hi - abs(wrap_deg(twist_now - f._twist))) / (hi - lo), 0.0), 1.0)
        share = s.chest_share * w_c / (s.chest_share * w_c + (1.0 - s.chest_share) * w_p) * agreement
        root = pelvis + share * wrap_deg(chest - f._twist - pelvis)
        root = f._unwrap("yaw_deg", root)
        phi = _fold(root)
        f._phi_prev = phi
        return TurnResult(yaw_deg=root, chest_yaw_deg=chest, raw_yaw_deg=0.0, region=f.region, phi_deg=phi,
                          calibrated=f.calibrated, pelvis_yaw_deg=pelvis)




STRATEGIES = {v.name: v for v in (PaperVariant(), PaperCalibratedVariant(), RobustVariant())}
"""``TurningSettings.variant`` → its strategy."""
assert set(STRATEGIES) == set(VARIANTS)


RUN_FIELDS = ("yaw_deg", "chest_yaw_deg", "pelvis_yaw_deg", "raw_yaw_deg", "raw_chest_yaw_deg", "region", "phi_deg",
              "calibrated", "held", "estimated")


def run_filter(times, positions, states=None, settings: TurningSettings | None = None, *,
               face_yaw_deg=None, calibration_frames=None, smoother=None) -> dict[str, np.ndarray]:
    """Run relabel + update over a whole take of one performer.

    ``times (F,)`` s, ``positions (F, 25, 3)`` world metres as the sensor
    labelled them, ``states (F, 25)``, ``face_yaw_deg (F,)`` or None.
    ``calibration_frames``: optional ``(times, positions, states)`` of a
    recorded turn given to :meth:`TurningFilter.calibrate_from` first.
    ``smoother``: optional object with ``update(t, positions, states)``
    (core.smoothing) applied between relabel and update.
    Returns arrays ``(F,)`` for each of ``RUN_FIELDS`` plus ``positions``
    ``(F, 25, 3)`` and ``states`` with the labels un-swapped.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3) or t.shape != (len(p),):
        raise ConfigError(f"run_filter: expected times (F,) and positions (F, 25, 3); got {t.shape}, {p.shape}")
    st = np.where(np.isfinite(p).all(axis=2), TRACKED, 0).astype(np.int8) if states is None else np.asarray(states, np.int8)
    filt = TurningFilter(settings)
    if calibration_frames is not None:
        filt.calibrate_from(*calibration_frames)
    out = {k: np.zeros(len(t)) for k in RUN_FIELDS}
    relabelled = np.full_like(p, np.nan)
    rel_states = np.zeros_like(st)
    for i in range(len(t)):
        q, s_i = filt.relabel(t[i], p[i], st[i])
        relabelled[i], rel_states[i] = q, s_i
        if smoother is not None:
            q = smoother.update(t[i], q, s_i)
        face = None if face_yaw_deg is None else face_yaw_deg[i]
        res = filt.update(t[i], q, s_i, face)
        for k in RUN_FIELDS:
            out[k][i] = getattr(res, k)
    out["positions"], out["states"] = relabelled, rel_states
    return out


def settings_for(variant: str, **overrides) -> TurningSettings:
    """Settings of a named variant with any field overridden (unknown fields are a ConfigError)."""
    known = {f.name for f in fields(TurningSettings)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ConfigError(f"unknown turning setting(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
    return TurningSettings(variant=variant, **overrides)


__all__ = [
    "VARIANTS", "TurningSettings", "TurnResult", "TurningFilter", "StillCompensator", "run_filter", "settings_for",
    "width_angle", "arccos_angle", "image_width", "line_yaw", "otsu_two_thresholds", "check_body",
    "PAPER_SHOULDER_THRESHOLDS", "PAPER_HIP_THRESHOLDS",
]
