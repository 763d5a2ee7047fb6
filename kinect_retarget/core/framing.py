"""Hints for the performer, numpy only: the hands-free recording gesture and how well they are framed.

docs/DESIGN.md#capture ("Hands-free recording", "Framing hints") describes both.
"""

from __future__ import annotations

import math

import numpy as np

from .skeleton import HAND_LASSO, J, NOT_TRACKED


class GestureTrigger:
    """Fires once when a lasso hand (two fingers up) is held for ``hold_s`` seconds; re-arms on release."""

    def __init__(self, hold_s: float = 1.0):
        self.hold_s = float(hold_s)
        self._since: float | None = None
        self._fired = False

    def update(self, t: float, hands: tuple[int, int] | None) -> bool:
        lasso = hands is not None and HAND_LASSO in hands
        if not lasso:
            self._since, self._fired = None, False
            return False
        if self._since is None:
            self._since = t
        if not self._fired and t - self._since >= self.hold_s:
            self._fired = True
            return True
        return False


# Kinect v2 FrameEdges flags (Kinect for Windows SDK 2.0, Body::get_ClippedEdges).
EDGE_RIGHT, EDGE_LEFT, EDGE_TOP, EDGE_BOTTOM = 0x1, 0x2, 0x4, 0x8
TOO_NEAR_M, TOO_FAR_M = 1.0, 4.0  # the v2 sensor tracks bodies best between about 1 and 4 m


def framing_feedback(positions: np.ndarray, states: np.ndarray, *, clipped: int | None = None,
                     space: str = "kinect_camera") -> str | None:
    """A short hint for a performer badly placed in the frame, or None when all is well.

    ``positions (25, 3)`` canonical joints in the take's space (metres),
    ``states (25,)``, ``clipped`` the sensor's FrameEdges flags. Checks how
    many joints are lost, the clipped edges and, in camera space, the depth.
    """
    states = np.asarray(states)
    lost = int((states == NOT_TRACKED).sum())
    if lost > len(states) // 3:
        return f"out of frame: {lost} of {len(states)} joints lost — step into view"
    edges = clipped or 0
    for flag, text in ((EDGE_LEFT, "clipped at the left edge — step right"),
                       (EDGE_RIGHT, "clipped at the right edge — step left"),
                       (EDGE_TOP, "clipped at the top — step back"),
                       (EDGE_BOTTOM, "feet clipped — step back")):
        if edges & flag:
            return text
    if space != "kinect_camera":
        return None
    depth = float(np.asarray(positions)[J["SpineBase"], 2])
    if math.isfinite(depth) and depth < TOO_NEAR_M:
        return f"too near ({depth:.1f} m) — step back"
    if math.isfinite(depth) and depth > TOO_FAR_M:
        return f"too far ({depth:.1f} m) — come closer"
    return None


__all__ = ["GestureTrigger", "framing_feedback", "EDGE_LEFT", "EDGE_RIGHT", "EDGE_TOP", "EDGE_BOTTOM",
           "TOO_NEAR_M", "TOO_FAR_M"]
