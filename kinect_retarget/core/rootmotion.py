"""Root motion (docs/DESIGN.md#root-motion, paper Eq. 9–10 corrected): where the character's root bone goes each frame.

The root (the preset's ``root_bone``, Mixamo ``Hips``) follows the pelvis
displacement scaled by ``σ = character hip height / performer hip height``.
Its height comes from foot contact: while the lowest foot is planted the
pelvis height is measured from that foot, so a squat lowers the hips and
leaves the feet on the floor; once both feet are higher than the standing
foot height plus a margin (a jump) the height is measured from the standing
floor, so the whole body rises. A jump needs both feet seen off the floor:
while no ankle is usable (lost, or held by the plausibility gate) the feet
stay planted where they last were. Per-axis locks keep the root in place. The
result is the root bone's ``location`` in its own rest frame, in the
armature's units (centimetres on a 0.01-scale FBX import).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, RigError
from .quat import length, vector_norm
from .retarget import forward_kinematics
from .rig import RestData
from .rootbounds import foot_joints
from .skeleton import J, NUM_JOINTS, TRACKED

PELVIS = J["SpineBase"]
ANKLES = (J["AnkleLeft"], J["AnkleRight"])
DEFAULT_ANKLE_HEIGHT = 0.08
"""Standing ankle-joint height above the floor (metres) assumed until a performer is measured."""
HIP_HEIGHT_RANGE = (0.45, 1.3)
"""Performer hip heights (pelvis above the ankles, metres) root motion accepts: a small child to a very
tall adult. σ is therefore always within character hip height ÷ 1.3 … ÷ 0.45 (docs/EVALUATION.md
"Root motion under tracking faults"); a measurement outside is replaced by the most plausible evidence."""
FOOT_STEP_M = 0.1
"""The lowest ankle moves at most this much a frame for root motion (3 m/s at 30 fps: a jump's take-off)."""
ROOT_STEP_M = 0.4
"""The root moves at most σ × this much between two frames the body is in (6 m/s, the gate's trunk speed,
at 15 fps, the slowest sensor read: MSR Action3D's Kinect v1). A pelvis the plausibility gate held
and then lets go far away (Kinect v1 losing a bending body: 0.7 m in a frame) glides there instead of
jumping; a body that left and comes back starts where it is."""
SETTLE = 0.25
"""The root sinks at most this fraction of the character's hip height to put FK feet that float above the
floor under a planted performer foot back on it (``FootGround``)."""
SETTLE_STEP = 0.02
"""That sinking changes by at most this fraction of the hip height a frame (2 cm on YBot), either way."""
DEFAULT_HIP_HEIGHT = 0.85
"""Assumed when no evidence is plausible (an adult's Kinect pelvis above the ankles)."""
ANKLE_Z_RANGE = (-0.1, 0.25)
"""Standing ankle heights above the world floor (z = 0) that are believable."""
AGREE = 0.15
"""Two hip-height estimates agree within this fraction of the larger."""
STRAIGHT = 0.95
"""A leg is straight when hip→ankle is at least this fraction of thigh + shin, and near vertical."""
BENT = 0.85
LEVEL_SIN = 0.5
"""A leg is bent (seated, kneeling) when hip→ankle is less than ``BENT`` × thigh + shin and its thigh or its
shin lies within 30° of level (sin 30° = ``LEVEL_SIN``): a standing leg folded a little is neither."""
BENT_TAKE = 0.5
"""When both legs are tracked in more than this share of the frames and more than this share of those has a
bent leg, the performer sits or kneels: the pelvis height of such a take (above the ankles, above the
floor) is not a standing hip height."""


@dataclass(frozen=True)
class RootMotionSettings:
    """``scale``: σ by hand (None: from hip heights). ``lock_x/y/z``: keep the rest position on that
    world axis. ``foot_contact``: height from the planted foot (else from the standing floor only).
    ``contact_margin`` metres: a foot this much above its standing height still counts as planted.
    ``hip_height`` metres: the performer's hip height by hand (None: measured from the take)."""

    scale: float | None = None
    lock_x: bool = False
    lock_y: bool = False
    lock_z: bool = False
    foot_contact: bool = True
    contact_margin: float = 0.05
    hip_height: float | None = None

    def __post_init__(self):
        if self.scale is not None and not (np.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(f"root motion scale must be a positive number, got {self.scale!r}")
        if self.hip_height is not None and not (np.isfinite(self.hip_height) and self.hip_height > 0.2):
            raise ConfigError(f"performer hip height must be more than 0.2 m, got {self.hip_height!r}")
        if not (0.0 <= self.contact_margin < 0.5):
            raise ConfigError(f"contact margin must be in [0, 0.5) m, got {self.contact_margin!r}")


@dataclass(frozen=True)
class RootRig:
    """The root bone of a rig at rest, in world metres and armature space.

    ``index`` of the root bone; ``head_world (3,)``; ``ankle_z`` world height
    of the foot bones' heads (the character's ankles; 0 when the preset has no
    feet); ``hip_height`` = head z − ankle z (metres); ``rest_matrix (4, 4)``
    armature space; ``object_matrix (4, 4)``.
    """

    index: int
    name: str
    head_world: np.ndarray
    ankle_z: float
    hip_height: float
    rest_matrix: np.ndarray
    object_matrix: np.ndarray

    @property
    def inverse_object_matrix(self) -> np.ndarray:
        inv = self.__dict__.get("_inverse")
        if inv is None:
            inv = np.linalg.inv(self.object_matrix)
            object.__setattr__(self, "_inverse", inv)
        return inv

    @classmethod
    def from_rest(cls, rest: RestData, root_bone: str, foot_bones: tuple[str, ...] = ()) -> "RootRig":
        if root_bone not in rest.bone_names:
            raise RigError(f"root bone {root_bone!r} is not in armature {rest.name!r}")
        i = rest.index(root_bone)
        heads = rest.world_heads()
        feet = [rest.index(b) for b in foot_bones if b in rest.bone_names]
        ankle_z = float(np.mean(heads[feet, 2])) if feet else 0.0
        hip = float(heads[i, 2] - ankle_z)
        if hip <= 1e-6:
            raise RigError(f"root bone {root_bone!r} of {rest.name!r} is not above its feet; cannot scale root motion")
        root = cls(i, root_bone, heads[i].copy(), ankle_z, hip, rest.rest_matrices[i].copy(),
                   rest.object_matrix.copy())
        object.__setattr__(root, "_inverse", rest.inverse_object_matrix())  # the rig's, inverted once per rig
        return root


class FootGround:
    """The character's own feet on the floor: the root height corrected by forward kinematics of the legs.

    The root height from the performer (pelvis above the planted ankle, × σ) puts the character's feet
    on the floor only when its legs are the performer's legs scaled by σ, and they are not: other
    proportions, a knee the sensor reads straighter than it is. So, with the retargeted rotations of
    a frame, the feet (the preset's foot bones and every bone below them) are posed by numpy FK under
    the root's target, and where the lowest foot head or toe end would be under its rest height (under the
    floor) the root rises by the difference (``clearance``: how far the feet stand above the floor).
    Pulling the root down onto feet that float is ``RootMotion``'s, bounded and only over a planted
    performer foot: legs the sensor folds (ankles pulled up towards the pelvis) would otherwise drag a
    standing character into a crouch.
    """

    def __init__(self, retarget_rig, root: RootRig):
        rest = retarget_rig.rest
        preset = retarget_rig.preset
        feet = foot_joints(rest, [retarget_rig.bone_map.get(b, b) for b in preset.foot_bones.values()])
        self.enabled = bool(feet)
        keep: set[int] = set()
        for b in feet + [root.index]:
            while b >= 0 and b not in keep:
                keep.add(b)
                b = int(rest.parents[b])
        self.bones = np.array(sorted(keep), dtype=np.intp)
        position = {int(b): k for k, b in enumerate(self.bones)}
        self.rest = rest.subset(self.bones)
        self.root = position[root.index]
        self.feet = np.array([position[b] for b in feet], dtype=np.intp)
        self.rest_low = float(rest.world_heads()[feet, 2].min()) if feet else 0.0
        # Tails only of bones with a child among the joints: an end bone's tail (Toe_End's) is no joint, its
        # length is whatever the file or the importer made up (``rootbounds.foot_joints``).
        parents = set(int(rest.parents[b]) for b in feet)
        inner = [k for k, b in enumerate(feet) if b in parents]
        self.tailed = self.feet[inner]
        self.rest_low_tails = float(rest.world_tails()[[feet[k] for k in inner], 2].min()) if inner else self.rest_low
        self.lengths = np.linalg.norm(rest.tails[feet] - rest.heads[feet], axis=-1)[inner]

    def lowest(self, quats: np.ndarray, locations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World heights ``(F,)`` of the lowest foot head and of the lowest foot tail (toe ends) for local
        ``quats (F, B, 4)`` and root ``locations (F, 3)``."""
        pose = forward_kinematics(self.rest, np.asarray(quats)[:, self.bones], locations, self.root)
        heads = pose[:, self.feet][..., :3, 3]
        tailed = pose[:, self.tailed]
        tails = tailed[..., :3, 3] + tailed[..., :3, 1] * self.lengths[:, None]
        row = self.rest.object_matrix[2]
        low_tails = (tails @ row[:3] + row[3]).min(axis=-1) if len(self.tailed) else np.full(len(heads), np.inf)
        return (heads @ row[:3] + row[3]).min(axis=-1), low_tails

    def clearance(self, quats: np.ndarray, locations: np.ndarray) -> np.ndarray:
        """How far ``(F,)`` the feet stand above the floor (negative: under it): the lowest foot head above
        the lowest one at rest, or the lowest toe end above the lowest one at rest, whichever is less."""
        heads, tails = self.lowest(quats, locations)
        return np.minimum(heads - self.rest_low, tails - self.rest_low_tails)


def root_rig_for(retarget_rig) -> RootRig | None:
    """The ``RootRig`` of a ``core.retarget.RetargetRig`` (None when its preset names no root bone)."""
    preset = retarget_rig.preset
    if not preset.root_bone:
        return None
    name = retarget_rig.bone_map.get(preset.root_bone, preset.root_bone)
    feet = tuple(retarget_rig.bone_map.get(b, b) for b in preset.foot_bones.values())
    return RootRig.from_rest(retarget_rig.rest, name, feet)


def _lowest_ankle(joints: np.ndarray, usable: np.ndarray) -> np.ndarray:
    z = np.where(usable[..., ANKLES], joints[..., ANKLES, 2], np.inf)
    low = z.min(axis=-1)
    return np.where(np.isfinite(low), low, np.nan)


def measure_performer(joints: np.ndarray, states: np.ndarray | None = None, *, min_state: int = 1
                      ) -> tuple[float, float]:
    """``(hip_height, standing_ankle_z)`` metres of a performer from frames ``(F, 25, 3)`` in Blender world.

    Hip height is the median of pelvis − lowest ankle (a take is mostly
    standing, squats and jumps are the exception); the standing ankle height
    is the 10th percentile of the lowest ankle. ``ConfigError`` when no frame has a
    pelvis and an ankle.
    """
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
    usable = np.isfinite(joints).all(-1)
    if states is not None:
        usable &= np.asarray(states).reshape(-1, NUM_JOINTS) >= min_state
    low = _lowest_ankle(joints, usable)
    ok = usable[:, PELVIS] & np.isfinite(low)
    if not ok.any():
        raise ConfigError("root motion: no frame shows both the pelvis (SpineBase) and an ankle; "
                          "set the performer's hip height by hand or use --no-root")
    height = joints[ok, PELVIS, 2] - low[ok]
    return float(np.median(height)), float(np.percentile(low[ok], 10))


@dataclass(frozen=True)
class PerformerMeasure:
    """The performer's hip height and standing ankle height, where they came from, and what to tell the user.

    ``source``: ``"ankles"`` (median pelvis − lowest ankle, the plain measure), ``"legs"`` (pelvis −
    ankle on straight, tracked legs), ``"bones"`` (thigh + shin),
    ``"floor"`` (the pelvis above the world floor), ``"calibration"`` (T-pose or by hand) or
    ``"default"``; ``evidence`` every estimate found (metres); ``message`` one line for the sidebar
    and the bake log ('' when the evidence agreed).
    """

    hip_height: float
    standing_ankle_z: float
    source: str
    evidence: dict
    message: str = ""


def _agree(a: float, b: float) -> bool:
    return abs(a - b) <= AGREE * max(a, b)


def _plausible(h: float | None) -> bool:
    return h is not None and np.isfinite(h) and HIP_HEIGHT_RANGE[0] <= h <= HIP_HEIGHT_RANGE[1]


def measure_hip_height(joints: np.ndarray, states: np.ndarray | None = None, *,
                       calibration: float | None = None) -> PerformerMeasure:
    """The performer's hip height from evidence that agrees (never raises, never near zero).

    ``joints (F, 25, 3)`` Blender world (floor at z = 0), ``states (F, 25)``; ``calibration`` a hip
    height from a T-pose or typed in (metres), used as given when plausible. Evidence:

    * ``legs``: median pelvis − lowest ankle on frames where both legs are tracked, straight
      (hip→ankle ≥ ``STRAIGHT`` × thigh + shin) and below the pelvis;
    * ``bones``: median thigh + shin over frames with both legs tracked;
    * ``floor``: the median pelvis height over frames with an upright trunk, minus the standing ankle
      height (measured, else ``DEFAULT_ANKLE_HEIGHT``).

    When most frames with both legs tracked have a bent leg (hip→ankle under ``BENT`` × thigh + shin,
    the thigh or the shin near level: seated or kneeling), ``ankles`` and ``floor`` measure the pelvis of a bent body and are not used
    (the message says so). ``ankles``, else ``legs``, is used when it is plausible (``HIP_HEIGHT_RANGE``) and agrees
    (``AGREE``) with another estimate (the two leg-based ones do not confirm each other) or none
    other exists; otherwise the plausible estimate most others agree with (ties:
    calibration, floor, legs, bones), else ``DEFAULT_HIP_HEIGHT``; the result is clamped to
    ``HIP_HEIGHT_RANGE`` and ``message`` says what was done.
    """
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
    usable = np.isfinite(joints).all(-1)
    st = None if states is None else np.asarray(states).reshape(-1, NUM_JOINTS)
    if st is not None:
        usable &= st >= 1
    tracked = usable if st is None else usable & (st >= TRACKED)
    evidence: dict[str, float] = {}
    legs_ok = np.ones(len(joints), dtype=bool)
    lengths = []
    straight = np.ones(len(joints), dtype=bool)
    bent = np.zeros(len(joints), dtype=bool)
    for side in ("Left", "Right"):
        h, k, a = J["Hip" + side], J["Knee" + side], J["Ankle" + side]
        ok = tracked[:, h] & tracked[:, k] & tracked[:, a]
        legs_ok &= ok
        with np.errstate(invalid="ignore"):
            thigh = vector_norm(joints[:, k] - joints[:, h])
            shin = vector_norm(joints[:, a] - joints[:, k])
            reach = joints[:, h] - joints[:, a]
            dist = vector_norm(reach)
            straight &= (dist >= STRAIGHT * (thigh + shin)) & (reach[:, 2] >= 0.9 * dist)
            # Seated (thigh level) or kneeling (shin level): one segment within 30° of horizontal.
            level = np.minimum(np.abs(joints[:, k, 2] - joints[:, h, 2]) / thigh,
                               np.abs(joints[:, a, 2] - joints[:, k, 2]) / shin) < LEVEL_SIN
            bent |= (dist < BENT * (thigh + shin)) & level
        lengths.append(thigh + shin)
    legs_ok &= usable[:, PELVIS]
    low = _lowest_ankle(joints, tracked)
    if legs_ok.any():
        evidence["bones"] = float(np.median((lengths[0] + lengths[1])[legs_ok] / 2.0))
    any_low = _lowest_ankle(joints, usable)
    seen = usable[:, PELVIS] & np.isfinite(any_low)
    if seen.any():
        evidence["ankles"] = float(np.median(joints[seen, PELVIS, 2] - any_low[seen]))
    sel = legs_ok & straight & np.isfinite(low)
    if sel.sum() >= 5:
        evidence["legs"] = float(np.median(joints[sel, PELVIS, 2] - low[sel]))
    ankle_rows = usable[:, PELVIS] & np.isfinite(low) & (legs_ok if legs_ok.any() else True)
    ankle_z = float(np.percentile(low[ankle_rows], 10)) if ankle_rows.any() else DEFAULT_ANKLE_HEIGHT
    if not ANKLE_Z_RANGE[0] <= ankle_z <= ANKLE_Z_RANGE[1]:
        ankle_z = DEFAULT_ANKLE_HEIGHT
    chest = J["SpineShoulder"]
    trunk = joints[:, chest] - joints[:, PELVIS]
    with np.errstate(invalid="ignore"):
        upright = usable[:, PELVIS] & usable[:, chest] & (trunk[:, 2] > 0.7 * vector_norm(trunk))
    if upright.sum() >= 3:
        evidence["floor"] = float(np.median(joints[upright, PELVIS, 2])) - ankle_z
    if calibration is not None and np.isfinite(calibration) and calibration > 0:
        evidence["calibration"] = float(calibration)
    said = ", ".join(f"{SOURCE_WORDS[k]} {v:.2f} m" for k, v in evidence.items())
    # Seated or kneeling (most leg-tracked frames bent): the pelvis heights measure the chair or the
    # knees, not the standing legs. They are told but not used; the legs' own lengths remain.
    judged = legs_ok.sum() >= max(1, BENT_TAKE * usable[:, PELVIS].sum())  # legs seen in most frames
    # A pelvis higher above the floor than the legs reach is not seated: the legs are wrong (pulled up).
    seated = bool(judged and (bent & legs_ok).sum() > BENT_TAKE * legs_ok.sum() and "bones" in evidence
                  and evidence.get("floor", 0.0) < evidence["bones"])
    unused = {}
    if seated:
        unused = {k: evidence.pop(k) for k in ("ankles", "floor") if k in evidence}

    def confirmed(name: str) -> bool:  # the two pelvis-to-ankle measures do not confirm each other
        v = evidence.get(name)
        others = [w for k, w in evidence.items() if k not in ("ankles", "legs") and _plausible(w)]
        return _plausible(v) and (not others or any(_agree(v, w) for w in others))

    if "calibration" in evidence and _plausible(evidence["calibration"]):
        source = "calibration"
    elif confirmed("ankles"):
        source = "ankles"
    elif confirmed("legs"):
        source = "legs"
    else:
        source = "default"
        best = -1
        for name in ("calibration", "floor", "legs", "ankles", "bones"):
            v = evidence.get(name)
            if not _plausible(v):
                continue
            votes = sum(_agree(v, w) for k, w in evidence.items() if k != name and _plausible(w))
            if votes > best:
                source, best = name, votes
    hip = evidence.get(source, DEFAULT_HIP_HEIGHT)
    hip = float(min(max(hip, HIP_HEIGHT_RANGE[0]), HIP_HEIGHT_RANGE[1]))
    message = ""
    disagree = [k for k, v in evidence.items() if k != source and np.isfinite(v) and not _agree(hip, v)]
    if seated and source != "calibration":
        share = 100.0 * (bent & legs_ok).sum() / legs_ok.sum()
        message = (f"performer hip height {hip:.2f} m from {SOURCE_WORDS[source]}: legs bent in {share:.0f} % "
                   f"of the frames (seated or kneeling), so the pelvis height is not used ({said})")
    elif source == "default":
        message = (f"performer hip height: no plausible measurement ({said or 'no legs or pelvis seen'}); "
                   f"assuming {hip:.2f} m")
    elif source not in ("ankles", "legs") or disagree:
        message = (f"performer hip height {hip:.2f} m from {SOURCE_WORDS[source]}"
                   + (f" (disagrees: {said})" if disagree else f" ({said})"))
    return PerformerMeasure(hip, ankle_z, source, {**evidence, **unused}, message)


SOURCE_WORDS = {"ankles": "pelvis above the ankles", "legs": "straight legs", "bones": "thigh + shin",
                "floor": "pelvis above the floor",
                "calibration": "the calibration", "default": "the default"}


def _rising_ahead(floor: np.ndarray, present: np.ndarray, limit: float) -> np.ndarray:
    """``floor (F,)`` (lowest root heights, NaN where unknown) raised so that no frame's floor is more than
    ``limit`` above the one before it within a run of frames the body is in: the root rises ahead of a lift
    it will need. Kinect v1 losing a bending body leaves the root low under folded legs; when the legs
    come back straight the feet need a lift of 0.40 m in one frame (MSR Action3D a13_s08_e01), more than
    the step cap. Frame by frame (live) there is nothing ahead and the lift wins over the cap alone."""
    out = np.array(floor, dtype=np.float64)
    for i in range(len(out) - 2, -1, -1):
        if present[i] and present[i + 1] and np.isfinite(out[i + 1]) and np.isfinite(out[i]):
            out[i] = max(out[i], out[i + 1] - limit)
    return out


class RootMotion:
    """Root-bone locations for one performer on one rig.

    ``calibrate(joints, states)`` measures the performer (or give
    ``settings.hip_height``); ``locations(joints, states)`` then maps frames
    ``(F, 25, 3)`` (Blender world) to the root bone's ``location (F, 3)``.
    """

    def __init__(self, root: RootRig, settings: RootMotionSettings | None = None, ground: FootGround | None = None):
        self.root = root
        self.ground = ground if ground is not None and ground.enabled else None
        self.settings = settings or RootMotionSettings()
        self.performer_hip_height: float | None = self.settings.hip_height
        self.standing_ankle_z: float = DEFAULT_ANKLE_HEIGHT
        self.origin: np.ndarray | None = None
        self._last: np.ndarray | None = None
        self._last_low: float | None = None
        self._last_target: np.ndarray | None = None  # the last usable root target (world), held while untracked
        self._last_world: np.ndarray | None = None  # the last root head placed (world), for the step cap
        self._last_settle: float | None = None  # the last frame's sinking onto planted feet (m), for its rate
        self.measurement: PerformerMeasure | None = None

    @property
    def message(self) -> str:
        """One line about the performer measurement for the sidebar and the bake log ('' when all agreed)."""
        return "" if self.measurement is None else self.measurement.message

    @property
    def sigma(self) -> float:
        """σ = character hip height / performer hip height (or the setting); the hip height is kept
        within ``HIP_HEIGHT_RANGE``, so σ never divides by a near-zero height."""
        if self.settings.scale is not None:
            return float(self.settings.scale)
        if self.performer_hip_height is None:
            raise ConfigError("root motion is not calibrated: call calibrate() or set the performer's hip height")
        hip = min(max(float(self.performer_hip_height), HIP_HEIGHT_RANGE[0]), HIP_HEIGHT_RANGE[1])
        return self.root.hip_height / hip

    def calibrate(self, joints: np.ndarray, states: np.ndarray | None = None, *,
                  origin: np.ndarray | None = None) -> None:
        """Measure hip height and standing ankle height from frames ``(F, 25, 3)``; set the origin.

        ``origin (3,)`` world point whose displacement is zero (default: the
        first usable pelvis); several performers sharing one origin keep
        their spacing.
        """
        m = measure_hip_height(joints, states, calibration=self.settings.hip_height)
        self.measurement = m
        if self.settings.hip_height is None:
            self.performer_hip_height = m.hip_height
        self.standing_ankle_z = m.standing_ankle_z
        if origin is not None:
            self.origin = np.asarray(origin, dtype=np.float64)
        else:
            p = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)[:, PELVIS]
            ok = np.isfinite(p).all(-1)
            if states is not None:
                ok &= np.asarray(states).reshape(-1, NUM_JOINTS)[:, PELVIS] > 0
            self.origin = p[np.argmax(ok)].copy() if ok.any() else np.zeros(3)

    def world_targets(self, joints: np.ndarray, states: np.ndarray | None = None, *, follow: bool = False
                      ) -> np.ndarray:
        """The root bone head's world position ``(F, 3)`` metres; NaN where the pelvis is unusable.

        ``follow``: these frames continue the ones given before (live, frame by frame): the planted
        feet and the foot-speed limit carry over."""
        return self._targets(joints, states, follow=follow)[0]

    def _targets(self, joints: np.ndarray, states: np.ndarray | None, *, follow: bool
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``world_targets`` and ``(F,)`` whether a foot the sensor sees this frame is planted (the lowest
        usable ankle within the contact margin of its standing height; never with ``foot_contact`` off)."""
        s = self.settings
        joints = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
        usable = np.isfinite(joints).all(-1)
        if states is not None:
            usable &= np.asarray(states).reshape(-1, NUM_JOINTS) >= 1
        if self.origin is None:
            self.calibrate(joints, states)
        sigma = self.sigma
        f0 = self.standing_ankle_z
        pelvis = joints[:, PELVIS]
        low = _lowest_ankle(joints, usable)
        # No ankle seen: the feet stay planted where they last were (before the first one: where it is).
        seen = np.isfinite(low)
        last = np.maximum.accumulate(np.where(seen, np.arange(len(low)), -1))
        first = low[np.argmax(seen)] if seen.any() else f0
        carried = self._last_low if follow else None
        if carried is not None:
            first = carried
        planted = seen & (low <= f0 + s.contact_margin) & s.foot_contact
        low = np.where(last >= 0, low[np.maximum(last, 0)], first)
        # A foot moves at most FOOT_STEP_M a frame: an inferred ankle that jumps cannot throw the root.
        prev = carried
        for i in range(len(low)):
            if prev is not None:
                low[i] = min(max(low[i], prev - FOOT_STEP_M), prev + FOOT_STEP_M)
            prev = low[i]
        if len(low) and follow:
            self._last_low = float(low[-1])
        ground = f0 + np.minimum(low - f0, s.contact_margin) if s.foot_contact else np.full(len(low), f0)
        out = np.empty((len(joints), 3))
        out[:, :2] = self.root.head_world[:2] + sigma * (pelvis[:, :2] - self.origin[:2])
        out[:, 2] = self.root.ankle_z + sigma * (pelvis[:, 2] - ground)
        for axis, locked in enumerate((s.lock_x, s.lock_y, s.lock_z)):
            if locked:
                out[:, axis] = self.root.head_world[axis]
        out[~usable[:, PELVIS]] = np.nan
        return out, planted & usable[:, PELVIS]

    def locations(self, joints: np.ndarray, states: np.ndarray | None = None, quats: np.ndarray | None = None
                  ) -> np.ndarray:
        """The root bone's pose ``location (F, 3)`` (its rest frame, armature units); lost pelvis holds.

        With the frames' retarget ``quats (F, B, 4)`` and a ``FootGround``, the root rises where the
        character's own feet would go under the floor (``FootGround``)."""
        joints = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
        if self._last is None:  # nothing placed yet (or the pipeline was reset): no hold, no step to cap
            self._last_target = self._last_world = self._last_settle = None
        world, planted = self._targets(joints, states, follow=True)
        present = np.isfinite(joints[:, PELVIS]).all(-1)  # the body is there (its pelvis maybe untracked)
        world = self._held(world, present)
        floor = None  # per frame the lowest root height that keeps the feet on the floor
        if quats is not None and self.ground is not None:
            floor = self._lowest_root(world, quats)
            world = self._settled(world, floor, planted)
        return self.locations_from_world(self._capped(world, present, floor))

    def _settled(self, world: np.ndarray, floor: np.ndarray, planted: np.ndarray) -> np.ndarray:
        """Root targets ``(F, 3)`` sunk onto the character's own feet where they float above the floor while
        the performer's foot is planted: at most ``SETTLE`` × the hip height, changing by at most
        ``SETTLE_STEP`` × it a frame (``floor (F,)``: ``_lowest_root``). The root height from the pelvis
        assumes the performer's hip height is the height of straight legs; legs bent at the knee (a
        performer standing on soft knees, the sensor folding a knee) give the character FK legs shorter
        than that, and its feet float (131_03: 11 cm in every frame of a standing performer, IK off).
        Legs the gate holds or the sensor lost are not planted, so they never pull the root down."""
        H = self.root.hip_height
        want = np.where(planted & np.isfinite(floor), np.clip(world[:, 2] - floor, 0.0, SETTLE * H), 0.0)
        step = SETTLE_STEP * H
        prev = self._last_settle
        settle = np.empty(len(want))
        for i in range(len(want)):
            settle[i] = want[i] if prev is None else min(max(want[i], prev - step), prev + step)
            prev = settle[i]
        if len(want):
            self._last_settle = prev
        out = world.copy()
        out[:, 2] -= settle
        return out

    def _held(self, world: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Root targets ``(F, 3)`` with the frames whose pelvis is untracked but whose body is ``present``
        holding the last usable target, so the feet are grounded there too (held rows used to skip
        ``FootGround``: a held root under FK legs that straighten put the feet 27 cm under the floor)."""
        out = world.copy()
        last = self._last_target
        finite = np.isfinite(world).all(axis=1).tolist()  # row i is as given until the loop reaches it
        present = np.asarray(present).tolist()
        for i in range(len(out)):
            if finite[i]:
                last = out[i].copy()
            elif present[i] and last is not None:
                out[i] = last
            elif not present[i]:
                last = None  # a body that left and came back starts afresh
        self._last_target = last
        return out

    def _capped(self, world: np.ndarray, present: np.ndarray, floor: np.ndarray | None = None) -> np.ndarray:
        """``world (F, 3)`` with every step between consecutive frames of a present body at most
        σ × ``ROOT_STEP_M`` (``ROOT_STEP_M``); the root glides the rest over the next frames. ``floor (F,)``:
        the lowest root height per frame that keeps the feet on the floor (``FootGround``), which wins; the
        root starts rising ahead of a lift larger than the cap (``_rising_ahead``), so within the frames
        given together (a whole take in ``bake``) the lift wins without breaking the cap."""
        limit = ROOT_STEP_M * self.sigma
        if floor is not None:
            floor = _rising_ahead(floor, present, limit)
        out = world.copy()
        prev = self._last_world
        finite = np.isfinite(world).all(axis=1).tolist()  # row i is as given until the loop reaches it
        present = np.asarray(present).tolist()
        for i in range(len(out)):
            if not present[i] or not finite[i]:
                prev = None if not present[i] else prev
                continue
            if prev is not None:
                step = out[i] - prev
                n = length(step)
                if n > limit:
                    out[i] = prev + step * (limit / n)
            if floor is not None and np.isfinite(floor[i]) and floor[i] > out[i, 2]:
                out[i, 2] = floor[i]
                if prev is not None:  # the lift spends the step: the root glides less far across
                    across = out[i, :2] - prev[:2]
                    n = length(across)
                    budget = float(np.sqrt(max(limit * limit - (out[i, 2] - prev[2]) ** 2, 0.0)))
                    if n > budget:
                        out[i, :2] = prev[:2] + across * (budget / n)
            prev = out[i].copy()
        self._last_world = prev
        return out

    def _lowest_root(self, world: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """The lowest root height ``(F,)`` (world z, NaN where ``world`` is) at which the FK feet of ``quats``
        stay on the floor: the target's height less the feet's clearance there. A foot's height moves with the
        root's height one for one, so this holds wherever the root glides across. Not just the target's
        height where the feet are above the floor: a root the step cap holds below its target may rise
        only as far as the cap lets it while its feet are clear (a floor at the target itself let a root
        jump 0.53 m, MSR Action3D a13_s01_e03)."""
        out = np.full(len(world), np.nan)
        ok = np.isfinite(world).all(-1)
        if not ok.any():
            return out
        inv_obj = self.root.inverse_object_matrix
        rest = self.root.rest_matrix
        loc = ((world[ok] @ inv_obj[:3, :3].T + inv_obj[:3, 3]) - rest[:3, 3]) @ rest[:3, :3]
        out[ok] = world[ok, 2] - self.ground.clearance(np.asarray(quats)[ok], loc)
        return out

    def locations_from_world(self, world: np.ndarray) -> np.ndarray:
        """World head positions ``(F, 3)`` → bone-local locations ``(F, 3)``; NaN rows hold the last value."""
        inv_obj = self.root.inverse_object_matrix
        arm = world @ inv_obj[:3, :3].T + inv_obj[:3, 3]
        rest = self.root.rest_matrix
        loc = (arm - rest[:3, 3]) @ rest[:3, :3]  # R_rest^T · (target − rest head), row vectors
        ok = np.isfinite(loc).all(-1)
        if not ok.all():
            idx = np.maximum.accumulate(np.where(ok, np.arange(len(loc)), -1))
            start = np.zeros(3) if self._last is None else self._last
            loc = np.where((idx >= 0)[:, None], loc[np.maximum(idx, 0)], start)
        if len(loc):
            self._last = loc[-1].copy()
        return loc


__all__ = ["RootMotionSettings", "RootRig", "RootMotion", "FootGround", "root_rig_for", "measure_performer",
           "measure_hip_height", "PerformerMeasure", "HIP_HEIGHT_RANGE"]
