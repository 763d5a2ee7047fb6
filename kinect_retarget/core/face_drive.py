"""The face region's drive of the neck and head: the face yaw relative to the chest, clamped, held and faded.

docs/DESIGN.md#torso-drive. A source that sees the face (the Azure Kinect / Orbbec source, from k4abt's
ear line) gives ``Body.face_yaw``; the pipeline turns it into character space and this module gives the
twist the neck–head chain adds on top of the chest's (``core.retarget``, shared by
``HEAD_TWIST_PROFILE``). Without a face yaw the twist stays 0, so nothing else changes.
"""

from __future__ import annotations

import numpy as np

from .coords import wrap_deg

NECK_RANGE_DEG = 80.0
"""The head's largest turn relative to the chest, each way (degrees): healthy adults rotate the cervical
spine about 70–90° to each side (White & Panjabi, *Clinical Biomechanics of the Spine*)."""
FACE_HOLD_S = 0.5
"""Seconds a lost face yaw's twist is held before it fades (a blink of the face joints' confidence)."""
FACE_FADE_S = 0.5
"""Seconds a fade takes: to 0 when the face stays lost, and from the held pose onto a face seen again."""


class FaceDrive:
    """Causal neck–head twist for one performer: ``update(t, face_deg, chest_deg)`` → twist degrees.

    ``face_deg`` and ``chest_deg`` are yaws in the same frame (docs/DESIGN.md#yaw), ``face_deg`` None or
    NaN when the source gives none. While both are there the twist is ``wrap(face − chest)`` clamped to
    ``±range_deg``; when the face is lost it is held for ``hold_s`` and then fades to 0 over ``fade_s``;
    a face seen again after a loss is faded onto over ``fade_s`` from wherever the twist was (no snap).
    The first frame with a face starts on it (there is no earlier pose to jump from).
    """

    def __init__(self, range_deg: float = NECK_RANGE_DEG, hold_s: float = FACE_HOLD_S,
                 fade_s: float = FACE_FADE_S):
        self.range_deg, self.hold_s, self.fade_s = float(range_deg), float(hold_s), float(fade_s)
        self.reset()

    def reset(self) -> None:
        self.twist_deg = 0.0
        self._t: float | None = None
        self._seen: float | None = None
        self._anchor = 0.0
        self._ramp = 1.0
        self._following = False

    def update(self, t: float, face_deg: float | None, chest_deg: float | None) -> float:
        """The twist (degrees, positive = the head turned further left than the chest) for time ``t`` s."""
        dt = 0.0 if self._t is None else max(float(t) - self._t, 0.0)
        self._t = float(t)
        step = 1.0 if self.fade_s <= 0.0 else dt / self.fade_s
        seen = face_deg is not None and chest_deg is not None and bool(np.isfinite(face_deg)) \
            and bool(np.isfinite(chest_deg))
        if seen:
            target = float(np.clip(wrap_deg(float(face_deg) - float(chest_deg)), -self.range_deg, self.range_deg))
            if not self._following:
                self._following, self._anchor = True, self.twist_deg
                self._ramp = 1.0 if self._seen is None else 0.0
            self._seen = float(t)
        elif self._seen is not None and float(t) - self._seen <= self.hold_s:
            return self.twist_deg
        else:
            target = 0.0
            if self._following:
                self._following, self._anchor, self._ramp = False, self.twist_deg, 0.0
        self._ramp = min(1.0, self._ramp + step) if self._ramp < 1.0 else 1.0
        self.twist_deg = self._anchor + (target - self._anchor) * self._ramp
        return self.twist_deg


__all__ = ["FaceDrive", "NECK_RANGE_DEG", "FACE_HOLD_S", "FACE_FADE_S"]
