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
SLACK = 0.05
"""Metres of slack when comparing the root with the input pelvis × σ: the rig's floor is its feet's
lowest bone point, a few centimetres above its soles, and smoothing lags the input by a frame or two."""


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
        feet = rest.below(foot_bones)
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
    ``frames`` checked; ``bad_frames``: frames breaking any bound.
    """

    low: float
    low_allowed: float
    high: float
    step: float
    step_input: float
    sink: float
    frames: int
    bad_frames: int

    @property
    def ok(self) -> bool:
        return self.bad_frames == 0

    def as_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, (float, np.floating)) else int(v)) for k, v in self.__dict__.items()}


def check_root(frame: RigFrame, heads: np.ndarray, input_pelvis: np.ndarray, sigma: float) -> RootCheck:
    """Score world bone heads ``(F, B, 3)`` of one performer (NaN rows: absent) against the bounds.

    ``input_pelvis (F, 3)`` the performer's pelvis in Blender world (floor at z = 0), ``sigma`` the
    root-motion scale the take was baked with.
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
    lo = int(np.nanargmin(np.where(present, h, np.inf)))
    st = int(np.argmax(step))
    return RootCheck(
        low=float(h[lo]), low_allowed=float(allowed[lo]), high=float(np.nanmax(np.where(present, h, -np.inf))),
        step=float(step[st]), step_input=float(step_in[st]) if np.isfinite(step_in[st]) else 0.0,
        sink=float(np.max(sink)), frames=F, bad_frames=int((bad_low | bad_high | bad_step | bad_sink).sum()),
    )


__all__ = ["FULL_CROUCH", "HIGH", "STEP", "SINK", "RigFrame", "RootCheck", "check_root"]
