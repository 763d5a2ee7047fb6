"""Sensor camera space to Blender world (SPEC §3): axes, floor and tilt removal, mirror.

Kinect camera space: metres, right-handed, +Y up, +Z from the sensor into the
room, +X toward the sensor's own left. Blender world: metres, Z up, a performer
facing the sensor becomes a character facing −Y. The axis change
``(x_b, y_b, z_b) = (−x_k, z_k, y_k)`` is a proper rotation (det +1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .skeleton import CANONICAL, J, MIRROR, TRACKED

# Rows map camera (x, y, z) to Blender (x, y, z).
CAMERA_TO_BLENDER = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])

FOOT_JOINTS = (J["FootLeft"], J["FootRight"], J["AnkleLeft"], J["AnkleRight"])


def azure_to_kinect_camera(positions_mm: np.ndarray) -> np.ndarray:
    """k4abt camera space (mm, +X right, +Y down, +Z forward) to Kinect camera space (m).

    Two axes flip together, ``(−x, −y, z) / 1000``: flipping one alone would mirror the body.
    """
    p = np.asarray(positions_mm, dtype=np.float64) / 1000.0
    return p * np.array([-1.0, -1.0, 1.0])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 3×3 rotation taking unit vector ``a`` onto unit vector ``b`` (minimal arc)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        raise ConfigError("floor normal points down; expected the plane's normal toward the ceiling")
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


@dataclass(frozen=True)
class CameraPose:
    """How camera-space points become Blender world points: ``world = R @ p + offset``.

    ``rotation (3, 3)`` includes the axis change and the sensor tilt; ``offset (3,)``
    puts the floor at z = 0.
    """

    rotation: np.ndarray
    offset: np.ndarray
    mirror: bool = False

    def apply(self, positions: np.ndarray, states: np.ndarray | None = None):
        """Camera-space canonical positions ``(..., 25, 3)`` to world; mirror swaps labels too.

        Returns positions, or ``(positions, states)`` when states are given.
        """
        p = np.asarray(positions, dtype=np.float64) @ self.rotation.T + self.offset
        if self.mirror:
            p = p * np.array([-1.0, 1.0, 1.0])
            p = p[..., MIRROR, :]
            if states is not None:
                states = np.asarray(states)[..., MIRROR]
        return p if states is None else (p, states)

    def as_matrix(self) -> np.ndarray:
        """4×4 homogeneous matrix camera → world (without the mirror relabel)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.offset
        if self.mirror:
            m[0] *= -1.0
        return m


def pose_from_floor(floor: tuple[float, float, float, float], *, mirror: bool = False) -> CameraPose:
    """Camera pose from a floor plane ``a·x + b·y + c·z + d = 0`` in camera space (Kinect's FloorClipPlane).

    ``(a, b, c)`` is the floor's up normal and ``d`` the sensor height above it.
    """
    a, b, c, d = (float(v) for v in floor)
    n = np.array([a, b, c])
    norm = np.linalg.norm(n)
    if not np.isfinite(norm) or norm < 1e-6:
        raise ConfigError(f"floor plane {floor} has no usable normal")
    n, d = n / norm, d / norm
    tilt = _rotation_between(n, np.array([0.0, 1.0, 0.0]))  # camera → level camera
    rot = CAMERA_TO_BLENDER @ tilt
    # A point on the floor, -d·n, must land at z = 0.
    z_floor = (rot @ (-d * n))[2]
    return CameraPose(rot, np.array([0.0, 0.0, -z_floor]), mirror)


def estimate_pose_from_feet(
    positions: np.ndarray,
    states: np.ndarray | None = None,
    *,
    mirror: bool = False,
    min_depth_span: float = 0.6,
) -> CameraPose:
    """Camera pose estimated from where the feet are over a stretch of frames.

    ``positions (F, 25, 3)`` canonical camera-space joints. The floor height is
    the 5th percentile of the tracked feet's heights; when the feet cover at
    least ``min_depth_span`` metres of depth the tilt is fitted too (a line
    through the lowest foot per depth bin), otherwise the sensor is taken as level.
    """
    p = np.asarray(positions, dtype=np.float64)
    feet = p[:, FOOT_JOINTS, :].reshape(-1, 3)
    if states is not None:
        ok = (np.asarray(states)[:, FOOT_JOINTS] == TRACKED).reshape(-1)
        feet = feet[ok]
    feet = feet[np.isfinite(feet).all(axis=1)]
    if len(feet) == 0:
        # No feet at all: a seated or cropped performer. Put the pelvis 0.95 m up.
        pelvis = p[:, J["SpineBase"], :]
        pelvis = pelvis[np.isfinite(pelvis).all(axis=1)]
        if len(pelvis) == 0:
            return CameraPose(CAMERA_TO_BLENDER.copy(), np.zeros(3), mirror)
        height = float(np.median(pelvis[:, 1])) - 0.95
        return CameraPose(CAMERA_TO_BLENDER.copy(), np.array([0.0, 0.0, -height]), mirror)
    slope = 0.0
    z = feet[:, 2]
    if np.ptp(z) >= min_depth_span:
        bins = np.linspace(z.min(), z.max(), 7)
        zs, ys = [], []
        for lo, hi in zip(bins[:-1], bins[1:]):
            m = (z >= lo) & (z <= hi)
            if m.sum() >= 3:
                zs.append(np.median(z[m]))
                ys.append(np.percentile(feet[m, 1], 5))
        if len(zs) >= 3:
            slope = float(np.polyfit(zs, ys, 1)[0])
    n = np.array([0.0, 1.0, -slope])
    n /= np.linalg.norm(n)
    tilt = _rotation_between(n, np.array([0.0, 1.0, 0.0]))
    rot = CAMERA_TO_BLENDER @ tilt
    heights = (feet @ rot.T)[:, 2]
    # Ankles sit above the floor; the foot joints are close to it. Use the feet's low percentile.
    return CameraPose(rot, np.array([0.0, 0.0, -float(np.percentile(heights, 5))]), mirror)


def default_pose(*, sensor_height: float = 0.8, tilt_deg: float = 0.0, mirror: bool = False) -> CameraPose:
    """Camera pose from a known sensor height (m) and downward tilt (degrees)."""
    t = np.radians(tilt_deg)
    # Pitched down by t, the camera's +Z axis is (0, -sin t, cos t) in a level frame,
    # so world up seen from the camera is (0, cos t, -sin t).
    floor = (0.0, np.cos(t), -np.sin(t), sensor_height)
    return pose_from_floor(floor, mirror=mirror)


__all__ = [
    "CAMERA_TO_BLENDER", "CameraPose", "azure_to_kinect_camera", "pose_from_floor",
    "estimate_pose_from_feet", "default_pose", "CANONICAL",
]
