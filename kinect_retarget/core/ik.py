"""IK targets from captured joints (SPEC §9, paper Algorithm 3), bpy-free: the Blender layer only places them.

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

Positions are Blender world metres; times seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .skeleton import HAND_CLOSED, HAND_LASSO, HAND_OPEN, J, TRACKED

CHAINS = ("spine", "arm.L", "arm.R", "leg.L", "leg.R")
# base, middle, tip joints of each limb chain (canonical joints)
LIMBS = {
    "arm.L": ("ShoulderLeft", "ElbowLeft", "WristLeft"),
    "arm.R": ("ShoulderRight", "ElbowRight", "WristRight"),
    "leg.L": ("HipLeft", "KneeLeft", "AnkleLeft"),
    "leg.R": ("HipRight", "KneeRight", "AnkleRight"),
}
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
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
        self._last: tuple[float, np.ndarray] | None = None
        self.speed = 0.0

    def update(self, t: float, ankle: np.ndarray, standing_height: float) -> bool:
        if self._last is not None and t > self._last[0]:
            v = _norm((ankle[:2] - self._last[1][:2])) / (t - self._last[0])
            vz = abs(ankle[2] - self._last[1][2]) / (t - self._last[0])
            self.speed = 0.6 * self.speed + 0.4 * float(np.hypot(v, vz))
        self._last = (t, ankle.copy())
        h = float(ankle[2] - standing_height)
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


def reach_target(char_base: np.ndarray, char_lengths: tuple[float, float], base: np.ndarray, mid: np.ndarray,
                 tip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(target, pole)`` for a two-bone limb: the captured direction and reach on the character's lengths.

    The pole sits beyond the character's middle joint along the captured bend
    direction (perpendicular to base→tip), one upper-limb length away.
    """
    performer_len = _norm(mid - base) + _norm(tip - mid)
    d = tip - base
    reach = min(_norm(d) / max(performer_len, 1e-6), 1.0)
    direction = _unit(d)
    total = char_lengths[0] + char_lengths[1]
    target = char_base + direction * max(reach * total, min_reach(char_lengths))
    bend = (mid - base) - np.dot(mid - base, direction) * direction
    bend = _unit(bend)
    if not bend.any():
        bend = np.array([0.0, -1.0, 0.0])  # straight limb: any pole in front keeps the plane stable
    along = np.dot(mid - base, direction) / max(_norm(mid - base), 1e-6)
    pole = char_base + direction * along * char_lengths[0] + bend * char_lengths[0]
    return target, pole


def _lift_needed(hip: np.ndarray, foot: np.ndarray, lengths: tuple[float, float]) -> float:
    """How far (m) the hip must rise so a planted ``foot`` target stays at least ``min_reach`` away.

    A character whose hips sink lower than its legs can fold (a deep squat on
    shorter legs) is lifted instead of having its feet pushed through the floor.
    """
    low = min_reach(lengths)
    h = _norm((hip - foot)[:2])
    if h >= low:
        return 0.0
    need = foot[2] + np.sqrt(low * low - h * h) - hip[2]
    return float(max(need, 0.0))


def _drop_needed(hip: np.ndarray, foot: np.ndarray, lengths: tuple[float, float], reach: float = 0.995) -> float:
    """How far (m, ≤ 0) the hip must come down for a planted ``foot`` target to be within the leg's reach."""
    full = reach * (lengths[0] + lengths[1])
    h = _norm((hip - foot)[:2])
    if _norm(hip - foot) <= full or h >= full:
        return 0.0
    return float(min(foot[2] + np.sqrt(full * full - h * h) - hip[2], 0.0))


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
    out[:2] = base[:2] + direction * np.sqrt(low * low - dz * dz)
    return out


def flat_on_floor(rotation: np.ndarray, ankle: np.ndarray, points: np.ndarray, floor_z: float) -> np.ndarray:
    """A foot orientation like ``rotation (3, 3)`` but pitched up about the ankle until no point is under the floor.

    ``points (K, 3)``: the foot's extremities (toe tips…) relative to the ankle in the foot's own
    frame, metres. A few pitch steps about the horizontal axis across the lowest point's direction.
    """
    r = np.array(rotation, dtype=np.float64)
    for _ in range(4):
        tips = ankle + points @ r.T
        low = int(np.argmin(tips[:, 2]))
        dip = floor_z - tips[low, 2]
        d = tips[low] - ankle
        reach = _norm(d[:2])
        if dip <= 1e-4 or reach < 1e-3:
            break
        axis = np.array([-d[1], d[0], 0.0]) / reach  # z × d, horizontal
        r = _axis_angle(axis, -np.arcsin(min(dip / reach, 1.0))) @ r
    return r


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s, C = np.cos(angle), np.sin(angle), 1.0 - np.cos(angle)
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def push_out_of_capsule(point: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """``point`` moved to the surface of the capsule a–b of ``radius`` when it is inside it."""
    ab = b - a
    s = np.clip(np.dot(point - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
    closest = a + s * ab
    off = point - closest
    d = _norm(off)
    if d >= radius:
        return point
    if d < 1e-9:  # dead centre: push forward (−Y is the character's front at rest)
        off, d = np.array([0.0, -1.0, 0.0]), 1.0
    return closest + off / d * radius


class IKTargets:
    """One performer's IK targets, frame after frame (state: holds, foot locks, curls).

    ``char_lengths``: per limb chain ``(upper, lower)`` lengths of the character in metres;
    ``scale``: character height / performer height (σ), for spine and torso sizes.
    """

    def __init__(self, char_lengths: dict[str, tuple[float, float]], settings: IKSettings | None = None,
                 *, scale: float = 1.0):
        self.lengths = char_lengths
        self.s = settings or IKSettings()
        self.scale = scale
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self.root_lift = 0.0
        self.contacts = {c: FootContact(self.s) for c in ("leg.L", "leg.R")}
        self._locks: dict[str, np.ndarray | None] = {"leg.L": None, "leg.R": None}
        self._release: dict[str, _Blend | None] = {"leg.L": None, "leg.R": None}
        self._held: dict[str, ChainTarget | None] = {c: None for c in CHAINS}
        self._glide: dict[str, _Blend | None] = {c: None for c in CHAINS}
        self._ankle_floor: dict[str, float | None] = {"leg.L": None, "leg.R": None}
        self.curl = {"left": _Blend(np.zeros(5)), "right": _Blend(np.zeros(5))}

    def _tracked(self, states: np.ndarray, names) -> bool:
        return bool(all(states[J[n]] >= self.s.min_state for n in names))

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
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        out: dict[str, ChainTarget] = {}
        bases = dict(char_bases)
        self.root_lift = 0.0
        raises: list[float] = []
        lowers: list[float] = []
        # Legs first: where the planted feet are decides how low the hips may go.
        for chain in ("leg.L", "leg.R", "spine", "arm.L", "arm.R"):
            if chain == "spine" and self.root_lift != 0.0:
                bases = {k: v + np.array([0.0, 0.0, self.root_lift]) for k, v in bases.items()}
                if char_spine is not None:
                    char_spine = tuple(v + np.array([0.0, 0.0, self.root_lift]) for v in char_spine)
            if not self.s.enabled.get(chain, True):
                continue
            if chain == "spine":
                tgt = self._spine(joints, states, bases)
            elif self.s.seated and chain.startswith("leg"):
                tgt = self._seated_leg(chain, bases)
            else:
                tgt = self._limb(chain, joints, states, bases, floor_z, ankle_height)
            if tgt is None:  # the body is lost this frame: hold where the chain was
                held = self._held[chain]
                if held is None:
                    continue
                tgt = ChainTarget(held.target.copy(), None if held.pole is None else held.pole.copy(),
                                  held.influence, held=True)
            else:
                tgt = self._hold_or_follow(chain, tgt, joints, states, dt)
            if chain.startswith("leg") and not self.s.seated:
                tgt = self._foot_lock(chain, t, tgt, dt, floor_z, ankle_height)
                raises.append(_lift_needed(bases[chain], tgt.target, self.lengths[chain]))
                if tgt.locked:
                    lowers.append(_drop_needed(bases[chain], tgt.target, self.lengths[chain]))
                # Hips too low for a planted foot: lift; too high to reach it: lower (root height from contact).
                self.root_lift = max(raises) if max(raises) > 0.0 else min(lowers, default=0.0)
            if chain.startswith("arm") and char_spine is not None:
                radius = self.s.torso_radius * self.scale
                tgt.target = push_out_of_capsule(tgt.target, char_spine[0], char_spine[1], radius)
            if chain in LIMBS and chain in bases:
                base = bases[chain] + (np.array([0.0, 0.0, self.root_lift]) if chain.startswith("leg") else 0.0)
                tgt.target = _keep_reachable(base, tgt.target, self.lengths[chain], keep_height=chain.startswith("leg"))
            tgt.influence *= float(self.s.influence.get(chain, 1.0))
            out[chain] = tgt
        if hands is not None:
            for side, state in zip(("left", "right"), hands):
                if state in CURL:
                    self.curl[side].toward(CURL[state], dt, self.s.curl_time_s)
        return out

    # ------------------------------------------------------------ pieces

    def _limb(self, chain, joints, states, bases, floor_z: float = 0.0, ankle_height: float = 0.08
              ) -> ChainTarget | None:
        if chain not in bases:
            return None
        b, m, tip = (joints[J[n]] for n in LIMBS[chain])
        if not (np.isfinite(b).all() and np.isfinite(m).all() and np.isfinite(tip).all()):
            return None
        target, pole = reach_target(bases[chain], self.lengths[chain], b, m, tip)
        if chain.startswith("leg"):
            # Feet are grounded: their height above the floor is the performer's ankle height above
            # its lowest recent value, scaled to the character's legs, whatever the root does.
            low = self._ankle_floor[chain]
            low = tip[2] if low is None else min(low + 0.001, tip[2])
            self._ankle_floor[chain] = low
            performer_leg = _norm(m - b) + _norm(tip - m)
            gain = sum(self.lengths[chain]) / max(performer_leg, 1e-6)
            target[2] = floor_z + ankle_height + gain * max(0.0, tip[2] - low)
        return ChainTarget(target, pole, 1.0)

    def _spine(self, joints, states, bases) -> ChainTarget | None:
        if "spine" not in bases or "pelvis" not in bases:
            return None
        pel, chest = joints[J["SpineBase"]], joints[J["SpineShoulder"]]
        if not (np.isfinite(pel).all() and np.isfinite(chest).all()):
            return None
        length = _norm(bases["spine"] - bases["pelvis"])
        return ChainTarget(bases["pelvis"] + _unit(chest - pel) * length, None, 1.0)

    def _seated_leg(self, chain, bases) -> ChainTarget | None:
        if chain not in bases:
            return None
        upper, lower = self.lengths[chain]
        hip = bases[chain]
        fwd = np.array([0.0, -1.0, 0.0])
        knee = hip + fwd * upper
        return ChainTarget(knee + np.array([0.0, 0.0, -lower]), knee + fwd * upper, 1.0)

    def _hold_or_follow(self, chain, tgt: ChainTarget, joints, states, dt) -> ChainTarget:
        names = LIMBS.get(chain, ("SpineBase", "SpineShoulder"))
        held = self._held[chain]
        if not self._tracked(states, names) and held is not None:
            self._glide[chain] = None
            return ChainTarget(held.target.copy(), None if held.pole is None else held.pole.copy(),
                               held.influence, held=True)
        # Tracked (again): glide from where the target was held toward the live one.
        g = self._glide[chain]
        if g is None and held is not None and dt > 0 and getattr(held, "held", False):
            g = self._glide[chain] = _Blend(held.target)
        if g is not None:
            tgt.target = g.toward(tgt.target, dt, self.s.reacquire_s)
            if _norm(g.value - tgt.target) < 1e-4:
                self._glide[chain] = None
        self._held[chain] = ChainTarget(tgt.target.copy(), None if tgt.pole is None else tgt.pole.copy(),
                                        tgt.influence, held=not self._tracked(states, names))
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

