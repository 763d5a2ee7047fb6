"""Hand-made turning bodies for the turning-filter tests: a rigid canonical body turned about Z, seen by a toy sensor.

The toy sensor swaps left/right labels while ``|yaw| > swap_deg`` (as a Kinect
does with the back to it), marks the far shoulder and hip inferred near
side-on and adds Gaussian noise. Blender world, camera along +Y, body 2.5 m
from the camera; yaw in degrees (docs/DESIGN.md#yaw).
"""

from __future__ import annotations

import numpy as np

from kinect_retarget.core.skeleton import INFERRED, J, MIRROR, NUM_JOINTS, TRACKED

_TEMPLATE = {
    "SpineBase": (0.0, 0.0, 1.0), "SpineMid": (0.0, 0.0, 1.25), "SpineShoulder": (0.0, 0.0, 1.45),
    "Neck": (0.0, 0.0, 1.52), "Head": (0.0, 0.0, 1.66),
    "ShoulderLeft": (0.17, 0.0, 1.42), "ElbowLeft": (0.20, 0.0, 1.15), "WristLeft": (0.22, 0.0, 0.92),
    "HandLeft": (0.23, 0.0, 0.85), "HandTipLeft": (0.24, 0.0, 0.78), "ThumbLeft": (0.22, -0.03, 0.86),
    "HipLeft": (0.08, 0.0, 0.95), "KneeLeft": (0.09, 0.0, 0.52), "AnkleLeft": (0.09, 0.0, 0.10),
    "FootLeft": (0.09, -0.10, 0.03),
}


def template() -> np.ndarray:
    """The facing body ``(25, 3)``: shoulders 0.34 m apart, hips 0.16 m, left = +X."""
    p = np.zeros((NUM_JOINTS, 3))
    for name, xyz in _TEMPLATE.items():
        p[J[name]] = xyz
        twin = name.replace("Left", "Right")
        if twin != name:
            p[J[twin]] = (-xyz[0], xyz[1], xyz[2])
    return p


def turned(yaw_deg: np.ndarray, *, chest_extra_deg: np.ndarray | None = None, depth: float = 2.5) -> np.ndarray:
    """True bodies ``(F, 25, 3)`` at the given yaws; ``chest_extra_deg`` twists the upper body alone."""
    yaw = np.radians(np.asarray(yaw_deg, dtype=np.float64))
    base = template()
    out = np.empty((len(yaw), NUM_JOINTS, 3))
    upper = np.zeros(NUM_JOINTS, bool)
    for n in ("SpineShoulder", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft", "HandTipLeft",
              "ThumbLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HandTipRight", "ThumbRight"):
        upper[J[n]] = True
    extra = np.zeros(len(yaw)) if chest_extra_deg is None else np.radians(chest_extra_deg)
    for i, a in enumerate(yaw):
        for mask, ang in ((~upper, a), (upper, a + extra[i])):
            c, s = np.cos(ang), np.sin(ang)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            out[i, mask] = base[mask] @ rot.T
    out[..., 1] += depth
    return out


def sensed(true_positions: np.ndarray, yaw_deg: np.ndarray, *, swap_deg: float = 90.0, noise: float = 0.0,
           rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """What the toy sensor reports: ``(positions (F, 25, 3), states (F, 25))`` with swapped labels when back-facing."""
    p = true_positions.copy()
    st = np.full(p.shape[:2], TRACKED, np.int8)
    folded = np.abs((np.asarray(yaw_deg) + 180.0) % 360.0 - 180.0)
    for i in range(len(p)):
        side_on = min(folded[i], 180.0 - folded[i]) > 65.0
        if side_on:  # the far shoulder and hip are hidden behind the body: inferred
            for a, b in (("ShoulderLeft", "ShoulderRight"), ("HipLeft", "HipRight")):
                far = J[a] if p[i, J[a], 1] > p[i, J[b], 1] else J[b]
                st[i, far] = INFERRED
        if folded[i] > swap_deg:
            p[i] = p[i, MIRROR]
            st[i] = st[i, MIRROR]
    if noise > 0:
        rng = rng or np.random.default_rng(0)
        p = p + rng.normal(0.0, noise, p.shape)
    return p, st


def turn_profile(fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """``(time (F,), yaw_deg (F,))``: 1.5 s facing, a 475° left turn in 3 s, 1 s hold, 200° back right, 1 s hold."""
    segments = [(1.5, 0.0), (3.0, 475.0), (1.0, 0.0), (2.0, -200.0), (1.0, 0.0)]
    yaw, t = [0.0], [0.0]
    for dur, delta in segments:
        n = int(round(dur * fps))
        start = yaw[-1]
        ramp = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n + 1)[1:])
        yaw.extend(start + delta * ramp)
        t.extend(t[-1] + np.arange(1, n + 1) / fps)
    return np.array(t), np.array(yaw)
