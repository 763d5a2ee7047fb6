"""Bounds a character's root must keep on any take, and the check that scores a baked take against them.

numpy only. The bounds (docs/EVALUATION.md, "Root motion on real rigs"):

* the root (Hips) stays between a full crouch and ``HIGH × standing hip
  height`` above the rig's floor, lower only where the input pelvis, after
  σ, is that low itself (someone lying down);
* it never moves more than ``STEP`` metres between consecutive frames unless
  the input pelvis moved that far × σ;
* the feet never go more than ``SINK`` metres under the floor.

Heights are measured from the rig's own floor (its feet's lowest rest point) in
world Z; "standing hip height" is the root head's rest height above that
floor. The feet are every bone from the preset's foot bones down (toes, toe
ends): their heads never go more than ``SINK`` below the lowest of them at
rest, which stands on the floor in the rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rig import RestData

FULL_CROUCH = 0.3
"""Hip height of a full crouch, as a fraction of the standing hip height (hips just above the heels)."""
HIGH = 1.7
"""The root never rises above this many standing hip heights (a jump reaches about 1.3)."""
STEP = 0.5
"""Metres the root may move between consecutive frames without the input pelvis doing the same (× σ)."""
SINK = 0.02
"""Metres a foot may go under the floor."""
HOVER = 0.10
"""Metres a character's lowest foot may stand above the floor while the performer's foot is planted before
it counts as floating (``RootCheck.hover_frames``; shown, not a bound). Above the IK's release height
(9 cm: a foot higher than that is lifted), so a planted foot's own lock never counts; a foot σ-scaled
a little high or an ankle the sensor reads 2–3 cm off does not either."""
PLANTED = 0.05
"""The performer's foot is planted when its lowest ankle is within this of its standing height (the
take's 10th percentile of the lowest ankle)."""
SLACK = 0.05
"""Metres of slack when comparing the root with the input pelvis × σ: the rig's floor is its feet's
lowest bone point, a few centimetres above its soles, and smoothing lags the input by a frame or two."""


CONTINUES_COS = 0.996
"""A bone continues its parent when it starts at the parent's tail and points its way within 5°."""


def foot_joints(rest: RestData, foot_bones) -> list[int]:
    """The bones from the ``foot_bones`` down whose heads are the foot's joints: all of them but a leaf
    bone added to an end bone, i.e. a leaf that continues its parent (starts at its tail, points its way
    within 5°, an only child) where the parent continues its own parent too. An end bone's tail is no
    joint (its length is the file's or the importer's invention), and an exporter turns that tail into a
    leaf bone of its own (Blender's FBX exporter: ``Toe_End`` gets ``Toe_End_end``); counted, that
    phantom toe 10 cm past the toes set the floor and lifted one character's FBX round trip 3 % of its
    hip height above its plain import on a seated take (docs/EVALUATION.md §8)."""
    feet = rest.below(foot_bones)
    inside = set(feet)
    heads, tails = rest.heads, rest.tails
    children: dict[int, list[int]] = {}
    for b in feet:
        children.setdefault(int(rest.parents[b]), []).append(b)

    def continues(b: int) -> bool:
        a = int(rest.parents[b])
        if a not in inside or len(children.get(a, [])) != 1:
            return False
        da, db = tails[a] - heads[a], tails[b] - heads[b]
        na, nb = float(np.linalg.norm(da)), float(np.linalg.norm(db))
        if na < 1e-9 or nb < 1e-9 or np.linalg.norm(heads[b] - tails[a]) > 0.01 * na:
            return False
        return float(np.dot(da, db)) / (na * nb) >= CONTINUES_COS

    return [b for b in feet if children.get(b) or not (continues(b) and continues(int(rest.parents[b])))]


@dataclass(frozen=True)
class RigFrame:
    """Where a rig stands: ``root`` bone index, ``feet`` bone indices (foot bones and everything below),
    ``floor_z`` its feet's lowest rest point (world metres, ``RestData.floor_z``), ``feet_rest_z`` the lowest foot head at rest,
    ``hip_height`` the root head's rest height above the floor, ``origin (3,)`` the root head at rest
    projected onto the floor: the origin of the rig's placement frame (world axes)."""

    root: int
    feet: tuple[int, ...]
    floor_z: float
    feet_rest_z: float
    hip_height: float
    origin: np.ndarray

    @classmethod
    def from_rest(cls, rest: RestData, root_bone: str, foot_bones: tuple[str, ...]) -> "RigFrame":
        heads = rest.world_heads()
        root = rest.index(root_bone)
        feet = foot_joints(rest, foot_bones)
        floor = rest.floor_z(foot_bones)
        feet_rest = float(heads[feet, 2].min()) if feet else floor
        origin = heads[root].copy()
        origin[2] = floor
        return cls(root, tuple(feet), floor, feet_rest, float(heads[root, 2] - floor), origin)

    def placement(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` in the rig's placement frame, in standing hip heights."""
        return (np.asarray(points, dtype=np.float64) - self.origin) / self.hip_height


@dataclass
class RootCheck:
    """The worst value of each bound over a take, and whether each held.

    ``low`` / ``high``: lowest / highest root height ÷ standing hip height;
    ``low_allowed``: the lowest the bound allowed at the lowest frame (a full crouch, or the input pelvis
    × σ there); ``step``: largest move between consecutive frames (m) and ``step_input`` the input
    pelvis move × σ at that frame; ``sink``: deepest foot under the floor (m, positive = under);
    ``frames`` checked; ``bad_frames``: frames breaking any bound. ``hover``: the highest the character's
    lowest foot stood above the floor (m) in a frame whose input foot was planted, and ``hover_frames``
    how many of those frames it floated over ``HOVER`` (not a bound: not in ``bad_frames``; 0 when the
    check was not given the input ankles).
    """

    low: float
    low_allowed: float
    high: float
    step: float
    step_input: float
    sink: float
    frames: int
    bad_frames: int
    hover: float = 0.0
    hover_frames: int = 0

    @property
    def ok(self) -> bool:
        return self.bad_frames == 0

    def as_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, (float, np.floating)) else int(v)) for k, v in self.__dict__.items()}


def check_root(frame: RigFrame, heads: np.ndarray, input_pelvis: np.ndarray, sigma: float,
               input_ankles: np.ndarray | None = None) -> RootCheck:
    """Score world bone heads ``(F, B, 3)`` of one performer (NaN rows: absent) against the bounds.

    ``input_pelvis (F, 3)`` the performer's pelvis in Blender world (floor at z = 0), ``sigma`` the
    root-motion scale the take was baked with; ``input_ankles (F, 2)`` (optional) the performer's ankle
    heights in that world (NaN where not seen), for the floating-feet measure (``RootCheck.hover``).
    """
    heads = np.asarray(heads, dtype=np.float64)
    pelvis = np.asarray(input_pelvis, dtype=np.float64)
    H = frame.hip_height
    root = heads[:, frame.root]
    present = np.isfinite(root).all(-1)
    F = int(present.sum())
    if F == 0:
        return RootCheck(np.nan, np.nan, np.nan, 0.0, 0.0, 0.0, 0, 0)
    h = (root[:, 2] - frame.floor_z) / H
    pel_h = np.where(np.isfinite(pelvis[:, 2]), sigma * pelvis[:, 2] / H, np.inf)
    allowed = np.minimum(FULL_CROUCH, pel_h - SLACK / H)
    bad_low = present & (h < allowed)
    bad_high = present & (h > HIGH)
    step = np.zeros(len(root))
    step_in = np.zeros(len(root))
    pair = present[1:] & present[:-1]
    step[1:] = np.where(pair, np.linalg.norm(root[1:] - root[:-1], axis=-1), 0.0)
    moved = np.linalg.norm(pelvis[1:] - pelvis[:-1], axis=-1)
    step_in[1:] = np.where(pair & np.isfinite(moved), sigma * moved, np.inf)
    bad_step = (step > STEP) & (step > step_in + SLACK)
    if frame.feet:
        z = heads[:, list(frame.feet), 2]
        low_feet = np.min(np.where(np.isfinite(z), z, np.inf), axis=1)
        sink = np.where(present, frame.feet_rest_z - low_feet, -np.inf)
    else:
        sink = np.full(len(root), -np.inf)
    bad_sink = present & (sink > SINK)
    hover, hover_frames = 0.0, 0
    if frame.feet and input_ankles is not None:
        ankle = np.asarray(input_ankles, dtype=np.float64).reshape(len(root), -1)
        low_in = np.min(np.where(np.isfinite(ankle), ankle, np.inf), axis=1)
        seen = present & np.isfinite(low_in)
        if seen.any():
            standing = float(np.percentile(low_in[seen], 10))
            planted = seen & (low_in <= standing + PLANTED)
            up = np.where(planted, -sink, -np.inf)  # the character's lowest foot above its rest height
            if planted.any():
                hover = float(max(np.max(up), 0.0))
                hover_frames = int((up > HOVER).sum())
    lo = int(np.nanargmin(np.where(present, h, np.inf)))
    st = int(np.argmax(step))
    return RootCheck(
        low=float(h[lo]), low_allowed=float(allowed[lo]), high=float(np.nanmax(np.where(present, h, -np.inf))),
        step=float(step[st]), step_input=float(step_in[st]) if np.isfinite(step_in[st]) else 0.0,
        sink=float(np.max(sink)), frames=F, bad_frames=int((bad_low | bad_high | bad_step | bad_sink).sum()),
        hover=hover, hover_frames=hover_frames,
    )


__all__ = ["FULL_CROUCH", "HIGH", "STEP", "SINK", "HOVER", "PLANTED", "foot_joints", "RigFrame", "RootCheck", "check_root"]
