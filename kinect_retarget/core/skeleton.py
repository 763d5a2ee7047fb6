"""Joint sets of the supported sensors and the canonical body every one maps onto.

The canonical body uses the Kinect v2 joint names and order (docs/DESIGN.md#joint-sets). Joints a
source lacks are marked not tracked (state 0) with NaN positions; derived
joints (for example OpenNI's missing pelvis, the hip midpoint) are marked
inferred (state 1), never passed off as tracked.

Arrays: positions ``(..., J, 3)`` float64 metres, states ``(..., J)`` int8 with
0 = not tracked, 1 = inferred, 2 = tracked, orientations ``(..., J, 4)`` w-x-y-z.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from ..errors import ConfigError

NOT_TRACKED, INFERRED, TRACKED = 0, 1, 2

# Kinect v2 hand states (HandState enum of the Kinect for Windows SDK 2.0).
HAND_UNKNOWN, HAND_NOT_TRACKED, HAND_OPEN, HAND_CLOSED, HAND_LASSO = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class JointSet:
    """A sensor's joints: names in wire order, parent of each (-1 for the root)."""

    name: str
    joints: tuple[str, ...]
    parents: tuple[int, ...]

    def __post_init__(self):
        if len(self.joints) != len(self.parents):
            raise ValueError(f"joint set {self.name}: {len(self.joints)} joints, {len(self.parents)} parents")

    def __len__(self) -> int:
        return len(self.joints)

    def index(self, joint: str) -> int:
        try:
            return self.joints.index(joint)
        except ValueError:
            raise ConfigError(f"joint set {self.name!r} has no joint {joint!r}") from None

    @property
    def mirror(self) -> np.ndarray:
        """Index permutation that swaps every Left joint with its Right twin, ``(J,)``."""
        return _mirror_permutation(self.joints)


def _mirror_name(name: str) -> str:
    for a, b in (("Left", "Right"), ("LEFT", "RIGHT"), ("left", "right")):
        if a in name:
            return name.replace(a, b)
        if b in name:
            return name.replace(b, a)
    return name


def _mirror_permutation(joints: Sequence[str]) -> np.ndarray:
    lookup = {n: i for i, n in enumerate(joints)}
    return np.array([lookup.get(_mirror_name(n), i) for i, n in enumerate(joints)], dtype=np.intp)


def _parents(joints: Sequence[str], edges: Mapping[str, str | None]) -> tuple[int, ...]:
    lookup = {n: i for i, n in enumerate(joints)}
    return tuple(-1 if edges[n] is None else lookup[edges[n]] for n in joints)


_V2 = (
    "SpineBase", "SpineMid", "Neck", "Head",
    "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
    "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight",
    "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
)
_V2_EDGES = {
    "SpineBase": None, "SpineMid": "SpineBase", "SpineShoulder": "SpineMid", "Neck": "SpineShoulder",
    "Head": "Neck",
    "ShoulderLeft": "SpineShoulder", "ElbowLeft": "ShoulderLeft", "WristLeft": "ElbowLeft",
    "HandLeft": "WristLeft", "HandTipLeft": "HandLeft", "ThumbLeft": "WristLeft",
    "ShoulderRight": "SpineShoulder", "ElbowRight": "ShoulderRight", "WristRight": "ElbowRight",
    "HandRight": "WristRight", "HandTipRight": "HandRight", "ThumbRight": "WristRight",
    "HipLeft": "SpineBase", "KneeLeft": "HipLeft", "AnkleLeft": "KneeLeft", "FootLeft": "AnkleLeft",
    "HipRight": "SpineBase", "KneeRight": "HipRight", "AnkleRight": "KneeRight", "FootRight": "AnkleRight",
}
KINECT_V2 = JointSet("kinect_v2", _V2, _parents(_V2, _V2_EDGES))

_V1 = (
    "HipCenter", "Spine", "ShoulderCenter", "Head",
    "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
    "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight",
)
_V1_EDGES = {
    "HipCenter": None, "Spine": "HipCenter", "ShoulderCenter": "Spine", "Head": "ShoulderCenter",
    "ShoulderLeft": "ShoulderCenter", "ElbowLeft": "ShoulderLeft", "WristLeft": "ElbowLeft", "HandLeft": "WristLeft",
    "ShoulderRight": "ShoulderCenter", "ElbowRight": "ShoulderRight", "WristRight": "ElbowRight",
    "HandRight": "WristRight",
    "HipLeft": "HipCenter", "KneeLeft": "HipLeft", "AnkleLeft": "KneeLeft", "FootLeft": "AnkleLeft",
    "HipRight": "HipCenter", "KneeRight": "HipRight", "AnkleRight": "KneeRight", "FootRight": "AnkleRight",
}
KINECT_V1 = JointSet("kinect_v1", _V1, _parents(_V1, _V1_EDGES))

# k4abt_joint_id_t order, Azure Kinect Body Tracking SDK (k4abttypes.h).
_AZURE = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK",
    "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT",
    "CLAVICLE_RIGHT", "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT",
    "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT",
    "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT",
    "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
)
_AZURE_EDGES = {
    "PELVIS": None, "SPINE_NAVEL": "PELVIS", "SPINE_CHEST": "SPINE_NAVEL", "NECK": "SPINE_CHEST",
    "CLAVICLE_LEFT": "SPINE_CHEST", "SHOULDER_LEFT": "CLAVICLE_LEFT", "ELBOW_LEFT": "SHOULDER_LEFT",
    "WRIST_LEFT": "ELBOW_LEFT", "HAND_LEFT": "WRIST_LEFT", "HANDTIP_LEFT": "HAND_LEFT", "THUMB_LEFT": "WRIST_LEFT",
    "CLAVICLE_RIGHT": "SPINE_CHEST", "SHOULDER_RIGHT": "CLAVICLE_RIGHT", "ELBOW_RIGHT": "SHOULDER_RIGHT",
    "WRIST_RIGHT": "ELBOW_RIGHT", "HAND_RIGHT": "WRIST_RIGHT", "HANDTIP_RIGHT": "HAND_RIGHT",
    "THUMB_RIGHT": "WRIST_RIGHT",
    "HIP_LEFT": "PELVIS", "KNEE_LEFT": "HIP_LEFT", "ANKLE_LEFT": "KNEE_LEFT", "FOOT_LEFT": "ANKLE_LEFT",
    "HIP_RIGHT": "PELVIS", "KNEE_RIGHT": "HIP_RIGHT", "ANKLE_RIGHT": "KNEE_RIGHT", "FOOT_RIGHT": "ANKLE_RIGHT",
    "HEAD": "NECK", "NOSE": "HEAD", "EYE_LEFT": "HEAD", "EAR_LEFT": "HEAD", "EYE_RIGHT": "HEAD", "EAR_RIGHT": "HEAD",
}
AZURE_KINECT = JointSet("azure_kinect", _AZURE, _parents(_AZURE, _AZURE_EDGES))

# NiTE / OSCeleton's 15 joints (XnSkeletonJoint subset that NiTE tracks).
_OPENNI = (
    "Head", "Neck", "Torso",
    "LeftShoulder", "LeftElbow", "LeftHand",
    "RightShoulder", "RightElbow", "RightHand",
    "LeftHip", "LeftKnee", "LeftFoot",
    "RightHip", "RightKnee", "RightFoot",
)
_OPENNI_EDGES = {
    "Torso": None, "Neck": "Torso", "Head": "Neck",
    "LeftShoulder": "Neck", "LeftElbow": "LeftShoulder", "LeftHand": "LeftElbow",
    "RightShoulder": "Neck", "RightElbow": "RightShoulder", "RightHand": "RightElbow",
    "LeftHip": "Torso", "LeftKnee": "LeftHip", "LeftFoot": "LeftKnee",
    "RightHip": "Torso", "RightKnee": "RightHip", "RightFoot": "RightKnee",
}
OPENNI_15 = JointSet("openni_15", _OPENNI, _parents(_OPENNI, _OPENNI_EDGES))

CANONICAL = KINECT_V2
JOINT_SETS: dict[str, JointSet] = {s.name: s for s in (KINECT_V2, KINECT_V1, AZURE_KINECT, OPENNI_15)}
J = {name: i for i, name in enumerate(CANONICAL.joints)}
"""Canonical joint index by name, e.g. ``J["ShoulderLeft"] == 4``."""
NUM_JOINTS = len(CANONICAL)
MIRROR = CANONICAL.mirror


def joint_set(name: str) -> JointSet:
    """The joint set called ``name`` (one of ``JOINT_SETS``); a clear error otherwise."""
    try:
        return JOINT_SETS[name]
    except KeyError:
        raise ConfigError(f"unknown joint set {name!r}; known: {', '.join(JOINT_SETS)}") from None


# How each source joint fills the canonical body: canonical name -> source name,
# or a tuple of source names whose mean is used (the result is then INFERRED).
_TO_CANONICAL: dict[str, dict[str, str | tuple[str, ...]]] = {
    "kinect_v2": {n: n for n in _V2},
    "kinect_v1": {
        **{n: n for n in _V1 if n not in ("HipCenter", "Spine", "ShoulderCenter")},
        "SpineBase": "HipCenter", "SpineMid": "Spine", "SpineShoulder": "ShoulderCenter",
    },
    "azure_kinect": {
        "SpineBase": "PELVIS", "SpineMid": "SPINE_NAVEL", "SpineShoulder": "SPINE_CHEST", "Neck": "NECK",
        "Head": "HEAD",
        "ShoulderLeft": "SHOULDER_LEFT", "ElbowLeft": "ELBOW_LEFT", "WristLeft": "WRIST_LEFT",
        "HandLeft": "HAND_LEFT", "HandTipLeft": "HANDTIP_LEFT", "ThumbLeft": "THUMB_LEFT",
        "ShoulderRight": "SHOULDER_RIGHT", "ElbowRight": "ELBOW_RIGHT", "WristRight": "WRIST_RIGHT",
        "HandRight": "HAND_RIGHT", "HandTipRight": "HANDTIP_RIGHT", "ThumbRight": "THUMB_RIGHT",
        "HipLeft": "HIP_LEFT", "KneeLeft": "KNEE_LEFT", "AnkleLeft": "ANKLE_LEFT", "FootLeft": "FOOT_LEFT",
        "HipRight": "HIP_RIGHT", "KneeRight": "KNEE_RIGHT", "AnkleRight": "ANKLE_RIGHT", "FootRight": "FOOT_RIGHT",
    },
    "openni_15": {
        "Head": "Head", "SpineShoulder": "Neck", "SpineMid": "Torso",
        "SpineBase": ("LeftHip", "RightHip"),
        "ShoulderLeft": "LeftShoulder", "ElbowLeft": "LeftElbow", "HandLeft": "LeftHand",
        "ShoulderRight": "RightShoulder", "ElbowRight": "RightElbow", "HandRight": "RightHand",
        "HipLeft": "LeftHip", "KneeLeft": "LeftKnee", "FootLeft": "LeftFoot",
        "HipRight": "RightHip", "KneeRight": "RightKnee", "FootRight": "RightFoot",
    },
}


def _build_gather(source: JointSet) -> tuple[np.ndarray, np.ndarray]:
    """``(index (25, K), weight (25, K))``: canonical joint = sum of weighted source joints.

    K is the largest number of source joints averaged into one canonical joint;
    rows of a canonical joint the source lacks have zero weight.
    """
    table = _TO_CANONICAL[source.name]
    width = max((len(v) if isinstance(v, tuple) else 1) for v in table.values())
    index = np.zeros((NUM_JOINTS, width), dtype=np.intp)
    weight = np.zeros((NUM_JOINTS, width))
    for name, src in table.items():
        names = src if isinstance(src, tuple) else (src,)
        for k, s in enumerate(names):
            index[J[name], k] = source.index(s)
            weight[J[name], k] = 1.0 / len(names)
    return index, weight


_GATHER = {name: _build_gather(s) for name, s in JOINT_SETS.items()}


def canonical_from_joint_set(
    positions: np.ndarray,
    states: np.ndarray | None,
    source: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Map ``positions (..., Js, 3)`` and ``states (..., Js)`` of ``source`` onto the canonical body.

    Returns ``(positions (..., 25, 3), states (..., 25))``. Joints the source
    lacks are NaN and not tracked; averaged joints are at most inferred.

    >>> p, s = canonical_from_joint_set(np.zeros((20, 3)), None, "kinect_v1")
    >>> int(s[J["Neck"]]), int(s[J["SpineBase"]])
    (0, 2)
    """
    js = joint_set(source)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[-2:] != (len(js), 3):
        raise ConfigError(f"{source}: expected positions (..., {len(js)}, 3), got {positions.shape}")
    if states is None:
        states = np.full(positions.shape[:-1], TRACKED, dtype=np.int8)
    states = np.asarray(states, dtype=np.int8)
    if source == CANONICAL.name:
        return positions.copy(), states.copy()
    index, weight = _GATHER[source]
    gathered = positions[..., index, :]  # (..., 25, K, 3)
    w = weight[..., None]
    out = np.where(weight.sum(axis=1)[:, None] > 0, (gathered * w).sum(axis=-2), np.nan)
    st_g = states[..., index]  # (..., 25, K)
    used = weight > 0
    st = np.where(used, st_g, np.int8(TRACKED)).min(axis=-1)
    averaged = used.sum(axis=1) > 1
    st = np.where(averaged, np.minimum(st, INFERRED), st)
    st = np.where(used.any(axis=1), st, NOT_TRACKED).astype(np.int8)
    return out, st


@dataclass
class Body:
    """One tracked person in one frame.

    ``positions (J, 3)`` metres in the take's space, ``states (J,)`` int8,
    ``orientations (J, 4)`` w-x-y-z or None, ``face_yaw`` degrees or None,
    ``hands`` (left, right) Kinect v2 hand states or None.
    """

    id: str
    positions: np.ndarray
    states: np.ndarray
    orientations: np.ndarray | None = None
    face_yaw: float | None = None
    hands: tuple[int, int] | None = None
    clipped: int | None = None

    def to_canonical(self, source: str) -> "Body":
        """This body on the canonical (Kinect v2) joints; orientations kept only for v2."""
        p, s = canonical_from_joint_set(self.positions, self.states, source)
        q = self.orientations if source == CANONICAL.name else None
        return replace(self, positions=p, states=s, orientations=None if q is None else q.copy())


@dataclass
class Frame:
    """Every body seen at one instant: ``t`` seconds since the take started, ``seq`` frame number."""

    t: float
    seq: int
    bodies: list[Body] = field(default_factory=list)
    sent: float | None = None
    meta: dict | None = None


@dataclass
class TakeHeader:
    """The first line of a take (docs/FORMATS.md)."""

    joint_set: str = "kinect_v2"
    fps: float = 30.0
    source: str = "unknown"
    space: str = "kinect_camera"
    units: str = "m"
    swaps_when_back_facing: bool | None = None
    floor: tuple[float, float, float, float] | None = None
    sensor: dict | None = None
    meta: dict | None = None

    @property
    def swaps(self) -> bool:
        """Whether the source reports left/right swapped when the back faces it (docs/DESIGN.md#turning-filter)."""
        if self.swaps_when_back_facing is not None:
            return bool(self.swaps_when_back_facing)
        return self.space == "kinect_camera"


@dataclass
class Take:
    """A whole recording: a header and its frames in time order."""

    header: TakeHeader
    frames: list[Frame]

    @property
    def body_ids(self) -> list[str]:
        """Every body id in the order it first appears."""
        seen: dict[str, None] = {}
        for f in self.frames:
            for b in f.bodies:
                seen.setdefault(b.id, None)
        return list(seen)

    def arrays(self, body_id: str | None = None, *, canonical: bool = True):
        """``(time (F,), positions (F, J, 3), states (F, J))`` of one body (the first by default).

        Frames where the body is absent have NaN positions and state 0.
        """
        ids = self.body_ids
        if body_id is None:
            if not ids:
                raise ConfigError("the take has no bodies")
            body_id = ids[0]
        js = joint_set(self.header.joint_set)
        n = NUM_JOINTS if canonical else len(js)
        t = np.array([f.t for f in self.frames], dtype=np.float64)
        pos = np.full((len(self.frames), n, 3), np.nan)
        st = np.zeros((len(self.frames), n), dtype=np.int8)
        for i, f in enumerate(self.frames):
            for b in f.bodies:
                if b.id == body_id:
                    if canonical:
                        pos[i], st[i] = canonical_from_joint_set(b.positions, b.states, js.name)
                    else:
                        pos[i], st[i] = b.positions, b.states
                    break
        return t, pos, st

    def face_yaws(self, body_id: str | None = None) -> np.ndarray | None:
        """``(F,)`` face yaw (degrees, the sensor's frame) of one body (the first by default) per frame, NaN
        where it has none; None when no frame of it has one (the source gives no face yaw)."""
        ids = self.body_ids
        body_id = body_id if body_id is not None else (ids[0] if ids else None)
        out = np.full(len(self.frames), np.nan)
        for i, f in enumerate(self.frames):
            for b in f.bodies:
                if b.id == body_id:
                    if b.face_yaw is not None:
                        out[i] = b.face_yaw
                    break
        return None if np.isnan(out).all() else out
