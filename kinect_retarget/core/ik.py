"""IK targets from captured joints (docs/DESIGN.md#ik, paper Algorithm 3), bpy-free: the Blender layer only places them.

Per performer and frame this computes, for the five chains (spine, two arms,
two legs), where the character's IK target and pole should be:

* **reach-normalised** limbs: the captured limb's direction, and its reach as a
  fraction of the performer's own limb length, applied from the character's
  shoulder or hip with the character's limb length — a child-sized character
  at full stretch is at full stretch too;
* **poles** from the captured elbow or knee: the bend direction, perpendicular
  to the base→tip line;
* **tracking-state awareness**: while a chain's joints are only inferred or
  lost, its target holds where it was (so an occluded arm does not wander);
  when they are tracked again it glides back within ``reacquire_s``;
* **foot locking**: a foot that is low and slow is in contact (hysteresis on
  both thresholds); its target then stays put, and blends out over
  ``release_s`` on lift-off; no target goes below the floor;
* **torso volume**: hand targets are pushed out of a capsule around the spine;
* **seated mode**: the legs take a seated pose (thighs forward, shins down);
* **hands**: Kinect v2 hand states become finger curls (open, fist, lasso),
  eased over ``curl_time_s``.

``IKTargets.update`` advances one frame (live); ``IKTargets.update_take`` a
whole take, with the stateless steps (reach, poles, torso push, reach limits)
vectorised over its frames and only the state machine (holds, glides, foot
contact, root lift, curls) frame by frame — the same targets either way.
``calibrate_lengths`` measures the performer's limb lengths from a T-pose.

Positions are Blender world metres; times seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .quat import vector_norm
from .skeleton import HAND_CLOSED, HAND_LASSO, HAND_OPEN, J, TRACKED

CHAINS = ("spine", "arm.L", "arm.R", "leg.L", "leg.R")
# base, middle, tip joints of each limb chain (canonical joints)
LIMBS = {
    "arm.L": ("ShoulderLeft", "ElbowLeft", "WristLeft"),
    "arm.R": ("ShoulderRight", "ElbowRight", "WristRight"),
    "leg.L": ("HipLeft", "KneeLeft", "AnkleLeft"),
    "leg.R": ("HipRight", "KneeRight", "AnkleRight"),
}
_LEGS, _ARMS = frozenset({"leg.L", "leg.R"}), frozenset({"arm.L", "arm.R"})
"""The leg and arm chains: the per-frame paths test membership (a set look-up, not a ``startswith`` call)."""
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
# Segments a T-pose calibrates (performer limb lengths), joint pairs from base to tip.
SEGMENTS = {
    "upper_arm_l": ("ShoulderLeft", "ElbowLeft"), "forearm_l": ("ElbowLeft", "WristLeft"),
    "upper_arm_r": ("ShoulderRight", "ElbowRight"), "forearm_r": ("ElbowRight", "WristRight"),
    "thigh_l": ("HipLeft", "KneeLeft"), "shin_l": ("KneeLeft", "AnkleLeft"),
    "thigh_r": ("HipRight", "KneeRight"), "shin_r": ("KneeRight", "AnkleRight"),
    "spine_length": ("SpineBase", "SpineShoulder"),
}
# Which calibrated segments are each limb chain's (upper, lower).
CHAIN_SEGMENTS = {"arm.L": ("upper_arm_l", "forearm_l"), "arm.R": ("upper_arm_r", "forearm_r"),
                  "leg.L": ("thigh_l", "shin_l"), "leg.R": ("thigh_r", "shin_r")}
MIN_CALIBRATION_FRAMES = 5  # a segment needs both joints tracked in at least this many frames


def calibrate_lengths(positions: np.ndarray, states: np.ndarray, *, min_frames: int = MIN_CALIBRATION_FRAMES
                      ) -> dict[str, float]:
    """The performer's segment lengths (``SEGMENTS`` keys, metres) from a T-pose history.

    ``positions (F, 25, 3)`` metres in any rigid frame (camera or world), ``states (F, 25)``.
    Each length is the median over the frames where both of its joints are tracked and
    finite; a segment with fewer than ``min_frames`` such frames is left out.
    """
    p = np.asarray(positions, dtype=np.float64)
    st = np.asarray(states)
    out = {}
    for name, (a, b) in SEGMENTS.items():
        ok = (st[:, J[a]] >= TRACKED) & (st[:, J[b]] >= TRACKED)
        ok &= np.isfinite(p[:, J[a]]).all(-1) & np.isfinite(p[:, J[b]]).all(-1)
        if ok.sum() >= min_frames:
            out[name] = float(np.median(vector_norm(p[ok, J[b]] - p[ok, J[a]])))
    return out


def performer_lengths(calibration: dict) -> dict[str, tuple[float, float]]:
    """Per limb chain the performer's ``(upper, lower)`` lengths from calibrated segments (``SEGMENTS``
    keys; 0 or missing = not calibrated, and the chain is left out)."""
    out = {}
    for chain, (upper, lower) in CHAIN_SEGMENTS.items():
        u, l = float(calibration.get(upper) or 0.0), float(calibration.get(lower) or 0.0)
        if u > 0.0 and l > 0.0:
            out[chain] = (u, l)
    return out

# Finger curl (0 straight … 1 fist) per hand state; lasso is Kinect's two-finger pointing pose.
CURL = {
    HAND_OPEN: np.zeros(5),
    HAND_CLOSED: np.ones(5),
    HAND_LASSO: np.array([0.6, 0.0, 0.0, 1.0, 1.0]),
}


def _norm(v: np.ndarray) -> float:
    """Length of a 3-vector (``np.linalg.norm`` costs several times more on tiny arrays; this runs per frame)."""
    return float(np.dot(v, v)) ** 0.5


def _unit(v: np.ndarray) -> np.ndarray:
    n = _norm(v)
    return v / n if n > 1e-9 else np.zeros_like(v)


@dataclass
class IKSettings:
    """Per-performer IK settings. Heights above the floor and speeds in metres (per second)."""

    enabled: dict = field(default_factory=lambda: {c: True for c in CHAINS})
    influence: dict = field(default_factory=lambda: {c: 1.0 for c in CHAINS})
    contact_height: float = 0.06     # ankle this close above its standing height: may be in contact
    release_height: float = 0.09     # …and leaves contact above this (hysteresis)
    contact_speed: float = 0.30      # slower than this: may be in contact
    release_speed: float = 0.60      # faster than this: leaves contact
    release_s: float = 0.15          # a released foot blends from its lock to the captured target
    reacquire_s: float = 0.15        # a re-tracked limb glides back this fast
    torso_radius: float = 0.11       # metres, capsule around SpineBase–SpineShoulder (scaled per character)
    seated: bool = False
    curl_time_s: float = 0.12
    min_state: int = TRACKED         # joints below this state hold their chain
    # Reach = captured base→tip distance over the performer's limb length: this frame's measured
    # segments (False, the default) or the T-pose's calibrated lengths where there are some (True).
    # On the simulated Kinect (docs/USER_GUIDE.md, calibration) the measured segments follow the true
    # reach better: they shrink with the limb when the sensor foreshortens it side-on.
    reach_from_calibration: bool = False
    # Bounds on the root-height correction (lift when legs cannot fold, lower when a planted foot is
    # out of reach): at most this fraction of the character's leg length either way, changing by at most
    # this many leg lengths per second; never farther from a planted foot than the leg reaches, never
    # below a full crouch unless the captured hips already are (docs/EVALUATION.md "Root motion under
    # tracking faults").
    max_root_correction: float = 0.35
    max_root_speed: float = 1.5
    # A leg the sensor has not tracked for this long stops holding its last tracked target and glides to
    # the captured (inferred) leg, kept on the floor as any foot target: a take recorded too near the
    # sensor infers the legs for minutes, and a hold from its last tracked frame left the feet hovering
    # 0.4 m up (docs/EVALUATION.md §8). A guess all the same: it never moves the root.
    hold_s: float = 1.0
    # A held leg's target comes down to the floor over this time constant (it keeps its place across):
    # the last tracked frame before a leg is lost is often one the sensor already got wrong, the foot
    # pulled up to the knee, and holding it there left the feet hovering up to 0.43 m for the whole hold
    # (docs/EVALUATION.md §8). A foot really lost in the air is on the floor a moment later.
    held_foot_down_s: float = 0.2


@dataclass
class ChainTarget:
    """Where one chain's IK target and pole go this frame, and how strongly."""

    target: np.ndarray
    pole: np.ndarray | None
    influence: float
    held: bool = False
    locked: bool = False
    rotation: np.ndarray | None = None  # legs: the foot's world orientation (3, 3), set by the Blender layer


class FootContact:
    """Contact state of one foot from its height above the floor and its speed, with hysteresis."""

    def __init__(self, settings: IKSettings):
        self.s = settings
        self.in_contact = False
        self._last: tuple[float, tuple[float, float, float]] | None = None  # time and ankle
        self.speed = 0.0

    def update(self, t: float, ankle: np.ndarray, standing_height: float) -> bool:
        x, y, z = ankle.tolist()  # Python floats (the bits ``_norm`` gives, see ``_lift_needed``)
        if self._last is not None and t > self._last[0]:
            lx, ly, lz = self._last[1]
            dx, dy = x - lx, y - ly
            v = (dx * dx + dy * dy) ** 0.5 / (t - self._last[0])
            vz = abs(z - lz) / (t - self._last[0])
            self.speed = 0.6 * self.speed + 0.4 * math.hypot(v, vz)
        self._last = (t, (x, y, z))
        h = float(z - standing_height)
        if self.in_contact:
            if h > self.s.release_height or self.speed > self.s.release_speed:
                self.in_contact = False
        elif h < self.s.contact_height and self.speed < self.s.contact_speed:
            self.in_contact = True
        return self.in_contact


class _Blend:
    """A value that follows its target over a time constant (for holds, releases and curls)."""

    def __init__(self, value):
        self.value = np.array(value, dtype=float)

    def toward(self, target, dt: float, time_s: float):
        a = 1.0 if time_s <= 0 else min(1.0, dt / time_s)
        self.value = self.value + a * (np.asarray(target, float) - self.value)
        return self.value


@lru_cache(maxsize=64)
def min_reach(lengths: tuple[float, float], max_flexion_deg: float = 140.0) -> float:
    """Closest a two-bone limb's tip may come to its base: the distance at ``max_flexion_deg`` of bend.

    Kept 15° short of the knee and elbow limits: a target nearer than the limits
    allow makes Blender's solver give up and straighten the limb.
    """
    u, l = lengths
    inner = np.radians(180.0 - max_flexion_deg)
    return float(np.sqrt(max(u * u + l * l - 2 * u * l * np.cos(inner), 0.0)))


def _vunit(v: np.ndarray) -> np.ndarray:
    """``v (..., 3)`` scaled to unit length; vectors shorter than 1e-9 become zero."""
    n = vector_norm(v)
    ok = n > 1e-9
    return np.where(ok[..., None], v / np.where(ok, n, 1.0)[..., None], 0.0)


def _min_reaches(lengths: np.ndarray) -> np.ndarray:
    """``min_reach`` of every row of ``lengths (..., 2)``: ``(...)`` (cached per distinct table)."""
    key = (lengths.shape, lengths.tobytes())
    low = _MIN_REACH_TABLES.get(key)
    if low is None:
        if len(_MIN_REACH_TABLES) > 64:
            _MIN_REACH_TABLES.clear()
        flat = [min_reach((float(u), float(l))) for u, l in lengths.reshape(-1, 2)]
        low = _MIN_REACH_TABLES[key] = np.array(flat).reshape(lengths.shape[:-1])
    return low


_MIN_REACH_TABLES: dict = {}


BEND_PRIOR_WEIGHT = 0.1
"""How much of the performer's upper segment the pole's bend prior weighs (``reach_targets``): 4 cm on a
0.4 m thigh, twice the off-line noise of a straight Kinect v2 knee; a knee bent 20° is off the line by 7 cm."""


def reach_targets(char_base: np.ndarray, char_lengths, base: np.ndarray, mid: np.ndarray, tip: np.ndarray,
                  performer_length=None, bend_prior: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``reach_target`` for many frames (and limbs) at once: positions ``(..., 3)`` world metres.

    ``char_lengths``: ``(upper, lower)`` or an array ``(..., 2)`` broadcasting against
    the positions' leading axes (one row per limb); ``performer_length``: the
    performer's calibrated limb length (upper + lower, metres, from a T-pose), a
    number or an array like the leading axes, NaN or None where not calibrated —
    there each frame's own segment lengths are summed, which shrink when a joint is
    inferred or noisy and make the reach jump.

    ``bend_prior``: unit directions ``(..., 3)`` the middle joint bends toward when the capture
    cannot say (a knee: the performer's front), zero rows where there is none. A nearly straight
    captured limb's middle joint is off the base→tip line by no more than the sensor's noise
    (Kinect v2 standing knees: 1–2 cm, pointing anywhere, often sideways), so the pole follows
    the captured offset plus ``BEND_PRIOR_WEIGHT`` × the performer's upper segment along the prior:
    a limb bent by more than about 20° keeps its own bend direction.
    """
    lengths = np.asarray(char_lengths, dtype=np.float64)
    upper_len, lower_len = lengths[..., 0], lengths[..., 1]
    upper = mid - base
    performer_len = vector_norm(upper) + vector_norm(tip - mid)
    if performer_length is not None:
        calibrated = np.asarray(performer_length, dtype=np.float64)
        performer_len = np.where(np.isfinite(calibrated), calibrated, performer_len)
    d = tip - base
    reach = np.minimum(vector_norm(d) / np.maximum(performer_len, 1e-6), 1.0)
    direction = _vunit(d)
    low = _min_reaches(lengths)
    target = char_base + direction * np.maximum(reach * (upper_len + lower_len), low)[..., None]
    along_len = (upper * direction).sum(-1)
    offset = upper - along_len[..., None] * direction
    if bend_prior is not None:
        prior = np.asarray(bend_prior, dtype=np.float64)
        prior = _vunit(prior - (prior * direction).sum(-1)[..., None] * direction)
        offset = offset + prior * (BEND_PRIOR_WEIGHT * vector_norm(upper))[..., None]
    bend = _vunit(offset)
    straight = ~bend.any(-1)
    bend[straight] = (0.0, -1.0, 0.0)  # straight limb: any pole in front keeps the plane stable
    along = along_len / np.maximum(vector_norm(upper), 1e-6)
    pole = char_base + direction * (along * upper_len)[..., None] + bend * upper_len[..., None]
    return target, pole


def reach_target(char_base: np.ndarray, char_lengths: tuple[float, float], base: np.ndarray, mid: np.ndarray,
                 tip: np.ndarray, performer_length: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(target, pole)`` for a two-bone limb: the captured direction and reach on the character's lengths.

    The reach is the captured base→tip distance over the performer's limb
    length (``performer_length`` when calibrated, else this frame's upper +
    lower segment), applied to the character's limb from ``char_base``. The
    pole sits beyond the character's middle joint along the captured bend
    direction (perpendicular to base→tip), one upper-limb length away.
    """
    rows = [np.asarray(v, dtype=np.float64)[None] for v in (char_base, base, mid, tip)]
    target, pole = reach_targets(rows[0], char_lengths, *rows[1:], performer_length=performer_length)
    return target[0], pole[0]


# Per frame the state machine's lengths are taken on Python floats: ``_norm``'s dot product adds the squares in
# order, ``(x·x + y·y) + z·z``, and the root is the same ``** 0.5``, so a float triple gives its bits.

def _lift_needed(hip, foot, lengths: tuple[float, float]) -> float:
    """How far (m) the hip must rise so a planted ``foot`` target stays at least ``min_reach`` away
    (``hip``, ``foot``: three floats each).

    A character whose hips sink lower than its legs can fold (a deep squat on
    shorter legs) is lifted instead of having its feet pushed through the floor.
    """
    low = min_reach(lengths)
    dx, dy = hip[0] - foot[0], hip[1] - foot[1]
    h = (dx * dx + dy * dy) ** 0.5
    if h >= low:
        return 0.0
    need = foot[2] + math.sqrt(low * low - h * h) - hip[2]
    return float(max(need, 0.0))


def _drop_needed(hip, foot, lengths: tuple[float, float], reach: float = 0.995) -> float:
    """How far (m, ≤ 0) the hip must come down for a planted ``foot`` target to be within the leg's reach
    (``hip``, ``foot``: three floats each)."""
    full = reach * (lengths[0] + lengths[1])
    dx, dy, dz = hip[0] - foot[0], hip[1] - foot[1], hip[2] - foot[2]
    h = (dx * dx + dy * dy) ** 0.5
    if ((dx * dx + dy * dy) + dz * dz) ** 0.5 <= full or h >= full:
        return 0.0
    return float(min(foot[2] + math.sqrt(full * full - h * h) - hip[2], 0.0))


def _keep_reachable(base: np.ndarray, target: np.ndarray, lengths: tuple[float, float], *,
                    keep_height: bool = False) -> np.ndarray:
    """``target`` moved to at least ``min_reach`` from the limb's base.

    Arms move out along base→target; feet (``keep_height``) move horizontally
    only — their height is the floor's business — forward when directly below.
    """
    d = target - base
    n = _norm(d)
    low = min_reach(lengths)
    if n >= low:
        return target
    if not keep_height:
        return base + (d / n if n > 1e-9 else np.array([0.0, -1.0, 0.0])) * low
    dz = d[2]
    if abs(dz) >= low:
        return target
    h = d[:2]
    hn = _norm(h)
    direction = h / hn if hn > 1e-6 else np.array([0.0, -1.0])
    out = target.copy()
    out[:2] = base[:2] + direction * math.sqrt(low * low - dz * dz)
    return out


def flat_on_floor(rotation: np.ndarray, ankle: np.ndarray, points: np.ndarray, floor_z) -> np.ndarray:
    """A foot orientation like ``rotation (3, 3)`` but pitched up about the ankle until no point is under the floor.

    ``points (K, 3)``: the foot's extremities (toe tips…) relative to the ankle in the foot's own
    frame, metres; ``floor_z``: the floor's height, or per point ``(K,)`` the lowest each may go (a
    joint no lower than the lowest joint at rest, a bone's tail no lower than the lowest tail). A few
    pitch steps about the horizontal axis across the deepest point's direction.
    """
    r = np.array(rotation, dtype=np.float64)
    floor = np.broadcast_to(np.asarray(floor_z, dtype=np.float64), (len(points),))
    for _ in range(4):
        tips = ankle + points @ r.T
        low = int(np.argmax(floor - tips[:, 2]))
        dip = floor[low] - tips[low, 2]
        d = tips[low] - ankle
        reach = _norm(d[:2])
        if dip <= 1e-4 or reach < 1e-3:
            break
        axis = np.array([-d[1], d[0], 0.0]) / reach  # z × d, horizontal
        r = _axis_angle(axis, -np.arcsin(min(dip / reach, 1.0))) @ r
    return r


def flat_on_floor_many(rotations: np.ndarray, ankles: np.ndarray, points: np.ndarray, floor_z) -> np.ndarray:
    """``flat_on_floor`` for ``rotations (F, 3, 3)`` at ``ankles (F, 3)`` at once: ``(F, 3, 3)``.

    The same pitch steps; a frame whose foot is clear (or nearly vertical) stops changing, as in the scalar loop.
    """
    r = np.array(rotations, dtype=np.float64)
    ankles = np.asarray(ankles, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    floor = np.broadcast_to(np.asarray(floor_z, dtype=np.float64), (len(points),))
    active = np.ones(len(r), dtype=bool)
    rows = np.arange(len(r))
    for _ in range(4):
        tips = ankles[:, None, :] + np.einsum("kj,fij->fki", points, r)  # (F, K, 3)
        deepest = np.argmax(floor - tips[..., 2], axis=1)
        low = tips[rows, deepest]
        dip = floor[deepest] - low[:, 2]
        d = low - ankles
        reach = vector_norm(d[:, :2])
        active &= (dip > 1e-4) & (reach >= 1e-3)
        if not active.any():
            break
        k = np.flatnonzero(active)
        axis = np.stack([-d[k, 1], d[k, 0], np.zeros(len(k))], axis=-1) / reach[k, None]
        r[k] = _axis_angles(axis, -np.arcsin(np.minimum(dip[k] / reach[k], 1.0))) @ r[k]
    return r


def _axis_angles(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(N, 3, 3)`` about unit ``axis (N, 3)`` by ``angle (N,)`` radians."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    return np.stack([np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
                     np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
                     np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1)], axis=1)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s, C = np.cos(angle), np.sin(angle), 1.0 - np.cos(angle)
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def push_out_of_capsule(point: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """``point`` moved to the surface of the capsule a–b of ``radius`` when it is inside it."""
    ab = b - a
    s = min(max(float(np.dot(point - a, ab)) / max(float(np.dot(ab, ab)), 1e-12), 0.0), 1.0)
    closest = a + s * ab
    off = point - closest
    d = _norm(off)
    if d >= radius:
        return point
    if d < 1e-9:  # dead centre: push forward (−Y is the character's front at rest)
        off, d = np.array([0.0, -1.0, 0.0]), 1.0
    return closest + off / d * radius


def push_out_of_capsules(points: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """``push_out_of_capsule`` for many frames: ``points``, ``a``, ``b`` ``(N, 3)``."""
    ab = b - a
    s = np.minimum(np.maximum(((points - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0), 1.0)
    closest = a + s[:, None] * ab
    off = points - closest
    d = vector_norm(off)
    inside = d < radius
    centre = inside & (d < 1e-9)
    off[centre] = (0.0, -1.0, 0.0)
    d[centre] = 1.0
    out = points.copy()
    out[inside] = closest[inside] + off[inside] / d[inside, None] * radius
    return out


def keep_reachable_many(base: np.ndarray, target: np.ndarray, lengths: tuple[float, float], *,
                        keep_height: bool = False) -> np.ndarray:
    """``_keep_reachable`` for many frames: ``base``, ``target`` ``(N, 3)``."""
    d = target - base
    n = vector_norm(d)
    low = min_reach(tuple(lengths))
    out = target.copy()
    short = n < low
    if not short.any():
        return out
    if not keep_height:
        safe = np.where(n > 1e-9, n, 1.0)[:, None]
        direction = np.where((n > 1e-9)[:, None], d / safe, np.array([0.0, -1.0, 0.0]))
        out[short] = base[short] + direction[short] * low
        return out
    dz = d[:, 2]
    move = short & (np.abs(dz) < low)
    h = d[:, :2]
    hn = vector_norm(h)
    direction = np.where((hn > 1e-6)[:, None], h / np.where(hn > 1e-6, hn, 1.0)[:, None], np.array([0.0, -1.0]))
    out[move, :2] = base[move, :2] + direction[move] * np.sqrt(np.maximum(low * low - dz[move] ** 2, 0.0))[:, None]
    return out


ANKLE_FLOOR_DROP = 0.01
"""The lowest recent ankle height a leg's target is grounded on goes down at most this much a frame (m; it
rises 1 mm a frame). One wild frame (an ankle 12 cm under the floor in the simulated squats' first frame)
used to set it at once, and the feet stood 12–19 cm up for the seconds it took to creep back."""
ANKLE_UNDER_FLOOR = 0.05
"""An ankle joint more than this far under the character's floor (m) is the sensor's error, not a lower floor:
it does not lower the height the feet are grounded on (an ankle's centre is 5–10 cm above the sole)."""

SPINE_JOINTS = ("SpineBase", "SpineShoulder")
_UP = np.array([0.0, 0.0, 1.0])


@dataclass
class RawTargets:
    """The stateless part of every chain's target over ``F`` frames, computed in numpy at once.

    ``limbs[chain] = (target (F, 3), pole (F, 3), valid (F,), tip_z (F,), gain (F,))``: the
    reach-normalised target and pole from the character's (unlifted) base, where the captured
    joints are finite; legs also carry the captured ankle height and the character/performer
    leg-length ratio for grounding. ``seated[leg] = (target (F, 3), pole (F, 3))``.
    ``spine = (direction (F, 3) unit pelvis→chest, valid (F,))``. ``tracked[chain] (F,)``:
    every joint of the chain at least ``min_state``.
    """

    limbs: dict
    seated: dict
    spine: tuple | None
    tracked: dict

    def frames(self, count: int):
        """Per frame ``f`` in ``range(count)`` its raw targets per chain (rows, to be copied before they are changed),
        None where absent; the per-frame scalars read out once a take."""
        limbs = [(chain, target, pole, np.asarray(valid).tolist(), np.asarray(tip_z, dtype=np.float64).tolist(),
                  np.asarray(gain, dtype=np.float64).tolist())
                 for chain, (target, pole, valid, tip_z, gain) in self.limbs.items()]
        spine_ok = None if self.spine is None else np.asarray(self.spine[1]).tolist()
        for f in range(count):
            out: dict = {}
            for chain, target, pole, valid, tip_z, gain in limbs:
                out[chain] = (target[f], pole[f], tip_z[f], gain[f]) if valid[f] else None
            for chain, (target, pole) in self.seated.items():
                out[f"{chain} seated"] = (target[f], pole[f])
            if spine_ok is not None and spine_ok[f]:
                out["spine"] = self.spine[0][f]
            yield out


def _performer_front(joints: np.ndarray) -> np.ndarray:
    """The performer's horizontal front ``(F, 3)`` from the hips (right → left hip, turned a quarter about
    up), zero where a hip is missing or the hips are level with each other in plan."""
    left = joints[:, J["HipLeft"]] - joints[:, J["HipRight"]]
    front = np.stack([left[:, 1], -left[:, 0], np.zeros(len(left))], axis=-1)  # left × up
    return np.where(np.isfinite(front).all(-1, keepdims=True), _vunit(np.nan_to_num(front)), 0.0)


class IKTargets:
    """One performer's IK targets, frame after frame (state: holds, foot locks, curls).

    ``char_lengths``: per limb chain ``(upper, lower)`` lengths of the character in metres;
    ``scale``: character height / performer height (σ), for spine and torso sizes;
    ``performer_lengths``: per limb chain the performer's calibrated ``(upper, lower)``
    lengths in metres (a T-pose), used for the reach instead of each frame's measured segments.

    ``update`` advances one frame (live); ``update_take`` a whole take, its stateless
    part vectorised over the frames — both run the same state machine on the same raw
    targets, so a take gives the targets of ``update`` called frame after frame.
    """

    def __init__(self, char_lengths: dict[str, tuple[float, float]], settings: IKSettings | None = None,
                 *, scale: float = 1.0, performer_lengths: dict[str, tuple[float, float]] | None = None):
        self.lengths = char_lengths
        self.s = settings or IKSettings()
        self.scale = scale
        self.performer_lengths = dict(performer_lengths or {})
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self.root_lift = 0.0
        self._prev_lift: float | None = None
        self.leg_lift = {"leg.L": 0.0, "leg.R": 0.0}
        self.contacts = {c: FootContact(self.s) for c in ("leg.L", "leg.R")}
        self._locks: dict[str, np.ndarray | None] = {"leg.L": None, "leg.R": None}
        self._release: dict[str, _Blend | None] = {"leg.L": None, "leg.R": None}
        self._held: dict[str, ChainTarget | None] = {c: None for c in CHAINS}
        self._glide: dict[str, _Blend | None] = {c: None for c in CHAINS}
        self._untracked_s: dict[str, float] = {c: 0.0 for c in CHAINS}
        self._ankle_floor: dict[str, float | None] = {"leg.L": None, "leg.R": None}
        self.curl = {"left": _Blend(np.zeros(5)), "right": _Blend(np.zeros(5))}

    def _performer_length(self, chain: str) -> float | None:
        """The calibrated limb length the reach divides by, None: each frame's measured segments."""
        if not self.s.reach_from_calibration:
            return None
        lengths = self.performer_lengths.get(chain)
        if lengths is None or not all(np.isfinite(lengths)) or sum(lengths) <= 0.05:
            return None
        return float(sum(lengths))

    # ------------------------------------------------------------ stateless part, vectorised

    def raw_targets(self, joints: np.ndarray, states: np.ndarray, char_bases: dict[str, np.ndarray]) -> RawTargets:
        """``RawTargets`` for ``joints (F, 25, 3)`` character space, ``states (F, 25)`` and the
        character's FK ``char_bases`` (each ``(F, 3)``, keys as in ``update``). All limbs of all
        frames go through one ``reach_targets`` call."""
        tracked = {}
        for chain in CHAINS:
            idx = [J[n] for n in LIMBS.get(chain, SPINE_JOINTS)]
            tracked[chain] = (states[:, idx] >= self.s.min_state).all(-1)
        chains = [c for c in LIMBS if c in char_bases]
        limbs, seated = {}, {}
        if chains:
            ids = np.array([[J[n] for n in LIMBS[c]] for c in chains])  # (L, 3) base, mid, tip
            base_j, mid_j, tip_j = joints[:, ids[:, 0]], joints[:, ids[:, 1]], joints[:, ids[:, 2]]  # (F, L, 3)
            valid = (np.isfinite(base_j).all(-1) & np.isfinite(mid_j).all(-1) & np.isfinite(tip_j).all(-1))
            lengths = np.array([self.lengths[c] for c in chains], dtype=np.float64)  # (L, 2)
            calibrated = np.array([self._performer_length(c) or np.nan for c in chains])
            char_base = np.stack([char_bases[c] for c in chains], axis=1)
            prior = np.zeros_like(base_j)  # knees bend toward the performer's front; elbows: no prior
            legs = [k for k, c in enumerate(chains) if c.startswith("leg")]
            if legs:
                prior[:, legs] = _performer_front(joints)[:, None]
            target, pole = reach_targets(char_base, lengths, base_j, mid_j, tip_j, performer_length=calibrated,
                                         bend_prior=prior)
            measured = vector_norm(mid_j - base_j) + vector_norm(tip_j - mid_j)
            performer_leg = np.where(np.isfinite(calibrated), calibrated, measured)
            gain = lengths.sum(-1) / np.maximum(performer_leg, 1e-6)
            fwd = np.array([0.0, -1.0, 0.0])
            for k, chain in enumerate(chains):
                limbs[chain] = (target[:, k], pole[:, k], valid[:, k], tip_j[:, k, 2], gain[:, k])
                if chain.startswith("leg"):
                    upper, lower = self.lengths[chain]
                    knee = char_bases[chain] + fwd * upper
                    seated[chain] = (knee + np.array([0.0, 0.0, -lower]), knee + fwd * upper)
        spine = None
        if "spine" in char_bases and "pelvis" in char_bases:
            pel, chest = joints[:, J["SpineBase"]], joints[:, J["SpineShoulder"]]
            valid = np.isfinite(pel).all(-1) & np.isfinite(chest).all(-1)
            spine = (_vunit(chest - pel), valid)
        return RawTargets(limbs, seated, spine, tracked)

    # ------------------------------------------------------------ per frame

    def update(self, t: float, joints: np.ndarray, states: np.ndarray, char_bases: dict[str, np.ndarray],
               *, floor_z: float = 0.0, ankle_height: float = 0.08, hands: tuple[int, int] | None = None,
               char_spine: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, ChainTarget]:
        """Targets for this frame.

        ``joints (25, 3)``: the captured body in character space (world metres,
        after root motion), ``states (25,)``; ``char_bases``: the character's
        shoulder/hip heads (world) per limb chain, from its FK pose, plus
        ``"spine"`` → the character's chest position; ``char_spine``: the
        character's pelvis and chest (for the torso capsule).
        """
        bases1 = {k: np.asarray(v, dtype=np.float64)[None] for k, v in char_bases.items() if np.ndim(v) == 1}
        raw = self.raw_targets(np.asarray(joints, dtype=np.float64)[None], np.asarray(states)[None], bases1)
        tracked = {c: bool(raw.tracked[c][0]) for c in CHAINS}
        return self._advance(t, next(raw.frames(1)), tracked, char_bases, floor_z, ankle_height, hands, char_spine)

    def update_take(self, times: np.ndarray, joints: np.ndarray, states: np.ndarray, char_bases: dict[str, np.ndarray],
                    *, floor_z: float = 0.0, ankle_height: float = 0.08, hands: np.ndarray | None = None,
                    char_spine: tuple[np.ndarray, np.ndarray] | None = None):
        """``update`` for every frame of a take: ``times (F,)`` s, ``joints (F, 25, 3)``, ``states (F, 25)``,
        ``char_bases`` ``{key: (F, 3)}``, ``hands (F, 2)`` or None, ``char_spine`` ``((F, 3), (F, 3))`` or None.

        Returns ``(targets: list of F dicts as update gives, root_lift (F,) m, curls (F, 2, 5))``.
        """
        raw = self.raw_targets(joints, states, char_bases)
        F = len(times)
        tracked_rows = np.stack([raw.tracked[c] for c in CHAINS], axis=1).tolist()
        keys = [k for k, v in char_bases.items() if np.ndim(v) == 2]
        out, lifts, curls = [], np.zeros(F), np.zeros((F, 2, 5))
        leg_lifts = {"leg.L": np.zeros(F), "leg.R": np.zeros(F)}
        for f, raw_f in enumerate(raw.frames(F)):
            bases = {k: char_bases[k][f] for k in keys}
            spine = None if char_spine is None else (char_spine[0][f], char_spine[1][f])
            out.append(self._advance(float(times[f]), raw_f, dict(zip(CHAINS, tracked_rows[f])), bases,
                                     floor_z, ankle_height, None if hands is None else tuple(hands[f]), spine,
                                     finish=False))
            lifts[f] = self.root_lift
            for leg in leg_lifts:
                leg_lifts[leg][f] = self.leg_lift[leg]
            curls[f] = (self.curl["left"].value, self.curl["right"].value)
        self._finish_take(out, {"arm.L": lifts, "arm.R": lifts, **leg_lifts}, char_bases, char_spine)
        return out, lifts, curls

    def _finish_take(self, targets: list[dict], lifts: dict[str, np.ndarray], char_bases: dict, char_spine) -> None:
        """The torso push (arms) and the reach limits (limbs) over a whole take, vectorised (``_advance``).

        ``lifts[chain] (F,)``: the root lift each chain's frame saw (a left leg's, before the right leg's).
        """
        for chain in LIMBS:
            frames = [f for f, tg in enumerate(targets) if chain in tg]
            if not frames or chain not in char_bases:
                continue
            points = np.array([targets[f][chain].target for f in frames])
            lift = np.zeros((len(frames), 3))
            lift[:, 2] = lifts[chain][frames]
            if chain.startswith("arm") and char_spine is not None:
                pelvis, chest = char_spine[0][frames] + lift, char_spine[1][frames] + lift
                points = push_out_of_capsules(points, pelvis, chest, self.s.torso_radius * self.scale)
            points = keep_reachable_many(char_bases[chain][frames] + lift, points, self.lengths[chain],
                                         keep_height=chain.startswith("leg"))
            for k, f in enumerate(frames):
                targets[f][chain].target = points[k]

    def _advance(self, t: float, raw: dict, tracked: dict, char_bases: dict, floor_z: float, ankle_height: float,
                 hands, char_spine, *, finish: bool = True) -> dict[str, ChainTarget]:
        """The state machine over one frame: holds and glides, foot locks, root lift, torso, reach limits, curls.

        ``finish=False`` leaves out the torso push and the reach limits, which change this frame's
        targets only (no state): ``update_take`` applies them to all frames at once (``_finish_take``).
        """
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        out: dict[str, ChainTarget] = {}
        bases = dict(char_bases)
        self.root_lift = 0.0
        self.leg_lift = {"leg.L": 0.0, "leg.R": 0.0}
        lift = None
        raises: list[float] = []
        lowers: list[float] = []
        legs_seen: list[tuple] = []
        leg = None  # the character's longest leg (m), once a frame
        moved_root = False
        # Legs first: where the planted feet are decides how low the hips may go.
        for chain in ("leg.L", "leg.R", "spine", "arm.L", "arm.R"):
            if chain == "spine" and self.root_lift != 0.0:
                lift = np.array([0.0, 0.0, self.root_lift])
                # From here on the spine's target reads its bases, and ``finish`` the arms' and the torso's.
                bases = {k: v + lift for k, v in bases.items()} if finish else \
                    {**bases, **{k: bases[k] + lift for k in ("spine", "pelvis") if k in bases}}
                if finish and char_spine is not None:
                    char_spine = tuple(v + lift for v in char_spine)
            if not self.s.enabled.get(chain, True):
                continue
            tgt = self._from_raw(chain, raw, bases, lift, floor_z, ankle_height)
            if tgt is None:  # the body is lost this frame: hold where the chain was
                held = self._held[chain]
                if held is None:
                    continue
                tgt = ChainTarget(held.target.copy(), None if held.pole is None else held.pole.copy(),
                                  held.influence, held=True)
            else:
                tgt = self._hold_or_follow(chain, tgt, tracked[chain], dt, floor_z + ankle_height)
            if chain in _LEGS and not self.s.seated:
                tgt = self._foot_lock(chain, t, tgt, dt, floor_z, ankle_height)
                # Only a foot the sensor sees this frame moves the root: a held one is a guess.
                if not tgt.held:
                    hip, foot = bases[chain].tolist(), tgt.target.tolist()
                    raises.append(_lift_needed(hip, foot, self.lengths[chain]))
                    if tgt.locked:
                        lowers.append(_drop_needed(hip, foot, self.lengths[chain]))
                    legs_seen.append((hip, foot, self.lengths[chain], tgt.locked))
                # Hips too low for a planted foot: lift; too high to reach it: lower (root height from contact).
                wanted = max(raises, default=0.0) if max(raises, default=0.0) > 0.0 else min(lowers, default=0.0)
                if leg is None:
                    leg = max((sum(v) for k, v in self.lengths.items() if k.startswith("leg")), default=1.0)
                self.root_lift = self._bounded_lift(wanted, legs_seen, dt, floor_z, ankle_height, leg)
                moved_root = True
            if finish and chain in _ARMS and char_spine is not None:
                radius = self.s.torso_radius * self.scale
                tgt.target = push_out_of_capsule(tgt.target, char_spine[0], char_spine[1], radius)
            if chain in _LEGS:
                self.leg_lift[chain] = self.root_lift  # the hip height this leg's reach limit uses
            if finish and chain in LIMBS and chain in bases:
                base = bases[chain] + (_UP * self.root_lift if chain in _LEGS else 0.0)
                tgt.target = _keep_reachable(base, tgt.target, self.lengths[chain], keep_height=chain in _LEGS)
            tgt.influence *= float(self.s.influence.get(chain, 1.0))
            out[chain] = tgt
        if hands is not None:
            for side, state in zip(("left", "right"), hands):
                if state in CURL:
                    self.curl[side].toward(CURL[state], dt, self.s.curl_time_s)
        if moved_root:
            self._prev_lift = self.root_lift
        return out

    def _bounded_lift(self, wanted: float, legs: list[tuple], dt: float, floor_z: float, ankle_height: float,
                      leg: float) -> float:
        """The root-height correction ``wanted`` (m) within its bounds (``IKSettings.max_root_*``).

        ``legs``: ``(hip base, foot target, (upper, lower), locked)`` of the legs seen so far this frame (the
        points as three floats); ``leg``: the character's longest leg (m).
        In order: at most ``max_root_correction`` leg lengths; at most ``max_root_speed`` leg lengths per
        second from the last frame's; no higher than a planted foot's leg reaches; no lower than a full
        crouch above the floor unless the uncorrected hips already are that low (lying down).
        """
        cap = self.s.max_root_correction * leg
        lift = min(max(wanted, -cap), cap)
        if self._prev_lift is not None and dt > 0.0:
            step = self.s.max_root_speed * leg * dt
            lift = min(max(lift, self._prev_lift - step), self._prev_lift + step)
        for hip, foot, lengths, locked in legs:
            if not locked:
                continue
            full = 0.995 * (lengths[0] + lengths[1])
            dx, dy = hip[0] - foot[0], hip[1] - foot[1]
            h = (dx * dx + dy * dy) ** 0.5
            if h < full:
                lift = min(lift, foot[2] + math.sqrt(full * full - h * h) - hip[2])
        for hip, _foot, lengths, _locked in legs:
            crouch = floor_z + ankle_height + min_reach(lengths)
            lift = max(lift, min(0.0, crouch - hip[2]))
        return float(lift)

    # ------------------------------------------------------------ pieces

    def _from_raw(self, chain: str, raw: dict, bases: dict, lift, floor_z: float, ankle_height: float
                  ) -> ChainTarget | None:
        """This frame's live target of ``chain`` from its raw one (None: lost), in the (lifted) ``bases``."""
        if chain == "spine":
            direction = raw.get("spine")
            if direction is None or "spine" not in bases or "pelvis" not in bases:
                return None
            length = _norm(bases["spine"] - bases["pelvis"])
            return ChainTarget(bases["pelvis"] + direction * length, None, 1.0)
        if self.s.seated and chain in _LEGS:
            seated = raw.get(f"{chain} seated")
            return None if seated is None else ChainTarget(seated[0].copy(), seated[1].copy(), 1.0)
        limb = raw.get(chain)
        if limb is None:
            return None
        target, pole, tip_z, gain = limb
        if lift is not None and chain in _ARMS:  # the arms hang from the lifted chest
            target, pole = target + lift, pole + lift
        else:
            target, pole = target.copy(), pole.copy()
        if chain in _LEGS:
            # Feet are grounded: their height above the floor is the performer's ankle height above
            # its lowest recent value, scaled to the character's legs, whatever the root does.
            low = self._ankle_floor[chain]
            if tip_z >= floor_z - ANKLE_UNDER_FLOOR:  # an ankle joint deeper under the floor lowers nothing
                low = tip_z if low is None else min(low + 0.001, max(tip_z, low - ANKLE_FLOOR_DROP))
                self._ankle_floor[chain] = low
            low = tip_z if low is None else low
            target[2] = floor_z + ankle_height + gain * max(0.0, tip_z - low)
        return ChainTarget(target, pole, 1.0)

    def _hold_or_follow(self, chain, tgt: ChainTarget, tracked: bool, dt, standing: float) -> ChainTarget:
        held = self._held[chain]
        self._untracked_s[chain] = 0.0 if tracked else self._untracked_s[chain] + dt
        stale = chain in _LEGS and self._untracked_s[chain] > self.s.hold_s
        if not tracked and held is not None and not stale:
            self._glide[chain] = None
            if chain in _LEGS and not self.s.seated and held.target[2] > standing:
                a = 1.0 if self.s.held_foot_down_s <= 0 else min(1.0, dt / self.s.held_foot_down_s)
                held.target[2] -= a * (held.target[2] - standing)  # the held foot comes down (held_foot_down_s)
            return ChainTarget(held.target.copy(), None if held.pole is None else held.pole.copy(),
                               held.influence, held=True)
        if stale:
            tgt.held = True  # the captured leg is inferred: follow it, but never let it move the root
            if held is not None and not held.held:  # the hold ends: glide from it
                self._glide[chain] = _Blend(held.target)
        # Tracked (again): glide from where the target was held toward the live one.
        g = self._glide[chain]
        if g is None and held is not None and dt > 0 and getattr(held, "held", False):
            g = self._glide[chain] = _Blend(held.target)
        if g is not None:
            tgt.target = g.toward(tgt.target, dt, self.s.reacquire_s)
            if _norm(g.value - tgt.target) < 1e-4:
                self._glide[chain] = None
        self._held[chain] = ChainTarget(tgt.target.copy(), None if tgt.pole is None else tgt.pole.copy(),
                                        tgt.influence, held=not tracked)
        return tgt

    def _foot_lock(self, chain, t, tgt: ChainTarget, dt, floor_z, ankle_height) -> ChainTarget:
        standing = floor_z + ankle_height
        contact = self.contacts[chain].update(t, tgt.target, standing)
        if contact:
            if self._locks[chain] is None:
                lock = tgt.target.copy()
                lock[2] = standing
                self._locks[chain] = lock
            self._release[chain] = None
            tgt.target = self._locks[chain].copy()
            tgt.locked = True
        else:
            if self._locks[chain] is not None:
                self._release[chain] = _Blend(self._locks[chain])
                self._locks[chain] = None
            r = self._release[chain]
            if r is not None:
                tgt.target = r.toward(tgt.target, dt, self.s.release_s)
                if _norm(r.value - tgt.target) < 1e-4:
                    self._release[chain] = None
        tgt.target[2] = max(tgt.target[2], standing)  # never below the floor
        return tgt

